#include "render/renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <string>

#include "core/geometry/error.h"
#include "render/gl_context.h"
#include "tests/render/render_fixtures.h"

namespace oanbv::render {
namespace {

// World z up, camera 3 m behind the origin looking along +x.
Rigid3d DefaultCamFromWorld() {
  return LookAt(Eigen::Vector3d(-3, 0.2, 1.0), Eigen::Vector3d(0, 0, 0.5)).inverse();
}

// An off-centre principal point and fx != fy, so a projection built from a
// symmetric frustum or with the half-pixel offset missing fails.
PinholeCamera OddCamera() {
  return PinholeCamera::FromK(317, 239, {402.5, 0, 151.3, 0, 398.25, 127.8, 0, 0, 1});
}

long RssKb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

TEST(GlContextTest, CreatedOnceAndReportsLlvmpipe) {
  GlContext& a = GlContext::Instance();
  GlContext& b = GlContext::Instance();
  EXPECT_EQ(&a, &b);
  EXPECT_TRUE(GlContext::Exists());
  EXPECT_FALSE(a.info().renderer.empty());
  EXPECT_FALSE(a.info().version.empty());
  EXPECT_NE(GlInfoText(a.info()).find(a.info().renderer), std::string::npos);
}

TEST(GlContextTest, OtherBackendInSameProcessIsAnInputError) {
  GlContext& a = GlContext::Instance();
  GlContextOptions other;
  other.backend = a.info().backend == GlBackend::kOsMesa ? GlBackend::kEgl : GlBackend::kOsMesa;
  EXPECT_THROW(GlContext::Instance(other), InputError);
}

TEST(GlContextTest, BackendNamesRoundTrip) {
  for (GlBackend b : {GlBackend::kOsMesa, GlBackend::kEgl}) {
    GlBackend parsed;
    ASSERT_TRUE(GlBackendFromString(ToString(b), &parsed));
    EXPECT_EQ(parsed, b);
  }
  GlBackend parsed;
  EXPECT_FALSE(GlBackendFromString("vulkan", &parsed));
}

// DESIGN.md: a projected vertex lands on the pixel PixelOf(Project(x)) gives.
// Many points with sub-pixel offsets all over the image, including the four
// corner pixels and offsets just inside the half-pixel boundaries.
TEST(RendererTest, PointsLandOnThePixelCoreProjectionGives) {
  const PinholeCamera camera = OddCamera();
  const Rigid3d cam_from_world = DefaultCamFromWorld();
  const Rigid3d world_from_cam = cam_from_world.inverse();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> frac(-0.48, 0.48), depth(0.3, 40.0);
  Cloud cloud;
  std::vector<Eigen::Vector2i> expected;
  // Every 7th pixel on a grid plus the four corners; one point per pixel so
  // points never share a pixel.
  std::vector<Eigen::Vector2i> pixels = {
      {0, 0}, {camera.width - 1, 0}, {0, camera.height - 1}, {camera.width - 1, camera.height - 1}};
  for (int r = 3; r < camera.height - 3; r += 7)
    for (int c = 3; c < camera.width - 3; c += 7) pixels.emplace_back(c, r);
  for (const auto& px : pixels) {
    Eigen::Vector2d uv(px.x() + frac(rng), px.y() + frac(rng));
    // Corner pixels: push towards the outer edge (the hardest case).
    if (px.x() == 0) uv.x() = -0.45;
    if (px.y() == 0) uv.y() = -0.45;
    if (px.x() == camera.width - 1) uv.x() = camera.width - 1 + 0.45;
    if (px.y() == camera.height - 1) uv.y() = camera.height - 1 + 0.45;
    const Eigen::Vector3d x_in_world = world_from_cam * camera.Unproject(uv, depth(rng));
    PointT p;
    p.x = static_cast<float>(x_in_world.x());
    p.y = static_cast<float>(x_in_world.y());
    p.z = static_cast<float>(x_in_world.z());
    // Expected pixel from the float point actually uploaded.
    const auto uv_f = camera.Project(cam_from_world * Eigen::Vector3d(p.x, p.y, p.z));
    ASSERT_TRUE(uv_f && camera.InImage(*uv_f));
    cloud.push_back(p);
    expected.push_back(PinholeCamera::PixelOf(*uv_f));
  }
  RenderScene scene;
  CloudStyle style;
  style.min_point_px = style.max_point_px = 1;  // exactly one pixel per point
  const int id = scene.AddCloud(cloud, style);
  Renderer renderer;
  const RenderResult r = renderer.Render(scene, camera, cam_from_world);
  int misses = 0;
  for (const auto& px : expected)
    if (r.ids.at<uint16_t>(px.y(), px.x()) != scene.instance_id(id)) ++misses;
  EXPECT_EQ(misses, 0) << "of " << expected.size() << " points";
  EXPECT_EQ(cv::countNonZero(r.ids), static_cast<int>(expected.size()));
}

// An inclined plane: every pixel's depth equals the ray-plane intersection
// through that pixel centre. Any offset or flip in the projection would move
// the image of the plane and change these depths.
TEST(RendererTest, DepthIsMetricOpticalAxisZPerPixel) {
  const PinholeCamera camera = OddCamera();
  const Rigid3d cam_from_world = DefaultCamFromWorld();
  // Plane through the origin, tilted: normal (1, 0.3, 0.2) in world.
  const Eigen::Vector3d n_in_world = Eigen::Vector3d(1, 0.3, 0.2).normalized();
  const Eigen::Vector3d e1 = n_in_world.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d e2 = n_in_world.cross(e1);
  const Eigen::Vector3d o = -50 * e1 - 50 * e2;
  RenderScene scene;
  scene.AddMesh(
      test::MakeQuad(o.cast<float>(), (100 * e1).cast<float>(), (100 * e2).cast<float>()));
  Renderer renderer;
  const RenderResult r = renderer.Render(scene, camera, cam_from_world);
  const Eigen::Vector3d n_in_cam = cam_from_world.linear() * n_in_world;
  const double d_in_cam = n_in_cam.dot(cam_from_world.translation());  // plane: n.x = -d... below
  double max_rel = 0;
  int drawn = 0;
  for (int row = 0; row < camera.height; ++row)
    for (int col = 0; col < camera.width; ++col) {
      // Ray x = t * Unproject((col,row), 1); plane n_in_cam . x = n_in_cam . (cam_from_world * 0).
      const Eigen::Vector3d ray = camera.Unproject(Eigen::Vector2d(col, row), 1.0);
      const double z = d_in_cam / n_in_cam.dot(ray);
      const float got = r.depth_m.at<float>(row, col);
      if (z > 0 && z < 400) {
        ASSERT_GT(got, 0) << col << "," << row;
        max_rel = std::max(max_rel, std::abs(got - z) / z);
        ++drawn;
      }
    }
  EXPECT_GT(drawn, camera.width * camera.height / 2);
  EXPECT_LT(max_rel, 2e-5);
}

TEST(RendererTest, IdsAndRgbPerObjectAndRowZeroIsTop) {
  const PinholeCamera camera = PinholeCamera::FromFov(160, 120, 1.2);
  const Rigid3d cam_from_world = Rigid3d::Identity();  // camera frame = world here
  RenderScene scene;
  MeshStyle top;
  top.color = {255, 0, 0};
  top.lighting = false;
  top.instance_id = 7;
  MeshStyle bottom;
  bottom.color = {0, 0, 255};
  bottom.lighting = false;
  // y is down in the optical frame: the first quad is above the second.
  scene.AddMesh(test::MakeQuad({-1, -1, 2}, {2, 0, 0}, {0, 0.9f, 0}), top);
  const int b = scene.AddMesh(test::MakeQuad({-1, 0.1f, 3}, {2, 0, 0}, {0, 0.9f, 0}), bottom);
  Renderer renderer;
  RenderOptions options;
  options.background = {10, 20, 30};
  const RenderResult r = renderer.Render(scene, camera, cam_from_world, options);
  ASSERT_EQ(r.rgb.type(), CV_8UC3);
  ASSERT_EQ(r.depth_m.type(), CV_32FC1);
  ASSERT_EQ(r.ids.type(), CV_16UC1);
  EXPECT_EQ(r.ids.at<uint16_t>(20, 80), 7);
  EXPECT_EQ(r.ids.at<uint16_t>(90, 80), scene.instance_id(b));
  EXPECT_EQ(scene.instance_id(b), 2);
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(20, 80), cv::Vec3b(0, 0, 255));  // red in BGR
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(90, 80), cv::Vec3b(255, 0, 0));  // blue in BGR
  EXPECT_FLOAT_EQ(r.depth_m.at<float>(20, 80), 2.0f);
  EXPECT_FLOAT_EQ(r.depth_m.at<float>(90, 80), 3.0f);
  // The gap row between the quads (y in (-0.1, 0.1) at z 2-3) is background.
  EXPECT_EQ(r.ids.at<uint16_t>(60, 80), 0);
  EXPECT_EQ(r.depth_m.at<float>(60, 80), 0.0f);
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(60, 80), cv::Vec3b(30, 20, 10));
}

