#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "drivers/transport.hpp"

namespace scanrig {

void UniqueFd::reset(int fd) {
  if (fd_ >= 0) ::close(fd_);
  fd_ = fd;
}

namespace {

using Clock = std::chrono::steady_clock;

int remaining_ms(Clock::time_point deadline) {
  const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now());
  return static_cast<int>(std::max<int64_t>(0, left.count()));
}

class TcpTransport final : public Transport {
 public:
  explicit TcpTransport(TcpOptions o) : o_(std::move(o)) {}

  std::string describe() const override { return "tcp " + o_.host + ":" + std::to_string(o_.port); }
  bool is_open() const override { return static_cast<bool>(fd_); }
  void close() override { fd_.reset(); }

  Result<void> open() override {
    close();
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* res = nullptr;
    const std::string port = std::to_string(o_.port);
    if (const int e = getaddrinfo(o_.host.c_str(), port.c_str(), &hints, &res); e != 0)
      return fail(ErrorCode::kIo, describe() + ": cannot resolve: " + gai_strerror(e));
    std::string why = "no address";
    for (addrinfo* a = res; a; a = a->ai_next) {
      UniqueFd s(
          ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol));
      if (!s) {
        why = std::strerror(errno);
        continue;
      }
      if (::connect(s.get(), a->ai_addr, a->ai_addrlen) != 0) {
        if (errno != EINPROGRESS) {
          why = std::strerror(errno);
          continue;
        }
        pollfd p{s.get(), POLLOUT, 0};
        const int n = ::poll(&p, 1, static_cast<int>(o_.connect_timeout.count()));
        if (n == 0) {
          why = "connect timed out after " + std::to_string(o_.connect_timeout.count()) + " ms";
          continue;
        }
        int err = 0;
        socklen_t len = sizeof err;
        if (n < 0 || ::getsockopt(s.get(), SOL_SOCKET, SO_ERROR, &err, &len) != 0 || err != 0) {
          why = std::strerror(n < 0 ? errno : err);
          continue;
        }
      }
      const int one = 1;
      ::setsockopt(s.get(), IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      if (o_.keepalive) {
        const int idle = 5, interval = 1, count = 3;
        ::setsockopt(s.get(), SOL_SOCKET, SO_KEEPALIVE, &one, sizeof one);
        ::setsockopt(s.get(), IPPROTO_TCP, TCP_KEEPIDLE, &idle, sizeof idle);
        ::setsockopt(s.get(), IPPROTO_TCP, TCP_KEEPINTVL, &interval, sizeof interval);
        ::setsockopt(s.get(), IPPROTO_TCP, TCP_KEEPCNT, &count, sizeof count);
      }
      fd_ = std::move(s);
      freeaddrinfo(res);
      return {};
    }
    freeaddrinfo(res);
    return fail(ErrorCode::kIo, describe() + ": cannot connect: " + why);
  }

  Result<size_t> read(std::span<uint8_t> out, std::chrono::milliseconds timeout) override {
    if (!fd_) return fail(ErrorCode::kIo, describe() + ": not connected");
    const auto deadline = Clock::now() + timeout;
    for (;;) {
      const ssize_t n = ::recv(fd_.get(), out.data(), out.size(), 0);
      if (n > 0) return static_cast<size_t>(n);
      if (n == 0) {
        close();
        return fail(ErrorCode::kIo, describe() + ": the far end closed the connection");
      }
      if (errno == EINTR) continue;
      if (errno != EAGAIN && errno != EWOULDBLOCK) {
        const std::string why = std::strerror(errno);
        close();
        return fail(ErrorCode::kIo, describe() + ": " + why);
      }
      const int left = remaining_ms(deadline);
      if (left == 0) return size_t{0};
      pollfd p{fd_.get(), POLLIN, 0};
      const int r = ::poll(&p, 1, left);
      if (r == 0) return size_t{0};
      if (r < 0 && errno != EINTR) {
        const std::string why = std::strerror(errno);
        close();
        return fail(ErrorCode::kIo, describe() + ": " + why);
      }
      // POLLHUP/POLLERR: recv reports which on the next turn.
    }
  }

  Result<void> write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) override {
    if (!fd_) return fail(ErrorCode::kIo, describe() + ": not connected");
    const auto deadline = Clock::now() + timeout;
    size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::send(fd_.get(), bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
      if (n > 0) {
        done += static_cast<size_t>(n);
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) {
        const std::string why = std::strerror(errno);
        close();
        return fail(ErrorCode::kIo, describe() + ": " + why);
      }
      const int left = remaining_ms(deadline);
      pollfd p{fd_.get(), POLLOUT, 0};
      if (left == 0 || ::poll(&p, 1, left) == 0) {
        close();
        return fail(ErrorCode::kIo, describe() + ": write timed out after " +
                                        std::to_string(timeout.count()) + " ms");
      }
    }
    return {};
  }

 private:
  TcpOptions o_;
  UniqueFd fd_;
};

}  // namespace

std::unique_ptr<Transport> make_tcp_transport(const TcpOptions& options) {
  return std::make_unique<TcpTransport>(options);
}

Result<TcpOptions> parse_tcp_address(const std::string& address) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == address.size())
    return fail(ErrorCode::kInvalidInput, "'" + address + "': expected HOST:PORT");
  TcpOptions o;
  o.host = address.substr(0, colon);
  if (o.host.size() > 2 && o.host.front() == '[' && o.host.back() == ']')
    o.host = o.host.substr(1, o.host.size() - 2);
  const std::string p = address.substr(colon + 1);
  char* end = nullptr;
  const long port = std::strtol(p.c_str(), &end, 10);
  if (*end != '\0' || port < 1 || port > 65535)
    return fail(ErrorCode::kInvalidInput, "'" + address + "': port must be 1 to 65535");
  o.port = static_cast<uint16_t>(port);
  return o;
}

}  // namespace scanrig
