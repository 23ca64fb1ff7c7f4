#include "core/planning/body_visibility.h"

#include <gtest/gtest.h>

#include <random>

#include "core/body/body_parts.h"
#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

PinholeCamera Camera() {
  return PinholeCamera::FromK(640, 480, {615, 0, 319.5, 0, 615, 239.5, 0, 0, 1});
}

Candidate FromPose(int id, const Rigid3d& world_from_camera) {
  Candidate c;
  c.id = id;
  c.position_index = id;
  c.generator = GeneratorKind::kShell;
  c.world_from_camera = world_from_camera;
  c.position_eye_in_world = world_from_camera.translation();
  return c;
}

// A standing person of six ellipsoids at x = 3, facing -x (towards a camera
// at the origin), each labelled with one part of its region, and the 17
// COCO keypoints where a body has them. Legs and arms are apart enough that
// a box can hide one of them alone.
TargetState Person() {
  TargetState s;
  auto add = [&](const Eigen::Vector3d& centre, const Eigen::Vector3d& radii, const char* part) {
    for (const auto& v : test::EllipsoidMesh(centre, radii, 800)) {
      s.mesh_vertices_in_world.push_back(v);
      s.part_of_mesh_vertex.push_back(BodyPartIndex(part));
    }
  };
  add({3, 0, 1.70}, {0.10, 0.09, 0.10}, "head");
  add({3, 0, 1.20}, {0.12, 0.16, 0.30}, "spine1");
  add({3, 0.30, 1.20}, {0.05, 0.05, 0.25}, "leftArm");
  add({3, -0.30, 1.20}, {0.05, 0.05, 0.25}, "rightArm");
  add({3, 0.15, 0.45}, {0.07, 0.07, 0.42}, "leftUpLeg");
  add({3, -0.15, 0.45}, {0.07, 0.07, 0.42}, "rightUpLeg");
  const std::vector<Eigen::Vector3f> kp = {
      {2.90f, 0.00f, 1.70f},                           // nose
      {2.92f, 0.04f, 1.73f}, {2.92f, -0.04f, 1.73f},   // eyes
      {3.00f, 0.09f, 1.70f}, {3.00f, -0.09f, 1.70f},   // ears
      {3.00f, 0.22f, 1.45f}, {3.00f, -0.22f, 1.45f},   // shoulders
      {3.00f, 0.30f, 1.20f}, {3.00f, -0.30f, 1.20f},   // elbows
      {3.00f, 0.30f, 1.00f}, {3.00f, -0.30f, 1.00f},   // wrists
      {3.00f, 0.15f, 0.80f}, {3.00f, -0.15f, 0.80f},   // hips
      {3.00f, 0.15f, 0.45f}, {3.00f, -0.15f, 0.45f},   // knees
      {3.00f, 0.15f, 0.10f}, {3.00f, -0.15f, 0.10f}};  // ankles
  s.keypoints_in_world = kp;
  s.target_centroid_in_world = Eigen::Vector3d(3, 0, 0.95);
  return s;
}

const Candidate& Front() {
  static const Candidate c =
      FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), Eigen::Vector3d(3, 0, 0.95)));
  return c;
}

double Share(const BodyVisibility& b, BodyRegion r) { return b.region_share[static_cast<int>(r)]; }

constexpr std::array<BodyRegion, kNumBodyRegions> kRegions = {
    BodyRegion::kHead,     BodyRegion::kTorso,   BodyRegion::kLeftArm,
    BodyRegion::kRightArm, BodyRegion::kLeftLeg, BodyRegion::kRightLeg};

TEST(BodyVisibility, InPlainViewEveryRegionKeypointAndTheFaceAreVisible) {
  const BodyVisibility b = BodyVisibilityPredictor(Person(), Camera(), {}).Predict(Front());
  for (const BodyRegion r : kRegions) EXPECT_EQ(Share(b, r), 1.0) << ToString(r);
  EXPECT_EQ(b.num_keypoints(), 17);
  EXPECT_EQ(b.r_vis(), 1.0);
  EXPECT_TRUE(b.face);
}

