// The session store's record log: records read back in order; a file cut
// at any point keeps every record before the cut and can be appended to
// again; damage in the middle loses only the damaged record; a process
// killed while appending leaves every record it finished.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include "core/crc32.hpp"
#include "daemon/record_log.hpp"

namespace scanrig {
namespace {

namespace fs = std::filesystem;

std::string temp_file(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / (name + "-" + std::to_string(::getpid()));
  fs::remove(p);
  return p.string();
}

std::vector<uint8_t> payload(uint32_t i) {
  std::vector<uint8_t> p(8 + (i * 37) % 300);
  for (size_t k = 0; k < p.size(); ++k) p[k] = uint8_t(i * 13 + k);
  p[0] = uint8_t(i);
  p[1] = uint8_t(i >> 8);
  return p;
}

std::vector<uint32_t> read_ids(const std::string& path, LogRecovery* r = nullptr) {
  std::vector<uint32_t> ids;
  auto rec = read_records(path, [&](uint32_t type, std::span<const uint8_t> p) {
    const uint32_t id = type;
    EXPECT_EQ(std::vector<uint8_t>(p.begin(), p.end()), payload(id)) << "record " << id;
    ids.push_back(id);
  });
  EXPECT_TRUE(rec) << (rec ? "" : rec.error().message);
  if (r && rec) *r = *rec;
  return ids;
}

TEST(RecordLog, Crc32IsZlibs) {
  const std::string s = "123456789";
  EXPECT_EQ(crc32(std::span(reinterpret_cast<const uint8_t*>(s.data()), s.size())), 0xCBF43926u);
}

TEST(RecordLog, RecordsReadBackInOrderAcrossReopens) {
  const std::string path = temp_file("log-order");
  {
    auto log = RecordLog::open(path, {});
    ASSERT_TRUE(log) << log.error().message;
    for (uint32_t i = 0; i < 300; ++i) ASSERT_TRUE(log->append(i, payload(i)));
  }
  {
    LogRecovery r;
    auto log = RecordLog::open(path, {FsyncPolicy::kEveryRecord, {}}, &r);
    ASSERT_TRUE(log);
    EXPECT_EQ(r.records, 300u);
    EXPECT_EQ(r.torn_bytes, 0u);
    for (uint32_t i = 300; i < 310; ++i) ASSERT_TRUE(log->append(i, payload(i)));
  }
  const auto ids = read_ids(path);
  ASSERT_EQ(ids.size(), 310u);
  for (uint32_t i = 0; i < 310; ++i) EXPECT_EQ(ids[i], i);
  fs::remove(path);
}

TEST(RecordLog, ACutAnywhereKeepsEveryWholeRecordAndAppendingGoesOn) {
  const std::string path = temp_file("log-cut");
  std::vector<uint64_t> ends;  // file size after each record
  {
    auto log = RecordLog::open(path, {FsyncPolicy::kNever, {}});
    ASSERT_TRUE(log);
    for (uint32_t i = 0; i < 40; ++i) {
      ASSERT_TRUE(log->append(i, payload(i)));
      ends.push_back(log->size());
    }
  }
  std::vector<char> whole(fs::file_size(path));
  std::ifstream(path, std::ios::binary).read(whole.data(), std::streamsize(whole.size()));
  std::mt19937 g(3);
  for (int trial = 0; trial < 120; ++trial) {
    const size_t cut = 8 + g() % (whole.size() - 8);
    std::ofstream(path, std::ios::binary | std::ios::trunc)
        .write(whole.data(), std::streamsize(cut));
    const size_t whole_records =
        size_t(std::upper_bound(ends.begin(), ends.end(), cut) - ends.begin());
    LogRecovery r;
    ASSERT_EQ(read_ids(path, &r).size(), whole_records) << "cut at " << cut;
    EXPECT_EQ(r.damaged_regions, 0u);
    {
      auto log = RecordLog::open(path, {FsyncPolicy::kNever, {}});
      ASSERT_TRUE(log);
      ASSERT_TRUE(log->append(uint32_t(whole_records), payload(uint32_t(whole_records))));
    }
    const auto ids = read_ids(path);
    ASSERT_EQ(ids.size(), whole_records + 1) << "cut at " << cut;
    for (size_t i = 0; i < ids.size(); ++i) ASSERT_EQ(ids[i], i);
  }
  fs::remove(path);
}

TEST(RecordLog, DamageInTheMiddleLosesOnlyTheDamagedRecord) {
  const std::string path = temp_file("log-damage");
  uint64_t start_of_10 = 0;
  {
    auto log = RecordLog::open(path, {FsyncPolicy::kNever, {}});
    ASSERT_TRUE(log);
    for (uint32_t i = 0; i < 50; ++i) {
      if (i == 10) start_of_10 = log->size();
      ASSERT_TRUE(log->append(i, payload(i)));
    }
  }
  {
    std::fstream f(path, std::ios::binary | std::ios::in | std::ios::out);
    f.seekp(std::streamoff(start_of_10 + 20));
    f.put('\x77');
  }
  LogRecovery r;
  const auto ids = read_ids(path, &r);
  ASSERT_EQ(ids.size(), 49u);
  EXPECT_EQ(std::count(ids.begin(), ids.end(), 10u), 0);
  EXPECT_EQ(r.damaged_regions, 1u);
  EXPECT_EQ(r.torn_bytes, 0u);
  // Reopening keeps what follows the damage.
  ASSERT_TRUE(RecordLog::open(path, {}));
  EXPECT_EQ(read_ids(path).size(), 49u);
  fs::remove(path);
}

TEST(RecordLog, AProcessKilledWhileAppendingLeavesEveryFinishedRecord) {
  const std::string path = temp_file("log-kill");
  const pid_t child = fork();
  if (child == 0) {
    auto log = RecordLog::open(path, {FsyncPolicy::kNever, {}});
    if (!log) _exit(2);
    for (uint32_t i = 0;; ++i)
      if (!log->append(i, payload(i % 60000))) _exit(3);
  }
  ASSERT_GT(child, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(150));
  ::kill(child, SIGKILL);
  int status = 0;
  ::waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  std::vector<uint32_t> ids;
  auto r = read_records(path, [&](uint32_t type, std::span<const uint8_t> p) {
    EXPECT_EQ(std::vector<uint8_t>(p.begin(), p.end()), payload(type % 60000));
    ids.push_back(type);
  });
  ASSERT_TRUE(r);
  ASSERT_GT(ids.size(), 100u);
  for (size_t i = 0; i < ids.size(); ++i) ASSERT_EQ(ids[i], i) << "no record lost or reordered";
  EXPECT_EQ(r->damaged_regions, 0u);
  fs::remove(path);
}

TEST(RecordLog, WhatIsNoLogIsAnErrorNamingIt) {
  const std::string path = temp_file("log-bad");
  std::ofstream(path) << "not a log at all";
  auto r = read_records(path, nullptr);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find(path), std::string::npos);
  EXPECT_FALSE(RecordLog::open(path, {}));
  EXPECT_FALSE(RecordLog::open(fs::temp_directory_path().string(), {}));
  EXPECT_FALSE(read_records("/nonexistent/scanrig.log", nullptr));
  fs::remove(path);
}

}  // namespace
}  // namespace scanrig
