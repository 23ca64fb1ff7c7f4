// Deterministic scenes rendered headless and compared with tests/golden/*.png
// (metric and tolerance: tests/render/golden.h). Regenerate on purpose with
//   OANBV_UPDATE_GOLDEN=1 build/bin/oanbv_render_tests --gtest_filter='Golden*'
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "render/overlay.h"
#include "render/preview.h"
#include "render/renderer.h"
#include "tests/render/golden.h"
#include "tests/render/render_fixtures.h"

namespace oanbv::render {
namespace {

PinholeCamera GoldenCamera() {
  return PinholeCamera::FromK(160, 120, {150.0, 0, 79.5, 0, 150.0, 59.5, 0, 0, 1});
}

Rigid3d GoldenCamFromWorld() {
  return LookAt(Eigen::Vector3d(-1.2, -0.9, 1.3), Eigen::Vector3d(1.5, 0, 0.4)).inverse();
}

TriangleMesh GoldenBody() {
  TriangleMesh mesh = test::MakeSphere({1.5f, 0.1f, 0.5f}, 0.4f, 16, 32);
  for (auto& v : mesh.vertices) v.z() = 0.5f + (v.z() - 0.5f) * 1.3f;
  return mesh;
}

Cloud::Ptr GoldenGround() {
  return test::MakeGridCloud({-1, -2, 0}, {5, 0, 0}, {0, 4, 0}, 126, 101);
}

// rgb | depth (0..6 m -> 0..255 grey) | ids (x 60) side by side.
cv::Mat Panels(const RenderResult& r) {
  cv::Mat depth8, ids8, depth_bgr, ids_bgr, out;
  r.depth_m.convertTo(depth8, CV_8U, 255.0 / 6.0);
  r.ids.convertTo(ids8, CV_8U, 60.0);
  cv::cvtColor(depth8, depth_bgr, cv::COLOR_GRAY2BGR);
  cv::cvtColor(ids8, ids_bgr, cv::COLOR_GRAY2BGR);
  cv::hconcat(std::vector<cv::Mat>{r.rgb, depth_bgr, ids_bgr}, out);
  return out;
}

TEST(GoldenTest, SceneRgbDepthIds) {
  RenderScene scene;
  CloudStyle ground;
  ground.point_radius = 0.02;
  scene.AddCloud(*GoldenGround(), ground);
  scene.AddMesh(GoldenBody());
  scene.AddLines(
      FrustumLines(GoldenCamera(), LookAt({0.5, 1.0, 0.6}, {1.5, 0, 0.4}), 0.4, {255, 255, 0}));
  scene.AddLines(AxesLines(Rigid3d::Identity(), 0.5), {2.0f});
  Renderer renderer;
  RenderOptions options;
  options.background = {30, 30, 40};
  const RenderResult r = renderer.Render(scene, GoldenCamera(), GoldenCamFromWorld(), options);
  EXPECT_TRUE(test::MatchesGolden("scene_rgb_depth_ids", Panels(r)));
}

TEST(GoldenTest, Overlay) {
  const PinholeCamera camera = GoldenCamera();
  cv::Mat image(camera.height, camera.width, CV_8UC3);
  for (int r = 0; r < image.rows; ++r)
    for (int c = 0; c < image.cols; ++c)
      image.at<cv::Vec3b>(r, c) = cv::Vec3b(40 + r, 60 + c / 2, 90);
  const TriangleMesh body = GoldenBody();
  Cloud target, background;
  for (size_t i = 0; i < body.vertices.size(); i += 7) {
    PointT p;
    p.getVector3fMap() = body.vertices[i];
    (body.vertices[i].y() > 0.1f ? target : background).push_back(p);
  }
  OverlayInputs inputs;
  inputs.mesh = &body;
  inputs.target_points = &target;
  inputs.background_points = &background;
  inputs.keypoints = {{"nose", {1.5, 0.1, 1.0}}, {"left_hip", {1.3, 0.35, 0.3}}};
  const cv::Mat out = DrawOverlay(image, camera, GoldenCamFromWorld(), inputs);
  EXPECT_TRUE(test::MatchesGolden("overlay", out));
}

TEST(GoldenTest, PreviewWithOccludedVertices) {
  const TriangleMesh body = GoldenBody();
  PreviewOptions options;
  options.cloud.point_radius = 0.02;
  PreviewRenderer previews(*GoldenGround(), body, options);
  std::vector<uint8_t> occluded(body.vertices.size(), 0);
  for (size_t i = 0; i < body.vertices.size(); ++i) occluded[i] = body.vertices[i].z() < 0.5f;
  const cv::Mat rgb = previews.Render(GoldenCamera(), GoldenCamFromWorld(), occluded);
  EXPECT_TRUE(test::MatchesGolden("preview_occluded", rgb));
}

TEST(GoldenTest, ContactSheet) {
  PreviewOptions options;
  options.cloud.point_radius = 0.02;
  PreviewRenderer previews(*GoldenGround(), GoldenBody(), options);
  std::vector<PreviewRequest> requests;
  for (int k = 0; k < 4; ++k) {
    PreviewRequest r;
    const double a = -0.6 + 0.4 * k;
    r.cam_from_world = LookAt(Eigen::Vector3d(1.5 - 2.0 * std::cos(a), 2.0 * std::sin(a), 1.0),
                              Eigen::Vector3d(1.5, 0.1, 0.4))
                           .inverse();
    r.caption = {k + 1, 0.9 - 0.1 * k, 0.5 - 0.05 * k, 0.3, 0.1 + 0.02 * k, ""};
    requests.push_back(r);
  }
  ContactSheetOptions sheet;
  sheet.columns = 2;
  sheet.tile_width = 160;
  sheet.tile_height = 120;
  sheet.font_scale = 0.33;
  const cv::Mat out = RenderContactSheet(previews, GoldenCamera(), requests, sheet);
  EXPECT_TRUE(test::MatchesGolden("contact_sheet", out));
}

// The harness itself: identical passes; a 3-px shift and a vertical flip
// fail and write the artifacts.
TEST(GoldenHarnessTest, DetectsShiftAndFlipAndWritesArtifacts) {
  const cv::Mat golden = cv::imread(test::GoldenPath("preview_occluded"), cv::IMREAD_UNCHANGED);
  if (golden.empty()) GTEST_SKIP() << "golden not generated yet";
  EXPECT_TRUE(test::MatchesImage("harness_selftest", golden, golden.clone()));
  cv::Mat shifted;
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, 3, 0, 1, 0);
  cv::warpAffine(golden, shifted, m, golden.size());
  EXPECT_FALSE(test::MatchesImage("harness_selftest", golden, shifted));
  EXPECT_TRUE(std::filesystem::exists(test::ArtifactDir() + "/golden/harness_selftest.diff.png"));
  cv::Mat flipped;
  cv::flip(golden, flipped, 0);
  EXPECT_FALSE(test::MatchesImage("harness_selftest", golden, flipped));
  EXPECT_FALSE(test::MatchesImage("harness_selftest", golden, golden(cv::Rect(0, 0, 10, 10))));
}

}  // namespace
}  // namespace oanbv::render