TEST(RendererTest, NearAndFarNeverClipTheSensorRange) {
  const PinholeCamera camera = PinholeCamera::FromFov(64, 48, 1.0);
  RenderScene scene;
  Cloud near_far;
  // y = 0.1 z: off the row boundary at v = cy = 23.5.
  for (double z : {0.1, 50.0}) {
    PointT p;
    p.x = 0;
    p.y = static_cast<float>(0.1 * z);
    p.z = static_cast<float>(z);
    near_far.push_back(p);
  }
  near_far.points[1].x = 10.0f;  // off to the right at 50 m
  scene.AddCloud(near_far);
  Renderer renderer;
  const RenderResult r = renderer.Render(scene, camera, Rigid3d::Identity());
  const auto uv_far = camera.Project({10.0, 5.0, 50.0});
  const auto px_far = PinholeCamera::PixelOf(*uv_far);
  EXPECT_NEAR(r.depth_m.at<float>(px_far.y(), px_far.x()), 50.0f, 1e-4);
  const auto px_near = PinholeCamera::PixelOf(*camera.Project({0, 0.01, 0.1}));
  EXPECT_NEAR(r.depth_m.at<float>(px_near.y(), px_near.x()), 0.1f, 1e-6);
}

// Points sampled every 2 cm with point_radius 1 cm close up into a surface
// at any distance: no holes inside the grid's image.
TEST(RendererTest, PointSizeFromDistanceClosesSurfaces) {
  const PinholeCamera camera = PinholeCamera::FromFov(320, 240, 1.2);
  for (float z : {1.0f, 4.0f, 15.0f}) {
    RenderScene scene;
    const float half = 0.4f * z;  // same image extent at every distance
    const int n = static_cast<int>(2 * half / 0.02f) + 1;
    scene.AddCloud(
        *test::MakeGridCloud({-half, -half, z}, {2 * half, 0, 0}, {0, 2 * half, 0}, n, n));
    Renderer renderer;
    const RenderResult r = renderer.Render(scene, camera, Rigid3d::Identity());
    // Inner box, a few pixels inside the grid's projected edges.
    const auto lo = PinholeCamera::PixelOf(*camera.Project({-half, -half, z}));
    const auto hi = PinholeCamera::PixelOf(*camera.Project({half, half, z}));
    const cv::Rect inner(lo.x() + 3, lo.y() + 3, hi.x() - lo.x() - 6, hi.y() - lo.y() - 6);
    const cv::Mat roi = r.ids(inner);
    EXPECT_EQ(cv::countNonZero(roi), inner.area()) << "holes at z=" << z;
  }
}

