// systemd notifications without systemd: a datagram socket stands in for
// NOTIFY_SOCKET, as systemd's own is one, and WATCHDOG_USEC/WATCHDOG_PID are
// set as systemd sets them for the service's main process.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <thread>

#include "daemon/notify.hpp"

namespace scanrig {
namespace {

struct FakeSystemd {
  int fd = -1;
  std::string path;
  FakeSystemd() {
    path = (std::filesystem::temp_directory_path() / ("notify-" + std::to_string(::getpid())))
               .string();
    ::unlink(path.c_str());
    fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
    EXPECT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    ::setenv("NOTIFY_SOCKET", path.c_str(), 1);
  }
  ~FakeSystemd() {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::unsetenv("WATCHDOG_PID");
    ::close(fd);
    ::unlink(path.c_str());
  }
  // The next datagram, or "" after 500 ms.
  std::string next() {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 500) <= 0) return "";
    char buf[512];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    return n > 0 ? std::string(buf, size_t(n)) : "";
  }
  bool quiet() {
    pollfd p{fd, POLLIN, 0};
    return ::poll(&p, 1, 20) == 0;
  }
};

TEST(Notify, ReadyStatusAndStoppingReachSystemd) {
  FakeSystemd systemd;
  Notifier n;
  EXPECT_FALSE(n.watchdog_interval());
  n.ready("scanner and camera open");
  EXPECT_EQ(systemd.next(), "READY=1\nSTATUS=scanner and camera open");
  n.status("scanning: 120 of 1850 lines");
  EXPECT_EQ(systemd.next(), "STATUS=scanning: 120 of 1850 lines");
  n.keep_alive();  // no watchdog asked for: nothing sent
  n.stopping();
  EXPECT_EQ(systemd.next(), "STOPPING=1");
}

TEST(Notify, TheWatchdogIsPingedAtMostEveryHalfInterval) {
  FakeSystemd systemd;
  ::setenv("WATCHDOG_USEC", "200000", 1);
  ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
  Notifier n;
  ASSERT_TRUE(n.watchdog_interval());
  EXPECT_EQ(n.watchdog_interval()->count(), 200000);
  n.keep_alive();
  EXPECT_EQ(systemd.next(), "WATCHDOG=1");
  n.keep_alive();  // too soon
  EXPECT_TRUE(systemd.quiet());
  std::this_thread::sleep_for(std::chrono::milliseconds(110));
  n.keep_alive();
  EXPECT_EQ(systemd.next(), "WATCHDOG=1");
  EXPECT_EQ(n.pings(), 2);
}

TEST(Notify, AWatchdogForAnotherProcessIsNotOurs) {
  FakeSystemd systemd;
  ::setenv("WATCHDOG_USEC", "200000", 1);
  ::setenv("WATCHDOG_PID", "1", 1);
  EXPECT_FALSE(Notifier().watchdog_interval());
}

TEST(Notify, WithoutSystemdNothingHappens) {
  ::unsetenv("NOTIFY_SOCKET");
  Notifier n;
  n.ready("x");
  n.keep_alive();
  EXPECT_EQ(n.pings(), 0);
}

}  // namespace
}  // namespace scanrig
