#include "simulators/lms_sim.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <random>
#include <string>
#include <thread>

#include "drivers/lms_z210/codec.hpp"

namespace scanrig::sim {

int host_baud(int pty_fd);  // line_speed.cpp

namespace {

using Clock = std::chrono::steady_clock;

// Writes everything, no faster than `bytes_per_s` (0: as fast as the link
// takes it), keeping the wire's time in `next_free` across calls: the bytes
// go on the wire from `ready` (when the instrument had them) or when the
// wire is free, whichever is later. They are handed over in chunks of 5 ms,
// each when the wire would have carried its last byte, or at once if this
// process comes late: a byte never reaches the host before the baud rate
// could bring it, and a process that oversleeps does not slow the wire.
bool send_all(int fd, bool socket, const uint8_t* p, size_t n, double bytes_per_s,
              Clock::time_point& next_free, Clock::time_point ready) {
  const size_t chunk = bytes_per_s > 0 ? std::max<size_t>(1, size_t(bytes_per_s / 200)) : n;
  if (next_free < ready) next_free = ready;
  while (n > 0) {
    size_t k = std::min(n, chunk);
    if (bytes_per_s > 0) {
      next_free += std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(double(k) / bytes_per_s));
      std::this_thread::sleep_until(next_free);
    }
    while (k > 0) {
      const ssize_t w = socket ? ::send(fd, p, k, MSG_NOSIGNAL) : ::write(fd, p, k);
      if (w < 0 && errno == EINTR) continue;
      if (w < 0 && errno == EAGAIN) {
        pollfd q{fd, POLLOUT, 0};
        if (::poll(&q, 1, 1000) <= 0 || (q.revents & (POLLHUP | POLLERR))) return false;
        continue;
      }
      if (w <= 0) return false;
      p += w;
      k -= static_cast<size_t>(w);
      n -= static_cast<size_t>(w);
    }
  }
  return true;
}

int32_t to_ugon4(double rad) { return static_cast<int32_t>(std::lround(rad * 200.0 / M_PI * 1e4)); }

}  // namespace

