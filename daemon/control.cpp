#include "daemon/control.hpp"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

namespace scanrig {

namespace {

using Clock = std::chrono::steady_clock;

std::string why() { return std::strerror(errno); }

std::string reply_line(const nlohmann::json& j) { return j.dump() + "\n"; }

nlohmann::json error_reply(const std::string& what) { return {{"ok", false}, {"error", what}}; }

Result<sockaddr_un> address(const std::string& path) {
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof a.sun_path)
    return fail(ErrorCode::kConfig, "control socket '" + path + "': path empty or longer than " +
                                        std::to_string(sizeof a.sun_path - 1) + " bytes");
  std::memcpy(a.sun_path, path.c_str(), path.size() + 1);
  return a;
}

}  // namespace

Result<ControlServer> ControlServer::listen(const std::string& path, const ControlOptions& o) {
  auto a = address(path);
  if (!a) return std::unexpected(a.error());
  ControlServer s;  // path_ is set once bound: until then the file is not ours to remove
  s.o_ = o;
  s.listen_.reset(::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!s.listen_) return fail(ErrorCode::kIo, path + ": socket: " + why());
  // A socket left by a daemon that died is stale; one that answers is not.
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) return fail(ErrorCode::kIo, path + ": exists and is not a socket");
    UniqueFd probe(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
    if (::connect(probe.get(), reinterpret_cast<sockaddr*>(&*a), sizeof *a) == 0)
      return fail(ErrorCode::kIo, path + ": another daemon is listening there");
    ::unlink(path.c_str());
  }
  if (::bind(s.listen_.get(), reinterpret_cast<sockaddr*>(&*a), sizeof *a) != 0)
    return fail(ErrorCode::kIo, path + ": bind: " + why());
  s.path_ = path;
  if (::chmod(path.c_str(), o.mode) != 0) return fail(ErrorCode::kIo, path + ": chmod: " + why());
  if (!o.group.empty()) {
    const group* g = ::getgrnam(o.group.c_str());
    if (!g) return fail(ErrorCode::kConfig, path + ": no group '" + o.group + "'");
    if (::chown(path.c_str(), uid_t(-1), g->gr_gid) != 0)
      return fail(ErrorCode::kIo, path + ": chown to group " + o.group + ": " + why());
  }
  if (::listen(s.listen_.get(), 16) != 0) return fail(ErrorCode::kIo, path + ": listen: " + why());
  return s;
}

ControlServer::~ControlServer() {
  if (listen_ && !path_.empty()) ::unlink(path_.c_str());
}

void ControlServer::answer(Client& c, const ControlHandler& handler) {
  for (size_t nl; !c.closing && (nl = c.in.find('\n')) != std::string::npos;) {
    std::string line = c.in.substr(0, nl);
    c.in.erase(0, nl + 1);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const auto req = nlohmann::json::parse(line, nullptr, false);
    nlohmann::json rep;
    if (req.is_discarded()) {
      rep = error_reply("not JSON: " + line.substr(0, 80));
    } else if (!req.is_object() || !req.contains("cmd") || !req["cmd"].is_string()) {
      rep = error_reply("a request is an object with a string \"cmd\"");
    } else {
      try {
        rep = handler(req);
      } catch (const std::exception& e) {
        rep = error_reply(std::string("failed: ") + e.what());
      }
    }
    c.out += reply_line(rep);
  }
  if (c.in.size() > o_.max_request_bytes) {
    c.out += reply_line(
        error_reply("request longer than " + std::to_string(o_.max_request_bytes) + " bytes"));
    c.in.clear();
    c.closing = true;
  }
}

void ControlServer::serve(std::chrono::milliseconds wait, const ControlHandler& handler) {
  std::vector<pollfd> fds;
  fds.push_back({listen_.get(), POLLIN, 0});
  for (auto& [fd, c] : clients_)
    fds.push_back({fd, short(POLLIN | (c.out.empty() ? 0 : POLLOUT)), 0});
  if (::poll(fds.data(), fds.size(), int(wait.count())) <= 0) return;
  if (fds[0].revents & POLLIN) {
    for (;;) {
      const int fd = ::accept4(listen_.get(), nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) break;
      if (int(clients_.size()) >= o_.max_clients) {
        const std::string busy = reply_line(error_reply("too many clients"));
        (void)::send(fd, busy.data(), busy.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
        ::close(fd);
        ++dropped_;
        continue;
      }
      clients_[fd].fd.reset(fd);
    }
  }
  std::vector<int> gone;
  for (size_t i = 1; i < fds.size(); ++i) {
    auto it = clients_.find(fds[i].fd);
    if (it == clients_.end()) continue;
    Client& c = it->second;
    bool drop = false;
    if (fds[i].revents & POLLIN) {
      char buf[4096];
      const ssize_t n = ::recv(c.fd.get(), buf, sizeof buf, 0);
      if (n > 0) {
        c.in.append(buf, size_t(n));
        answer(c, handler);
      } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
        drop = c.out.empty();  // half-closed: still send what it asked for
        if (!drop) c.closing = true;
      }
    } else if (fds[i].revents & (POLLHUP | POLLERR)) {
      drop = true;
    }
    if (!drop && !c.out.empty()) {
      const ssize_t n = ::send(c.fd.get(), c.out.data(), c.out.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n > 0)
        c.out.erase(0, size_t(n));
      else if (n < 0 && errno != EAGAIN && errno != EINTR)
        drop = true;
    }
    if (c.out.size() > o_.max_pending_reply_bytes) drop = true;  // it does not read
    if (c.closing && c.out.empty()) drop = true;
    if (drop) gone.push_back(it->first);
  }
  for (int fd : gone) {
    clients_.erase(fd);
    ++dropped_;
  }
}

Result<nlohmann::json> control_request(const std::string& path, const nlohmann::json& request,
                                       std::chrono::milliseconds timeout) {
  auto a = address(path);
  if (!a) return std::unexpected(a.error());
  UniqueFd fd(::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  if (::connect(fd.get(), reinterpret_cast<sockaddr*>(&*a), sizeof *a) != 0)
    return fail(ErrorCode::kIo, path + ": cannot connect (is scanrigd running?): " + why());
  const std::string line = request.dump() + "\n";
  if (::send(fd.get(), line.data(), line.size(), MSG_NOSIGNAL) != ssize_t(line.size()))
    return fail(ErrorCode::kIo, path + ": send: " + why());
  std::string in;
  const auto deadline = Clock::now() + timeout;
  while (in.find('\n') == std::string::npos) {
    const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now());
    pollfd p{fd.get(), POLLIN, 0};
    if (left.count() <= 0 || ::poll(&p, 1, int(left.count())) <= 0)
      return fail(ErrorCode::kIo,
                  path + ": no reply within " + std::to_string(timeout.count()) + " ms");
    char buf[4096];
    const ssize_t n = ::recv(fd.get(), buf, sizeof buf, 0);
    if (n <= 0) return fail(ErrorCode::kIo, path + ": the daemon closed the connection");
    in.append(buf, size_t(n));
  }
  auto j = nlohmann::json::parse(in.substr(0, in.find('\n')), nullptr, false);
  if (j.is_discarded()) return fail(ErrorCode::kIo, path + ": the reply is not JSON");
  return j;
}

}  // namespace scanrig
