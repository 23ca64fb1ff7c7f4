#include "render/preview.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "core/geometry/error.h"
#include "render/overlay.h"
#include "tests/render/render_fixtures.h"
#include "tests/test_util.h"

namespace oanbv::render {
namespace {

PinholeCamera Camera() { return PinholeCamera::FromFov(160, 120, 1.2); }

TEST(OverlayTest, MeshIsTranslucentWithOutlineAndPointsAreColoured) {
  const PinholeCamera camera = Camera();
  const cv::Mat image(camera.height, camera.width, CV_8UC3, cv::Scalar(0, 100, 0));
  const TriangleMesh quad = test::MakeQuad({-0.5f, -0.5f, 2}, {1, 0, 0}, {0, 1, 0});
  Cloud target, background;
  PointT p;
  p.x = -0.9f, p.y = 0.4f, p.z = 2.0f;  // left of the quad
  target.push_back(p);
  p.x = 0.9f;  // right of the quad
  background.push_back(p);
  OverlayInputs inputs;
  inputs.mesh = &quad;
  inputs.target_points = &target;
  inputs.background_points = &background;
  inputs.keypoints = {{"nose", {0.0, -0.8, 2.0}}};
  OverlayOptions options;
  options.mesh_color = {0, 0, 255};
  options.fill_alpha = 0.5;
  const cv::Mat out = DrawOverlay(image, camera, Rigid3d::Identity(), inputs, options);
  ASSERT_EQ(out.size(), image.size());
  // Centre: half image green, half lit blue.
  const cv::Vec3b c = out.at<cv::Vec3b>(60, 80);
  EXPECT_NEAR(c[1], 50, 3);
  EXPECT_GT(c[0], 100);
  // Outline on the silhouette's edge pixel, inside the quad.
  const auto edge = PinholeCamera::PixelOf(*camera.Project({-0.49, 0.0, 2}));
  EXPECT_EQ(out.at<cv::Vec3b>(edge.y(), edge.x()), cv::Vec3b(255, 255, 255));
  auto at = [&](double x, double y) {
    const auto px = PinholeCamera::PixelOf(*camera.Project({x, y, 2.0}));
    return out.at<cv::Vec3b>(px.y(), px.x());
  };
  EXPECT_EQ(at(-0.9, 0.4),
            cv::Vec3b(options.target_color.b, options.target_color.g, options.target_color.r));
  EXPECT_EQ(at(0.9, 0.4), cv::Vec3b(options.background_color.b, options.background_color.g,
                                    options.background_color.r));
  EXPECT_EQ(at(0, -0.8), cv::Vec3b(options.keypoint_color.b, options.keypoint_color.g,
                                   options.keypoint_color.r));
  // The name is written to the right of the keypoint.
  const auto kp = PinholeCamera::PixelOf(*camera.Project({0, -0.8, 2.0}));
  const cv::Mat label = out(cv::Rect(kp.x() + 5, kp.y() - 10, 20, 10));
  const cv::Mat orig = image(cv::Rect(kp.x() + 5, kp.y() - 10, 20, 10));
  EXPECT_GT(cv::norm(label, orig, cv::NORM_L1), 0);
  // The input is untouched.
  EXPECT_EQ(cv::norm(image, cv::Mat(image.size(), CV_8UC3, cv::Scalar(0, 100, 0)), cv::NORM_INF),
            0);
}

TEST(OverlayTest, WrongImageSizeOrTypeIsAnInputError) {
  const PinholeCamera camera = Camera();
  OverlayInputs inputs;
  EXPECT_THROW(DrawOverlay(cv::Mat(10, 10, CV_8UC3), camera, Rigid3d::Identity(), inputs),
               InputError);
  EXPECT_THROW(DrawOverlay(cv::Mat(120, 160, CV_8UC1), camera, Rigid3d::Identity(), inputs),
               InputError);
  OverlayOptions bad;
  bad.fill_alpha = 2;
  EXPECT_THROW(DrawOverlay(cv::Mat(120, 160, CV_8UC3), camera, Rigid3d::Identity(), inputs, bad),
               InputError);
  TriangleMesh empty;
  inputs.mesh = &empty;
  EXPECT_THROW(DrawOverlay(cv::Mat(120, 160, CV_8UC3), camera, Rigid3d::Identity(), inputs),
               InputError);
}

TEST(PreviewTest, OccludedVerticesAreHighlighted) {
  const TriangleMesh body = test::MakeSphere({0, 0, 3}, 1.0f, 16, 32, false);
  PreviewOptions options;
  PreviewRenderer previews(Cloud(), body, options);
  ASSERT_TRUE(previews.has_mesh());
  const cv::Vec3b flag(options.occluded_color.b, options.occluded_color.g,
                       options.occluded_color.r);
  auto count_flag_like = [&](const cv::Mat& rgb) {
    int n = 0;
    for (int r = 0; r < rgb.rows; ++r)
      for (int c = 0; c < rgb.cols; ++c) {
        const cv::Vec3b p = rgb.at<cv::Vec3b>(r, c);
        n += p[1] < 40 && p[2] > 120 && p[0] > 100;  // magenta-ish (lit)
      }
    return n;
  };
  EXPECT_EQ(count_flag_like(previews.Render(Camera(), Rigid3d::Identity())), 0);
  std::vector<uint8_t> occluded(body.vertices.size(), 0);
  for (size_t i = 0; i < body.vertices.size(); ++i) occluded[i] = body.vertices[i].x() > 0;
  const cv::Mat rgb = previews.Render(Camera(), Rigid3d::Identity(), occluded);
  EXPECT_GT(count_flag_like(rgb), 1000);
  // Right half (x > 0 in optical frame = image right) is flagged, left is not.
  EXPECT_GT(count_flag_like(rgb.colRange(90, 160)),
            10 * count_flag_like(rgb.colRange(0, 70)) + 100);
  const RenderResult all = previews.RenderAll(Camera(), Rigid3d::Identity(), occluded);
  EXPECT_EQ(all.ids.at<uint16_t>(60, 80), previews.mesh_instance_id());
  EXPECT_NEAR(all.depth_m.at<float>(60, 80), 2.0f, 0.02f);
}

TEST(PreviewTest, ContactSheetOfTwelveIsLaidOutAndFast) {
  Cloud::Ptr ground = test::MakeGridCloud({-2, -2, 0}, {6, 0, 0}, {0, 4, 0}, 300, 200);
  PreviewRenderer previews(*ground, test::MakeSphere({1.5f, 0, 0.5f}, 0.4f, 30, 60));
  const PinholeCamera camera =
      PinholeCamera::FromK(640, 480, {615, 0, 319.5, 0, 615, 239.5, 0, 0, 1});
  std::vector<PreviewRequest> requests(12);
  for (int k = 0; k < 12; ++k) {
    const double a = 0.3 * k;
    requests[k].cam_from_world =
        LookAt(Eigen::Vector3d(1.5 - 2.5 * std::cos(a), 2.5 * std::sin(a), 1.2), {1.5, 0, 0.5})
            .inverse();
    requests[k].caption = {k + 1, 1.0 - 0.05 * k, 0.5, 0.3, 0.2, "cand-" + std::to_string(k)};
  }
  ContactSheetOptions options;  // 4 columns of 320x240 + 20 px captions, 4 px margins
  const cv::Mat sheet = RenderContactSheet(previews, camera, requests, options);
  EXPECT_EQ(sheet.cols, 4 + 4 * (320 + 4));
  EXPECT_EQ(sheet.rows, 4 + 3 * (240 + 20 + 4));
  // Every tile shows something (not the black background) and every caption strip has text.
  for (int k = 0; k < 12; ++k) {
    const int x = 4 + (k % 4) * 324, y = 4 + (k / 4) * 264;
    EXPECT_GT(cv::countNonZero(sheet(cv::Rect(x, y, 320, 240)).reshape(1)), 10000) << k;
    EXPECT_GT(cv::countNonZero(sheet(cv::Rect(x, y + 240, 320, 20)).reshape(1) > 100), 50) << k;
  }
  const std::string path = test::TempDir() + "/sheet.png";
  WritePngAtomic(path, sheet);
  const cv::Mat back = cv::imread(path, cv::IMREAD_UNCHANGED);
  EXPECT_EQ(cv::norm(back, sheet, cv::NORM_INF), 0);
  // No temp files left next to it.
  int files = 0;
  for (const auto& e :
       std::filesystem::directory_iterator(std::filesystem::path(path).parent_path()))
    files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(PreviewTest, CaptionAndSheetErrors) {
  EXPECT_EQ(CaptionText({1, 0.8123, 0.5, 0.2, 0.11, ""}), "#1  0.812  Sv 0.50 Sa 0.20 So 0.11");
  EXPECT_THROW(ComposeContactSheet({}, {}), InputError);
  EXPECT_THROW(ComposeContactSheet({cv::Mat(10, 10, CV_8UC3)}, {}), InputError);
  EXPECT_THROW(ComposeContactSheet({cv::Mat(10, 10, CV_32F)}, {PreviewCaption()}), InputError);
  ContactSheetOptions bad;
  bad.columns = 0;
  EXPECT_THROW(ComposeContactSheet({cv::Mat(10, 10, CV_8UC3)}, {PreviewCaption()}, bad),
               InputError);
  EXPECT_THROW(WritePngAtomic("/nonexistent-dir/x.png", cv::Mat(4, 4, CV_8UC3)), RuntimeError);
}

}  // namespace
}  // namespace oanbv::render
