#include "daemon/record_log.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "core/crc32.hpp"

namespace scanrig {

namespace {

// File: the 8-byte header, then records of
//   magic u32 | type u32 | length u32 | payload | crc32(type, length, payload) u32
// all little-endian.
constexpr char kHeader[8] = {'S', 'C', 'N', 'R', 'L', 'O', 'G', '1'};
constexpr uint32_t kMagic = 0x4C52'5253;  // "SRRL"
constexpr size_t kFrame = 16;

uint32_t get32(const uint8_t* p) {
  return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24;
}
void put32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = uint8_t(v >> (8 * i));
}

std::string why() { return std::strerror(errno); }

// The length of a valid record at `p` (avail bytes there), or 0.
size_t valid_at(const uint8_t* p, size_t avail) {
  if (avail < kFrame || get32(p) != kMagic) return 0;
  const uint32_t len = get32(p + 8);
  if (len > kMaxRecordBytes || kFrame + len > avail) return 0;
  const uint32_t want = get32(p + 12 + len);
  return crc32(std::span(p + 4, 8 + len)) == want ? kFrame + len : 0;
}

Result<std::vector<uint8_t>> slurp(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return fail(ErrorCode::kIo, path + ": " + why());
  std::vector<uint8_t> data;
  struct stat st {};
  if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode))
    data.reserve(size_t(st.st_size));
  else if (S_ISDIR(st.st_mode)) {
    ::close(fd);
    return fail(ErrorCode::kIo, path + ": is a directory");
  }
  uint8_t buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const std::string e = why();
      ::close(fd);
      return fail(ErrorCode::kIo, path + ": " + e);
    }
    if (n == 0) break;
    data.insert(data.end(), buf, buf + n);
  }
  ::close(fd);
  return data;
}

LogRecovery scan(const std::vector<uint8_t>& d,
                 const std::function<void(uint32_t, std::span<const uint8_t>)>& on) {
  LogRecovery r;
  size_t pos = sizeof kHeader;
  r.good_end = pos;
  while (pos < d.size()) {
    if (const size_t n = valid_at(d.data() + pos, d.size() - pos)) {
      if (on) on(get32(d.data() + pos + 4), std::span(d.data() + pos + 12, n - kFrame));
      ++r.records;
      pos += n;
      r.good_end = pos;
      continue;
    }
    // Damage: the next intact record, if any, ends it; otherwise it is the tail.
    size_t q = pos + 1;
    while (q < d.size() && !valid_at(d.data() + q, d.size() - q)) ++q;
    if (q >= d.size()) {
      r.torn_bytes = d.size() - pos;
      break;
    }
    r.damaged_bytes += q - pos;
    ++r.damaged_regions;
    pos = q;
  }
  return r;
}

}  // namespace

Result<LogRecovery> read_records(
    const std::string& path, const std::function<void(uint32_t, std::span<const uint8_t>)>& on) {
  auto d = slurp(path);
  if (!d) return std::unexpected(d.error());
  if (d->size() < sizeof kHeader || std::memcmp(d->data(), kHeader, sizeof kHeader) != 0)
    return fail(ErrorCode::kInvalidInput, path + ": not a scanrig record log");
  return scan(*d, on);
}

Result<RecordLog> RecordLog::open(const std::string& path, const RecordLogOptions& options,
                                  LogRecovery* recovery) {
  RecordLog log;
  log.path_ = path;
  log.o_ = options;
  log.fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0640);
  if (log.fd_ < 0) return fail(ErrorCode::kIo, path + ": cannot open: " + why());
  struct stat st {};
  if (::fstat(log.fd_, &st) != 0 || !S_ISREG(st.st_mode))
    return fail(ErrorCode::kIo, path + ": not a regular file");
  LogRecovery r;
  if (st.st_size == 0) {
    if (::write(log.fd_, kHeader, sizeof kHeader) != ssize_t(sizeof kHeader))
      return fail(ErrorCode::kIo, path + ": cannot write: " + why());
    r.good_end = sizeof kHeader;
  } else {
    auto rr = read_records(path, nullptr);
    if (!rr) return std::unexpected(rr.error());
    r = *rr;
    // Only a torn tail is cut: what follows the last intact record.
    if (r.torn_bytes > 0 && ::ftruncate(log.fd_, off_t(r.good_end)) != 0)
      return fail(ErrorCode::kIo, path + ": cannot cut the torn tail: " + why());
  }
  log.size_ = r.good_end;
  if (::lseek(log.fd_, off_t(log.size_), SEEK_SET) < 0)
    return fail(ErrorCode::kIo, path + ": " + why());
  log.last_sync_ = std::chrono::steady_clock::now();
  if (recovery) *recovery = r;
  return log;
}

RecordLog::RecordLog(RecordLog&& o) noexcept
    : fd_(std::exchange(o.fd_, -1)),
      path_(std::move(o.path_)),
      o_(o.o_),
      size_(o.size_),
      dirty_(o.dirty_),
      last_sync_(o.last_sync_) {}

RecordLog& RecordLog::operator=(RecordLog&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = std::exchange(o.fd_, -1);
    path_ = std::move(o.path_);
    o_ = o.o_;
    size_ = o.size_;
    dirty_ = o.dirty_;
    last_sync_ = o.last_sync_;
  }
  return *this;
}

RecordLog::~RecordLog() {
  if (fd_ < 0) return;
  if (o_.fsync != FsyncPolicy::kNever && dirty_) ::fdatasync(fd_);
  ::close(fd_);
}

Result<void> RecordLog::append(uint32_t type, std::span<const uint8_t> payload) {
  if (fd_ < 0) return fail(ErrorCode::kIo, path_ + ": not open");
  if (payload.size() > kMaxRecordBytes)
    return fail(ErrorCode::kInvalidInput,
                path_ + ": a record of " + std::to_string(payload.size()) + " bytes is too big");
  std::vector<uint8_t> rec(kFrame + payload.size());
  put32(rec.data(), kMagic);
  put32(rec.data() + 4, type);
  put32(rec.data() + 8, uint32_t(payload.size()));
  std::memcpy(rec.data() + 12, payload.data(), payload.size());
  put32(rec.data() + 12 + payload.size(), crc32(std::span(rec.data() + 4, 8 + payload.size())));
  // One write per record, so a kill leaves at most one torn record.
  size_t done = 0;
  while (done < rec.size()) {
    const ssize_t n = ::write(fd_, rec.data() + done, rec.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string e = why();
      // Put the file back to its last whole record so the log stays appendable.
      (void)::ftruncate(fd_, off_t(size_));
      (void)::lseek(fd_, off_t(size_), SEEK_SET);
      return fail(ErrorCode::kIo, path_ + ": cannot append: " + e);
    }
    done += size_t(n);
  }
  size_ += rec.size();
  dirty_ = true;
  const auto now = std::chrono::steady_clock::now();
  if (o_.fsync == FsyncPolicy::kEveryRecord ||
      (o_.fsync == FsyncPolicy::kInterval && now - last_sync_ >= o_.interval))
    return sync();
  return {};
}

Result<void> RecordLog::sync() {
  if (fd_ < 0 || !dirty_) return {};
  if (::fdatasync(fd_) != 0) return fail(ErrorCode::kIo, path_ + ": fdatasync: " + why());
  dirty_ = false;
  last_sync_ = std::chrono::steady_clock::now();
  return {};
}

}  // namespace scanrig