Result<UniqueFd> listen_tcp(const std::string& address, uint16_t* port) {
  auto addr = parse_tcp_address(address);
  if (!addr && address.size() > 2 && address.substr(address.size() - 2) == ":0") {
    addr = TcpOptions{};  // a client's address needs a port; a listener may take any
    addr->host = address.substr(0, address.size() - 2);
    addr->port = 0;
  }
  if (!addr) return std::unexpected(addr.error());
  UniqueFd fd(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0));
  const int one = 1;
  ::setsockopt(fd.get(), SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(addr->port);
  if (::inet_pton(AF_INET, addr->host.c_str(), &a.sin_addr) != 1)
    return fail(ErrorCode::kInvalidInput,
                address + ": '" + addr->host + "' is not an IPv4 address");
  if (::bind(fd.get(), reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::listen(fd.get(), 4) != 0)
    return fail(ErrorCode::kIo, "cannot listen on " + address + ": " + std::strerror(errno));
  socklen_t len = sizeof a;
  ::getsockname(fd.get(), reinterpret_cast<sockaddr*>(&a), &len);
  if (port) *port = ntohs(a.sin_port);
  return fd;
}

LmsSimulator::LmsSimulator(const Scan& scan, const LmsSimOptions& options)
    : scan_(scan), o_(options) {}

void LmsSimulator::serve(int listen_fd) {
  while (!stop_) {
    pollfd p{listen_fd, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    const int fd = ::accept(listen_fd, nullptr, nullptr);
    if (fd < 0) continue;
    session(Link{fd, true});
    hold_head(head_ugon4_at(Clock::now()));  // the host gone, the frame stops
    ::close(fd);
  }
}

void LmsSimulator::serve(PtyLine& line) {
  while (!stop_) {
    // A pty master sees POLLHUP while no host has the slave open.
    pollfd p{line.master(), POLLIN, 0};
    ::poll(&p, 1, 20);
    if (p.revents & POLLHUP) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      continue;
    }
    const bool dropped = !session(Link{line.master(), false});
    hold_head(head_ugon4_at(Clock::now()));  // the host gone, the frame stops
    if (dropped) {
      if (auto r = line.replug(); !r) {
        std::fprintf(stderr, "scanner simulator: %s\n", r.error().message.c_str());
        return;
      }
    }
  }
}

bool LmsSimulator::session(const Link& link) {
  const int fd = link.fd;
  std::mt19937 g(o_.faults.seed + static_cast<uint32_t>(lines_sent_));
  std::uniform_real_distribution<double> U(0, 1);
  std::string pending;
  uint8_t mask = lms::kRange | lms::kAmplitude;
  int lines = scan_.cols, next = 0;
  bool scanning = false;
  const auto period = o_.line_rate_hz > 0 ? std::chrono::duration<double>(1.0 / o_.line_rate_hz)
                                          : std::chrono::duration<double>(0);
  // The frame's pace from ST: the line rate, or slower when the link cannot
  // carry a line in a period.
  auto pace = period;
  auto due = Clock::now();
  int stalled_line = -1;  // the stall fault's line, once this scan stood at it
  // The instrument's timer counts from the scan's start (ST); each line's
  // reading, at its first point, is kept for resends.
  auto scan_start = due;
  std::vector<uint32_t> line_ticks(size_t(std::max(scan_.cols, 0)), 0);
  const double sweep_s = period.count() / 4;  // the mirror sweeps a line in a quarter period
  // 8N1: ten bits on the line per byte.
  const double bytes_per_s = !link.socket && o_.baud > 0 ? o_.baud / 10.0 : 0;
  auto next_free = Clock::now();
  auto send_bytes = [&](const uint8_t* p, size_t n, Clock::time_point ready) {
    return send_all(fd, link.socket, p, n, bytes_per_s, next_free, ready);
  };
  auto send_text = [&](const std::string& s) {
    return send_bytes(reinterpret_cast<const uint8_t*>(s.data()), s.size(), Clock::now());
  };
  // A host at another baud rate than the instrument's is heard as noise.
  auto host_at_wrong_baud = [&] {
    if (link.socket || o_.baud <= 0) return false;
    const int host = host_baud(fd);
    return host > 0 && host != o_.baud;
  };
  // The instrument keeps the frame's lines for RL (or only its last ones).
  const int retained = o_.retained_lines > 0 ? o_.retained_lines : scan_.cols;
  int block = 0;  // points per record (BK); 0: a whole line
  struct Resend {
    int line, first, count;
  };
  std::deque<Resend> resends;  // sent before the next new line
  // The record of points [f, f + n) of column `c`.
  auto record = [&](int c, int f, int n, bool resent) {
    lms::LineRecord rec;
    rec.line = static_cast<uint32_t>(c);
    rec.mask = mask;
    rec.frame_angle_ugon4 = line_ugon4(c);
    rec.timer_10us =
        line_ticks[size_t(c)] +
        static_cast<uint32_t>(std::lround(sweep_s * 1e5 * f / std::max(scan_.rows, 1)));
    rec.first_point = static_cast<uint16_t>(f);
    rec.line_points = static_cast<uint16_t>(scan_.rows);
    rec.resent = resent;
    for (int row = f; row < f + n; ++row) {
      rec.range_mm.push_back(scan_.valid(row, c)
                                 ? static_cast<uint32_t>(std::lround(scan_.range_m(row, c) * 1000))
                                 : 0);
      if (mask & lms::kAmplitude)
        rec.amplitude.push_back(
            static_cast<uint16_t>(std::lround(scan_.reflectance(row, c) * 65535)));
      if (mask & lms::kLineAngle)
        rec.line_angle_ugon4.push_back(to_ugon4(scan_.elevation_rad(row, c)));
      if (mask & lms::kQuality) rec.quality.push_back(scan_.valid(row, c) ? 200 : 0);
    }
    return rec;
  };
  // The bytes of line `c`, whole, as records of `block` points.
  auto line_bytes = [&](int c) {
    const int step = block > 0 ? block : scan_.rows;
    size_t total = 0;
    for (int f = 0; f < scan_.rows; f += step)
      if (auto b = lms::encode_line(record(c, f, std::min(step, scan_.rows - f), false)))
        total += b->size();
    return total;
  };
  // Points [first, first + count) of column `c`, as records of `block`
  // points, each with the faults on the way out, the instrument having them
  // from `ready`.
  auto send_points = [&](int c, int first, int count, bool resent, Clock::time_point ready) {
    const int step = block > 0 ? block : scan_.rows;
    for (int f = first; f < first + count; f += step) {
      const int n = std::min(step, first + count - f);
      auto bytes = lms::encode_line(record(c, f, n, resent));
      if (!bytes) return false;
      ++records_;
      if (o_.faults.corrupt_every > 0 && records_ % o_.faults.corrupt_every == 0)
        (*bytes)[bytes->size() / 2] ^= 0x5A;
      std::vector<uint8_t> out;
      out.reserve(bytes->size() + 16);
      for (uint8_t b : *bytes) {
        if (o_.faults.garbage_per_byte > 0 && U(g) < o_.faults.garbage_per_byte)
          out.push_back(static_cast<uint8_t>(g()));
        out.push_back(b);
      }
      if (!send_bytes(out.data(), out.size(), ready)) return false;
    }
    return true;
  };
  // A PA in progress: answered when the head arrives.
  bool moving = false;
  int64_t move_target = 0;
  auto arrive = Clock::now();
  while (!stop_) {
    int wait_ms = 50;
    auto ms_until = [](Clock::time_point t) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(t - Clock::now());
      return static_cast<int>(std::max<int64_t>(0, left.count()));
    };
    if (scanning) wait_ms = ms_until(due);
    if (!resends.empty()) wait_ms = 0;
    if (moving) wait_ms = std::min(wait_ms, ms_until(arrive));
    if (moving && Clock::now() >= arrive) {
      moving = false;
      hold_head(double(move_target));
      if (!send_text(lms::encode_reply({"PA", ""}))) return true;
      continue;
    }
    pollfd p{fd, POLLIN, 0};
    const int r = ::poll(&p, 1, wait_ms);
    if (r > 0) {
      if (p.revents & (POLLHUP | POLLERR)) return true;  // the host hung up
      char buf[512];
      const ssize_t n = link.socket ? ::recv(fd, buf, sizeof buf, 0) : ::read(fd, buf, sizeof buf);
      if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
      if (n <= 0) return true;  // the host hung up
      if (host_at_wrong_baud()) continue;
      pending.append(buf, static_cast<size_t>(n));
      for (size_t cr; (cr = pending.find('\r')) != std::string::npos;) {
        std::string line = pending.substr(0, cr);
        pending.erase(0, cr + 1);
        if (!pending.empty() && pending[0] == '\n') pending.erase(0, 1);
        const auto cmd = lms::parse_command(line);
        const std::string name = cmd ? cmd->name : (line.size() >= 2 ? line.substr(0, 2) : "??");
        auto arg = [&](size_t i, int64_t def) {
          return cmd && i < cmd->args.size() ? cmd->args[i] : def;
        };
        lms::Reply rep{name, ""};
        if (!cmd) {
          rep.value = "ERR:SYNTAX";
        } else if (name == "ID") {
          rep.value = "LMS-Z210,SIM1,SN0001";
        } else if (name == "LS") {
          if (arg(2, -1) != scan_.rows) rep.value = "ERR:RANGE";
        } else if (name == "FS") {
          const int64_t want = arg(2, -1);
          if (want < 1 || want > scan_.cols)
            rep.value = "ERR:RANGE";
          else
            lines = static_cast<int>(want);
        } else if (name == "DM") {
          const int64_t m = arg(0, -1);
          if (m < 0 || m > 15)
            rep.value = "ERR:RANGE";
          else
            mask = static_cast<uint8_t>(m | lms::kRange);
        } else if (name == "ST") {
          const int64_t first = arg(0, 0);
          if (moving) {
            rep.value = "ERR:BUSY";
          } else if (first < 0 || first > lines) {
            rep.value = "ERR:RANGE";
          } else {
            next = static_cast<int>(first);
            scanning = next < lines;
            due = scan_start = Clock::now();
            stalled_line = -1;
            pace = period;
            if (bytes_per_s > 0 && period.count() > 0 && scanning)
              pace = std::max(period, std::chrono::duration<double>(
                                          1.02 * double(line_bytes(next)) / bytes_per_s));
            if (scanning && pace.count() > 0) scan_head(due, next, lines - 1, pace.count());
          }
        } else if (name == "BK") {
          const int64_t b = arg(0, -1);
          if (cmd->args.size() != 1 || b < 0 || b > lms::kMaxPoints)
            rep.value = "ERR:RANGE";
          else
            block = static_cast<int>(b);
        } else if (name == "RL") {
          const int64_t l = arg(0, -1), first = arg(1, -1), count = arg(2, -1);
          if (cmd->args.size() != 3 || l < 0 || l >= lines || first < 0 || count < 1 ||
              first + count > scan_.rows)
            rep.value = "ERR:RANGE";
          else if (l >= next && scanning)
            rep.value = "ERR:NOT_YET";
          else if (l < next - retained)
            rep.value = "ERR:GONE";
          else if (resends.size() < 4096)
            resends.push_back({int(l), int(first), int(count)});
        } else if (name == "SP") {
          scanning = false;
          hold_head(head_ugon4_at(Clock::now()));
        } else if (name == "SS") {
          rep.value = std::string(scanning ? "SCANNING"
                                  : moving ? "MOVING"
                                           : "IDLE") +
                      "," + std::to_string(next) + "," +
                      std::to_string(std::lround(head_ugon4_at(Clock::now())));
        } else if (name == "PA") {
          if (cmd->args.size() != 1) {
            rep.value = "ERR:SYNTAX";
          } else if (scanning || moving) {
            rep.value = "ERR:BUSY";
          } else {
            // Turns the short way at the head's speed; the reply comes on arrival.
            move_target = cmd->args[0];
            const auto now = Clock::now();
            const double from = head_ugon4_at(now);
            const double deg = std::abs(double(move_target) - from) * 360.0 / 400.0 / 1e4;
            arrive = now + std::chrono::duration_cast<Clock::duration>(
                               std::chrono::duration<double>(deg / o_.head_deg_per_s));
            turn_head(now, from, arrive, double(move_target));
            moving = true;
            continue;
          }
        } else {
          rep.value = "ERR:UNKNOWN";
        }
        if (!send_text(lms::encode_reply(rep))) return true;
      }
      if (pending.size() > 64) pending.clear();  // no command is that long
      continue;
    }
    if (!resends.empty()) {
      const Resend rs = resends.front();
      resends.pop_front();
      if (!send_points(rs.line, rs.first, rs.count, true, Clock::now())) return true;
      continue;
    }
    if (!scanning || Clock::now() < due) continue;

    // The next line of the frame.
    if (next == o_.faults.low_batt_at_line && !send_text(lms::encode_message({"ERROR:LOW_BATT"})))
      return true;
    if (next == o_.faults.stall_at_line && o_.faults.stall_ms > 0 && stalled_line != next) {
      // The instrument stops at this line, then scans on from it. Paced, on
      // its own clock: the head's motion holds the stall (scan_head), and the
      // line is due that much later, whenever this process comes here.
      stalled_line = next;
      if (pace.count() > 0) {
        due += std::chrono::milliseconds(o_.faults.stall_ms);
        continue;
      }
      hold_head(line_ugon4(next));
      std::this_thread::sleep_for(std::chrono::milliseconds(o_.faults.stall_ms));
    }
    // Paced, the line was scanned at its time (the head turning steadily
    // through it) even when this process comes to send it late: the
    // instrument keeps it until the link is free. Unpaced, it is scanned
    // when it can go.
    const auto line_time = pace.count() > 0 ? due : Clock::now();
    if (pace.count() <= 0) hold_head(line_ugon4(next));
    line_ticks[size_t(next)] = static_cast<uint32_t>(
        std::llround(std::chrono::duration<double>(line_time - scan_start).count() * 1e5 *
                     (1 + o_.faults.clock_ppm * 1e-6)));
    if (!send_points(next, 0, scan_.rows, false, line_time)) return true;
    ++lines_sent_;
    ++next;
    due += std::chrono::duration_cast<Clock::duration>(pace);
    if (next_drop_ < o_.faults.drop_after_lines.size() &&
        lines_sent_ >= o_.faults.drop_after_lines[next_drop_]) {
      ++next_drop_;
      return false;  // the cable is pulled
    }
    if (next == lines) {
      scanning = false;
      if (!send_text(lms::encode_message({"INFO:SCAN_END," + std::to_string(lines)}))) return true;
    }
  }
  return true;
}

