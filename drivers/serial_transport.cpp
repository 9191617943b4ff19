// The serial transport: libserialport for opening and configuring the port,
// poll() on its handle for waiting, so that a hang-up is seen as one (a
// blocking libserialport read only times out, spinning, when the far end has
// gone).
#include <libserialport.h>
#include <poll.h>

#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>

#include "drivers/transport.hpp"

namespace scanrig {

namespace {

using Clock = std::chrono::steady_clock;

int remaining_ms(Clock::time_point deadline) {
  const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now());
  return static_cast<int>(std::max<int64_t>(0, left.count()));
}

// An open libserialport port, closed and freed on every path.
struct PortDeleter {
  void operator()(sp_port* p) const {
    sp_close(p);
    sp_free_port(p);
  }
};
using PortPtr = std::unique_ptr<sp_port, PortDeleter>;

std::string sp_why() {
  char* m = sp_last_error_message();
  std::string s = m ? m : "unknown error";
  sp_free_error_message(m);
  return s;
}

class SerialTransport final : public Transport {
 public:
  explicit SerialTransport(SerialOptions o) : o_(std::move(o)) {}

  std::string describe() const override {
    return "serial " + o_.device +
           (resolved_.empty() || resolved_ == o_.device ? std::string() : " (" + resolved_ + ")");
  }
  bool is_open() const override { return static_cast<bool>(port_); }
  void close() override { port_.reset(); }
  double seconds_per_byte() const override {
    const int bits = 1 + o_.data_bits + (o_.parity == Parity::kNone ? 0 : 1) + o_.stop_bits;
    return o_.baud > 0 ? double(bits) / o_.baud : 0;
  }

  Result<void> open() override {
    close();
    if (auto v = o_.validate(); !v)
      return fail(ErrorCode::kConfig, describe() + ": " + v.error().message);
    // libserialport finds a port by its /dev name in sysfs: give it the
    // device a symlink points to.
    char real[PATH_MAX];
    if (!::realpath(o_.device.c_str(), real))
      return fail(ErrorCode::kIo, describe() + ": " + std::strerror(errno));
    resolved_ = real;
    sp_port* raw = nullptr;
    if (sp_get_port_by_name(real, &raw) != SP_OK)
      return fail(ErrorCode::kIo, describe() + ": not a serial port: " + sp_why());
    if (sp_open(raw, SP_MODE_READ_WRITE) != SP_OK) {
      const std::string why = sp_why();
      sp_free_port(raw);
      return fail(ErrorCode::kIo, describe() + ": cannot open: " + why);
    }
    PortPtr port(raw);
    const sp_parity parity = o_.parity == Parity::kOdd    ? SP_PARITY_ODD
                             : o_.parity == Parity::kEven ? SP_PARITY_EVEN
                                                          : SP_PARITY_NONE;
    const sp_flowcontrol flow = o_.flow == FlowControl::kXonXoff  ? SP_FLOWCONTROL_XONXOFF
                                : o_.flow == FlowControl::kRtsCts ? SP_FLOWCONTROL_RTSCTS
                                : o_.flow == FlowControl::kDtrDsr ? SP_FLOWCONTROL_DTRDSR
                                                                  : SP_FLOWCONTROL_NONE;
    struct Step {
      const char* what;
      sp_return r;
    };
    for (const Step& s : {Step{"baud rate", sp_set_baudrate(raw, o_.baud)},
                          Step{"data bits", sp_set_bits(raw, o_.data_bits)},
                          Step{"parity", sp_set_parity(raw, parity)},
                          Step{"stop bits", sp_set_stopbits(raw, o_.stop_bits)},
                          Step{"flow control", sp_set_flowcontrol(raw, flow)}})
      if (s.r != SP_OK)
        return fail(ErrorCode::kIo, describe() + ": cannot set " + s.what + ": " + sp_why());
    // What an earlier session left in the buffers is not ours.
    sp_flush(raw, SP_BUF_BOTH);
    if (sp_get_port_handle(raw, &handle_) != SP_OK)
      return fail(ErrorCode::kIo, describe() + ": no handle: " + sp_why());
    port_ = std::move(port);
    return {};
  }

