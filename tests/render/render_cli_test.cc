// `oanbv render` end to end on the code-made fixture capture.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#if __has_include("datasets/mesh_io.h")
#include "datasets/mesh_io.h"
#endif
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;

std::string WriteFixture(const std::string& dir) {
  const std::string path = dir + "/capture";
  WriteCapture(MakeFixtureCapture(), path);
  return path;
}

TEST(RenderCliTest, OwnViewWritesAllImagesConsistentWithTheCapture) {
  const std::string tmp = test::TempDir();
  const std::string cap = WriteFixture(tmp);
  const std::string out = tmp + "/out";
  const test::CliResult r = test::RunCli("render " + cap + " --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Capture c = ReadCapture(cap);
  const cv::Mat rgb = cv::imread(out + "/rgb.png", cv::IMREAD_UNCHANGED);
  const cv::Mat depth = cv::imread(out + "/depth.png", cv::IMREAD_UNCHANGED);
  const cv::Mat depth_m = cv::imread(out + "/depth_m.tiff", cv::IMREAD_UNCHANGED);
  const cv::Mat ids = cv::imread(out + "/ids.png", cv::IMREAD_UNCHANGED);
  const cv::Mat overlay = cv::imread(out + "/overlay.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(rgb.type(), CV_8UC3);
  ASSERT_EQ(depth.type(), CV_16UC1);
  ASSERT_EQ(depth_m.type(), CV_32FC1);
  ASSERT_EQ(ids.type(), CV_16UC1);
  ASSERT_EQ(overlay.type(), CV_8UC3);
  EXPECT_EQ(rgb.cols, c.camera.width);
  EXPECT_EQ(rgb.rows, c.camera.height);
  // depth.png is depth_m in mm.
  const nlohmann::json meta = nlohmann::json::parse(test::ReadText(out + "/render.json"));
  const int cloud_id = meta["instances"][0]["id"];
  int compared = 0, close = 0;
  std::vector<double> errors;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      const float m = depth_m.at<float>(y, x);
      EXPECT_NEAR(depth.at<uint16_t>(y, x), std::round(1000 * m), 0.51);
      // From its own camera the capture's cloud reproduces its depth image.
      const uint16_t d_capture = c.depth.at<uint16_t>(y, x);
      if (d_capture > 0 && m > 0 && ids.at<uint16_t>(y, x) == cloud_id) {
        ++compared;
        errors.push_back(std::abs(1000 * m - d_capture));
        close += errors.back() < 30;
      }
    }
  // Square splats of nearer points cover farther ground at grazing angles,
  // so compare robustly: median under 1 cm, 80 % within 3 cm.
  EXPECT_GT(compared, depth.total() / 2);
  ASSERT_FALSE(errors.empty());
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  EXPECT_LT(errors[errors.size() / 2], 10.0);
  EXPECT_GT(close, 0.8 * compared);
  EXPECT_EQ(meta["pose_source"], "capture");
  EXPECT_FALSE(meta["gl"]["renderer"].get<std::string>().empty());
  ASSERT_GE(meta["instances"].size(), 2u) << meta.dump(2);  // cloud + human estimate
  EXPECT_EQ(meta["instances"][1]["what"], "human estimate");
  // The estimate's id appears in the id image, and the overlay differs from the capture there.
  const int human_id = meta["instances"][1]["id"];
  EXPECT_GT(cv::countNonZero(ids == human_id), 20);
  EXPECT_GT(cv::norm(overlay, c.rgb, cv::NORM_L1), 0);
  // Nothing but the outputs (no staging leftovers) next to out.
  for (const auto& e : fs::directory_iterator(tmp))
    EXPECT_EQ(e.path().filename().string().rfind(".out", 0), std::string::npos) << e.path();
}

TEST(RenderCliTest, OtherPosesAndSizes) {
  const std::string tmp = test::TempDir();
  const std::string cap = WriteFixture(tmp);
  const test::CliResult r = test::RunCli(
      "render " + cap + " --base-pose 0.5,0.8,-0.3 --pitch 0.2 --size 80x60 --out " + tmp + "/a");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const cv::Mat rgb = cv::imread(tmp + "/a/rgb.png");
  EXPECT_EQ(rgb.size(), cv::Size(80, 60));
  const nlohmann::json meta = nlohmann::json::parse(test::ReadText(tmp + "/a/render.json"));
  EXPECT_EQ(meta["pose_source"], "base-pose");
  // The same pose given as a file renders the same image.
  test::WriteText(tmp + "/pose.json",
                  nlohmann::json{{"world_from_camera", meta["world_from_camera"]}}.dump());
  const test::CliResult r2 = test::RunCli("render " + cap + " --camera-pose " + tmp +
                                          "/pose.json --size 80x60 --out " + tmp + "/b");
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  EXPECT_EQ(cv::norm(cv::imread(tmp + "/b/rgb.png"), rgb, cv::NORM_INF), 0);
  // The EGL backend (when this machine has it) renders the same pixels.
  setenv("OANBV_GL", "egl", 1);
  const test::CliResult r3 = test::RunCli("render " + cap + " --camera-pose " + tmp +
                                          "/pose.json --size 80x60 --out " + tmp + "/c");
  unsetenv("OANBV_GL");
  if (r3.exit_code == 0) {
    EXPECT_EQ(cv::norm(cv::imread(tmp + "/c/rgb.png"), rgb, cv::NORM_INF), 0);
    EXPECT_EQ(nlohmann::json::parse(test::ReadText(tmp + "/c/render.json"))["gl"]["backend"],
              "egl");
  } else {
    EXPECT_EQ(r3.exit_code, 1);
    EXPECT_NE(r3.err.find("EGL backend unavailable"), std::string::npos) << r3.err;
  }
}

#if __has_include("datasets/mesh_io.h")
TEST(RenderCliTest, TruthMeshesAreRendered) {
  const std::string tmp = test::TempDir();
  const std::string cap = WriteFixture(tmp);
  // A 1 m box-like quad pair standing in front of the camera, in world.
  MeshData mesh;
  mesh.vertices.resize(4, 3);
  mesh.vertices << 1.2, -0.5, 0.0, 1.2, 0.5, 0.0, 1.2, 0.5, 1.0, 1.2, -0.5, 1.0;
  mesh.faces.resize(2, 3);
  mesh.faces << 0, 1, 2, 0, 2, 3;
  SaveMesh(cap + "/truth/wall.obj", mesh);
  const test::CliResult r = test::RunCli("render " + cap + " --out " + tmp + "/out");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json meta = nlohmann::json::parse(test::ReadText(tmp + "/out/render.json"));
  int truth_id = -1;
  for (const auto& i : meta["instances"])
    if (i["what"] == "truth mesh") truth_id = i["id"];
  ASSERT_GT(truth_id, 0) << meta.dump(2);
  const cv::Mat ids = cv::imread(tmp + "/out/ids.png", cv::IMREAD_UNCHANGED);
  EXPECT_GT(cv::countNonZero(ids == truth_id), static_cast<int>(ids.total() / 10));
  // --no-truth leaves it out.
  ASSERT_EQ(test::RunCli("render " + cap + " --no-truth --out " + tmp + "/out2").exit_code, 0);
  const cv::Mat ids2 = cv::imread(tmp + "/out2/ids.png", cv::IMREAD_UNCHANGED);
  EXPECT_EQ(cv::countNonZero(ids2 == truth_id), 0);
}
#endif

TEST(RenderCliTest, BadInputExitsTwoAndWritesNothing) {
  const std::string tmp = test::TempDir();
  const std::string cap = WriteFixture(tmp);
  const std::string out = tmp + "/out";
  test::WriteText(tmp + "/bad_pose.json", "[1, 2, 3]");
  test::WriteText(tmp + "/scaled_pose.json", "[2,0,0,0, 0,2,0,0, 0,0,2,0, 0,0,0,1]");
  for (const std::string& args :
       {"render " + tmp + "/missing --out " + out, "render " + cap + " --size 0x10 --out " + out,
        "render " + cap + " --size 640 --out " + out,
        "render " + cap + " --base-pose 1,2 --out " + out,
        "render " + cap + " --pitch 0.3 --out " + out,
        "render " + cap + " --base-pose 1,2,0 --camera-pose " + tmp + "/bad_pose.json --out " + out,
        "render " + cap + " --camera-pose " + tmp + "/bad_pose.json --out " + out,
        "render " + cap + " --camera-pose " + tmp + "/scaled_pose.json --out " + out}) {
    const test::CliResult r = test::RunCli(args);
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.err;
    EXPECT_NE(r.err.find("error:"), std::string::npos) << args;
    EXPECT_FALSE(fs::exists(out)) << args;
  }
}

TEST(RenderCliTest, VersionVerboseNamesTheGlRenderer) {
  const test::CliResult r = test::RunCli("--version --verbose");
  ASSERT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("gl      osmesa: "), std::string::npos) << r.out;
  const test::CliResult plain = test::RunCli("--version");
  EXPECT_EQ(plain.out.find("gl "), std::string::npos);
  // EGL either works or says clearly why not; never crashes.
  setenv("OANBV_GL", "egl", 1);
  const test::CliResult egl = test::RunCli("--version --verbose");
  unsetenv("OANBV_GL");
  EXPECT_EQ(egl.exit_code, 0);
  EXPECT_TRUE(egl.out.find("gl      egl: ") != std::string::npos ||
              egl.out.find("EGL backend unavailable") != std::string::npos)
      << egl.out;
}

}  // namespace
}  // namespace oanbv
