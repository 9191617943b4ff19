#include "drivers/remote/remote.hpp"

#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <mutex>
#include <vector>

#include "drivers/remote/wire.hpp"
#include "drivers/transport.hpp"

namespace scanrig {

using remote::Op;
using remote::Reader;
using remote::Writer;

namespace {

// A reply takes at most this long beyond the call's own wait: the
// simulated camera renders a frame inside a poll or a dequeue, which takes
// seconds, and tens of them under the sanitizers. Only the camera's thread
// waits this long for a server that hangs.
constexpr int kReplyMarginMs = 60000;

// One connection, one call at a time. A failed call closes it.
class Link {
 public:
  explicit Link(std::string path) : path_(std::move(path)) {}
  bool connected() const { return bool(sock_); }
  bool connect() {
    if (sock_) return true;
    const int s = remote::connect_seqpacket(path_);
    if (s < 0) return false;
    sock_.reset(s);
    return true;
  }
  void drop() { sock_.reset(); }
  std::optional<std::vector<uint8_t>> call(const Writer& w, int wait_ms, int* fd = nullptr) {
    if (!sock_ || !remote::send_message(sock_.get(), w.data())) {
      drop();
      return std::nullopt;
    }
    auto reply = remote::recv_message(sock_.get(), wait_ms + kReplyMarginMs, fd);
    if (!reply) drop();
    return reply;
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  UniqueFd sock_;
};

int gone() {
  errno = ENODEV;
  return -1;
}

class RemoteV4l2 final : public V4l2Syscalls {
 public:
  explicit RemoteV4l2(std::string path) : link_(std::move(path)) {}
  ~RemoteV4l2() override {
    for (const auto& m : maps_) ::munmap(m.addr, m.length);
  }

  int open(const char* path, int flags) override {
    std::lock_guard lock(m_);
    if (!link_.connect()) {
      errno = ENOENT;  // no server: no device
      return -1;
    }
    return simple(Writer().put(Op::kOpen).str(path ? path : "").put(int32_t(flags)), 0);
  }
  int close(int fd) override {
    std::lock_guard lock(m_);
    return simple(Writer().put(Op::kClose).put(int32_t(fd)), 0);
  }
  int ioctl(int fd, unsigned long request, void* arg) override {
    std::lock_guard lock(m_);
    const size_t size = _IOC_SIZE(request);
    Writer w;
    w.put(Op::kIoctl).put(int32_t(fd)).put(uint64_t(request)).bytes(arg, arg ? size : 0);
    auto reply = link_.call(w, 0);
    if (!reply) return gone();
    Reader r(*reply);
    const auto ret = r.get<int32_t>();
    const auto err = r.get<int32_t>();
    const auto out = r.bytes();
    if (!r.ok()) return gone();
    if (arg && out.size() == size) std::memcpy(arg, out.data(), size);
    errno = err;
    return ret;
  }
  void* mmap(size_t length, int prot, int flags, int fd, off_t offset) override {
    std::lock_guard lock(m_);
    int memfd = -1;
    auto reply = link_.call(Writer()
                                .put(Op::kMmap)
                                .put(uint64_t(length))
                                .put(int32_t(prot))
                                .put(int32_t(flags))
                                .put(int32_t(fd))
                                .put(int64_t(offset)),
                            0, &memfd);
    UniqueFd owned(memfd);
    if (!reply) {
      gone();
      return MAP_FAILED;
    }
    Reader r(*reply);
    const auto ret = r.get<int32_t>();
    const auto err = r.get<int32_t>();
    const auto token = r.get<uint64_t>();
    if (!r.ok()) {
      gone();
      return MAP_FAILED;
    }
    if (ret != 0 || memfd < 0) {
      errno = ret != 0 ? err : EIO;
      return MAP_FAILED;
    }
    void* addr = ::mmap(nullptr, length, prot, MAP_SHARED, memfd, 0);
    if (addr == MAP_FAILED) return MAP_FAILED;
    maps_.push_back({addr, length, token});
    return addr;
  }
  int munmap(void* addr, size_t length) override {
    std::lock_guard lock(m_);
    for (auto it = maps_.begin(); it != maps_.end(); ++it) {
      if (it->addr != addr) continue;
      ::munmap(addr, length);
      const uint64_t token = it->token;
      maps_.erase(it);
      if (!link_.connected()) return 0;  // the server's side went with the connection
      return simple(Writer().put(Op::kMunmap).put(token), 0);
    }
    errno = EINVAL;
    return -1;
  }
  int poll(pollfd* fds, nfds_t n, int timeout_ms) override {
    std::lock_guard lock(m_);
    Writer w;
    w.put(Op::kPoll).put(int32_t(timeout_ms)).put(uint32_t(n));
    for (nfds_t i = 0; i < n; ++i) w.put(int32_t(fds[i].fd)).put(int16_t(fds[i].events));
    auto reply = link_.call(w, std::max(0, timeout_ms));
    if (!reply) return gone();
    Reader r(*reply);
    const auto ret = r.get<int32_t>();
    const auto err = r.get<int32_t>();
    for (nfds_t i = 0; i < n; ++i) fds[i].revents = r.get<int16_t>();
    if (!r.ok()) return gone();
    errno = err;
    return ret;
  }