TEST(BodyVisibility, AnOccluderInFrontOfTheHeadHidesTheHeadAndTheFaceOnly) {
  TargetState s = Person();
  std::mt19937 rng(5);
  // Between the camera (z = 1.0) and the head: the lines of sight to the
  // head cross x = 2.7 above z = 1.53, those to the shoulders below 1.47.
  test::AddBoxPoints({2.70, -0.2, 1.51}, {2.75, 0.2, 1.95}, 30000, &rng,
                     &s.background_points_in_world);
  const BodyVisibility b = BodyVisibilityPredictor(s, Camera(), {}).Predict(Front());
  EXPECT_LT(Share(b, BodyRegion::kHead), 0.05);
  for (const BodyRegion r : kRegions) {
    if (r != BodyRegion::kHead) {
      EXPECT_GT(Share(b, r), 0.95) << ToString(r);
    }
  }
  EXPECT_FALSE(b.face);
  EXPECT_EQ(b.num_keypoints(), 12);  // all but nose, eyes and ears
  EXPECT_EQ(b.keypoints & 0x1fu, 0u);
}

TEST(BodyVisibility, AnOccluderInFrontOfOneLegHidesThatLegOnly) {
  TargetState s = Person();
  std::mt19937 rng(6);
  test::AddBoxPoints({2.70, 0.05, -0.1}, {2.75, 0.35, 0.92}, 30000, &rng,
                     &s.background_points_in_world);
  const BodyVisibility b = BodyVisibilityPredictor(s, Camera(), {}).Predict(Front());
  EXPECT_LT(Share(b, BodyRegion::kLeftLeg), 0.05);
  for (const BodyRegion r : kRegions) {
    if (r != BodyRegion::kLeftLeg) {
      EXPECT_GT(Share(b, r), 0.9) << ToString(r);
    }
  }
  EXPECT_TRUE(b.face);
  // Left hip, knee and ankle (COCO 11, 13, 15) hidden.
  EXPECT_EQ(b.num_keypoints(), 14);
  EXPECT_EQ(b.keypoints & ((1u << 11) | (1u << 13) | (1u << 15)), 0u);
}

TEST(BodyVisibility, FromBehindTheKeypointsAreVisibleButNotTheFace) {
  const Candidate back =
      FromPose(1, LookAt(Eigen::Vector3d(6, 0, 1.0), Eigen::Vector3d(3, 0, 0.95)));
  const BodyVisibility b = BodyVisibilityPredictor(Person(), Camera(), {}).Predict(back);
  EXPECT_EQ(b.num_keypoints(), 17);  // scene occlusion only, as R_vis
  EXPECT_FALSE(b.face);
}

TEST(BodyVisibility, AViewThatCropsTheLegsCountsThemAsNotSeen) {
  // Close and level at head height: the legs are below the image.
  const Candidate close =
      FromPose(2, LookAt(Eigen::Vector3d(2.0, 0, 1.6), Eigen::Vector3d(3, 0, 1.6)));
  const BodyVisibility b = BodyVisibilityPredictor(Person(), Camera(), {}).Predict(close);
  EXPECT_EQ(Share(b, BodyRegion::kHead), 1.0);
  EXPECT_EQ(Share(b, BodyRegion::kLeftLeg), 0.0);
  EXPECT_EQ(Share(b, BodyRegion::kRightLeg), 0.0);
  EXPECT_TRUE(b.face);
  EXPECT_EQ(b.keypoints & ((1u << 15) | (1u << 16)), 0u);  // ankles out of frame
}

