// Golden images of the open body model in every triage preset. One 3x3 sheet of
// 120x160 tiles, each preset placed on the ground and seen from the same
// camera, coloured by body part so a broken rig or labelling shows at once.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/body/body_model.h"
#include "core/body/body_presets.h"
#include "core/body/body_template.h"
#include "render/renderer.h"
#include "tests/render/golden.h"

namespace oanbv::render {
namespace {

Color PartColor(int part) {
  // A fixed 24-colour palette (hue steps of 15 degrees, two brightness levels).
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((part * 37) % 180, 200, part % 2 ? 230 : 170)), bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  const cv::Vec3b c = bgr.at<cv::Vec3b>(0, 0);
  return Color{c[2], c[1], c[0]};
}

cv::Mat RenderPreset(BodyPreset preset) {
  const BodyModel& model = OpenBodyModel();
  BodyParams params = PresetPose(preset);
  const PosedBody posed = PlaceOnGround(model, &params);
  const Rigid3d world_from_smpl = WorldFromSmpl();
  TriangleMesh mesh;
  for (Eigen::Index i = 0; i < posed.vertices.rows(); ++i) {
    mesh.vertices.push_back(
        (world_from_smpl * Eigen::Vector3d(posed.vertices.row(i))).cast<float>());
    mesh.vertex_colors.push_back(PartColor(model.part_of_vertex[i]));
  }
  for (Eigen::Index i = 0; i < model.faces.rows(); ++i)
    mesh.triangles.push_back(model.faces.row(i).transpose());
  RenderScene scene;
  scene.AddMesh(mesh);
  const PinholeCamera camera =
      PinholeCamera::FromK(120, 160, {160.0, 0, 59.5, 0, 160.0, 79.5, 0, 0, 1});
  const Rigid3d cam_from_world = LookAt({2.2, -1.2, 1.5}, {0.0, 0.0, 0.5}).inverse();
  RenderOptions opt;
  opt.want_depth = opt.want_ids = false;
  opt.background = Color{30, 30, 30};
  Renderer renderer;
  return renderer.Render(scene, camera, cam_from_world, opt).rgb;
}

TEST(GoldenTest, BodyPresets) {
  std::vector<cv::Mat> rows;
  const auto& presets = AllBodyPresets();
  for (int r = 0; r < 3; ++r) {
    std::vector<cv::Mat> tiles;
    for (int c = 0; c < 3; ++c) tiles.push_back(RenderPreset(presets[r * 3 + c]));
    cv::Mat row;
    cv::hconcat(tiles, row);
    rows.push_back(row);
  }
  cv::Mat sheet;
  cv::vconcat(rows, sheet);
  // Non-trivial: every tile holds the body (not a blank frame).
  for (int i = 0; i < 9; ++i) {
    const cv::Mat tile = sheet(cv::Rect((i % 3) * 120, (i / 3) * 160, 120, 160));
    cv::Mat grey;
    cv::cvtColor(tile, grey, cv::COLOR_BGR2GRAY);
    EXPECT_GT(cv::countNonZero(grey > 40), 300) << ToString(presets[i]);
  }
  EXPECT_TRUE(test::MatchesGolden("body_presets", sheet));
}

}  // namespace
}  // namespace oanbv::render
