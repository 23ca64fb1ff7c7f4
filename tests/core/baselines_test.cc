#include "core/baselines/baselines.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

const Eigen::Vector3d kCentre(3.0, 0.0, 0.95);
const Eigen::Vector3d kRadii(0.18, 0.25, 0.85);
const Eigen::Vector3d kObservedFrom(0.0, 0.0, 1.0);

PinholeCamera Camera() {
  return PinholeCamera::FromK(160, 120, {154, 0, 79.5, 0, 154, 59.5, 0, 0, 1});
}

Candidate FromEye(int id, const Eigen::Vector3d& eye, const Eigen::Vector3d& at = kCentre) {
  Candidate c;
  c.id = id;
  c.position_index = id;
  c.generator = GeneratorKind::kShell;
  c.world_from_camera = LookAt(eye, at);
  c.position_eye_in_world = eye;
  c.x = eye.x();
  c.y = eye.y();
  c.z = eye.z();
  return c;
}

// The person seen from kObservedFrom: its front half observed, ground and a
// wall behind it; optionally a wall that hides it from the +y side.
TargetState Scene(bool wall_on_left, std::uint32_t seed = 1) {
  TargetState s;
  s.mesh_vertices_in_world = test::EllipsoidMesh(kCentre, kRadii, 2000);
  s.target_points_in_world =
      test::VisibleEllipsoidPoints(kCentre, kRadii, kObservedFrom, 3000, seed);
  std::mt19937 rng(seed);
  test::AddGroundPoints(-1.0, 6.0, -3.0, 3.0, 0.0, 6000, &rng, &s.background_points_in_world);
  if (wall_on_left)
    test::AddBoxPoints(Eigen::Vector3d(1.5, 1.0, 0.0), Eigen::Vector3d(4.5, 1.1, 2.5), 6000, &rng,
                       &s.background_points_in_world);
  s.target_centroid_in_world = kCentre;
  return s;
}

// Candidates around the person: front (seen already), back, left (behind
// the wall when there is one), right.
std::vector<Candidate> Ring() {
  return {FromEye(0, Eigen::Vector3d(0.5, 0.0, 1.2)), FromEye(1, Eigen::Vector3d(5.5, 0.0, 1.2)),
          FromEye(2, Eigen::Vector3d(3.0, 2.5, 1.2)), FromEye(3, Eigen::Vector3d(3.0, -2.5, 1.2))};
}

TEST(Baselines, EnumStringPairsRoundTrip) {
  for (NbvMethod m :
       {NbvMethod::kOaNbv, NbvMethod::kVolumetric, NbvMethod::kPredNbv, NbvMethod::kRandom}) {
    NbvMethod back = NbvMethod::kRandom;
    ASSERT_TRUE(FromString(ToString(m), &back));
    EXPECT_EQ(back, m);
  }
  NbvMethod m;
  EXPECT_FALSE(FromString("octomap", &m));
  PredictionSource p;
  EXPECT_TRUE(FromString("symmetric", &p));
  EXPECT_EQ(p, PredictionSource::kSymmetric);
  EXPECT_FALSE(FromString("learned", &p));
}

TEST(Baselines, InvalidOptionsAreInputErrors) {
  ScorerOptions o;
  o.volumetric.resolution = 0;
  EXPECT_THROW(ScoreWithMethod(Scene(false), {kObservedFrom}, Ring(), Camera(), o), InputError);
  o = ScorerOptions();
  o.prednbv.hpr_radius_factor = 0.5;
  EXPECT_THROW(ScoreWithMethod(Scene(false), {kObservedFrom}, Ring(), Camera(), o), InputError);
  TargetState empty;
  EXPECT_THROW(ScoreWithMethod(empty, {kObservedFrom}, Ring(), Camera(), ScorerOptions()),
               InputError);
}

// ---- the invariant suite every method passes ----

class EveryMethod : public ::testing::TestWithParam<NbvMethod> {
 protected:
  ScorerOptions Options() const {
    ScorerOptions o;
    o.method = GetParam();
    o.random.seed = 7;
    o.volumetric.pixel_stride = 4;
    return o;
  }
};

