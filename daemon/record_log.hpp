// An append-only file of checksummed records: the session store's scan
// lines and events. Each record is framed (magic, type, length, CRC-32), so
// that after a power cut or a kill a reader keeps every intact record, skips
// a damaged region in the middle (finding the next record by its magic and
// checksum) and drops only a torn tail. Appending reopens after the last
// intact record and cuts the torn tail off first.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <span>
#include <string>

#include "core/error.hpp"

namespace scanrig {

enum class FsyncPolicy {
  kNever,        // the kernel writes back when it likes (a kill loses nothing, a power cut may)
  kEveryRecord,  // fdatasync after each record
  kInterval,     // fdatasync at most every `interval`, and on close
};

struct RecordLogOptions {
  FsyncPolicy fsync = FsyncPolicy::kInterval;
  std::chrono::milliseconds interval{1000};
};

struct LogRecovery {
  uint64_t records = 0;        // intact records
  uint64_t good_end = 0;       // file offset just past the last intact record
  uint64_t torn_bytes = 0;     // at the end, dropped
  uint64_t damaged_bytes = 0;  // in the middle, skipped
  uint64_t damaged_regions = 0;
};

constexpr uint32_t kMaxRecordBytes = 64u << 20;

// Reads every intact record in order. Errors: the file cannot be read or is
// not a record log (named).
Result<LogRecovery> read_records(
    const std::string& path,
    const std::function<void(uint32_t type, std::span<const uint8_t>)>& on);

class RecordLog {
 public:
  // Opens for appending, creating the file if it is missing; recovers first.
  static Result<RecordLog> open(const std::string& path, const RecordLogOptions& options,
                                LogRecovery* recovery = nullptr);
  RecordLog(RecordLog&&) noexcept;
  RecordLog& operator=(RecordLog&&) noexcept;
  RecordLog(const RecordLog&) = delete;
  RecordLog& operator=(const RecordLog&) = delete;
  ~RecordLog();  // syncs unless the policy is kNever, and closes

  Result<void> append(uint32_t type, std::span<const uint8_t> payload);
  Result<void> sync();
  const std::string& path() const { return path_; }
  uint64_t size() const { return size_; }

 private:
  RecordLog() = default;
  int fd_ = -1;
  std::string path_;
  RecordLogOptions o_;
  uint64_t size_ = 0;
  bool dirty_ = false;
  std::chrono::steady_clock::time_point last_sync_{};
};

}  // namespace scanrig