TEST(RendererTest, LightingDarkensObliqueSurfacesAndFlagsHighlight) {
  const PinholeCamera camera = PinholeCamera::FromFov(160, 120, 1.2);
  RenderScene scene;
  MeshStyle style;
  style.color = {200, 200, 200};
  const int sphere = scene.AddMesh(test::MakeSphere({0, 0, 3}, 1.0f, 32, 64, false), style);
  Renderer renderer;
  RenderResult r = renderer.Render(scene, camera, Rigid3d::Identity());
  const cv::Vec3b centre = r.rgb.at<cv::Vec3b>(60, 80);
  const auto px_rim = PinholeCamera::PixelOf(*camera.Project({0.97, 0, 3.2}));
  const cv::Vec3b rim = r.rgb.at<cv::Vec3b>(px_rim.y(), px_rim.x());
  EXPECT_GT(centre[1], 190);
  EXPECT_LT(rim[1], centre[1] - 60);
  // Flag every vertex: the flag colour replaces the surface colour (lit).
  const size_t n = 33 * 64;
  scene.SetVertexFlags(sphere, std::vector<uint8_t>(n, 1));
  r = renderer.Render(scene, camera, Rigid3d::Identity());
  const cv::Vec3b flagged = r.rgb.at<cv::Vec3b>(60, 80);
  EXPECT_GT(flagged[2], 240);  // R
  EXPECT_LT(flagged[1], 10);   // G
  EXPECT_GT(flagged[0], 240);  // B
  scene.SetVertexFlags(sphere, {});
  r = renderer.Render(scene, camera, Rigid3d::Identity());
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(60, 80), centre);
  EXPECT_THROW(scene.SetVertexFlags(sphere, std::vector<uint8_t>(3, 1)), InputError);
  scene.SetVisible(sphere, false);
  r = renderer.Render(scene, camera, Rigid3d::Identity());
  EXPECT_EQ(cv::countNonZero(r.ids), 0);
}

