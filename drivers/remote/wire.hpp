// The remote-device protocol: how a camera and a GPIO chip in another
// process (the simulated rig, `scanrig-sim rig`) reach the daemon's drivers.
// One Unix SOCK_SEQPACKET connection carries one request and one reply at a
// time; a message is an op byte and little-endian fields. The V4L2 ops carry
// the system calls of the driver's seam unchanged (an ioctl's argument is
// the _IOC_SIZE bytes of its struct, both ways); an mmap is answered with a
// memfd (SCM_RIGHTS) that the server fills on every DQBUF. A GPIO line is a
// connection of its own: closing it releases the line. See docs/daemon.md.
#pragma once

#include <cstdint>
#include <cstring>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace scanrig::remote {

enum class Op : uint8_t {
  kOpen = 1,
  kClose,
  kIoctl,
  kMmap,
  kMunmap,
  kPoll,
  kGpioOutput = 20,
  kGpioInput,
  kGpioSet,
  kGpioWait,
};

inline constexpr size_t kMaxMessage = 64 * 1024;

class Writer {
 public:
  template <class T>
  Writer& put(T v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    b_.insert(b_.end(), p, p + sizeof v);
    return *this;
  }
  Writer& bytes(const void* data, size_t n) {
    put(uint32_t(n));
    const auto* p = static_cast<const uint8_t*>(data);
    b_.insert(b_.end(), p, p + n);
    return *this;
  }
  Writer& str(const std::string& s) { return bytes(s.data(), s.size()); }
  const std::vector<uint8_t>& data() const { return b_; }

 private:
  std::vector<uint8_t> b_;
};

// Reads fields in order; a short message makes ok() false and every later
// field zero, so a garbled message is refused, never read past its end.
class Reader {
 public:
  explicit Reader(std::span<const uint8_t> b) : b_(b) {}
  template <class T>
  T get() {
    T v{};
    if (pos_ + sizeof v > b_.size()) {
      ok_ = false;
      return v;
    }
    std::memcpy(&v, b_.data() + pos_, sizeof v);
    pos_ += sizeof v;
    return v;
  }
  std::span<const uint8_t> bytes() {
    const auto n = get<uint32_t>();
    if (!ok_ || pos_ + n > b_.size()) {
      ok_ = false;
      return {};
    }
    auto out = b_.subspan(pos_, n);
    pos_ += n;
    return out;
  }
  std::string str() {
    auto s = bytes();
    return {s.begin(), s.end()};
  }
  bool ok() const { return ok_; }

 private:
  std::span<const uint8_t> b_;
  size_t pos_ = 0;
  bool ok_ = true;
};

// One message each way on a SOCK_SEQPACKET socket, with an optional file
// descriptor. send_message: false on failure. recv_message: nullopt on
// failure, hang-up or timeout (timeout_ms < 0: wait).
bool send_message(int sock, const std::vector<uint8_t>& msg, int pass_fd = -1);
std::optional<std::vector<uint8_t>> recv_message(int sock, int timeout_ms, int* got_fd = nullptr);

// A connected SOCK_SEQPACKET socket to `path`, or -1 with errno set.
int connect_seqpacket(const std::string& path);

}  // namespace scanrig::remote
