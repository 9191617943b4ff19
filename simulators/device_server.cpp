#include "simulators/device_server.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <map>
#include <set>

#include "drivers/remote/wire.hpp"

namespace scanrig::sim {

using remote::Op;
using remote::Reader;
using remote::Writer;

Result<std::unique_ptr<DeviceServer>> DeviceServer::listen(const std::string& path,
                                                           V4l2Syscalls* camera, Gpio* gpio) {
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof a.sun_path)
    return fail(ErrorCode::kInvalidInput, "device socket " + path + ": path empty or too long");
  std::memcpy(a.sun_path, path.c_str(), path.size() + 1);
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode))
      return fail(ErrorCode::kIo, "device socket " + path + ": exists and is not a socket");
    ::unlink(path.c_str());  // stale: a server that is still running would hold it
  }
  std::unique_ptr<DeviceServer> s(new DeviceServer);
  s->path_ = path;
  s->camera_ = camera;
  s->gpio_ = gpio;
  s->listen_fd_ = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (s->listen_fd_ < 0 || ::bind(s->listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::listen(s->listen_fd_, 8) != 0 || ::pipe2(s->wake_, O_CLOEXEC) != 0)
    return fail(ErrorCode::kIo, "device socket " + path + ": " + std::strerror(errno));
  s->acceptor_ = std::thread([p = s.get()] { p->accept_loop(); });
  return s;
}

DeviceServer::~DeviceServer() {
  if (wake_[1] >= 0) {
    const char c = 0;
    [[maybe_unused]] auto n = ::write(wake_[1], &c, 1);
  }
  if (acceptor_.joinable()) acceptor_.join();
  {
    std::lock_guard lock(m_);
    for (int fd : open_) ::shutdown(fd, SHUT_RDWR);  // their threads see the hang-up
  }
  for (auto& t : threads_) t.join();
  for (int fd : {listen_fd_, wake_[0], wake_[1]})
    if (fd >= 0) ::close(fd);
  if (!path_.empty()) ::unlink(path_.c_str());
}

int DeviceServer::connections() const {
  std::lock_guard lock(m_);
  return int(open_.size());
}

void DeviceServer::accept_loop() {
  for (;;) {
    pollfd p[2] = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
    if (::poll(p, 2, -1) < 0) {
      if (errno == EINTR) continue;
      return;
    }
    if (p[1].revents) return;
    if (!(p[0].revents & POLLIN)) continue;
    const int c = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) continue;
    std::lock_guard lock(m_);
    open_.push_back(c);
    threads_.emplace_back([this, c] { serve(c); });
  }
}

namespace {

struct Mapping {
  off_t offset = 0;
  void* device = nullptr;  // what the device's mmap returned
  void* shared = nullptr;  // the memfd, as the client sees it
  size_t length = 0;
};

std::vector<uint8_t> ret_errno(int ret, int err) {
  return Writer().put(int32_t(ret)).put(int32_t(ret < 0 ? err : 0)).data();
}

std::vector<uint8_t> gpio_reply(const Result<void>& r) {
  return Writer().put(uint8_t(r.has_value())).str(r ? std::string() : r.error().message).data();
}

}  // namespace