 private:
  // A call whose reply is just (ret, errno).
  int simple(const Writer& w, int wait_ms) {
    auto reply = link_.call(w, wait_ms);
    if (!reply) return gone();
    Reader r(*reply);
    const auto ret = r.get<int32_t>();
    const auto err = r.get<int32_t>();
    if (!r.ok()) return gone();
    errno = err;
    return ret;
  }
  struct Map {
    void* addr;
    size_t length;
    uint64_t token;
  };
  std::mutex m_;
  Link link_;
  std::vector<Map> maps_;
};

// A reply (ok, message, ...): the error named with the line. The reader
// points into `reply`.
Result<Reader> checked(const std::optional<std::vector<uint8_t>>& reply, const std::string& what) {
  if (!reply) return fail(ErrorCode::kIo, what + ": the device server is gone");
  Reader r(*reply);
  const auto ok = r.get<uint8_t>();
  const std::string message = r.str();
  if (!r.ok()) return fail(ErrorCode::kIo, what + ": garbled reply from the device server");
  if (!ok) return fail(ErrorCode::kIo, message);
  return r;
}

class RemoteOutput final : public OutputLine {
 public:
  RemoteOutput(std::unique_ptr<Link> link, std::string name)
      : link_(std::move(link)), name_(std::move(name)) {}
  Result<void> set(bool active) override {
    std::lock_guard lock(m_);
    auto r = checked(link_->call(Writer().put(Op::kGpioSet).put(uint8_t(active)), 0), name_);
    if (!r) return std::unexpected(r.error());
    return {};
  }
  std::string describe() const override { return name_; }

 private:
  std::mutex m_;
  std::unique_ptr<Link> link_;
  std::string name_;
};

class RemoteInput final : public InputLine {
 public:
  RemoteInput(std::unique_ptr<Link> link, std::string name)
      : link_(std::move(link)), name_(std::move(name)) {}
  Result<std::optional<EdgeEvent>> wait_edge(std::chrono::milliseconds timeout) override {
    std::lock_guard lock(m_);
    const int ms = int(std::max<int64_t>(0, timeout.count()));
    const auto reply = link_->call(Writer().put(Op::kGpioWait).put(int32_t(ms)), ms);
    auto r = checked(reply, name_);  // reads from `reply`, which must outlive it
    if (!r) return std::unexpected(r.error());
    const auto has = r->get<uint8_t>();
    const auto rising = r->get<uint8_t>();
    const auto ns = r->get<int64_t>();
    if (!r->ok()) return fail(ErrorCode::kIo, name_ + ": garbled edge from the device server");
    if (!has) return std::optional<EdgeEvent>{};
    EdgeEvent e;
    e.rising = rising;
    e.when = std::chrono::steady_clock::time_point(std::chrono::nanoseconds(ns));
    return std::optional<EdgeEvent>{e};
  }
  std::string describe() const override { return name_; }

 private:
  std::mutex m_;
  std::unique_ptr<Link> link_;
  std::string name_;
};

class RemoteGpio final : public Gpio {
 public:
  explicit RemoteGpio(std::string path) : path_(std::move(path)) {}
  Result<std::unique_ptr<OutputLine>> output(const LineRequest& q, bool initial) override {
    auto link = request(Op::kGpioOutput, q, uint8_t(initial));
    if (!link) return std::unexpected(link.error());
    return std::make_unique<RemoteOutput>(std::move(*link), line_name(q));
  }
  Result<std::unique_ptr<InputLine>> input(const LineRequest& q, Edge edge) override {
    auto link = request(Op::kGpioInput, q, uint8_t(edge));
    if (!link) return std::unexpected(link.error());
    return std::make_unique<RemoteInput>(std::move(*link), line_name(q));
  }
  std::string describe() const override { return "gpio sim:" + path_; }

 private:
  std::string line_name(const LineRequest& q) const { return describe() + " line " + q.line; }
  // A connection of its own holding line `q`, asked for with `op` (the
  // initial level of an output, the edges of an input in `extra`).
  Result<std::unique_ptr<Link>> request(Op op, const LineRequest& q, uint8_t extra) {
    auto link = std::make_unique<Link>(path_);
    if (!link->connect())
      return fail(ErrorCode::kIo,
                  line_name(q) + ": cannot reach the device server: " + std::strerror(errno));
    auto r = checked(
        link->call(
            Writer().put(op).str(q.line).str(q.consumer).put(uint8_t(q.active_low)).put(extra), 0),
        line_name(q));
    if (!r) return std::unexpected(r.error());
    return link;
  }
  std::string path_;
};

}  // namespace

std::optional<std::string> remote_device_path(const std::string& device) {
  if (device.rfind("sim:", 0) != 0 || device.size() <= 4) return std::nullopt;
  return device.substr(4);
}

std::unique_ptr<V4l2Syscalls> make_remote_v4l2(const std::string& socket_path) {
  return std::make_unique<RemoteV4l2>(socket_path);
}

Result<std::unique_ptr<Gpio>> open_remote_gpio(const std::string& socket_path) {
  const int s = remote::connect_seqpacket(socket_path);
  if (s < 0)
    return fail(ErrorCode::kIo, "gpio sim:" + socket_path +
                                    ": cannot reach the device server: " + std::strerror(errno));
  ::close(s);
  return std::make_unique<RemoteGpio>(socket_path);
}

}  // namespace scanrig
