// The named initial-view rules (InitialViewRule): the hard rule's views
// show 1-3 keypoints and at most a quarter of the body, checked again
// independently from the camera pose.
#include <gtest/gtest.h>

#include <algorithm>
#include <string>

#include "datasets/simulator.h"

namespace oanbv {
namespace {

TEST(InitialViewRule, NamesRoundTripAndSetTheBounds) {
  for (InitialViewRule r : {InitialViewRule::kHard, InitialViewRule::kModerate}) {
    InitialViewRule back;
    ASSERT_TRUE(FromString(ToString(r), &back));
    EXPECT_EQ(back, r);
  }
  InitialViewRule r;
  EXPECT_FALSE(FromString("paper", &r));
  InitialViewOptions v;
  v.min_distance = 2.0;  // not the rule's business
  ApplyInitialViewRule(InitialViewRule::kHard, &v);
  EXPECT_EQ(v.min_distance, 2.0);
  // 1..3 of the 17 keypoints are in the band; 0 and 4 are not.
  EXPECT_LT(v.min_visible, 1.0 / 17);
  EXPECT_GT(v.min_visible, 0.0);
  EXPECT_GE(v.max_visible, 3.0 / 17);
  EXPECT_LT(v.max_visible, 4.0 / 17);
  EXPECT_DOUBLE_EQ(v.max_visible_surface, 0.25);
  std::string error;
  EXPECT_TRUE(v.IsValid(&error)) << error;
  ApplyInitialViewRule(InitialViewRule::kModerate, &v);
  const InitialViewOptions defaults;
  EXPECT_EQ(v.min_visible, defaults.min_visible);
  EXPECT_EQ(v.max_visible, defaults.max_visible);
  EXPECT_EQ(v.max_visible_surface, 1.0);
  v.max_visible_surface = 1.5;
  EXPECT_FALSE(v.IsValid(&error));
  EXPECT_NE(error.find("max_visible_surface"), std::string::npos) << error;
}

TEST(InitialViewRule, HardViewsHideMostOfTheBodyByTheScene) {
  int found = 0, total = 0;
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor})
    for (int env = 1; env < kNumSubEnvironments; env += 3) {
      const uint32_t seed = static_cast<uint32_t>(40 + env);
      SimulatorOptions o;
      o.scene.family = f;
      o.scene.env = env;
      o.scene.seed = seed;
      o.sensor.camera.width = 160;
      o.sensor.camera.height = 120;
      o.write_scene_meshes = false;
      ApplyInitialViewRule(InitialViewRule::kHard, &o.initial_view);
      const Simulator sim(o);
      if (!sim.human().ok) continue;
      const InitialView iv = sim.SampleInitialView(seed);
      ++total;
      SCOPED_TRACE(std::string(ToString(f)) + " env " + std::to_string(env) + ": " + iv.message);
      if (!iv.found) {
        EXPECT_NE(iv.message.find("25% of the body's surface"), std::string::npos);
        continue;
      }
      ++found;
      EXPECT_GE(iv.keypoints.n_visible, 1);
      EXPECT_LE(iv.keypoints.n_visible, 3);
      EXPECT_EQ(iv.keypoints.n_in_view, kNumCocoKeypoints);  // hidden by the scene, not framing
      EXPECT_GE(iv.visible_surface, 0.0);
      EXPECT_LE(iv.visible_surface, 0.25);
      EXPECT_NE(iv.message.find("of the body's surface"), std::string::npos);
      // The surface share again, from the pose alone.
      VisibilityOptions vo;
      vo.min_range = o.sensor.camera.min_range;
      vo.max_range = o.sensor.camera.max_range;
      const auto vis = sim.oracle().Vertices(sim.camera(), sim.WorldFromCamera(iv.pose), vo);
      const double share =
          static_cast<double>(std::count_if(vis.begin(), vis.end(), [](uint8_t v) { return v; })) /
          static_cast<double>(vis.size());
      EXPECT_NEAR(share, iv.visible_surface, 1e-12);
      // And the observation of that view agrees.
      const SimObservation ob = sim.Observe(iv.pose, 0, 7);
      EXPECT_NEAR(ob.visible_vertex_fraction, iv.visible_surface, 1e-12);
      // Observed from where it was sampled: the same keypoints, not in
      // collision (the robot stands on what it stood on when sampled).
      EXPECT_EQ(ob.keypoints.n_visible, iv.keypoints.n_visible);
      EXPECT_FALSE(ob.pose_in_collision);
      EXPECT_FALSE(sim.RobotPoseCollides(iv.pose));
    }
  EXPECT_GE(total, 8);
  EXPECT_GE(found, total * 3 / 4) << found << " of " << total << " scenes gave a hard initial view";
}

}  // namespace
}  // namespace oanbv