TEST(RendererTest, LinesAreDrawn) {
  const PinholeCamera camera = PinholeCamera::FromFov(160, 120, 1.2);
  RenderScene scene;
  LineSet lines;
  lines.segments.push_back({{-1, 0.1f, 2}, {1, 0.1f, 2}, {0, 255, 0}});
  scene.AddLines(lines);
  scene.AddLines(FrustumLines(camera, LookAt({0, 0, 0}, {1, 0, 0}), 0.5, {255, 255, 0}));
  scene.AddLines(AxesLines(Rigid3d::Identity(), 0.2));
  Renderer renderer;
  const RenderResult r = renderer.Render(scene, camera, Rigid3d::Identity());
  const auto px = PinholeCamera::PixelOf(*camera.Project({0.3, 0.1, 2}));
  EXPECT_EQ(r.rgb.at<cv::Vec3b>(px.y(), px.x()), cv::Vec3b(0, 255, 0));
  EXPECT_FLOAT_EQ(r.depth_m.at<float>(px.y(), px.x()), 2.0f);
}

TEST(RendererTest, OptionalOutputsAreSkipped) {
  const PinholeCamera camera = PinholeCamera::FromFov(64, 48, 1.2);
  RenderScene scene;
  scene.AddMesh(test::MakeSphere({0, 0, 3}, 1.0f, 8, 16));
  Renderer renderer;
  RenderOptions options;
  options.want_depth = options.want_ids = false;
  const RenderResult r = renderer.Render(scene, camera, Rigid3d::Identity(), options);
  EXPECT_FALSE(r.rgb.empty());
  EXPECT_TRUE(r.depth_m.empty());
  EXPECT_TRUE(r.ids.empty());
}

