// The simulator end to end: initial views, the capture
// writer, determinism, re-observation and the CLI.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/body/body_model.h"
#include "core/geometry/error.h"
#include "core/planning/traversability.h"
#include "datasets/capture.h"
#include "datasets/mesh_io.h"
#include "datasets/simulator.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

SimulatorOptions Small(SceneFamily family, int env, uint32_t seed) {
  SimulatorOptions o;
  o.scene.family = family;
  o.scene.env = env;
  o.scene.seed = seed;
  o.sensor.camera.width = 160;
  o.sensor.camera.height = 120;
  return o;
}

std::map<std::string, std::string> ReadTree(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file())
      files[fs::relative(e.path(), dir).string()] = test::ReadText(e.path().string());
  return files;
}

TEST(SimOptions, DefaultsAreValidAndBadValuesAreNamed) {
  SimulatorOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.initial_view.min_visible = 0.7;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("initial_view"), std::string::npos) << error;
  o = SimulatorOptions();
  o.estimator.parts_precision = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("estimator"), std::string::npos) << error;
  o = SimulatorOptions();
  o.sensor.camera.max_range = 0.1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("sensor"), std::string::npos) << error;
  EXPECT_THROW(Simulator{o}, InputError);
}

TEST(SimCapture, SameSeedGivesAByteIdenticalCapture) {
  const std::string root = test::TempDir("sim_same_seed");
  const SimulatorOptions o = Small(SceneFamily::kIndoor, 3, 7);
  const SimulateResult a = SimulateCapture(o);
  const SimulateResult b = SimulateCapture(o);
  ASSERT_TRUE(a.ok) << a.message;
  WriteCapture(a.observation.capture, root + "/a");
  WriteCapture(b.observation.capture, root + "/b");
  const auto fa = ReadTree(root + "/a"), fb = ReadTree(root + "/b");
  ASSERT_EQ(fa.size(), fb.size());
  for (const auto& [name, bytes] : fa) {
    ASSERT_TRUE(fb.count(name)) << name;
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs";
  }
  EXPECT_EQ(fa.size(), 13u);  // manifest + 6 capture files + provenance + 5 truth files
  // Another seed, another capture.
  const SimulateResult c = SimulateCapture(Small(SceneFamily::kIndoor, 3, 8));
  ASSERT_TRUE(c.ok) << c.message;
  WriteCapture(c.observation.capture, root + "/c");
  EXPECT_NE(test::ReadText(root + "/a/rgb.png"), test::ReadText(root + "/c/rgb.png"));
}

// Every sampled initial view is partially occluded within the requested
// band, with all keypoints framed (so hidden means occluded), standing on a
// traversable cell, within sensor range.
TEST(SimCapture, EveryInitialViewIsPartiallyOccludedWithinTheBand) {
  int found = 0, total = 0;
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor})
    for (int env = 0; env < kNumSubEnvironments; env += 2) {
      const uint32_t seed = static_cast<uint32_t>(env * 3 + 1);
      SimulatorOptions o = Small(f, env, seed);
      if (env % 4 == 0) {  // also a narrower, custom band
        o.initial_view.min_visible = 0.3;
        o.initial_view.max_visible = 0.5;
      }
      const Simulator sim(o);
      const InitialView iv = sim.SampleInitialView(seed);
      ++total;
      SCOPED_TRACE(std::string(ToString(f)) + " " + SubEnvironmentNames(f)[env] + ": " +
                   iv.message);
      if (!iv.found) continue;
      ++found;
      const double share = iv.keypoints.fraction();
      EXPECT_GE(share, o.initial_view.min_visible);
      EXPECT_LE(share, o.initial_view.max_visible);
      EXPECT_EQ(iv.keypoints.n_in_view, kNumCocoKeypoints);
      EXPECT_LT(iv.keypoints.n_visible, kNumCocoKeypoints);
      EXPECT_GE(iv.distance, o.initial_view.min_distance - 0.35);
      EXPECT_LE(iv.distance, o.initial_view.max_distance + 0.35);
      // Re-checked independently from the camera pose.
      VisibilityOptions vo;
      const KeypointVisibility again =
          sim.oracle().Keypoints(sim.camera(), sim.WorldFromCamera(iv.pose), vo);
      EXPECT_EQ(again.n_visible, iv.keypoints.n_visible);
      // The robot stands on a traversable cell of the ground-truth map.
      const ElevationMap& gt = sim.GroundTruthMap();
      TraversabilityOptions to;
      const TraversabilityResult t =
          ComputeTraversability(gt, Eigen::Vector2d(iv.pose.x, iv.pose.y), to);
      const auto cell = gt.CellOf(Eigen::Vector2d(iv.pose.x, iv.pose.y));
      ASSERT_TRUE(cell);
      const CellState s = t.At(cell->x(), cell->y());
      EXPECT_TRUE(s == CellState::kReachable || s == CellState::kDisconnected) << ToString(s);
    }
  EXPECT_GE(found, total - 1) << found << "/" << total << " scenes gave an initial view";
}

