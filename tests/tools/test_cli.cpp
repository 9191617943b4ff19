// The executables as a user runs them: exit codes and messages.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace {

struct Result {
  int code;
  std::string out;
};

Result run(const std::string& cmd) {
  std::array<char, 4096> buf;
  std::string out;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return {-1, ""};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

const std::string kDir = (std::filesystem::temp_directory_path() / "scanrig_cli_station").string();

TEST(Cli, SimStationThenInfoOnEveryFileKind) {
  std::filesystem::remove_all(kDir);
  Result r = run(std::string(SCANRIG_SIM_BIN) +
                 " station --seed 3 --photos 2 --rows 100 --cols 400 -o " + kDir);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("100 x 400 scan"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/scan.ptx --reflectance-png " + kDir +
          "/r.png");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("100 rows x 400 columns"), std::string::npos) << r.out;
  EXPECT_TRUE(std::filesystem::exists(kDir + "/r.png"));
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/photos/00.png");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("1536 x 1024"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/truth/00.json");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("ground-truth camera"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/rig.toml");
  EXPECT_EQ(r.code, 0) << r.out;
}

TEST(Cli, BadInputExitsTwoWithOneClearLine) {
  std::filesystem::create_directories(kDir);
  const std::string bad = kDir + "/bad.ptx";
  std::ofstream(bad) << "3\n2\n0 0 0\n";
  Result r = run(std::string(SCANRIG_BIN) + " info " + bad);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(bad + ":3:"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info /nonexistent.ptx");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("no such file"), std::string::npos);
  const std::string toml = kDir + "/bad.toml";
  std::ofstream(toml) << "[camera]\nwidth = 3.5\n";
  r = run(std::string(SCANRIG_BIN) + " info " + toml);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(toml + ":2: key 'camera.width'"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_SIM_BIN) + " station --photos 0 -o " + kDir);
  EXPECT_NE(r.code, 0);
}

}  // namespace

namespace {

const std::string kRegDir =
    (std::filesystem::temp_directory_path() / "scanrig_cli_register").string();

TEST(CliRegister, RegistersAStationPhotoAndReportsIt) {
  std::filesystem::remove_all(kRegDir);
  Result r = run(std::string(SCANRIG_SIM_BIN) +
                 " station --seed 1000 --photos 12 --only-photos 1 -o " + kRegDir + "/st");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream meta(kRegDir + "/st/photos/01.json");
  std::string text((std::istreambuf_iterator<char>(meta)), std::istreambuf_iterator<char>());
  const auto at = text.find("\"pan_deg\":");
  ASSERT_NE(at, std::string::npos);
  const double pan = std::stod(text.substr(at + 10));
  const std::string base = std::string(SCANRIG_BIN) + " register " + kRegDir + "/st/scan.ptx " +
                           kRegDir + "/st/photos/01.png --config " + kRegDir + "/st/rig.toml";
  r = run(base + " --pan-deg " + std::to_string(pan) + " -o " + kRegDir + "/out");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_FALSE(std::filesystem::exists(kRegDir + "/st/photos/00.png"));  // not asked for
  for (const char* f : {"camera.yml", "report.json", "edges_initial.png", "edges_rescaled.png",
                        "edges_calibrated.png", "matches.png"})
    EXPECT_TRUE(std::filesystem::exists(kRegDir + "/out/" + f)) << f;
  // The pan angle recorded beside the photo serves when none is given.
  r = run(base + " -o " + kRegDir + "/out2");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("pan placement"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kRegDir + "/out/camera.yml");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("success 1"), std::string::npos) << r.out;
  // Bad input: exit 2 with one line naming the problem.
  r = run(base + " --rect 10,20,-5,4 -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--rect"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " register " + kRegDir + "/st/scan.ptx " + kRegDir +
          "/st/photos/01.png --pan-deg 30 -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--config"), std::string::npos) << r.out;
  r = run(base + " --intrinsics " + kRegDir + "/st/rig.toml -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2) << r.out;
}

}  // namespace