void DeviceServer::serve(int sock) {
  std::set<int> fds;
  std::map<uint64_t, Mapping> maps;
  uint64_t next_token = 1;
  std::unique_ptr<OutputLine> out;
  std::unique_ptr<InputLine> in;

  for (;;) {
    auto msg = remote::recv_message(sock, -1);
    if (!msg) break;
    Reader r(*msg);
    const auto op = Op(r.get<uint8_t>());
    std::vector<uint8_t> reply;
    int pass_fd = -1;
    const bool v4l2_op = op >= Op::kOpen && op <= Op::kPoll;
    if (v4l2_op && !camera_) {
      reply = ret_errno(-1, ENODEV);
    } else if (op == Op::kOpen) {
      const std::string path = r.str();
      const auto flags = r.get<int32_t>();
      if (!r.ok()) break;
      const int fd = camera_->open(path.c_str(), flags);
      reply = ret_errno(fd, errno);
      if (fd >= 0) fds.insert(fd);
    } else if (op == Op::kClose) {
      const auto fd = r.get<int32_t>();
      if (!r.ok()) break;
      const int ret = fds.count(fd) ? camera_->close(fd) : (errno = EBADF, -1);
      reply = ret_errno(ret, errno);
      fds.erase(fd);
    } else if (op == Op::kIoctl) {
      const auto fd = r.get<int32_t>();
      const auto request = r.get<uint64_t>();
      const auto arg = r.bytes();
      if (!r.ok()) break;
      std::vector<uint8_t> buf(arg.begin(), arg.end());
      int ret, err = 0;
      if (buf.size() != _IOC_SIZE(request) || !fds.count(fd)) {
        ret = -1;
        err = buf.size() != _IOC_SIZE(request) ? EINVAL : EBADF;
      } else {
        ret = camera_->ioctl(fd, static_cast<unsigned long>(request), buf.data());
        err = errno;
      }
      if (ret == 0 && request == VIDIOC_DQBUF) {
        // The frame reaches the client through the shared copy of its buffer.
        v4l2_buffer b;
        std::memcpy(&b, buf.data(), sizeof b);
        for (auto& [token, m] : maps)
          if (m.offset == off_t(b.m.offset))
            std::memcpy(m.shared, m.device, std::min<size_t>(b.bytesused, m.length));
      }
      reply = Writer()
                  .put(int32_t(ret))
                  .put(int32_t(ret < 0 ? err : 0))
                  .bytes(buf.data(), buf.size())
                  .data();
    } else if (op == Op::kMmap) {
      const auto length = r.get<uint64_t>();
      const auto prot = r.get<int32_t>();
      const auto flags = r.get<int32_t>();
      const auto fd = r.get<int32_t>();
      const auto offset = r.get<int64_t>();
      if (!r.ok()) break;
      void* dev = fds.count(fd) ? camera_->mmap(length, prot, flags, fd, offset) : MAP_FAILED;
      const int err = fds.count(fd) ? errno : EBADF;
      int memfd = -1;
      void* shared = MAP_FAILED;
      if (dev != MAP_FAILED) {
        memfd = ::memfd_create("scanrig-v4l2-buffer", MFD_CLOEXEC);
        if (memfd >= 0 && ::ftruncate(memfd, off_t(length)) == 0)
          shared = ::mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_SHARED, memfd, 0);
      }
      if (dev == MAP_FAILED || shared == MAP_FAILED) {
        const int e = dev == MAP_FAILED ? err : ENOMEM;
        if (dev != MAP_FAILED) camera_->munmap(dev, length);
        if (memfd >= 0) ::close(memfd);
        reply = Writer().put(int32_t(-1)).put(int32_t(e)).put(uint64_t(0)).data();
      } else {
        const uint64_t token = next_token++;
        maps[token] = Mapping{off_t(offset), dev, shared, length};
        reply = Writer().put(int32_t(0)).put(int32_t(0)).put(token).data();
        pass_fd = memfd;
      }
    } else if (op == Op::kMunmap) {
      const auto token = r.get<uint64_t>();
      if (!r.ok()) break;
      auto it = maps.find(token);
      if (it == maps.end()) {
        reply = ret_errno(-1, EINVAL);
      } else {
        const int ret = camera_->munmap(it->second.device, it->second.length);
        reply = ret_errno(ret, errno);
        ::munmap(it->second.shared, it->second.length);
        maps.erase(it);
      }
    } else if (op == Op::kPoll) {
      const auto timeout = r.get<int32_t>();
      const auto n = r.get<uint32_t>();
      if (!r.ok() || n > 64) break;
      std::vector<pollfd> p(n);
      for (auto& q : p) {
        q.fd = r.get<int32_t>();
        q.events = r.get<int16_t>();
      }
      if (!r.ok()) break;
      const int ret = camera_->poll(p.data(), nfds_t(n), timeout);
      Writer w;
      w.put(int32_t(ret)).put(int32_t(ret < 0 ? errno : 0));
      for (const auto& q : p) w.put(int16_t(q.revents));
      reply = w.data();
    } else if (op == Op::kGpioOutput || op == Op::kGpioInput) {
      LineRequest q;
      q.line = r.str();
      q.consumer = r.str();
      q.active_low = r.get<uint8_t>();
      const auto extra = r.get<uint8_t>();
      if (!r.ok()) break;
      Result<void> done;
      if (!gpio_)
        done = fail(ErrorCode::kIo, "no GPIO chip is simulated here");
      else if (out || in)
        done = fail(ErrorCode::kInvalidInput, "line " + q.line + ": this connection holds a line");
      else if (op == Op::kGpioOutput) {
        auto line = gpio_->output(q, extra != 0);
        if (line)
          out = std::move(*line);
        else
          done = std::unexpected(line.error());
      } else {
        auto line = gpio_->input(q, Edge(std::min<uint8_t>(extra, uint8_t(Edge::kBoth))));
        if (line)
          in = std::move(*line);
        else
          done = std::unexpected(line.error());
      }
      reply = gpio_reply(done);
    } else if (op == Op::kGpioSet) {
      const auto v = r.get<uint8_t>();
      if (!r.ok()) break;
      reply = gpio_reply(out ? out->set(v != 0)
                             : Result<void>(fail(ErrorCode::kInvalidInput, "no output line held")));
    } else if (op == Op::kGpioWait) {
      const auto ms = r.get<int32_t>();
      if (!r.ok()) break;
      if (!in) {
        reply = gpio_reply(fail(ErrorCode::kInvalidInput, "no input line held"));
      } else {
        auto e = in->wait_edge(std::chrono::milliseconds(std::max(0, ms)));
        if (!e) {
          reply = gpio_reply(std::unexpected(e.error()));
        } else {
          Writer w;
          w.put(uint8_t(1)).str("").put(uint8_t(e->has_value()));
          w.put(uint8_t(*e && (*e)->rising));
          w.put(int64_t(*e ? std::chrono::duration_cast<std::chrono::nanoseconds>(
                                 (*e)->when.time_since_epoch())
                                 .count()
                           : 0));
          reply = w.data();
        }
      }
    } else {
      break;  // not this protocol: hang up
    }
    const bool sent = remote::send_message(sock, reply, pass_fd);
    if (pass_fd >= 0) ::close(pass_fd);
    if (!sent) break;
  }
  // What the client held goes with it.
  for (auto& [token, m] : maps) {
    camera_->munmap(m.device, m.length);
    ::munmap(m.shared, m.length);
  }
  for (int fd : fds) camera_->close(fd);
  out.reset();
  in.reset();
  std::lock_guard lock(m_);
  open_.erase(std::remove(open_.begin(), open_.end(), sock), open_.end());
  ::close(sock);
}

}  // namespace scanrig::sim
