// Symbolic links in a capture: a file the capture names (or the folder it
// sits in) that resolves outside the capture directory, or to nothing, is
// refused by ReadCapture unless CaptureReadOptions::allow_outside_links;
// links that stay inside are fine. The refusal does not name the target.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;

std::string WriteSmallFixture(const std::string& dir) {
  FixtureOptions o;
  o.width = 64;
  o.height = 48;
  WriteCapture(MakeFixtureCapture(o), dir, WriteOptions{true});
  return dir;
}

// The message of ReadCapture's InputError, or "" when it accepted.
std::string Refusal(const std::string& dir, const CaptureReadOptions& o = CaptureReadOptions()) {
  try {
    ReadCapture(dir, o);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

class CaptureLinks : public ::testing::Test {
 protected:
  void SetUp() override {
    cap_ = WriteSmallFixture(test::TempDir("in") + "/cap");
    // Another valid capture outside: its files are what a link would reach.
    outside_ = WriteSmallFixture(test::TempDir("outside") + "/cap");
  }
  // Replaces `rel` in the capture by a link to `target`.
  void Link(const std::string& rel, const fs::path& target) {
    fs::remove_all(fs::path(cap_) / rel);
    fs::create_symlink(target, fs::path(cap_) / rel);
  }
  std::string cap_, outside_;
};

TEST_F(CaptureLinks, EveryNamedFileLinkedOutsideIsRefusedNamingItsField) {
  ASSERT_EQ(Refusal(cap_), "");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"rgb.png", "files.rgb"},
      {"depth.png", "files.depth"},
      {"cloud.pcd", "files.cloud"},
      {"mask.png", "files.mask"},
      {"elevation.json", "files.elevation"},
      {"human.json", "files.human"},
      {"capture.json", "capture.json"},
      {"truth", "truth"}};
  for (const auto& [rel, field] : cases) {
    SCOPED_TRACE(rel);
    cap_ = WriteSmallFixture(cap_);
    Link(rel, fs::path(outside_) / rel);
    const std::string msg = Refusal(cap_);
    EXPECT_NE(msg.find(field), std::string::npos) << msg;
    EXPECT_NE(msg.find("symbolic link that leads outside the capture directory"), std::string::npos)
        << msg;
    EXPECT_EQ(msg.find(outside_), std::string::npos) << "names the target: " << msg;
    CaptureReadOptions follow;
    follow.allow_outside_links = true;
    EXPECT_EQ(Refusal(cap_, follow), "") << "the same files, followed, are a valid capture";
  }
}

TEST_F(CaptureLinks, ALinkToNothingGetsTheSameMessageAsALinkToAFile) {
  Link("rgb.png", fs::path(outside_) / "rgb.png");
  const std::string to_file = Refusal(cap_);
  Link("rgb.png", fs::path(outside_) / "no-such.png");
  const std::string to_nothing = Refusal(cap_);
  ASSERT_NE(to_file, "");
  EXPECT_EQ(to_file, to_nothing);
}

TEST_F(CaptureLinks, AFolderLinkedOutsideIsRefusedForTheFilesBelowIt) {
  // rgb at img/rgb.png where img/ is a link to the other capture.
  nlohmann::json m = nlohmann::json::parse(test::ReadText(cap_ + "/capture.json"));
  m["files"]["rgb"] = "img/rgb.png";
  test::WriteText(cap_ + "/capture.json", m.dump(2));
  fs::create_symlink(outside_, fs::path(cap_) / "img");
  const std::string msg = Refusal(cap_);
  EXPECT_NE(msg.find("files.rgb"), std::string::npos) << msg;
  EXPECT_NE(msg.find("symbolic link"), std::string::npos) << msg;
}

TEST_F(CaptureLinks, LinksThatStayInsideAreFollowed) {
  fs::create_directories(fs::path(cap_) / "images");
  fs::rename(fs::path(cap_) / "rgb.png", fs::path(cap_) / "images/rgb.png");
  fs::create_symlink("images/rgb.png", fs::path(cap_) / "rgb.png");
  EXPECT_EQ(Refusal(cap_), "");
  // The capture directory itself may be reached through a link.
  const fs::path alias = fs::path(test::TempDir("alias")) / "cap";
  fs::create_symlink(cap_, alias);
  EXPECT_EQ(Refusal(alias.string()), "");
  // CheckCaptureLink applies the same rule to files the reader does not open.
  EXPECT_NO_THROW(CheckCaptureLink(cap_, "rgb.png", "truth", CaptureReadOptions()));
  Link("escape.ply", fs::path(outside_) / "truth");
  EXPECT_THROW(CheckCaptureLink(cap_, "escape.ply", "truth", CaptureReadOptions()), InputError);
}

TEST(CaptureReadOptions, LimitsMustBePositiveAndBelowTheCap) {
  std::string error;
  EXPECT_TRUE(CaptureReadOptions().IsValid(&error)) << error;
  CaptureReadOptions zero;
  zero.cloud.max_points = 0;
  EXPECT_FALSE(zero.IsValid(&error));
  EXPECT_NE(error.find("--max-points"), std::string::npos) << error;
  CaptureReadOptions huge;
  huge.mesh.max_file_bytes = kMaxReadLimit + 1;
  EXPECT_FALSE(huge.IsValid(&error));
  EXPECT_NE(error.find("--max-mesh-bytes"), std::string::npos) << error;
  EXPECT_THROW(ReadCapture(test::TempDir(), huge), InputError);
}

}  // namespace
}  // namespace oanbv
