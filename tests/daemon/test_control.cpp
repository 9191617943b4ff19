// The control socket: replies to requests, JSON errors for malformed and
// oversized ones, a client that floods without reading cannot hold up the
// others, and a stale socket is replaced while a live one is not taken over.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include "daemon/control.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;

std::string sock_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          (name + "-" + std::to_string(::getpid()) + ".sock"))
      .string();
}

nlohmann::json echo(const nlohmann::json& req) {
  if (req["cmd"] == "status") return {{"ok", true}, {"state", "idle"}};
  if (req["cmd"] == "boom") throw std::runtime_error("the handler broke");
  return {{"ok", false}, {"error", "unknown command '" + req["cmd"].get<std::string>() + "'"}};
}

struct Running {
  ControlServer server;
  std::atomic<bool> stop{false};
  std::jthread thread;
  explicit Running(ControlServer s) : server(std::move(s)) {
    thread = std::jthread([this] {
      while (!stop) server.serve(10ms, echo);
    });
  }
  ~Running() {
    stop = true;
    thread.join();
  }
};

UniqueFd raw_client(const std::string& path) {
  UniqueFd fd(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
  EXPECT_EQ(::connect(fd.get(), reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  return fd;
}

std::string read_line(int fd) {
  std::string in;
  while (in.find('\n') == std::string::npos) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 1000) <= 0) return in;
    char buf[256];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return in;
    in.append(buf, size_t(n));
  }
  return in.substr(0, in.find('\n'));
}

TEST(Control, RequestsGetRepliesAndBadOnesJsonErrors) {
  const std::string path = sock_path("control-basic");
  auto s = ControlServer::listen(path, {});
  ASSERT_TRUE(s) << s.error().message;
  Running run(std::move(*s));
  auto r = control_request(path, {{"cmd", "status"}}, 1s);
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_EQ((*r)["state"], "idle");
  r = control_request(path, {{"cmd", "fly"}}, 1s);
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["ok"], false);
  r = control_request(path, {{"cmd", "boom"}}, 1s);
  ASSERT_TRUE(r);
  EXPECT_NE((*r)["error"].get<std::string>().find("the handler broke"), std::string::npos);
  for (const char* bad : {"{not json\n", "[1,2]\n", "{\"cmd\": 3}\n"}) {
    UniqueFd c = raw_client(path);
    ASSERT_EQ(::send(c.get(), bad, std::strlen(bad), 0), ssize_t(std::strlen(bad)));
    const auto j = nlohmann::json::parse(read_line(c.get()), nullptr, false);
    ASSERT_FALSE(j.is_discarded()) << bad;
    EXPECT_EQ(j["ok"], false) << bad;
  }
}

TEST(Control, AnOversizedRequestIsAnsweredAndDropped) {
  const std::string path = sock_path("control-big");
  ControlOptions o;
  o.max_request_bytes = 1000;
  auto s = ControlServer::listen(path, o);
  ASSERT_TRUE(s);
  Running run(std::move(*s));
  UniqueFd c = raw_client(path);
  const std::string big(5000, 'x');
  (void)::send(c.get(), big.data(), big.size(), MSG_NOSIGNAL);
  const auto j = nlohmann::json::parse(read_line(c.get()), nullptr, false);
  ASSERT_FALSE(j.is_discarded());
  EXPECT_NE(j["error"].get<std::string>().find("longer than 1000"), std::string::npos);
  char b;
  pollfd p{c.get(), POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 1000), 1);
  EXPECT_LE(::recv(c.get(), &b, 1, 0), 0) << "the connection is closed (or reset)";
  EXPECT_TRUE(control_request(path, {{"cmd", "status"}}, 1s)) << "and the server goes on";
}

TEST(Control, AFloodingClientThatNeverReadsCannotHoldUpTheOthers) {
  const std::string path = sock_path("control-flood");
  ControlOptions o;
  o.max_pending_reply_bytes = 64 * 1024;
  auto s = ControlServer::listen(path, o);
  ASSERT_TRUE(s);
  Running run(std::move(*s));
  UniqueFd flood = raw_client(path);
  std::atomic<bool> stop{false};
  std::jthread flooder([&] {
    const std::string req = "{\"cmd\":\"status\"}\n";
    std::string burst;
    for (int i = 0; i < 200; ++i) burst += req;
    while (!stop)
      if (::send(flood.get(), burst.data(), burst.size(), MSG_NOSIGNAL | MSG_DONTWAIT) < 0 &&
          errno != EAGAIN)
        break;
  });
  std::this_thread::sleep_for(200ms);
  for (int i = 0; i < 5; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    auto r = control_request(path, {{"cmd", "status"}}, 1s);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_LT(std::chrono::steady_clock::now() - t0, 500ms);
  }
  stop = true;
  flooder.join();
  EXPECT_GE(run.server.dropped(), 1u) << "the flooding client is dropped";
}

TEST(Control, AStaleSocketIsReplacedButALiveOneIsNotTaken) {
  const std::string path = sock_path("control-stale");
  {
    auto first = ControlServer::listen(path, {});
    ASSERT_TRUE(first);
    auto second = ControlServer::listen(path, {});
    ASSERT_FALSE(second);
    EXPECT_NE(second.error().message.find("another daemon"), std::string::npos);
    EXPECT_TRUE(std::filesystem::exists(path))
        << "the refused second server must leave the first one's socket alone";
  }
  // A dead daemon's socket file: bind one and close it without unlinking.
  {
    UniqueFd dead(::socket(AF_UNIX, SOCK_STREAM, 0));
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
    ASSERT_EQ(::bind(dead.get(), reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  }
  EXPECT_TRUE(ControlServer::listen(path, {})) << "a stale socket is replaced";
  std::ofstream(path + ".file") << "x";
  EXPECT_FALSE(ControlServer::listen(path + ".file", {}));
  EXPECT_FALSE(ControlServer::listen("/tmp/" + std::string(200, 'x'), {}));
  std::filesystem::remove(path + ".file");
}

}  // namespace
}  // namespace scanrig