TEST(RendererTest, BadInputGetsClearErrors) {
  RenderScene scene;
  TriangleMesh empty;
  EXPECT_THROW(scene.AddMesh(empty), InputError);
  TriangleMesh nan_mesh = test::MakeQuad({0, 0, 1}, {1, 0, 0}, {0, 1, 0});
  nan_mesh.vertices[2].y() = std::nanf("");
  try {
    scene.AddMesh(nan_mesh);
    FAIL() << "NaN vertex accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
  TriangleMesh bad_index = test::MakeQuad({0, 0, 1}, {1, 0, 0}, {0, 1, 0});
  bad_index.triangles[1][2] = 4;
  EXPECT_THROW(scene.AddMesh(bad_index), InputError);
  TriangleMesh bad_colors = test::MakeQuad({0, 0, 1}, {1, 0, 0}, {0, 1, 0});
  bad_colors.vertex_colors.resize(2);
  EXPECT_THROW(scene.AddMesh(bad_colors), InputError);
  LineSet nan_lines;
  nan_lines.segments.push_back({{0, 0, 0}, {std::nanf(""), 0, 0}, {}});
  EXPECT_THROW(scene.AddLines(nan_lines), InputError);
  EXPECT_EQ(scene.num_objects(), 0);

  // NaN points in clouds are skipped and counted.
  Cloud cloud;
  cloud.resize(3);
  cloud.points[1].x = std::nanf("");
  scene.AddCloud(cloud);
  EXPECT_EQ(scene.dropped_points(), 1u);

  Renderer renderer;
  const Rigid3d id = Rigid3d::Identity();
  EXPECT_THROW(renderer.Render(scene, PinholeCamera::FromFov(0, 0, 1.0), id), InputError);
  EXPECT_THROW(
      renderer.Render(scene, PinholeCamera::FromK(64, 48, {0, 0, 32, 0, 100, 24, 0, 0, 1}), id),
      InputError);
  EXPECT_THROW(
      renderer.Render(scene, PinholeCamera::FromK(64, 48, {100, 0, NAN, 0, 100, 24, 0, 0, 1}), id),
      InputError);
  Rigid3d scaled = Rigid3d::Identity();
  scaled.linear() *= 2.0;
  EXPECT_THROW(renderer.Render(scene, PinholeCamera::FromFov(64, 48, 1.0), scaled), InputError);
  RenderOptions bad;
  bad.near_m = 0;
  EXPECT_THROW(renderer.Render(scene, PinholeCamera::FromFov(64, 48, 1.0), id, bad), InputError);
}

// Many renders in one process (the 10,000-render run is the benchmark
// BM_RenderLoopRss): RSS must not creep and no frame may be blank.
TEST(RendererTest, RepeatedRendersDoNotLeakOrGoBlank) {
  const PinholeCamera camera = PinholeCamera::FromFov(160, 120, 1.2);
  Renderer renderer;
  RenderScene scene;
  scene.AddMesh(test::MakeSphere({0, 0, 0.8f}, 0.5f, 16, 32));
  scene.AddCloud(*test::MakeGridCloud({-2, -2, 0}, {4, 0, 0}, {0, 4, 0}, 100, 100));
  RenderResult r;
  auto render_at = [&](int i) {
    const double a = 0.05 * i;
    const Rigid3d cam_from_world =
        LookAt({3 * std::cos(a), 3 * std::sin(a), 1.5}, {0, 0, 0.5}).inverse();
    renderer.Render(scene, camera, cam_from_world, RenderOptions(), &r);
    return cv::countNonZero(r.ids);
  };
  for (int i = 0; i < 20; ++i) render_at(i);  // warm-up: JIT, allocator pools
  const long before = RssKb();
  int blank = 0;
  for (int i = 0; i < 200; ++i)
    if (render_at(i) < 1000) ++blank;
  const long after = RssKb();
  EXPECT_EQ(blank, 0);
  EXPECT_LT(after - before, 4096) << "RSS grew from " << before << " kB to " << after << " kB";
  // Scenes and renderers created and destroyed in a loop release their GPU memory.
  const long before_churn = RssKb();
  for (int i = 0; i < 50; ++i) {
    RenderScene s;
    s.AddMesh(test::MakeSphere({0, 0, 3}, 1.0f, 16, 32));
    Renderer local;
    EXPECT_GT(cv::countNonZero(local.Render(s, camera, Rigid3d::Identity()).ids), 1000);
  }
  EXPECT_LT(RssKb() - before_churn, 8192);
}

}  // namespace
}  // namespace oanbv::render
