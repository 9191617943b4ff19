// Byte transports under the scanner driver: the driver reads and writes
// bytes with timeouts and learns when the far end has gone, whatever the
// link. TCP here; serial (libserialport) comes next.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "core/error.hpp"

namespace scanrig {

class Transport {
 public:
  virtual ~Transport() = default;
  // Opens (or reopens) the link. Errors name the device or address.
  virtual Result<void> open() = 0;
  virtual void close() = 0;
  virtual bool is_open() const = 0;
  // Up to out.size() bytes; 0 when nothing came within the timeout. An
  // error when the far end hung up or the link failed (then closed).
  virtual Result<size_t> read(std::span<uint8_t> out, std::chrono::milliseconds timeout) = 0;
  // All of the bytes, or an error (timeout included; then closed).
  virtual Result<void> write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) = 0;
  virtual std::string describe() const = 0;
};

// An owned file descriptor.
class UniqueFd {
 public:
  UniqueFd() = default;
  explicit UniqueFd(int fd) : fd_(fd) {}
  UniqueFd(UniqueFd&& o) noexcept : fd_(o.release()) {}
  UniqueFd& operator=(UniqueFd&& o) noexcept {
    if (this != &o) reset(o.release());
    return *this;
  }
  UniqueFd(const UniqueFd&) = delete;
  UniqueFd& operator=(const UniqueFd&) = delete;
  ~UniqueFd() { reset(); }
  int get() const { return fd_; }
  explicit operator bool() const { return fd_ >= 0; }
  int release() {
    const int f = fd_;
    fd_ = -1;
    return f;
  }
  void reset(int fd = -1);

 private:
  int fd_ = -1;
};

struct TcpOptions {
  std::string host = "127.0.0.1";
  uint16_t port = 0;
  std::chrono::milliseconds connect_timeout{2000};
  bool keepalive = true;  // idle 5 s, then 3 probes 1 s apart
};

// POSIX TCP client: non-blocking connect with a timeout, TCP keepalive,
// poll-based reads and writes, hang-up detection.
std::unique_ptr<Transport> make_tcp_transport(const TcpOptions& options);

// "HOST:PORT" -> options; errors say what is wrong.
Result<TcpOptions> parse_tcp_address(const std::string& address);

}  // namespace scanrig