  Result<size_t> read(std::span<uint8_t> out, std::chrono::milliseconds timeout) override {
    if (!port_) return fail(ErrorCode::kIo, describe() + ": not open");
    const auto deadline = Clock::now() + timeout;
    for (;;) {
      pollfd p{handle_, POLLIN, 0};
      const int r = ::poll(&p, 1, remaining_ms(deadline));
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return broken(std::strerror(errno));
      if (r == 0) return size_t{0};
      if (p.revents & (POLLHUP | POLLERR | POLLNVAL))
        return broken(p.revents & POLLHUP ? "hung up" : "line error");
      const int n = sp_nonblocking_read(port_.get(), out.data(), out.size());
      if (n < 0) return broken(sp_why());
      if (n > 0) return static_cast<size_t>(n);
      if (remaining_ms(deadline) == 0) return size_t{0};
    }
  }

  Result<void> write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) override {
    if (!port_) return fail(ErrorCode::kIo, describe() + ": not open");
    const auto deadline = Clock::now() + timeout;
    size_t done = 0;
    while (done < bytes.size()) {
      const int n = sp_nonblocking_write(port_.get(), bytes.data() + done, bytes.size() - done);
      if (n < 0) return broken(sp_why());
      done += static_cast<size_t>(n);
      if (done == bytes.size()) break;
      pollfd p{handle_, POLLOUT, 0};
      const int r = ::poll(&p, 1, remaining_ms(deadline));
      if (r < 0 && errno == EINTR) continue;
      if (r == 0) return broken("write timed out after " + std::to_string(timeout.count()) + " ms");
      if (r < 0 || (p.revents & (POLLHUP | POLLERR | POLLNVAL)))
        return broken(r < 0 ? std::strerror(errno) : "hung up");
    }
    return {};
  }

 private:
  Error broken_error(const std::string& why) {
    close();
    return Error{ErrorCode::kIo, describe() + ": " + why};
  }
  std::unexpected<Error> broken(const std::string& why) {
    return std::unexpected(broken_error(why));
  }

  SerialOptions o_;
  std::string resolved_;
  PortPtr port_;
  int handle_ = -1;
};

}  // namespace

Result<void> SerialOptions::validate() const {
  if (device.empty()) return fail(ErrorCode::kConfig, "serial device: empty");
  if (baud < 50 || baud > 4000000)
    return fail(ErrorCode::kConfig, "baud " + std::to_string(baud) + ": must be 50 to 4000000");
  if (data_bits < 5 || data_bits > 8)
    return fail(ErrorCode::kConfig, "data bits " + std::to_string(data_bits) + ": must be 5 to 8");
  if (stop_bits != 1 && stop_bits != 2)
    return fail(ErrorCode::kConfig, "stop bits " + std::to_string(stop_bits) + ": must be 1 or 2");
  return {};
}

Result<Parity> parse_parity(const std::string& s) {
  if (s == "none") return Parity::kNone;
  if (s == "odd") return Parity::kOdd;
  if (s == "even") return Parity::kEven;
  return fail(ErrorCode::kConfig, "parity '" + s + "': expected none, odd or even");
}

Result<FlowControl> parse_flow(const std::string& s) {
  if (s == "none") return FlowControl::kNone;
  if (s == "xonxoff") return FlowControl::kXonXoff;
  if (s == "rtscts") return FlowControl::kRtsCts;
  if (s == "dtrdsr") return FlowControl::kDtrDsr;
  return fail(ErrorCode::kConfig,
              "flow control '" + s + "': expected none, xonxoff, rtscts or dtrdsr");
}

std::unique_ptr<Transport> make_serial_transport(const SerialOptions& options) {
  return std::make_unique<SerialTransport>(options);
}

}  // namespace scanrig
