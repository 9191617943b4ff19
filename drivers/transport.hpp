// Byte transports under the scanner driver: the driver reads and writes
// bytes with timeouts and learns when the far end has gone, whatever the
// link: TCP (POSIX sockets) or a serial line (libserialport).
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
  // How long the link takes to carry one byte: a serial line's character
  // time (start, data, parity and stop bits at its baud rate); 0 where that
  // is too short to matter (TCP).
  virtual double seconds_per_byte() const { return 0; }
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

enum class Parity { kNone, kOdd, kEven };
enum class FlowControl { kNone, kXonXoff, kRtsCts, kDtrDsr };

struct SerialOptions {
  std::string device;  // /dev/ttyS0, /dev/ttyUSB0, or a symlink such as /dev/serial/by-id/...
  int baud = 115200;
  int data_bits = 8;  // 5-8
  Parity parity = Parity::kNone;
  int stop_bits = 1;  // 1 or 2
  FlowControl flow = FlowControl::kNone;
  // Checks the values; errors name the field.
  Result<void> validate() const;
  // Bytes per second the line carries: one start bit, data, parity, stop.
  double bytes_per_second() const {
    return baud / (1.0 + data_bits + (parity == Parity::kNone ? 0 : 1) + stop_bits);
  }
};

Result<Parity> parse_parity(const std::string& s);     // none | odd | even
Result<FlowControl> parse_flow(const std::string& s);  // none | xonxoff | rtscts | dtrdsr

// Serial line through libserialport. The device path is resolved anew on
// every open, so a udev symlink that moves to a re-enumerated USB adapter is
// followed. A hang-up (POLLHUP/POLLERR on the port's handle, or EIO) is an
// error and closes the port, so the driver reopens it with backoff.
std::unique_ptr<Transport> make_serial_transport(const SerialOptions& options);

}  // namespace scanrig