TEST(SimCapture, WrittenCaptureValidatesAndCarriesTheSimulatedOutputs) {
  const std::string dir = test::TempDir("sim_valid") + "/cap";
  const SimulateResult r = SimulateCapture(Small(SceneFamily::kOutdoor, 4, 21));
  ASSERT_TRUE(r.ok) << r.message;
  WriteCapture(r.observation.capture, dir);
  const ValidationReport v = ValidateCapture(dir);
  ASSERT_TRUE(v.ok) << v.error;
  const Capture c = ReadCapture(dir);
  EXPECT_EQ(c.source, "sim");
  EXPECT_EQ(c.camera.width, 160);
  EXPECT_NEAR(c.camera.fx, 615.0 / 4, 1e-9);
  ASSERT_TRUE(c.has_depth());
  ASSERT_TRUE(c.has_cloud());
  EXPECT_GT(c.cloud->size(), 1000u);
  ASSERT_FALSE(c.mask.empty());
  ASSERT_TRUE(c.elevation);
  EXPECT_EQ(c.elevation->width, 128);
  EXPECT_LT(c.elevation->CountValid(), c.elevation->data.size());  // unseen cells are null
  ASSERT_TRUE(c.human);
  EXPECT_EQ(c.human->provider, kSimHumanProvider);
  EXPECT_EQ(c.human->frame, HumanEstimate::Frame::kCamera);
  ASSERT_TRUE(c.human->smpl);
  ASSERT_TRUE(c.human->bbox);
  ASSERT_TRUE(c.human->score);
  EXPECT_FALSE(c.human->parts.empty());
  ASSERT_TRUE(c.truth);
  for (const char* f : {"truth/scene.json", "truth/person.ply", "truth/instance_mask.png",
                        "truth/keypoints.json", "truth/scene.glb", "provenance.json"})
    EXPECT_TRUE(fs::exists(fs::path(dir) / f)) << f;
  const json prov = json::parse(test::ReadText(dir + "/provenance.json"));
  EXPECT_EQ(prov["mask"]["provider"], kSimMaskProvider);
  {
    // truth/person.ply reads back as the simulated person: the body model's
    // vertex count, its size, and around the ground-truth keypoints (a
    // misdeclared binary layout reads colours as coordinates).
    const std::string ply = test::ReadText(dir + "/truth/person.ply");
    const MeshData truth = LoadMesh(dir + "/truth/person.ply");
    const size_t header = ply.find("end_header\n") + 11;
    EXPECT_EQ(ply.size(), header + truth.vertices.rows() * 16 + truth.faces.rows() * 13);
    EXPECT_EQ(truth.vertices.rows(), 7514);  // the open body model
    const Eigen::Vector3d lo = truth.vertices.colwise().minCoeff().cast<double>().transpose();
    const Eigen::Vector3d hi = truth.vertices.colwise().maxCoeff().cast<double>().transpose();
    EXPECT_LT((hi - lo).norm(), 2.5);
    EXPECT_GT((hi - lo).norm(), 0.8);
    const json kp = json::parse(test::ReadText(dir + "/truth/keypoints.json"));
    for (const auto& w : kp["world"]) {
      const Eigen::Vector3d p(w[0].get<double>(), w[1].get<double>(), w[2].get<double>());
      EXPECT_TRUE(((p - lo).array() > -0.05).all() && ((hi - p).array() > -0.05).all())
          << p.transpose();
    }
    ASSERT_EQ(truth.colors.rows(), truth.vertices.rows());
    EXPECT_GE(truth.colors.minCoeff(), 0.0f);
    EXPECT_LE(truth.colors.maxCoeff(), 1.0f);
  }
  const json desc = json::parse(test::ReadText(dir + "/truth/scene.json"));
  EXPECT_EQ(desc["scene"]["family"], "outdoor");
  EXPECT_EQ(desc["scene"]["env"], 4);
  EXPECT_EQ(desc["scene"]["seed"], 21);
  EXPECT_EQ(desc["human"]["pose"].size(), 24u);
  EXPECT_DOUBLE_EQ(desc["initial_view"]["keypoint_visibility"].get<double>(),
                   r.initial_view.keypoints.fraction());
  // The mask is the person's instance mask up to boundary noise.
  const cv::Mat ids = cv::imread(dir + "/truth/instance_mask.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(ids.type(), CV_16UC1);
  const cv::Mat gt = ids == kSimPersonInstanceId;
  cv::Mat both;
  cv::bitwise_and(gt, c.mask, both);
  EXPECT_GT(cv::countNonZero(both), 0.6 * cv::countNonZero(gt));
}

// Without noise the camera-frame SMPL parameters reproduce the ground-truth
// mesh in camera coordinates (global_orient includes the camera rotation).
TEST(SimCapture, NoiselessEstimateIsTheGroundTruthInTheCameraFrame) {
  SimulatorOptions o = Small(SceneFamily::kIndoor, 5, 4);
  o.estimator.global_orient_sigma = o.estimator.body_pose_sigma = o.estimator.betas_sigma = 0;
  o.estimator.global_orient_depth_sigma = o.estimator.occluded_pose_sigma = 0;
  o.estimator.size_sigma_rel = 0;
  o.estimator.depth_error_rel = o.estimator.lateral_sigma = 0;
  o.write_scene_meshes = false;
  o.sensor.lidar.cells = 8;  // speed
  const Simulator sim(o);
  const InitialView iv = sim.SampleInitialView(4);
  ASSERT_TRUE(iv.found) << iv.message;
  const SimObservation ob = sim.Observe(iv.pose, 0, 3);
  ASSERT_TRUE(ob.capture.human && ob.capture.human->smpl);
  const PosedBody est = PoseBody(sim.body_model(), BodyParamsFromSmpl(*ob.capture.human->smpl));
  const Rigid3d cam_from_world = ob.capture.world_from_camera().inverse();
  double worst = 0;
  for (int i = 0; i < est.vertices.rows(); ++i)
    worst = std::max(worst, (est.vertices.row(i).transpose() -
                             cam_from_world * sim.human().mesh.vertices[i].cast<double>())
                                .norm());
  EXPECT_LT(worst, 1e-4);

  // With the default noise the depth is off by ~13 % (1 sigma), the image
  // position of the pelvis much less.
  SimulatorOptions noisy = o;
  noisy.estimator = EstimatorNoiseOptions();
  const Simulator sim2(noisy);
  double rel_sum = 0;
  int n = 0;
  for (uint32_t s = 0; s < 20; ++s) {
    const SimObservation o2 = sim2.Observe(iv.pose, 0, s);
    const SmplParams& smpl = *o2.capture.human->smpl;
    const Eigen::Vector3d t(smpl.transl[0], smpl.transl[1], smpl.transl[2]);
    const Eigen::Vector3d t0(ob.capture.human->smpl->transl[0], ob.capture.human->smpl->transl[1],
                             ob.capture.human->smpl->transl[2]);
    rel_sum += std::pow((t.z() - t0.z()) / t0.z(), 2);
    ++n;
  }
  const double rms = std::sqrt(rel_sum / n);
  EXPECT_GT(rms, 0.07);
  EXPECT_LT(rms, 0.3);
}

// Reported parts have ~71 % precision against the ground-truth visible parts.
TEST(SimCapture, PartLabelsHaveTheStatedPrecision) {
  SimulatorOptions o = Small(SceneFamily::kIndoor, 0, 2);
  o.write_scene_meshes = false;
  o.sensor.lidar.cells = 8;  // the map is not under test here (speed)
  int tp = 0, reported = 0;
  for (uint32_t seed : {2u, 3u}) {
    o.scene.seed = seed;
    const Simulator sim(o);
    const InitialView iv = sim.SampleInitialView(seed);
    ASSERT_TRUE(iv.found) << iv.message;
    for (uint32_t v = 0; v < 30; ++v) {
      const SimObservation ob = sim.Observe(iv.pose, 0, v);
      for (const auto& p : ob.reported_parts) {
        ++reported;
        tp += std::count(ob.visible_parts.begin(), ob.visible_parts.end(), p) > 0;
      }
    }
  }
  ASSERT_GT(reported, 100);
  const double precision = tp / double(reported);
  EXPECT_NEAR(precision, 0.71, 0.07) << tp << "/" << reported;
}

// Elevation cells under the room's walls are untraversable in a capture.
TEST(SimCapture, ElevationCellsUnderWallsAreUntraversable) {
  const SimulatorOptions o = Small(SceneFamily::kIndoor, 2, 3);  // corridor: walls close by
  const Simulator sim(o);
  const InitialView iv = sim.SampleInitialView(3);
  ASSERT_TRUE(iv.found) << iv.message;
  const SimObservation ob = sim.Observe(iv.pose, 0, 1);
  const ElevationMap& map = *ob.capture.elevation;
  TraversabilityOptions to;
  const TraversabilityResult t =
      ComputeTraversability(map, Eigen::Vector2d(iv.pose.x, iv.pose.y), to);
  int under_wall = 0;
  for (const auto& o : sim.scene().objects) {
    if (o.kind != ObjectKind::kWall) continue;
    for (int iy = 0; iy < map.height; ++iy)
      for (int ix = 0; ix < map.width; ++ix) {
        const Eigen::Vector2d p = map.CellCentre(ix, iy);
        for (const auto& b : o.boxes) {
          const Eigen::Vector3d q = b.world_from_box.inverse() * Eigen::Vector3d(p.x(), p.y(), 0.5);
          if (std::abs(q.x()) < b.half.x() && std::abs(q.y()) < b.half.y() &&
              std::abs(q.z()) < b.half.z()) {
            ++under_wall;
            const CellState s = t.At(ix, iy);
            EXPECT_TRUE(s != CellState::kReachable && s != CellState::kDisconnected)
                << o.name << " cell " << ix << "," << iy << " " << ToString(s);
          }
        }
      }
  }
  EXPECT_GT(under_wall, 20);
  EXPECT_GT(t.n_reachable, 100u);
}

TEST(SimCapture, ReobservationRendersTheSameSceneFromANewPose) {
  const std::string root = test::TempDir("sim_reobserve");
  const SimulateResult r = SimulateCapture(Small(SceneFamily::kIndoor, 1, 5));
  ASSERT_TRUE(r.ok) << r.message;
  WriteCapture(r.observation.capture, root + "/v0");
  // Same pose, same view index: the same sensor data.
  ReobserveOptions same;
  same.pose = r.observation.pose;
  same.view_index = 0;
  const SimObservation again = Reobserve(root + "/v0", same);
  WriteCapture(again.capture, root + "/v0again");
  for (const char* f : {"rgb.png", "depth.png", "mask.png", "human.json", "elevation.json",
                        "truth/person.ply", "truth/instance_mask.png"})
    EXPECT_EQ(test::ReadText(root + "/v0/" + f), test::ReadText(root + "/v0again/" + f)) << f;
  // A step towards the person: a new view of the same person.
  ReobserveOptions step;
  const Eigen::Vector2d to =
      (Simulator::FromSceneDescription(json::parse(test::ReadText(root + "/v0/truth/scene.json")),
                                       "scene.json")
           ->human()
           .centroid_in_world.head<2>() -
       Eigen::Vector2d(r.observation.pose.x, r.observation.pose.y));
  const Eigen::Vector2d xy = Eigen::Vector2d(r.observation.pose.x, r.observation.pose.y) + 0.3 * to;
  step.pose = {xy.x(), xy.y(), std::atan2(to.y(), to.x()), 0.2};
  const SimObservation moved = Reobserve(root + "/v0", step);
  WriteCapture(moved.capture, root + "/v1");
  ASSERT_TRUE(ValidateCapture(root + "/v1").ok);
  EXPECT_EQ(moved.view_index, 1);
  EXPECT_DOUBLE_EQ(moved.capture.stamp, kSimStampOrigin + 1);
  EXPECT_EQ(test::ReadText(root + "/v0/truth/person.ply"),
            test::ReadText(root + "/v1/truth/person.ply"));
  EXPECT_NE(test::ReadText(root + "/v0/rgb.png"), test::ReadText(root + "/v1/rgb.png"));
  EXPECT_NEAR(moved.capture.world_from_base.translation().x(), xy.x(), 1e-12);
  // Chained: re-observing the re-observation gives view 2.
  EXPECT_EQ(Reobserve(root + "/v1", step).view_index, 2);
  // Bad input is named.
  ReobserveOptions bad = step;
  bad.pose.pitch = 1.2;
  EXPECT_THROW(Reobserve(root + "/v0", bad), InputError);
  EXPECT_THROW(Reobserve(root + "/missing", step), InputError);
}

}  // namespace
}  // namespace oanbv