TEST_P(EveryMethod, OneFiniteGainPerCandidateAndDeterministic) {
  const TargetState s = Scene(true);
  const auto a = ScoreWithMethod(s, {kObservedFrom}, Ring(), Camera(), Options());
  const auto b = ScoreWithMethod(s, {kObservedFrom}, Ring(), Camera(), Options());
  ASSERT_EQ(a.gain.size(), 4u);
  ASSERT_EQ(a.utility.size(), 4u);
  for (double g : a.gain) EXPECT_TRUE(std::isfinite(g));
  EXPECT_EQ(a.gain, b.gain);
  EXPECT_EQ(a.best, b.best);
  EXPECT_GE(a.best, 0);
  EXPECT_EQ(a.method, GetParam());
}

TEST_P(EveryMethod, NeverSelectsAnUnreachableCandidate) {
  std::vector<Candidate> c = Ring();
  for (int keep = 0; keep < 4; ++keep) {
    for (int i = 0; i < 4; ++i) c[i].reachable = i == keep;
    const auto r = ScoreWithMethod(Scene(true), {kObservedFrom}, c, Camera(), Options());
    EXPECT_EQ(r.best, keep) << ToString(GetParam());
  }
  for (auto& x : c) x.reachable = false;
  const auto r = ScoreWithMethod(Scene(true), {kObservedFrom}, c, Camera(), Options());
  EXPECT_EQ(r.best, -1);
  EXPECT_NE(r.message.find("no reachable"), std::string::npos);
}

TEST_P(EveryMethod, EmptyCandidateListIsData) {
  const auto r = ScoreWithMethod(Scene(false), {kObservedFrom}, {}, Camera(), Options());
  EXPECT_TRUE(r.gain.empty());
  EXPECT_EQ(r.best, -1);
}

INSTANTIATE_TEST_SUITE_P(Scorers, EveryMethod,
                         ::testing::Values(NbvMethod::kOaNbv, NbvMethod::kVolumetric,
                                           NbvMethod::kPredNbv, NbvMethod::kRandom),
                         [](const auto& info) { return std::string(ToString(info.param)); });

// ---- method-specific invariants ----

TEST(Volumetric, GainIsZeroWhenTheTargetRegionIsFullyKnown) {
  // Fill the region with occupied points: every voxel known, nothing to learn.
  TargetBox box;
  box.min = Eigen::Vector3d(2.8, -0.2, 0.6);
  box.max = Eigen::Vector3d(3.2, 0.2, 1.0);
  std::vector<Eigen::Vector3f> pts;
  VolumetricOptions o;
  o.resolution = 0.1;
  for (double x = 2.65; x <= 3.36; x += 0.05)
    for (double y = -0.35; y <= 0.36; y += 0.05)
      for (double z = 0.45; z <= 1.16; z += 0.05) pts.emplace_back(float(x), float(y), float(z));
  const auto g = VolumetricGains(pts, kObservedFrom, box, Ring(), Camera(), o);
  for (double v : g) EXPECT_EQ(v, 0.0);
}

TEST(Volumetric, UnknownBehindTheTargetIsWorthMoreThanTheSeenFront) {
  // Front observed from kObservedFrom: the far side is unknown, so the back
  // candidate gains more than the front one, which sees the known surface.
  VolumetricOptions o;
  o.pixel_stride = 2;
  const TargetState s = Scene(false);
  std::vector<Eigen::Vector3f> pts = s.background_points_in_world;
  pts.insert(pts.end(), s.target_points_in_world.begin(), s.target_points_in_world.end());
  const auto g = VolumetricGains(pts, kObservedFrom, TargetRegion(s, 0.2), Ring(), Camera(), o);
  EXPECT_GT(g[1], g[0]);
  EXPECT_GT(g[1], 0.0);
}

TEST(Volumetric, RaysStopAtOccupiedVoxels) {
  // The wall on +y occludes the left candidate's rays before the region.
  const TargetState s = Scene(true);
  ScorerOptions o;
  o.method = NbvMethod::kVolumetric;
  o.volumetric.pixel_stride = 2;
  const auto walled = ScoreWithMethod(s, {kObservedFrom}, Ring(), Camera(), o);
  EXPECT_LT(walled.gain[2], 0.25 * walled.gain[3]) << walled.gain[2] << " vs " << walled.gain[3];
}

