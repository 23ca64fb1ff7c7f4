#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>

#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

std::string Fixture() {
  FixtureOptions o;
  o.width = 64;
  o.height = 48;
  const std::string dir = test::TempDir("fixture") + "/cap";
  WriteCapture(MakeFixtureCapture(o), dir);
  return dir;
}

TEST(CaptureCli, ValidateAcceptsFixtureCapture) {
  const auto r = test::RunCli("capture validate " + Fixture());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("valid oanbv-capture v1"), std::string::npos);
}

TEST(CaptureCli, ValidateRejectsWithExitTwoAndOneLine) {
  const std::string dir = Fixture();
  test::WriteText(dir + "/capture.json", "{");
  const auto r = test::RunCli("capture validate " + dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("capture.json"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("malformed JSON"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

TEST(CaptureCli, InfoJsonIsMachineReadable) {
  const auto r = test::RunCli("capture info --json " + Fixture());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["camera"]["width"], 64);
  EXPECT_EQ(j["source"], "sim");
  EXPECT_GT(j["files"]["cloud"]["points"].get<int>(), 100);
  EXPECT_EQ(j["files"]["human"]["provider"], "fixture");
}

TEST(CaptureCli, InfoTextNamesEveryPart) {
  const auto r = test::RunCli("capture info " + Fixture());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* key : {"camera", "depth", "cloud", "mask", "elevation", "human", "truth"})
    EXPECT_NE(r.out.find(key), std::string::npos) << key;
}

TEST(CaptureCli, InfoOnMissingDirIsBadInput) {
  const auto r = test::RunCli("capture info /nonexistent/capture");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("does not exist"), std::string::npos);
}

TEST(Cli, HelpVersionAndUsageErrors) {
  auto r = test::RunCli("--help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("capture"), std::string::npos);
  r = test::RunCli("--version");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_EQ(r.out.rfind("oanbv ", 0), 0u);
  r = test::RunCli("capture --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("validate"), std::string::npos);
  r = test::RunCli("no-such-command");
  EXPECT_EQ(r.exit_code, 2);
  r = test::RunCli("capture validate");  // missing DIR
  EXPECT_EQ(r.exit_code, 2);
}

TEST(Cli, DemoRunsTheWholeLoopHeadless) {
  // The README's main command on the built-in scene, end to end (~2 s).
  const std::string out = test::TempDir("demo");
  const auto r = test::RunCli("demo --headless --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  EXPECT_TRUE(ValidateCapture(out + "/capture").ok);
  EXPECT_TRUE(ValidateCapture(out + "/after").ok);
  for (const char* f : {"plan.json", "overlay.png", "contact_sheet.png", "report.html"})
    EXPECT_TRUE(std::filesystem::exists(out + "/plan/" + f)) << f;
  EXPECT_NE(r.out.find("keypoint visibility (ground-truth oracle)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("provider        human estimate: sim-noisy-gt"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace oanbv
