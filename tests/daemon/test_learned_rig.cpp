// The rig a session measured, kept for the next (STORAGE/rig.json): read
// back as written, not carried under another configuration, and a file that
// is not one named with what is wrong.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "tools/learned_rig.hpp"

namespace scanrig {
namespace {

namespace fs = std::filesystem;

class LearnedRigFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("learned-rig-" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    path_ = learned_rig_path(dir_.string());
    learned_.session = "20261225-081500";
    learned_.photos = 11;
    SessionRig& r = learned_.rig;
    r.camera_from_head.linear() =
        Eigen::AngleAxisd(0.02, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    r.camera_from_head.translation() = Eigen::Vector3d(0.041, -0.003, 0.262);
    r.lens.width = 1536;
    r.lens.height = 1024;
    r.lens.f = 1431.25;
    r.lens.kappa1 = -3.7e-8;
    r.lens.cx = 771.5;
    r.lens.cy = 509.25;
    r.lens.sx = 1.0012;
  }
  void TearDown() override { fs::remove_all(dir_); }
  void write(const std::string& text) { std::ofstream(path_) << text; }

  fs::path dir_;
  std::string path_;
  RigConfig config_;
  LearnedRig learned_;
};

TEST_F(LearnedRigFile, ReadsBackWhatWasSaved) {
  std::string why;
  auto none = load_learned_rig(path_, config_, &why);
  ASSERT_TRUE(none);
  EXPECT_FALSE(*none);
  EXPECT_NE(why.find("no rig measured yet"), std::string::npos) << why;

  ASSERT_TRUE(save_learned_rig(path_, learned_, config_));
  auto got = load_learned_rig(path_, config_);
  ASSERT_TRUE(got) << got.error().message;
  ASSERT_TRUE(*got);
  EXPECT_EQ((*got)->session, learned_.session);
  EXPECT_EQ((*got)->photos, 11);
  const SessionRig& r = (*got)->rig;
  EXPECT_TRUE(r.camera_from_head.isApprox(learned_.rig.camera_from_head, 1e-15));
  EXPECT_EQ(r.lens.f, learned_.rig.lens.f);
  EXPECT_EQ(r.lens.kappa1, learned_.rig.lens.kappa1);
  EXPECT_EQ(r.lens.cx, learned_.rig.lens.cx);
  EXPECT_EQ(r.lens.cy, learned_.rig.lens.cy);
  EXPECT_EQ(r.lens.sx, learned_.rig.lens.sx);
  EXPECT_EQ(r.lens.width, 1536);
  EXPECT_EQ(r.lens.height, 1024);
  EXPECT_FALSE(fs::exists(path_ + ".tmp"));
}

// The camera remounted (scanrig.toml's mount edited) or replaced: the rig
// measured before is not this one.
TEST_F(LearnedRigFile, IsNotCarriedUnderAnotherConfiguration) {
  ASSERT_TRUE(save_learned_rig(path_, learned_, config_));
  RigConfig remounted = config_;
  remounted.mount.roll_deg = 90;
  std::string why;
  auto got = load_learned_rig(path_, remounted, &why);
  ASSERT_TRUE(got) << got.error().message;
  EXPECT_FALSE(*got);
  EXPECT_NE(why.find("mount.roll_deg was 0"), std::string::npos) << why;
  RigConfig other_camera = config_;
  other_camera.camera.width = 1920;
  got = load_learned_rig(path_, other_camera, &why);
  ASSERT_TRUE(got);
  EXPECT_FALSE(*got);
  EXPECT_NE(why.find("camera.width was 1536, is 1920"), std::string::npos) << why;
  // The plan, the storage, the scanner's link: not the rig's business.
  RigConfig same = config_;
  same.plan.pan_deg = {10, 20};
  same.storage.path = "/elsewhere";
  got = load_learned_rig(path_, same);
  ASSERT_TRUE(got && *got);
}

TEST_F(LearnedRigFile, AFileThatIsNotOneIsAnErrorNamingWhatIsWrong) {
  const auto error_of = [&](const std::string& text) {
    write(text);
    auto got = load_learned_rig(path_, config_);
    EXPECT_FALSE(got) << text;
    return got ? std::string() : got.error().message;
  };
  EXPECT_NE(error_of("").find(path_ + ": not a learned rig"), std::string::npos);
  EXPECT_NE(error_of("{\"rig\": 1").find("not a learned rig"), std::string::npos);
  ASSERT_TRUE(save_learned_rig(path_, learned_, config_));
  std::ifstream in(path_);
  const std::string good((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto with = [&](const std::string& from, const std::string& to) {
    std::string t = good;
    const auto at = t.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) t.replace(at, from.size(), to);
    return t;
  };
  EXPECT_NE(error_of(with("\"version\": 1", "\"version\": 7")).find("version 7"),
            std::string::npos);
  // Values of another type: errors, not exceptions.
  EXPECT_NE(error_of(with("\"version\": 1", "\"version\": \"1\"")).find("version \"1\""),
            std::string::npos);
  EXPECT_NE(error_of(with("\"format\": \"scanrig learned rig\"", "\"format\": 7"))
                .find("not a learned rig"),
            std::string::npos);
  EXPECT_NE(error_of(with("\"lens\": {", "\"lens\": 3, \"x\": {")).find("lens: key 'f'"),
            std::string::npos);
  write(with("\"photos\": 11", "\"photos\": \"eleven\""));
  auto odd = load_learned_rig(path_, config_);
  ASSERT_TRUE(odd && *odd) << "the count is for people; a rig without it is one";
  EXPECT_EQ((*odd)->photos, 0);
  EXPECT_NE(error_of(with("\"f\": 1431.25", "\"f\": \"wide\"")).find("lens: key 'f'"),
            std::string::npos);
  EXPECT_NE(error_of(with("\"f\": 1431.25", "\"f\": 14312.5")).find("is not one of a 1536 x 1024"),
            std::string::npos);
  EXPECT_NE(error_of(with("\"translation_m\"", "\"offset\"")).find("camera_from_head needs"),
            std::string::npos);
  // A rotation scaled: not a rotation.
  const double r00 = learned_.rig.camera_from_head.linear()(0, 0);
  const std::string r00s = nlohmann::json(r00).dump();
  EXPECT_NE(error_of(with(r00s, nlohmann::json(2 * r00).dump())).find("is not a rotation"),
            std::string::npos);
}

}  // namespace
}  // namespace scanrig