void LmsSimulator::turn_head(Clock::time_point t0, double from, Clock::time_point t1, double to) {
  std::lock_guard lock(head_m_);
  head_ = {t0, t1, from, to};
}

void LmsSimulator::hold_head(double at_ugon4) {
  const auto now = Clock::now();
  turn_head(now, at_ugon4, now, at_ugon4);
}

void LmsSimulator::scan_head(Clock::time_point t0, int first, int last, double line_s) {
  std::lock_guard lock(head_m_);
  head_ = {};
  head_.t0 = t0;
  head_.frame = true;
  head_.first = first;
  head_.last = std::max(first, last);
  head_.line_s = line_s;
  if (o_.faults.stall_at_line >= first && o_.faults.stall_at_line <= head_.last &&
      o_.faults.stall_ms > 0) {
    head_.stall_line = o_.faults.stall_at_line;
    head_.stall_s = o_.faults.stall_ms * 1e-3;
  }
}

int32_t LmsSimulator::line_ugon4(int line) const {
  return to_ugon4(-scan_.azimuth_rad(scan_.rows / 2, line));
}

double LmsSimulator::head_ugon4_at(Clock::time_point t) const {
  std::lock_guard lock(head_m_);
  if (head_.frame) {
    double s = std::chrono::duration<double>(t - head_.t0).count();
    if (head_.stall_line >= 0) {
      const double stall_at = (head_.stall_line - head_.first) * head_.line_s;
      if (s > stall_at) s = std::max(stall_at, s - head_.stall_s);  // standing, then on
    }
    const double u = s / head_.line_s;
    if (u <= 0) return line_ugon4(head_.first);
    const double k = std::floor(u);
    if (head_.first + k >= head_.last) return line_ugon4(head_.last);
    const int c = head_.first + int(k);
    const double here = line_ugon4(c);
    // The short way, where the angle wraps.
    return here + std::remainder(line_ugon4(c + 1) - here, 4e6) * (u - k);
  }
  if (t <= head_.t0) return head_.from;
  if (t >= head_.t1) return head_.to;
  const double u = std::chrono::duration<double>(t - head_.t0).count() /
                   std::chrono::duration<double>(head_.t1 - head_.t0).count();
  return head_.from + (head_.to - head_.from) * u;
}