TEST(BodyVisibility, TheVisibleVerticesAreTheEvaluatorsInImageAndNotOccludedOnes) {
  // The regions add up to n_in - n_occ of the evaluator: the same test.
  TargetState s = Person();
  std::mt19937 rng(7);
  test::AddBoxPoints({2.0, -0.5, 0.6}, {2.05, 0.1, 1.3}, 20000, &rng,
                     &s.background_points_in_world);
  const BodyVisibilityPredictor predictor(s, Camera(), {});
  for (int i = 0; i < 12; ++i) {
    const double a = 2 * test::kFixturePi * i / 12;
    const Candidate c =
        FromPose(i, LookAt(Eigen::Vector3d(3 + 2.5 * std::cos(a), 2.5 * std::sin(a), 0.4 + 0.1 * i),
                           Eigen::Vector3d(3, 0, 1.0)));
    const BodyVisibility b = predictor.Predict(c);
    const CandidateScore score = ScoreCandidates(s, {c}, Camera(), {}).scores[0];
    std::array<size_t, kNumBodyRegions> size{};
    for (const int p : s.part_of_mesh_vertex) ++size[static_cast<int>(RegionOfPart(p))];
    double seen = 0;
    for (int r = 0; r < kNumBodyRegions; ++r) seen += b.region_share[r] * size[r];
    EXPECT_NEAR(seen, double(score.n_in - score.n_occ), 1e-6) << "candidate " << i;
  }
}

TEST(BodyVisibility, RegionsPartitionTheTwentyFourParts) {
  std::array<int, kNumBodyRegions> count{};
  for (int p = 0; p < kNumBodyParts; ++p) ++count[static_cast<int>(RegionOfPart(p))];
  EXPECT_EQ(count, (std::array<int, kNumBodyRegions>{2, 6, 4, 4, 4, 4}));
  EXPECT_EQ(RegionOfPart(BodyPartIndex("leftShoulder")), BodyRegion::kTorso);
  EXPECT_EQ(RegionOfPart(BodyPartIndex("rightHandIndex1")), BodyRegion::kRightArm);
  EXPECT_EQ(RegionOfPart(BodyPartIndex("leftToeBase")), BodyRegion::kLeftLeg);
  EXPECT_EQ(RegionOfPart(BodyPartIndex("neck")), BodyRegion::kHead);
  for (const BodyRegion r : kRegions) {
    BodyRegion back;
    ASSERT_TRUE(FromString(ToString(r), &back));
    EXPECT_EQ(back, r);
  }
  BodyRegion unused;
  EXPECT_FALSE(FromString("tail", &unused));
}

TEST(BodyVisibility, JsonRoundTripsAndRejectsMalformedInput) {
  BodyVisibility b;
  b.region_share = {1.0, 0.8412, 0.0, 0.5, 0.25, 1.0};
  b.keypoints = (1u << 0) | (1u << 5) | (1u << 16);
  b.face = true;
  const nlohmann::json j = b.ToJson();
  EXPECT_EQ(j["keypoints"], nlohmann::json({0, 5, 16}));
  EXPECT_NEAR(j["r_vis"].get<double>(), 3.0 / 17, 1e-4);
  const BodyVisibility back = BodyVisibility::FromJson(j);
  EXPECT_EQ(back.region_share, b.region_share);
  EXPECT_EQ(back.keypoints, b.keypoints);
  EXPECT_EQ(back.face, b.face);
  nlohmann::json bad = j;
  bad["torso"] = 1.5;
  EXPECT_THROW(BodyVisibility::FromJson(bad), InputError);
  bad = j;
  bad["keypoints"] = {17};
  EXPECT_THROW(BodyVisibility::FromJson(bad), InputError);
  bad = j;
  bad.erase("face");
  EXPECT_THROW(BodyVisibility::FromJson(bad), InputError);
  EXPECT_THROW(BodyVisibility::FromJson(nlohmann::json::array()), InputError);
}

TEST(BodyVisibility, ATargetWithoutTheBodysStructureIsRefused) {
  TargetState s = Person();
  s.keypoints_in_world.pop_back();
  EXPECT_FALSE(HasBodyStructure(s));
  EXPECT_THROW(BodyVisibilityPredictor(s, Camera(), {}), InputError);
  s = Person();
  s.part_of_mesh_vertex[3] = 24;
  EXPECT_FALSE(HasBodyStructure(s));
  s = Person();
  s.part_of_mesh_vertex.pop_back();
  EXPECT_FALSE(HasBodyStructure(s));
  EXPECT_TRUE(HasBodyStructure(Person()));
}

}  // namespace
}  // namespace oanbv
