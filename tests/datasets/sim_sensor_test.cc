// Robot, sensor models and the visibility oracle.
#include <gtest/gtest.h>

#include <cmath>

#include "core/body/body_template.h"
#include "core/planning/candidates.h"
#include "core/planning/traversability.h"
#include "datasets/sim_human.h"
#include "datasets/sim_oracle.h"
#include "datasets/sim_scene.h"
#include "datasets/sim_sensor.h"
#include "datasets/simulator.h"

namespace oanbv {
namespace {

// A flat floor (id 1) and optionally one wall box (id 2) of the given
// footprint, plus a tiny person stand-in far away (the oracle needs one).
struct TestWorld {
  SimScene scene;
  render::TriangleMesh person;
  std::array<Eigen::Vector3d, kNumCocoKeypoints> keypoints{};
};

TestWorld FloorAndWall(bool with_wall, const Eigen::Vector3d& wall_centre = {2.0, 0.0, 1.25},
                       const Eigen::Vector3d& wall_half = {0.1, 1.5, 1.25}) {
  TestWorld w;
  SceneOptions so;
  so.clutter_scale = 0;
  w.scene = GenerateScene(so);
  w.scene.objects.resize(1);  // the floor only
  w.scene.bounds = Eigen::AlignedBox2d(Eigen::Vector2d(-20, -20), Eigen::Vector2d(20, 20));
  render::TriangleMesh& floor = w.scene.objects[0].mesh;
  floor = render::TriangleMesh();
  floor.vertices = {{-20, -20, 0}, {20, -20, 0}, {20, 20, 0}, {-20, 20, 0}};
  floor.triangles = {{0, 1, 2}, {0, 2, 3}};
  if (with_wall) {
    SceneObject wall;
    wall.name = "wall_01";
    wall.kind = ObjectKind::kWall;
    wall.instance_id = 2;
    SolidBox b;
    b.world_from_box = Eigen::Translation3d(wall_centre) * Rigid3d::Identity();
    b.half = wall_half;
    wall.boxes.push_back(b);
    AppendBox(b, &wall.mesh);
    w.scene.objects.push_back(wall);
  }
  SolidBox tiny;
  tiny.world_from_box = Eigen::Translation3d(-15, -15, 0.05) * Rigid3d::Identity();
  tiny.half = {0.05, 0.05, 0.05};
  AppendBox(tiny, &w.person);
  w.keypoints.fill(Eigen::Vector3d(-15, -15, 0.05));
  return w;
}

// ------------------------------------------------------------------- robot --

TEST(SimRobot, CameraChainMatchesThePlannersEquationOne) {
  const Go2Options go2;
  const RobotPose pose{1.0, 2.0, 0.7, 0.3};
  const Rigid3d world_from_base = WorldFromBase(pose, 0.1, go2);
  const Rigid3d a = world_from_base * go2.BaseFromCamera();
  const Rigid3d b = CameraPoseFromBase(BasePose(1.0, 2.0, 0.4, 0.7), 0.3, go2.BaseFromCamera());
  EXPECT_LT((a.matrix() - b.matrix()).cwiseAbs().maxCoeff(), 1e-12);
  // Level: the optical axis is the base's +x; positive pitch looks down.
  const Rigid3d level = WorldFromBase({0, 0, 0, 0}, 0, go2) * go2.BaseFromCamera();
  EXPECT_LT((level.linear().col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-12);
  EXPECT_NEAR(level.translation().z(), 0.30 + 0.07, 1e-12);
  const Rigid3d down = WorldFromBase({0, 0, 0, 0.5}, 0, go2) * go2.BaseFromCamera();
  EXPECT_LT(down.linear().col(2).z(), -0.4);
  std::string error;
  EXPECT_TRUE(go2.ToRobotModel().IsValid(&error)) << error;
  EXPECT_EQ(go2.ToRobotParams().standing_height, 0.30);
}

// --------------------------------------------------------------- depth ----

TEST(SimDepth, NoiseFollowsIntelsRmsModelAndRangeIsGated) {
  DepthCameraOptions o;
  o.width = 200;
  o.height = 150;
  o.edge_hole_probability = 0;
  o.dropout_probability = 0;
  EXPECT_NEAR(o.DepthSigma(1.0), 0.08 / (383.0 * 0.05), 1e-12);    // 4.18 mm
  EXPECT_NEAR(o.DepthSigma(2.0) / o.DepthSigma(1.0), 4.0, 1e-12);  // grows with z^2
  for (double z : {1.0, 3.0}) {
    cv::Mat truth(o.height, o.width, CV_32FC1, cv::Scalar(z));
    const cv::Mat d = SimulateDepth(truth, o, 3);
    double sum = 0, sum2 = 0;
    int n = 0;
    for (int r = 0; r < d.rows; ++r)
      for (int c = 0; c < d.cols; ++c) {
        ASSERT_GT(d.at<uint16_t>(r, c), 0);
        const double e = d.at<uint16_t>(r, c) / 1000.0 - z;
        sum += e;
        sum2 += e * e;
        ++n;
      }
    const double sigma = std::sqrt(sum2 / n - (sum / n) * (sum / n));
    // mm quantisation adds 1/sqrt(12) mm in quadrature.
    const double expected = std::sqrt(std::pow(o.DepthSigma(z), 2) + 1e-6 / 12);
    EXPECT_NEAR(sigma, expected, 0.05 * expected) << "z = " << z;
    EXPECT_NEAR(sum / n, 0.0, 0.1 * expected);
  }
  cv::Mat near(o.height, o.width, CV_32FC1, cv::Scalar(0.2f)),
      far(o.height, o.width, CV_32FC1, cv::Scalar(7.0f));
  EXPECT_EQ(cv::countNonZero(SimulateDepth(near, o, 1)), 0);
  EXPECT_EQ(cv::countNonZero(SimulateDepth(far, o, 1)), 0);
}

TEST(SimDepth, HolesAtDepthEdges) {
  DepthCameraOptions o;
  o.width = 640;
  o.height = 40;
  o.dropout_probability = 0;
  cv::Mat truth(o.height, o.width, CV_32FC1, cv::Scalar(1.0f));
  truth.colRange(320, 640).setTo(3.0f);
  const cv::Mat d = SimulateDepth(truth, o, 5);
  int edge_missing = 0, edge_total = 0, far_missing = 0;
  for (int r = 0; r < d.rows; ++r)
    for (int c = 0; c < d.cols; ++c) {
      const bool missing = d.at<uint16_t>(r, c) == 0;
      if (std::abs(c - 319.5) < 2.0) {
        ++edge_total;
        edge_missing += missing;
      } else if (std::abs(c - 319.5) > 5) {
        far_missing += missing;
      }
    }
  EXPECT_GT(edge_missing, 0.5 * edge_total);  // edge_hole_probability = 0.7
  EXPECT_EQ(far_missing, 0);
}

// ------------------------------------------------------------------- lidar --

TEST(SimLidar, CellsTheLidarCannotSeeAreInvalidAndWallsAreUntraversable) {
  // Robot at the origin facing +x; a 2.5 m tall, 3 m wide wall at x = 2.
  const TestWorld w = FloorAndWall(true);
  const VisibilityOracle oracle(w.scene, w.person, w.keypoints);
  const Go2Options go2;
  LidarOptions lo;
  LidarStats stats;
  const Rigid3d world_from_base = WorldFromBase({0, 0, 0, 0}, 0, go2);
  const ElevationMap map = SimulateLidarElevation(oracle, world_from_base, go2, lo, 9, &stats);
  ASSERT_EQ(map.width, 128);
  ASSERT_EQ(map.height, 128);
  EXPECT_EQ(map.resolution, 0.06);
  ASSERT_TRUE(map.CellOf(Eigen::Vector2d(0, 0)));
  EXPECT_EQ(*map.CellOf(Eigen::Vector2d(0, 0)), Eigen::Vector2i(64, 64));
  EXPECT_GT(stats.hits, 10000u);

  const Eigen::Vector3d lidar = world_from_base * go2.lidar_in_base;
  int shadow = 0, shadow_invalid = 0, open = 0, open_valid = 0;
  for (int iy = 0; iy < map.height; ++iy)
    for (int ix = 0; ix < map.width; ++ix) {
      const Eigen::Vector2d p = map.CellCentre(ix, iy);
      // Behind the wall: every point of the cell's column up to 2.5 m hides
      // behind it seen from the LiDAR (its ground and anything on it).
      const bool behind = p.x() > 2.2 &&
                          std::abs(p.y()) < 1.5 * (p.x() - lidar.x()) / (2.0 - lidar.x()) - 0.1 &&
                          std::abs(p.y()) < 1.3;
      if (behind) {
        ++shadow;
        shadow_invalid += !map.Valid(ix, iy);
      }
      if (p.x() < 1.5 && p.head<2>().norm() < 1.5) {
        ++open;
        if (map.Valid(ix, iy)) {
          ++open_valid;
          EXPECT_NEAR(map.At(ix, iy), 0.0, 0.1);
        }
      }
    }
  ASSERT_GT(shadow, 200);
  EXPECT_EQ(shadow_invalid, shadow);  // never filled from ground truth
  EXPECT_GT(open_valid, 0.95 * open);

  // Cells under the wall are untraversable; the wall's face is seen high up.
  TraversabilityOptions to;
  const TraversabilityResult t = ComputeTraversability(map, Eigen::Vector2d(0, 0), to);
  int wall_cells = 0;
  for (int iy = 0; iy < map.height; ++iy) {
    double face = -1;
    for (int ix = 0; ix < map.width; ++ix) {
      const Eigen::Vector2d p = map.CellCentre(ix, iy);
      if (std::abs(p.y()) >= 1.4) continue;
      if (std::abs(p.x() - 2.0) < 0.1) {
        ++wall_cells;
        const CellState s = t.At(ix, iy);
        EXPECT_TRUE(s != CellState::kReachable && s != CellState::kDisconnected)
            << "wall cell " << ix << "," << iy << " is " << ToString(s);
      }
      if (std::abs(p.x() - 1.9) < 0.07 && map.Valid(ix, iy)) face = std::max(face, map.At(ix, iy));
    }
    if (std::abs(map.CellCentre(0, iy).y()) < 1.4) {
      EXPECT_GT(face, 1.0) << "row " << iy;
    }
  }
  EXPECT_GT(wall_cells, 40);
  EXPECT_TRUE(t.Reachable(64, 64));
}

// ------------------------------------------------------------------ oracle --

TEST(SimOracle, RayCasterFindsTheNearestTriangle) {
  RayCaster caster;
  render::TriangleMesh quad;
  quad.vertices = {{1, -1, -1}, {1, 1, -1}, {1, 1, 1}, {1, -1, 1}};
  quad.triangles = {{0, 1, 2}, {0, 2, 3}};
  caster.AddMesh(quad, 7);
  for (auto& v : quad.vertices) v.x() = 3;
  caster.AddMesh(quad, 8);
  caster.Build();
  EXPECT_EQ(caster.num_triangles(), 4u);
  const auto h = caster.FirstHit({0, 0.2, 0.1}, {1, 0, 0}, 10);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.distance, 1.0, 1e-12);
  EXPECT_EQ(h.instance_id, 7);
  EXPECT_FALSE(caster.FirstHit({0, 0, 0}, {1, 0, 0}, 0.5).hit);
  EXPECT_FALSE(caster.FirstHit({0, 0, 0}, {-1, 0, 0}, 10).hit);
  EXPECT_TRUE(caster.SegmentBlocked({0, 0, 0}, {2, 0, 0}));
  EXPECT_FALSE(caster.SegmentBlocked({0, 0, 0}, {0.9, 0, 0}));
}

TEST(SimOracle, KeypointsAndVerticesFromAnOpenAndABlockedView) {
  TestWorld w = FloorAndWall(false);
  const BodyModel& model = OpenBodyModel();
  w.scene.sites = {PersonSite{PlacementMode::kFloor, {0, 0}, 0.0, -1}};
  HumanPlacementOptions ho;
  ho.preset = "lying_supine";
  const PlacedHuman h = PlaceHuman(w.scene, model, ho, 3);
  ASSERT_TRUE(h.ok) << h.message;
  const VisibilityOracle oracle(w.scene, h.mesh, h.keypoints_in_world);
  const PinholeCamera camera = PinholeCamera::FromFov(320, 240, 1.2);
  const Eigen::Vector3d c = h.centroid_in_world;
  const Rigid3d top = LookAt(c + Eigen::Vector3d(0.3, 0.0, 3.0), c);
  const KeypointVisibility open = oracle.Keypoints(camera, top);
  EXPECT_EQ(open.n_in_view, 17);
  EXPECT_EQ(open.n_visible, 17);
  const std::vector<uint8_t> vis = oracle.Vertices(camera, top);
  size_t n = 0;
  for (auto f : vis) n += f;
  EXPECT_GT(n, vis.size() / 4);  // the front half, roughly
  EXPECT_LT(n, vis.size() * 3 / 4);
  // Behind the camera nothing is in view.
  const Rigid3d away = LookAt(c + Eigen::Vector3d(0.3, 0.0, 3.0), c + Eigen::Vector3d(0.6, 0, 6.0));
  EXPECT_EQ(oracle.Keypoints(camera, away).n_in_view, 0);

  // A slab between camera and person hides everything.
  SceneObject slab;
  slab.instance_id = 9;
  SolidBox b;
  b.world_from_box = Eigen::Translation3d(c + Eigen::Vector3d(0.15, 0, 1.5)) * Rigid3d::Identity();
  b.half = {1.5, 1.5, 0.02};
  AppendBox(b, &slab.mesh);
  w.scene.objects.push_back(slab);
  const VisibilityOracle blocked(w.scene, h.mesh, h.keypoints_in_world);
  EXPECT_EQ(blocked.Keypoints(camera, top).n_visible, 0);
  const auto bv = blocked.Vertices(camera, top);
  EXPECT_EQ(std::count(bv.begin(), bv.end(), 1), 0);
}

TEST(SimOracle, NormalizedTargetArea) {
  cv::Mat ids(10, 20, CV_16UC1, cv::Scalar(1));
  ids(cv::Rect(0, 0, 5, 4)).setTo(kSimPersonInstanceId);
  EXPECT_DOUBLE_EQ(NormalizedTargetArea(ids, kSimPersonInstanceId), 20.0 / 200.0);
  EXPECT_EQ(NormalizedTargetArea(cv::Mat(), kSimPersonInstanceId), 0.0);
}

// The oracle (ray casting) agrees with the rendered instance mask (GL
// rasterisation) on the vertices it calls visible. Measured over initial
// views of both families at 320 x 240: exact pixel ~90 % (silhouette
// vertices land on pixels whose centre the rasteriser leaves to the
// background), within one pixel >= 98 %.
TEST(SimOracle, AgreesWithTheRenderedInstanceMask) {
  int visible = 0, agree = 0, agree3 = 0, hidden = 0, hidden_agree = 0;
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor})
    for (uint32_t seed : {2u, 5u}) {
      SimulatorOptions o;
      o.scene.family = f;
      o.scene.env = static_cast<int>(seed);
      o.scene.seed = seed;
      o.sensor.camera.width = 320;
      o.sensor.camera.height = 240;
      o.write_scene_meshes = false;
      const Simulator sim(o);
      const InitialView iv = sim.SampleInitialView(seed);
      ASSERT_TRUE(iv.found) << iv.message;
      const SimObservation ob = sim.Observe(iv.pose, 0, 1);
      visible += ob.agreement.n_visible;
      agree += ob.agreement.n_visible_agree;
      agree3 += ob.agreement.n_visible_agree_3x3;
      hidden += ob.agreement.n_hidden_in_view;
      hidden_agree += ob.agreement.n_hidden_agree;
    }
  ASSERT_GT(visible, 1000);
  const double exact = agree / double(visible), within1 = agree3 / double(visible);
  const double hidden_rate = hidden_agree / double(std::max(hidden, 1));
  std::cout << "oracle vs instance mask: " << visible << " visible vertices, exact pixel "
            << 100 * exact << " %, within 1 px " << 100 * within1 << " %; " << hidden
            << " scene-occluded in-view vertices, " << 100 * hidden_rate
            << " % not on person pixels\n";
  EXPECT_GE(within1, 0.95);
  EXPECT_GE(exact, 0.80);
  EXPECT_GE(hidden_rate, 0.95);
}

}  // namespace
}  // namespace oanbv