TEST(HiddenPointRemoval, KeepsAboutTheNearHalfOfASphere) {
  // Sphere of radius 1 seen from 10 m: the geometrically visible cap is
  // (1 - r/d) / 2 = 45 % of the surface.
  const auto v = test::EllipsoidMesh(Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), 2000);
  std::vector<Eigen::Vector3d> p;
  for (const auto& x : v) p.push_back(x.cast<double>());
  const Eigen::Vector3d eye(10, 0, 0);
  const std::vector<int> vis = HiddenPointRemoval(p, eye, 100.0);
  const double share = vis.size() / double(p.size());
  EXPECT_GT(share, 0.35);
  EXPECT_LT(share, 0.55);
  for (int i : vis) EXPECT_GT(p[i].x(), -0.2) << "a far-side point kept";
}

TEST(HiddenPointRemoval, FewPointsAreAllVisible) {
  const std::vector<Eigen::Vector3d> p = {{1, 0, 0}, {0, 1, 0}};
  EXPECT_EQ(HiddenPointRemoval(p, Eigen::Vector3d(5, 5, 5), 100.0).size(), 2u);
  EXPECT_TRUE(HiddenPointRemoval({}, Eigen::Vector3d::Zero(), 100.0).empty());
}

TEST(PredNbv, PrefersTheUnobservedBackSide) {
  ScorerOptions o;
  o.method = NbvMethod::kPredNbv;
  o.prednbv.lambda = 0;
  const auto r = ScoreWithMethod(Scene(false), {kObservedFrom}, Ring(), Camera(), o);
  EXPECT_GT(r.gain[1], r.gain[0]) << "the back sees predicted points the front view already has";
  EXPECT_EQ(r.best, 1);
}

TEST(PredNbv, ControlEffortBreaksNearTies) {
  // Two back candidates with (nearly) the same gain: the nearer one wins.
  ScorerOptions o;
  o.method = NbvMethod::kPredNbv;
  o.prednbv.lambda = 0.5;
  std::vector<Candidate> c = {FromEye(0, Eigen::Vector3d(5.5, 0.3, 1.2)),
                              FromEye(1, Eigen::Vector3d(9.0, 0.3, 1.2))};
  const auto r = ScoreWithMethod(Scene(false), {kObservedFrom}, c, Camera(), o);
  EXPECT_EQ(r.best, 0);
}

TEST(PredNbv, SymmetricCompletionMirrorsTheFront) {
  PredNbvOptions o;
  o.prediction = PredictionSource::kSymmetric;
  o.max_predicted_points = 100000;
  const TargetState s = Scene(false);
  const auto p = PredictedCloud(s, {kObservedFrom}, o);
  ASSERT_EQ(p.size(), 2 * s.target_points_in_world.size());
  int behind = 0;
  for (const auto& x : p) behind += x.x() > kCentre.x() + 0.05;
  EXPECT_GT(behind, static_cast<int>(s.target_points_in_world.size() / 2));
}

TEST(RandomScorer, SeededDeterministicAndSeedDependent) {
  ScorerOptions o;
  o.method = NbvMethod::kRandom;
  std::vector<Candidate> many;
  for (int i = 0; i < 50; ++i)
    many.push_back(FromEye(i, Eigen::Vector3d(3 + 3 * std::cos(i), 3 * std::sin(i), 1.2)));
  o.random.seed = 1;
  const auto a = ScoreWithMethod(Scene(false), {kObservedFrom}, many, Camera(), o);
  const auto b = ScoreWithMethod(Scene(false), {kObservedFrom}, many, Camera(), o);
  o.random.seed = 2;
  const auto c = ScoreWithMethod(Scene(false), {kObservedFrom}, many, Camera(), o);
  EXPECT_EQ(a.gain, b.gain);
  EXPECT_EQ(a.best, b.best);
  EXPECT_NE(a.gain, c.gain);
}

TEST(OaNbvMethod, MatchesTheEvaluator) {
  const TargetState s = Scene(true);
  ScorerOptions o;
  const auto r = ScoreWithMethod(s, {kObservedFrom}, Ring(), Camera(), o);
  const auto e = ScoreCandidates(s, Ring(), Camera(), o.oanbv);
  ASSERT_EQ(r.oanbv.scores.size(), e.scores.size());
  for (size_t i = 0; i < e.scores.size(); ++i) EXPECT_EQ(r.gain[i], e.scores[i].S_total);
  EXPECT_EQ(r.best, e.best);
  EXPECT_NE(r.best, 2) << "the walled-off view must not win";
}

}  // namespace
}  // namespace oanbv
