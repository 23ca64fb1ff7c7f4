// The simulated mesh estimator's error model (datasets/simulator.h, "Simulated
// estimator outputs" a-c): each error term alone, against the noiseless
// camera-frame ground truth of the same view.
#include <gtest/gtest.h>

#include <cmath>

#include "core/body/body_model.h"
#include "core/body/body_parts.h"
#include "datasets/simulator.h"

namespace oanbv {
namespace {

SimulatorOptions Quiet() {
  SimulatorOptions o;
  o.scene.family = SceneFamily::kIndoor;
  o.scene.env = 5;
  o.scene.seed = 4;
  o.sensor.camera.width = 160;
  o.sensor.camera.height = 120;
  o.sensor.lidar.cells = 8;  // speed
  o.write_scene_meshes = false;
  EstimatorNoiseOptions& e = o.estimator;
  e.global_orient_sigma = e.global_orient_depth_sigma = 0;
  e.body_pose_sigma = e.occluded_pose_sigma = e.betas_sigma = 0;
  e.size_sigma_rel = e.depth_error_rel = e.lateral_sigma = 0;
  return o;
}

struct Estimate {
  BodyParams params;
  VertexMatrix vertices_in_cam;
  std::vector<std::string> visible_parts;
};

Estimate Observe(const Simulator& sim, const RobotPose& pose, uint32_t view_seed) {
  const SimObservation ob = sim.Observe(pose, 0, view_seed);
  EXPECT_TRUE(ob.capture.human && ob.capture.human->smpl);
  Estimate e;
  e.params = BodyParamsFromSmpl(*ob.capture.human->smpl);
  e.vertices_in_cam = PoseBody(sim.body_model(), e.params).vertices;
  e.visible_parts = ob.visible_parts;
  return e;
}

class SimEstimator : public ::testing::Test {
 protected:
  void SetUp() override {
    truth_sim_ = std::make_unique<Simulator>(Quiet());
    view_ = truth_sim_->SampleInitialView(4);
    ASSERT_TRUE(view_.found) << view_.message;
    truth_ = Observe(*truth_sim_, view_.pose, 3);
  }
  std::unique_ptr<Simulator> truth_sim_;
  InitialView view_;
  Estimate truth_;
};

// c. With only the size error and depth_follows_size, the estimate is the
// truth scaled about the camera centre: a different size at a different
// distance with the same image.
TEST_F(SimEstimator, SizeErrorMovesTheDepthAndKeepsTheImage) {
  SimulatorOptions o = Quiet();
  o.estimator.size_sigma_rel = 0.1;
  const Simulator sim(o);
  double sum_k = 0, sum_k2 = 0;
  const int n = 10;
  for (uint32_t s = 0; s < n; ++s) {
    const Estimate e = Observe(sim, view_.pose, s);
    const VertexMatrix& t = truth_.vertices_in_cam;
    const double k = (e.vertices_in_cam.array() * t.array()).sum() / t.squaredNorm();
    double worst = 0;
    for (Eigen::Index i = 0; i < t.rows(); ++i)
      worst = std::max(worst, (e.vertices_in_cam.row(i) - k * t.row(i)).norm() / t.row(i).norm());
    EXPECT_LT(worst, 0.01) << "seed " << s << ", k " << k;
    sum_k += k;
    sum_k2 += k * k;
  }
  const double mean = sum_k / n, sd = std::sqrt(sum_k2 / n - mean * mean);
  EXPECT_NEAR(mean, 1.0, 0.08);
  EXPECT_GT(sd, 0.04);  // the size (and with it the depth) does vary
  EXPECT_LT(sd, 0.2);
}

// a. Joints of parts the camera does not see err more than visible ones.
// The noise of joint j is sigma_j * z with the same standard normal z for
// the same view seed, so the error ratio between sigma_j = 0.02 + 0.38 o_j
// and a flat 0.4 is exactly (0.02 + 0.38 o_j) / 0.4: near 1 for a part the
// camera does not see (o_j ~ 1), small for a well-seen part.
TEST_F(SimEstimator, OccludedJointsErrMoreThanVisibleOnes) {
  SimulatorOptions graded = Quiet(), flat = Quiet();
  graded.estimator.body_pose_sigma = 0.02;
  graded.estimator.occluded_pose_sigma = 0.4;
  flat.estimator.body_pose_sigma = flat.estimator.occluded_pose_sigma = 0.4;
  const Simulator sim_graded(graded), sim_flat(flat);
  double vis_sum = 0, occ_sum = 0, vis_min = 1;
  int vis_n = 0, occ_n = 0;
  for (uint32_t s = 0; s < 3; ++s) {
    const Estimate g = Observe(sim_graded, view_.pose, s), f = Observe(sim_flat, view_.pose, s);
    for (int j = 1; j < kNumBodyJoints; ++j) {
      const double ratio = (g.params.pose[j] - truth_.params.pose[j]).norm() /
                           (f.params.pose[j] - truth_.params.pose[j]).norm();
      EXPECT_GE(ratio, 0.05 - 1e-9) << "joint " << j;
      EXPECT_LE(ratio, 1 + 1e-9) << "joint " << j;
      const bool visible = std::find(g.visible_parts.begin(), g.visible_parts.end(),
                                     BodyPartNames()[j]) != g.visible_parts.end();
      if (visible) {
        vis_sum += ratio;
        vis_min = std::min(vis_min, ratio);
        ++vis_n;
      } else {
        occ_sum += ratio;
        ++occ_n;
      }
    }
  }
  ASSERT_GT(vis_n, 0);
  ASSERT_GT(occ_n, 0);
  EXPECT_GT(occ_sum / occ_n, 0.8);  // fewer than 15 of the part's vertices seen
  EXPECT_LT(vis_sum / vis_n, occ_sum / occ_n);
  EXPECT_LT(vis_min, 0.5);  // some part is well seen
}

// b. The root's rotation error has its axis across the pelvis' viewing ray
// (global_orient_depth_sigma) or along it (global_orient_sigma).
TEST_F(SimEstimator, RootRotationErrorIsSplitAboutTheViewingRay) {
  const Eigen::Vector3d pelvis_in_cam =
      truth_.params.transl + PoseBody(truth_sim_->body_model(), truth_.params).rest_joints[0];
  const Eigen::Vector3d ray = pelvis_in_cam.normalized();
  const Eigen::Matrix3d r_true = AxisAngleToRotation(truth_.params.pose[0]);
  for (bool across : {true, false}) {
    SimulatorOptions o = Quiet();
    (across ? o.estimator.global_orient_depth_sigma : o.estimator.global_orient_sigma) = 0.2;
    const Simulator sim(o);
    for (uint32_t s = 0; s < 5; ++s) {
      const Estimate e = Observe(sim, view_.pose, s);
      const Eigen::AngleAxisd err(AxisAngleToRotation(e.params.pose[0]) * r_true.transpose());
      ASSERT_GT(err.angle(), 1e-4);
      const double along = std::abs(err.axis().dot(ray));
      if (across) {
        EXPECT_LT(along, 1e-6) << "seed " << s;
      } else {
        EXPECT_GT(along, 1 - 1e-6) << "seed " << s;
      }
      // The pelvis stays where it was: rotation about the root joint.
      EXPECT_LT((e.params.transl - truth_.params.transl).norm(), 1e-9);
    }
  }
}

}  // namespace
}  // namespace oanbv