Result<PtyLine> PtyLine::create(const std::string& link_path) {
  PtyLine l;
  l.link_ = link_path;
  if (auto r = l.replug(); !r) return std::unexpected(r.error());
  return l;
}

PtyLine::PtyLine(PtyLine&& o) noexcept
    : master_(std::exchange(o.master_, -1)),
      link_(std::move(o.link_)),
      slave_(std::move(o.slave_)) {}

PtyLine& PtyLine::operator=(PtyLine&& o) noexcept {
  if (this != &o) {
    if (master_ >= 0) ::close(master_);
    master_ = std::exchange(o.master_, -1);
    link_ = std::move(o.link_);
    slave_ = std::move(o.slave_);
  }
  return *this;
}

PtyLine::~PtyLine() {
  if (master_ >= 0) ::close(master_);
  if (!link_.empty()) ::unlink(link_.c_str());
}

Result<void> PtyLine::replug() {
  if (master_ >= 0) ::close(master_);  // the host's end sees a hang-up
  master_ = ::posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (master_ < 0 || ::grantpt(master_) != 0 || ::unlockpt(master_) != 0)
    return fail(ErrorCode::kIo,
                std::string("cannot make a pseudo-terminal: ") + std::strerror(errno));
  char name[128];
  if (::ptsname_r(master_, name, sizeof name) != 0)
    return fail(ErrorCode::kIo, std::string("ptsname: ") + std::strerror(errno));
  slave_ = name;
  // Raw until the host sets its own line: no echo, no line editing.
  termios t{};
  ::tcgetattr(master_, &t);
  cfmakeraw(&t);
  ::tcsetattr(master_, TCSANOW, &t);
  // Move the link atomically, so the host never finds it missing.
  const std::string tmp = link_ + ".new";
  ::unlink(tmp.c_str());
  if (::symlink(slave_.c_str(), tmp.c_str()) != 0 || ::rename(tmp.c_str(), link_.c_str()) != 0)
    return fail(ErrorCode::kIo, link_ + ": cannot link to " + slave_ + ": " + std::strerror(errno));
  return {};
}

}  // namespace scanrig::sim
