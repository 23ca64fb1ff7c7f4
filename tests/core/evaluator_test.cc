#include "core/planning/evaluator.h"

#include <gtest/gtest.h>

#include <limits>

#include <cmath>
#include <random>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

const Eigen::Vector3d kCentre(3.0, 0.0, 0.95);
const Eigen::Vector3d kRadii(0.18, 0.25, 0.85);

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
  const Eigen::Vector3d t = world_from_camera.translation();
  c.x = t.x();
  c.y = t.y();
  c.z = t.z();
  return c;
}

TargetState Person(int n_vertices = 6890) {
  TargetState s;
  s.mesh_vertices_in_world = test::EllipsoidMesh(kCentre, kRadii, n_vertices);
  s.target_centroid_in_world = kCentre;
  return s;
}

// Ground around the person and a wall behind it: nothing between a camera at
// x < 2.5 and the person.
std::vector<Eigen::Vector3f> OpenBackground(std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<Eigen::Vector3f> bg;
  test::AddGroundPoints(-1.0, 6.0, -3.0, 3.0, 0.0, 20000, &rng, &bg);
  test::AddBoxPoints(Eigen::Vector3d(5.0, -3.0, 0.0), Eigen::Vector3d(5.2, 3.0, 2.5), 8000, &rng,
                     &bg);
  return bg;
}

void ExpectSameCounts(const EvaluationResult& a, const EvaluationResult& b,
                      const std::string& what) {
  ASSERT_EQ(a.scores.size(), b.scores.size()) << what;
  for (size_t i = 0; i < a.scores.size(); ++i) {
    EXPECT_EQ(a.scores[i].n_in, b.scores[i].n_in) << what << " candidate " << i;
    EXPECT_EQ(a.scores[i].n_occ, b.scores[i].n_occ) << what << " candidate " << i;
    EXPECT_EQ(a.scores[i].n_front, b.scores[i].n_front) << what << " candidate " << i;
    EXPECT_EQ(a.scores[i].S_total, b.scores[i].S_total) << what << " candidate " << i;
    EXPECT_EQ(a.scores[i].reason, b.scores[i].reason) << what << " candidate " << i;
  }
  EXPECT_EQ(a.best, b.best) << what;
}

// The fast scorer against the reference for both occluder sets x both eyes
// (default threads, and 1 thread when `also_one_thread`). Returns the
// reference results, in that order.
std::vector<EvaluationResult> ExpectFastEqualsReferenceInAllModes(
    const TargetState& s, const std::vector<Candidate>& cands, bool also_one_thread) {
  std::vector<EvaluationResult> refs;
  for (OccluderSet set : {OccluderSet::kBackground, OccluderSet::kAll}) {
    for (OcclusionEye eye : {OcclusionEye::kCamera, OcclusionEye::kPosition}) {
      EvaluatorOptions o;
      o.occluders = set;
      o.eye = eye;
      const std::string what = std::string(ToString(set)) + " " + ToString(eye);
      refs.push_back(ReferenceScore(s, cands, Camera(), o));
      ExpectSameCounts(ScoreCandidates(s, cands, Camera(), o), refs.back(), what);
      if (!also_one_thread) continue;
      o.num_threads = 1;
      ExpectSameCounts(ScoreCandidates(s, cands, Camera(), o), refs.back(), what + " 1 thread");
    }
  }
  return refs;
}

TEST(Evaluator, ScoresFollowEquations2And3) {
  EvaluatorOptions o;
  const CandidateScore s = ScoreFromCounts(100, 25, 150, 200, 1000, o);
  EXPECT_DOUBLE_EQ(s.S_v, 0.5);
  EXPECT_DOUBLE_EQ(s.S_a, 0.1);
  EXPECT_DOUBLE_EQ(s.S_o, 0.75);
  EXPECT_DOUBLE_EQ(s.S_total, 0.03 * 0.5 + 0.14 * 0.1 + 0.83 * 0.75);
  EXPECT_TRUE(s.reason.empty());
}

// Eq. 3's S_o is a share of the in-image vertices, so a view that shows only
// the edge of the person scores S_o = 1 and, with the paper's weights, beats
// a full view with a little occlusion. min_in_frame keeps it from being i*.
TEST(Evaluator, InFrameFloorStopsACroppedViewFromWinning) {
  TargetState s = Person();
  // A low wall hides the bottom of the person from the full view.
  for (int i = 0; i < 40; ++i)
    for (int k = 0; k < 30; ++k)
      s.background_points_in_world.emplace_back(2.0f, -0.6f + 0.03f * i, 0.0f + 0.02f * k);
  const Eigen::Vector3d eye(0, 0, 1.0);
  const Candidate full = FromPose(0, LookAt(eye, kCentre));
  // Turned up and away until only the top of the head is left in the image.
  const Candidate cropped = FromPose(1, LookAt(eye, kCentre + Eigen::Vector3d(0, 1.3, 2.2)));
  EvaluatorOptions paper;
  EvaluatorOptions floor = paper;
  floor.min_in_frame = 0.25;
  for (const auto& o : {paper, floor}) {
    const auto fast = ScoreCandidates(s, {full, cropped}, Camera(), o);
    const auto ref = ReferenceScore(s, {full, cropped}, Camera(), o);
    ExpectSameCounts(fast, ref, "min_in_frame " + std::to_string(o.min_in_frame));
    const CandidateScore& f = fast.scores[0];
    const CandidateScore& c = fast.scores[1];
    ASSERT_GT(c.n_in, 0u);
    EXPECT_LT(c.S_v, 0.2);         // a sliver of the body
    EXPECT_DOUBLE_EQ(c.S_o, 1.0);  // and nothing in front of it
    EXPECT_GT(f.S_v, 0.99);
    EXPECT_LT(f.S_o, 0.95);           // the wall hides some of the full view
    EXPECT_GT(c.S_total, f.S_total);  // so the paper's Eq. 2 prefers the sliver
    EXPECT_EQ(fast.best, o.min_in_frame > 0 ? 0 : 1);
    EXPECT_EQ(ref.best, fast.best);
    if (o.min_in_frame > 0) {
      EXPECT_NE(c.reason.find("of the body in frame (< 25 %): not recommended"), std::string::npos)
          << c.reason;
      EXPECT_NE(fast.message.find("1 with less than 25 % of the mesh in frame"), std::string::npos)
          << fast.message;
    } else {
      EXPECT_TRUE(c.reason.empty()) << c.reason;
    }
  }
  // Only the cropped view left: nothing is recommended under the floor.
  const auto alone = ScoreCandidates(s, {cropped}, Camera(), floor);
  EXPECT_EQ(alone.best, -1);
  EvaluatorOptions bad;
  bad.min_in_frame = 1.5;
  EXPECT_THROW(ScoreCandidates(s, {full}, Camera(), bad), InputError);
}

TEST(Evaluator, UnoccludedFullViewHasSoOne) {
  TargetState s = Person();
  s.background_points_in_world = OpenBackground(1);
  const std::vector<Candidate> c = {FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), kCentre))};
  for (const auto& r : {ScoreCandidates(s, c, Camera(), {}), ReferenceScore(s, c, Camera(), {})}) {
    EXPECT_EQ(r.scores[0].n_in, s.mesh_vertices_in_world.size());
    EXPECT_EQ(r.scores[0].n_occ, 0u);
    EXPECT_DOUBLE_EQ(r.scores[0].S_o, 1.0);
    EXPECT_DOUBLE_EQ(r.scores[0].S_v, 1.0);
    EXPECT_EQ(r.best, 0);
  }
}

TEST(Evaluator, TargetPointsOnTheSurfaceDoNotOccludeTheirVertices) {
  // tau at work: P_tgt lies on the visible surface (1 cm noise); front-facing vertices
  // (normal within 60 deg of the view ray) stay visible.
  const Eigen::Vector3d eye(0, 0, 1.0);
  TargetState s;
  for (const auto& v : test::EllipsoidMesh(kCentre, kRadii, 6890)) {
    const Eigen::Vector3d p = v.cast<double>();
    const Eigen::Vector3d normal =
        (p - kCentre).cwiseQuotient(kRadii.cwiseProduct(kRadii)).normalized();
    if (normal.dot((eye - p).normalized()) > 0.5) s.mesh_vertices_in_world.push_back(v);
  }
  std::mt19937 rng(5);
  std::normal_distribution<float> noise(0.f, 0.01f);
  for (auto p : test::VisibleEllipsoidPoints(kCentre, kRadii, eye, 20000, 6)) {
    s.target_points_in_world.push_back(p + Eigen::Vector3f(noise(rng), noise(rng), noise(rng)));
  }
  const std::vector<Candidate> c = {FromPose(0, LookAt(eye, kCentre))};
  EvaluatorOptions all;  // P_tgt takes part in the depth test only with occluders = all
  all.occluders = OccluderSet::kAll;
  const auto r = ScoreCandidates(s, c, Camera(), all);
  ASSERT_GT(r.scores[0].n_in, 1000u);
  EXPECT_EQ(r.scores[0].n_occ, 0u);
  ExpectSameCounts(r, ReferenceScore(s, c, Camera(), all), "surface");

  // With the depth tolerance switched off the same points do hide vertices.
  EvaluatorOptions no_tau = all;
  no_tau.tau_abs = 0;
  no_tau.tau_rel = 0;
  EXPECT_GT(ScoreCandidates(s, c, Camera(), no_tau).scores[0].n_occ, 0u);
}

TEST(Evaluator, BackgroundOccludersIgnoreTargetPoints) {
  // Target points in front of the mesh hide it only with occluders = all.
  TargetState s;
  s.mesh_vertices_in_world = test::EllipsoidMesh(kCentre, kRadii, 2000);
  const Eigen::Vector3d eye(0, 0, 1.0);
  for (auto p : test::VisibleEllipsoidPoints(kCentre, kRadii, eye, 20000, 6))
    s.target_points_in_world.push_back(p);
  const std::vector<Candidate> c = {FromPose(0, LookAt(eye, kCentre))};
  EvaluatorOptions all;
  all.occluders = OccluderSet::kAll;
  const auto with_tgt = ScoreCandidates(s, c, Camera(), all);
  const auto bg_only = ScoreCandidates(s, c, Camera(), EvaluatorOptions());
  EXPECT_GT(with_tgt.scores[0].n_occ, 0u);  // the far side hides behind the seen surface
  EXPECT_EQ(bg_only.scores[0].n_occ, 0u);
  EXPECT_DOUBLE_EQ(bg_only.scores[0].S_o, 1.0);
  ExpectSameCounts(bg_only, ReferenceScore(s, c, Camera(), EvaluatorOptions()), "background");
  OccluderSet set;
  ASSERT_TRUE(FromString("all", &set));
  EXPECT_EQ(set, OccluderSet::kAll);
  EXPECT_FALSE(FromString("everything", &set));
}

TEST(Evaluator, TargetBehindTheCameraScoresZeroWithReason) {
  TargetState s = Person();
  s.background_points_in_world = OpenBackground(2);
  const Eigen::Vector3d eye(0, 0, 1.0);
  const std::vector<Candidate> c = {FromPose(0, LookAt(eye, eye - (kCentre - eye))),
                                    FromPose(1, LookAt(eye, eye + Eigen::Vector3d(0, 1, 0)))};
  for (const auto& r : {ScoreCandidates(s, c, Camera(), {}), ReferenceScore(s, c, Camera(), {})}) {
    EXPECT_EQ(r.scores[0].n_in, 0u);
    EXPECT_EQ(r.scores[0].S_total, 0.0);
    EXPECT_EQ(r.scores[0].S_o, 0.0);
    EXPECT_NE(r.scores[0].reason.find("behind the camera"), std::string::npos)
        << r.scores[0].reason;
    // Looking sideways: vertices in front of the camera but outside the image.
    EXPECT_EQ(r.scores[1].n_in, 0u);
    EXPECT_EQ(r.scores[1].S_total, 0.0);
    EXPECT_NE(r.scores[1].reason.find("outside the image"), std::string::npos)
        << r.scores[1].reason;
    EXPECT_EQ(r.best, -1);
  }
}

TEST(Evaluator, WallInFrontFullyOccludes) {
  TargetState s = Person(2000);
  std::mt19937 rng(3);
  test::AddBoxPoints(Eigen::Vector3d(1.5, -1.5, 0.0), Eigen::Vector3d(1.6, 1.5, 2.5), 120000, &rng,
                     &s.background_points_in_world);
  const std::vector<Candidate> c = {FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), kCentre))};
  const auto r = ScoreCandidates(s, c, Camera(), {});
  EXPECT_EQ(r.scores[0].n_in, 2000u);
  EXPECT_EQ(r.scores[0].n_occ, 2000u);
  EXPECT_EQ(r.scores[0].S_o, 0.0);
  EXPECT_EQ(r.scores[0].reason, "target fully occluded");
}

TEST(Evaluator, EmptySceneMeansNothingOccludes) {
  const TargetState s = Person(1000);
  const std::vector<Candidate> c = {FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), kCentre))};
  const auto r = ScoreCandidates(s, c, Camera(), {});
  EXPECT_EQ(r.scores[0].S_o, 1.0);
  EXPECT_NE(r.message.find("empty scene"), std::string::npos) << r.message;
  ExpectSameCounts(r, ReferenceScore(s, c, Camera(), {}), "empty scene");
}

// Candidates around the person from both generators plus awkward hand-made
// eyes (very close, inside the bounding sphere).
std::vector<Candidate> MixedCandidates(const Eigen::Vector3d& centre, const ElevationMap& map,
                                       std::uint32_t seed) {
  GeneratorInput in;
  in.target_centroid_in_world = centre;
  in.world_from_base = BasePose(0, 0, 0.3, 0);
  in.robot = test::Go2Robot();
  in.elevation = &map;
  GeneratorOptions o;
  o.seed = seed;
  o.elevation.num_positions = 5;
  std::vector<Candidate> all = GenerateCandidates(in, o).candidates;
  o.kind = GeneratorKind::kShell;
  o.shell.radius_min = 1.5;
  o.shell.radius_max = 2.5;
  o.shell.per_shell = 4;
  for (auto c : GenerateCandidates(in, o).candidates) all.push_back(c);
  all.push_back(FromPose(0, LookAt(centre + Eigen::Vector3d(-0.6, 0.1, 0.2), centre)));
  all.push_back(FromPose(0, LookAt(centre + Eigen::Vector3d(-0.15, 0.05, 0.3), centre)));
  all.push_back(FromPose(0, LookAt(centre + Eigen::Vector3d(-8.0, 1.0, 1.0), centre)));
  for (size_t i = 0; i < all.size(); ++i) all[i].id = static_cast<int>(i);
  return all;
}

TEST(Evaluator, FastEqualsReferenceOnSeededRandomScenes) {
  size_t partial = 0, total_occ = 0;
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    const Eigen::Vector3d centre(2.5 + 0.5 * u(rng), 0.4 * u(rng), 0.5 + 0.4 * std::abs(u(rng)));
    const Eigen::Vector3d radii(0.2 + 0.1 * std::abs(u(rng)), 0.25, 0.4 + 0.4 * std::abs(u(rng)));
    TargetState s;
    s.target_centroid_in_world = centre;
    std::normal_distribution<float> noise(0.f, 0.01f);
    for (auto v : test::EllipsoidMesh(centre, radii, 1000))
      s.mesh_vertices_in_world.push_back(v + Eigen::Vector3f(noise(rng), noise(rng), noise(rng)));
    s.target_points_in_world =
        test::VisibleEllipsoidPoints(centre, radii, Eigen::Vector3d(0, 0, 0.5), 1000, seed);
    test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 1500, &rng, &s.background_points_in_world);
    for (int b = 0; b < 4; ++b) {
      const Eigen::Vector3d lo(0.8 + 1.2 * std::abs(u(rng)), 1.5 * u(rng), 0.0);
      const Eigen::Vector3d size(0.1 + 0.3 * std::abs(u(rng)), 0.2 + 0.8 * std::abs(u(rng)),
                                 0.3 + 1.0 * std::abs(u(rng)));
      test::AddBoxPoints(lo, lo + size, 800, &rng, &s.background_points_in_world);
    }
    const ElevationMap map = test::FlatMap(100, 100, 0.06, Eigen::Vector2d(1.0, 0.0));
    const std::vector<Candidate> cands = MixedCandidates(centre, map, seed);

    EvaluatorOptions o;
    o.point_radius = 0.01 + 0.04 * std::abs(u(rng));
    o.max_footprint_px = 2 + 14 * std::abs(u(rng));
    o.tau_abs = 0.02 + 0.06 * std::abs(u(rng));
    for (OcclusionEye eye : {OcclusionEye::kCamera, OcclusionEye::kPosition}) {
      o.eye = eye;
      const std::string what = "seed " + std::to_string(seed) + " eye " + ToString(eye);
      const EvaluationResult ref = ReferenceScore(s, cands, Camera(), o);
      const EvaluationResult fast = ScoreCandidates(s, cands, Camera(), o);
      ExpectSameCounts(fast, ref, what);
      EvaluatorOptions one = o;
      one.num_threads = 1;
      ExpectSameCounts(ScoreCandidates(s, cands, Camera(), one), ref, what + " 1 thread");
      // ScoreCandidates projects ahead while it builds the index; the
      // reusable scorer projects inside each cluster. A third thread joins
      // after the index is built.
      ExpectSameCounts(OaNbvScorer(s, Camera(), o).Score(cands), ref, what + " OaNbvScorer");
      EvaluatorOptions three = o;
      three.num_threads = 3;
      ExpectSameCounts(ScoreCandidates(s, cands, Camera(), three), ref, what + " 3 threads");
      if (seed == 1) {  // the preview flags agree with the counts
        for (size_t i = 0; i < cands.size(); i += 7) {
          const auto flags = OccludedVertexFlags(s, cands[i], Camera(), o);
          ASSERT_EQ(flags.size(), s.mesh_vertices_in_world.size());
          size_t n = 0;
          for (auto f : flags) n += f;
          EXPECT_EQ(n, ref.scores[i].n_occ) << what << " candidate " << i;
        }
      }
      for (const auto& sc : ref.scores) {
        partial += sc.n_occ > 0 && sc.n_occ < sc.n_in ? 1 : 0;
        total_occ += sc.n_occ;
      }
    }
  }
  // The comparison is meaningful: many candidates are partly occluded.
  EXPECT_GT(partial, 50u);
  EXPECT_GT(total_occ, 10000u);
}

TEST(Evaluator, FastEqualsReferenceWhenEyesShareAPosition) {
  // The fast scorer culls the scene once per cluster: the eyes of one
  // (generator, position_index) that lie within 1 m of their centre. Here
  // position 7 has 12 eyes spread over ~1.5 m (one cluster), position 8 has
  // 12 eyes spread over ~6 m (too far apart: scored one eye at a time).
  TargetState s = Person(800);
  s.target_points_in_world =
      test::VisibleEllipsoidPoints(kCentre, kRadii, Eigen::Vector3d(0, 0, 1.0), 1500, 4);
  std::mt19937 rng(21);
  test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 3000, &rng, &s.background_points_in_world);
  test::AddBoxPoints(Eigen::Vector3d(1.4, -0.6, 0.0), Eigen::Vector3d(1.7, 0.3, 1.1), 3000, &rng,
                     &s.background_points_in_world);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Candidate> cands;
  for (int k = 0; k < 24; ++k) {
    const double spread = k < 12 ? 0.5 : 2.0;
    const Eigen::Vector3d eye =
        Eigen::Vector3d(0.8, 0.0, 1.0) + spread * Eigen::Vector3d(u(rng), u(rng), 0.4 * u(rng));
    const Eigen::Vector3d look =
        kCentre + Eigen::Vector3d(0.3 * u(rng), 0.3 * u(rng), 0.6 * u(rng));
    Candidate c = FromPose(k, LookAt(eye, look));
    c.generator = GeneratorKind::kElevation;
    c.position_index = k < 12 ? 7 : 8;
    cands.push_back(c);
  }
  size_t partial = 0;
  for (const EvaluationResult& ref : ExpectFastEqualsReferenceInAllModes(s, cands, false))
    for (const auto& sc : ref.scores) partial += sc.n_occ > 0 && sc.n_occ < sc.n_in ? 1 : 0;
  EXPECT_GT(partial, 20u);

  // Footprints wider than a unit chord (f = 40 px, up to 64 px): the fast
  // scorer skips its cluster cull, the counts still agree.
  const PinholeCamera wide = PinholeCamera::FromK(64, 48, {40, 0, 31.5, 0, 40, 23.5, 0, 0, 1});
  EvaluatorOptions big;
  big.max_footprint_px = 64;
  big.point_radius = 0.2;
  const EvaluationResult ref = ReferenceScore(s, cands, wide, big);
  ExpectSameCounts(ScoreCandidates(s, cands, wide, big), ref, "huge footprints");
  size_t occ = 0;
  for (const auto& sc : ref.scores) occ += sc.n_occ;
  EXPECT_GT(occ, 0u);
}

TEST(Evaluator, AddingAnOccluderNeverRaisesSo) {
  TargetState s = Person(3000);
  s.background_points_in_world = OpenBackground(4);
  const ElevationMap map = test::FlatMap(100, 100, 0.06, Eigen::Vector2d(0.0, 0.0));
  const std::vector<Candidate> cands = MixedCandidates(kCentre, map, 9);
  const EvaluationResult before = ScoreCandidates(s, cands, Camera(), {});
  std::mt19937 rng(8);
  test::AddBoxPoints(Eigen::Vector3d(1.6, -0.5, 0.0), Eigen::Vector3d(1.9, 0.6, 1.0), 6000, &rng,
                     &s.background_points_in_world);
  const EvaluationResult after = ScoreCandidates(s, cands, Camera(), {});
  int lowered = 0;
  for (size_t i = 0; i < cands.size(); ++i) {
    EXPECT_EQ(after.scores[i].n_in, before.scores[i].n_in);
    EXPECT_LE(after.scores[i].S_o, before.scores[i].S_o) << "candidate " << i;
    lowered += after.scores[i].S_o < before.scores[i].S_o ? 1 : 0;
  }
  EXPECT_GT(lowered, 0);
}

// The fast scorer decides whole blocks of <= 64 mesh vertices by their
// bounding sphere and projects only the blocks that straddle the frustum.
// These poses put the frustum's edges, its apex and the image plane z = 0
// through the mesh: eyes inside the mesh's bounding box and inside the
// scene's bounding box, the mesh partly behind the camera, views that crop
// it at every image border, and candidates that see none of it.
std::vector<Candidate> FrustumCuttingCandidates() {
  std::vector<Candidate> c;
  const Eigen::Vector3d inside = kCentre + Eigen::Vector3d(0.02, 0.01, 0.1);
  for (const Eigen::Vector3d& look :
       {Eigen::Vector3d(4.0, 0.0, 1.0), Eigen::Vector3d(3.0, 1.0, 0.95),
        Eigen::Vector3d(3.0, 0.0, 3.0), Eigen::Vector3d(2.0, -0.5, 0.2)})
    c.push_back(FromPose(0, LookAt(inside, look)));  // eye inside the mesh
  // Just beside the body, looking along it: half of it behind the camera.
  for (const Eigen::Vector3d& eye :
       {Eigen::Vector3d(3.0, 0.3, 0.95), Eigen::Vector3d(2.9, -0.3, 1.5),
        Eigen::Vector3d(3.2, 0.0, 0.2)})
    c.push_back(FromPose(0, LookAt(eye, eye + Eigen::Vector3d(0.3, -1.0, 0.1))));
  // 1.2 m away: the image cuts the body at the top, bottom, left, right.
  const Eigen::Vector3d near(1.8, 0.0, 1.0);
  for (const Eigen::Vector3d& off :
       {Eigen::Vector3d(0, 0, 0.6), Eigen::Vector3d(0, 0, -0.6), Eigen::Vector3d(0, 0.45, 0),
        Eigen::Vector3d(0, -0.45, 0), Eigen::Vector3d(0, 0.3, 0.5)})
    c.push_back(FromPose(0, LookAt(near, kCentre + off)));
  // Looking away (nothing needed) and straight down past the head.
  c.push_back(FromPose(0, LookAt(near, near - Eigen::Vector3d(1, 0, 0))));
  c.push_back(FromPose(0, LookAt(Eigen::Vector3d(3.0, 0.0, 2.6), Eigen::Vector3d(3.3, 0.1, 0.0))));
  for (size_t i = 0; i < c.size(); ++i) {
    c[i].id = static_cast<int>(i);
    c[i].position_index = static_cast<int>(i);
  }
  return c;
}

TEST(Evaluator, FastEqualsReferenceWhenTheFrustumCutsTheMesh) {
  TargetState s = Person(1500);
  s.target_points_in_world =
      test::VisibleEllipsoidPoints(kCentre, kRadii, Eigen::Vector3d(0, 0, 1.0), 1500, 5);
  std::mt19937 rng(31);
  // The scene's bounding box holds every eye above.
  test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 4000, &rng, &s.background_points_in_world);
  test::AddBoxPoints(Eigen::Vector3d(2.2, -0.4, 0.0), Eigen::Vector3d(2.5, 0.5, 1.2), 3000, &rng,
                     &s.background_points_in_world);
  test::AddBoxPoints(Eigen::Vector3d(3.3, -0.8, 0.0), Eigen::Vector3d(3.5, -0.2, 1.8), 2000, &rng,
                     &s.background_points_in_world);
  const std::vector<Candidate> cands = FrustumCuttingCandidates();
  size_t cut = 0, behind = 0, none = 0, partial = 0;
  for (const EvaluationResult& ref : ExpectFastEqualsReferenceInAllModes(s, cands, true)) {
    for (const auto& sc : ref.scores) {
      cut += sc.n_in > 0 && sc.n_in < s.mesh_vertices_in_world.size();
      behind += sc.n_front > 0 && sc.n_front < s.mesh_vertices_in_world.size();
      none += sc.n_in == 0;
      partial += sc.n_occ > 0 && sc.n_occ < sc.n_in;
    }
  }
  // The poses do what they are meant to.
  EXPECT_GE(cut, 4u * 10);
  EXPECT_GE(behind, 4u * 5);
  EXPECT_GE(none, 4u * 1);
  EXPECT_GT(partial, 4u * 3);

  // Nothing between any eye and the person (only a wall behind it): every
  // cluster's cull is empty.
  TargetState open = Person(1500);
  test::AddBoxPoints(Eigen::Vector3d(6.0, -3.0, 0.0), Eigen::Vector3d(6.2, 3.0, 2.5), 4000, &rng,
                     &open.background_points_in_world);
  const std::vector<Candidate> far = {FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), kCentre)),
                                      FromPose(1, LookAt(Eigen::Vector3d(2.2, 0.6, 1.4), kCentre))};
  ExpectSameCounts(ScoreCandidates(open, far, Camera(), {}),
                   ReferenceScore(open, far, Camera(), {}), "empty cull");
}

// The per-eye grid (docs/EVALUATOR.md, step 5) has cells of about two
// footprints at the person's distance: a record stored once, in its cell, can
// only hide vertices in the 3 x 3 cells around it. Points much nearer the eye
// than the person have wider footprints and take the other path (stored in
// every cell they reach); eyes on a vertex, inside a block's sphere or inside
// a chunk of scene points take the exact-bounds paths; an eye right at the
// body makes the grid hit its size cap. All must agree with the reference.
TEST(Evaluator, FastEqualsReferenceForNearOccludersAndEyesAtTheBody) {
  TargetState s = Person(1200);
  // P_tgt on the whole surface: with `all` occluders the eyes at the body
  // have occluders a few cm away.
  s.target_points_in_world = test::EllipsoidMesh(kCentre, kRadii * 1.01, 4000);
  std::mt19937 rng(41);
  test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 3000, &rng, &s.background_points_in_world);
  // A sparse bar 0.3-0.6 m in front of eyes near the origin (footprint at the
  // clamp, 8 px, far wider than a cell for a person 3-6 m away) and a dense
  // box half way.
  test::AddBoxPoints(Eigen::Vector3d(0.35, -0.3, 0.9), Eigen::Vector3d(0.6, 0.3, 1.05), 300, &rng,
                     &s.background_points_in_world);
  test::AddBoxPoints(Eigen::Vector3d(1.6, -0.5, 0.0), Eigen::Vector3d(1.9, 0.1, 1.0), 3000, &rng,
                     &s.background_points_in_world);
  // The same 0.4 m in front of the far eyes (x = -2.5, -3; person 5.5-6 m
  // away, so the cells are half as wide and these footprints span several).
  test::AddBoxPoints(Eigen::Vector3d(-2.15, -0.3, 0.9), Eigen::Vector3d(-2.0, 0.3, 1.1), 300, &rng,
                     &s.background_points_in_world);
  std::vector<Candidate> cands;
  int id = 0;
  for (const Eigen::Vector3d& eye :
       {Eigen::Vector3d(0, 0, 1.0), Eigen::Vector3d(0.1, 0.1, 0.95),
        Eigen::Vector3d(-2.5, 0.0, 1.0), Eigen::Vector3d(-3.0, 0.4, 1.2),
        Eigen::Vector3d(0.3, -0.1, 0.98)})
    cands.push_back(FromPose(id++, LookAt(eye, kCentre)));
  // Eyes at the body: on a mesh vertex (r_v = 0 for that vertex), 1 cm
  // outside the surface, inside the body, and inside the near bar's points.
  const Eigen::Vector3f v0 = s.mesh_vertices_in_world[17];
  const Eigen::Vector3d on_vertex = v0.cast<double>();
  const Eigen::Vector3d outward = (on_vertex - kCentre).normalized();
  const std::vector<Eigen::Vector3d> at_body = {on_vertex, on_vertex + 0.01 * outward,
                                                kCentre + Eigen::Vector3d(0.05, 0.02, 0.3),
                                                Eigen::Vector3d(0.45, 0.0, 0.97)};
  for (const Eigen::Vector3d& eye : at_body) {
    const Eigen::Vector3d to_centre = (kCentre - eye).normalized();
    cands.push_back(FromPose(id++, LookAt(eye, eye + to_centre + Eigen::Vector3d(0, 0, 0.01))));
    cands.push_back(FromPose(id++, LookAt(eye, eye - to_centre + Eigen::Vector3d(0, 0.01, 0))));
  }
  size_t partial = 0;
  for (const EvaluationResult& ref : ExpectFastEqualsReferenceInAllModes(s, cands, true))
    for (const auto& sc : ref.scores) partial += sc.n_occ > 0 && sc.n_occ < sc.n_in;
  EXPECT_GT(partial, 4u * 4);
  // The near bar really hides part of the person from the first eye.
  EvaluatorOptions o;
  TargetState no_bar = Person(1200);
  std::mt19937 rng2(41);
  test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 3000, &rng2, &no_bar.background_points_in_world);
  for (const int k : {0, 2}) {
    const std::vector<Candidate> one = {cands[k]};
    EXPECT_GT(ScoreCandidates(s, one, Camera(), o).scores[0].n_occ,
              ScoreCandidates(no_bar, one, Camera(), o).scores[0].n_occ + 50)
        << "eye " << k;
  }
}

// Tiny random scenes: 1-12 vertices, 0-7 background and 0-3 target points,
// 1-15 candidates over 1-3 positions (so fewer clusters than threads, empty
// scenes, one-point and one-voxel indexes all occur), on a 64 x 48 camera.
// The one-shot path (ScoreCandidates, which projects and sorts on a second
// thread while it builds the index) and the reusable scorer against the
// reference, for 1, 2, 3 and 5 threads.
TEST(Evaluator, FastEqualsReferenceOnTinyRandomScenes) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  const PinholeCamera cam = PinholeCamera::FromK(64, 48, {60, 0, 31.5, 0, 60, 23.5, 0, 0, 1});
  size_t occluded = 0;
  for (int it = 0; it < 300; ++it) {
    TargetState s;
    const int nv = 1 + static_cast<int>(rng() % 12), np = static_cast<int>(rng() % 8),
              nt = static_cast<int>(rng() % 4);
    for (int i = 0; i < nv; ++i)
      s.mesh_vertices_in_world.emplace_back(3 + 0.3f * u(rng), 0.3f * u(rng), 1 + 0.3f * u(rng));
    for (int i = 0; i < np; ++i)
      s.background_points_in_world.emplace_back(1.5f + 1.5f * u(rng), 0.4f * u(rng),
                                                1 + 0.4f * u(rng));
    for (int i = 0; i < nt; ++i)
      s.target_points_in_world.emplace_back(3 + 0.3f * u(rng), 0.3f * u(rng), 1 + 0.3f * u(rng));
    s.target_centroid_in_world = Eigen::Vector3d(3, 0, 1);
    std::vector<Candidate> cands;
    const int nc = 1 + static_cast<int>(rng() % 15);
    for (int k = 0; k < nc; ++k) {
      const Eigen::Vector3d eye(0.5 * u(rng), 0.5 * u(rng), 1 + 0.3 * u(rng));
      Candidate c = FromPose(k, LookAt(eye, Eigen::Vector3d(3 + 0.5 * u(rng), 0.3 * u(rng), 1)));
      c.generator = GeneratorKind::kElevation;
      c.position_index = static_cast<int>(rng() % 3);
      c.position_eye_in_world = eye + Eigen::Vector3d(0.05 * u(rng), 0, 0);
      cands.push_back(c);
    }
    for (OccluderSet set : {OccluderSet::kBackground, OccluderSet::kAll}) {
      for (OcclusionEye eye : {OcclusionEye::kCamera, OcclusionEye::kPosition}) {
        EvaluatorOptions o;
        o.occluders = set;
        o.eye = eye;
        const EvaluationResult ref = ReferenceScore(s, cands, cam, o);
        for (const auto& sc : ref.scores) occluded += sc.n_occ;
        for (int threads : {1, 2, 3, 5}) {
          o.num_threads = threads;
          const std::string what = "scene " + std::to_string(it) + " " + ToString(set) + " " +
                                   ToString(eye) + " " + std::to_string(threads) + " threads";
          ExpectSameCounts(ScoreCandidates(s, cands, cam, o), ref, what);
          ExpectSameCounts(OaNbvScorer(s, cam, o).Score(cands), ref, what + " OaNbvScorer");
        }
      }
    }
  }
  EXPECT_GT(occluded, 200u);  // the scenes do occlude
}

// A scan reads up to 3 records past the end of its cells' run (docs/
// EVALUATOR.md, step 6). Those must be real occluders of the eye or
// harmless: here the only record kept is a point P 3 cm from the eye, and a
// point Q 0.5 mm from the eye (never an occluder, r_p < 1 mm) sits next to it
// in the same group of four, so Q's record follows P's in the scan order.
// Q points straight at the person with a clamp-wide footprint; read as an
// occluder it would hide the vertices around its direction.
TEST(Evaluator, PointsAtTheEyeNeverOccludeEvenNextToARealOccluder) {
  TargetState s = Person();
  const Eigen::Vector3d eye(0.0, 0.0, 1.0);
  const Eigen::Vector3d to_person = (kCentre - eye).normalized();
  // P: 10 px to the side of Q's direction, so it hides its own neighbourhood
  // (8 px) but not the vertices around Q's.
  const Eigen::Vector3d side = to_person.cross(Eigen::Vector3d::UnitZ()).normalized();
  const double px = 1.0 / 615.0;
  const Eigen::Vector3d to_p = (to_person + 10 * px * side).normalized();
  s.background_points_in_world = {(eye + 0.03 * to_p).cast<float>(),
                                  (eye + 0.0005 * to_person).cast<float>()};
  const std::vector<Candidate> cands = {FromPose(0, LookAt(eye, kCentre))};
  const std::vector<EvaluationResult> refs = ExpectFastEqualsReferenceInAllModes(s, cands, true);
  // P hides some vertices, and the reference is what we think it is: with Q
  // alone nothing is occluded.
  EXPECT_GT(refs[0].scores[0].n_occ, 0u);
  TargetState q_only = s;
  q_only.background_points_in_world.erase(q_only.background_points_in_world.begin());
  EXPECT_EQ(ScoreCandidates(q_only, cands, Camera(), {}).scores[0].n_occ, 0u);
}

// Map frames can be far from the origin (UTM-like coordinates): the float
// chunk cull widens its radius with the coordinates' magnitude, so the fast
// scorer still matches the reference there.
TEST(Evaluator, FastEqualsReferenceFarFromTheOrigin) {
  const Eigen::Vector3d offset(43210.5, -65432.25, 120.0);
  TargetState s = Person(800);
  std::mt19937 rng(51);
  test::AddGroundPoints(-1.0, 5.0, -3.0, 3.0, 0.0, 4000, &rng, &s.background_points_in_world);
  test::AddBoxPoints(Eigen::Vector3d(1.5, -0.5, 0.0), Eigen::Vector3d(1.8, 0.2, 1.1), 3000, &rng,
                     &s.background_points_in_world);
  const Eigen::Vector3f off = offset.cast<float>();
  for (auto& v : s.mesh_vertices_in_world) v += off;
  for (auto& p : s.background_points_in_world) p += off;
  s.target_centroid_in_world += offset;
  std::vector<Candidate> cands;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 12; ++k) {
    const Eigen::Vector3d eye =
        offset + Eigen::Vector3d(0.2 * k - 1.0, 0.8 * u(rng), 0.6 + 0.3 * u(rng));
    cands.push_back(
        FromPose(k, LookAt(eye, offset + kCentre + Eigen::Vector3d(0, 0.2 * u(rng), 0))));
  }
  const EvaluationResult ref = ReferenceScore(s, cands, Camera(), {});
  ExpectSameCounts(ScoreCandidates(s, cands, Camera(), {}), ref, "far from the origin");
  size_t partial = 0;
  for (const auto& sc : ref.scores) partial += sc.n_occ > 0 && sc.n_occ < sc.n_in;
  EXPECT_GE(partial, 4u);
}

TEST(Evaluator, OccludedFlagsAreInInputVertexOrder) {
  // A wall 0.9 m high at x = 1.5 hides the vertices whose ray from the eye
  // passes below its top. The fast scorer stores the mesh in block order;
  // the flags must come back in the input order.
  const TargetState person = Person(3000);
  TargetState s = person;
  std::mt19937 rng(17);
  test::AddBoxPoints(Eigen::Vector3d(1.5, -1.0, 0.0), Eigen::Vector3d(1.6, 1.0, 0.9), 60000, &rng,
                     &s.background_points_in_world);
  const Eigen::Vector3d eye(0, 0, 1.0);
  const Candidate c = FromPose(0, LookAt(eye, kCentre));
  const std::vector<std::uint8_t> flags = OccludedVertexFlags(s, c, Camera(), {});
  ASSERT_EQ(flags.size(), s.mesh_vertices_in_world.size());
  size_t n = 0, low = 0, high = 0;
  for (size_t i = 0; i < flags.size(); ++i) {
    const Eigen::Vector3d v = s.mesh_vertices_in_world[i].cast<double>();
    const double z_at_wall = eye.z() + (v.z() - eye.z()) * (1.5 - eye.x()) / (v.x() - eye.x());
    n += flags[i];
    if (z_at_wall < 0.9 - 0.05) {  // well below the top: hidden
      EXPECT_EQ(flags[i], 1) << "vertex " << i;
      ++low;
    } else if (z_at_wall > 0.9 + 0.05) {  // well above: nothing in front
      EXPECT_EQ(flags[i], 0) << "vertex " << i;
      ++high;
    }
  }
  EXPECT_GT(low, 300u);
  EXPECT_GT(high, 300u);
  EXPECT_EQ(n, ReferenceScore(s, {c}, Camera(), {}).scores[0].n_occ);
}

TEST(Evaluator, BestIsArgmaxOverReachable) {
  TargetState s = Person(1000);
  s.background_points_in_world = OpenBackground(3);
  std::vector<Candidate> c = {FromPose(0, LookAt(Eigen::Vector3d(-1.0, 0, 1.0), kCentre)),
                              FromPose(1, LookAt(Eigen::Vector3d(0.5, 0, 1.0), kCentre)),
                              FromPose(2, LookAt(Eigen::Vector3d(1.0, 0, 1.0), kCentre))};
  EvaluationResult r = ScoreCandidates(s, c, Camera(), {});
  // Candidates 0 and 1 see the whole, unoccluded person (equal scores: S_a counts vertices,
  // not pixels), so the tie goes to the lower index; 2 is too close to fit it in the image.
  EXPECT_EQ(r.best, 0);
  c[0].reachable = false;
  r = ScoreCandidates(s, c, Camera(), {});
  EXPECT_EQ(r.best, 1);
  EXPECT_FALSE(r.scores[0].reachable);
}

TEST(Evaluator, BadInputThrows) {
  TargetState s = Person(500);
  const std::vector<Candidate> c = {FromPose(0, LookAt(Eigen::Vector3d(0, 0, 1.0), kCentre))};
  auto expect_error = [&](const TargetState& st, const EvaluatorOptions& o, const char* needle) {
    for (int which = 0; which < 2; ++which) {
      try {
        which ? (void)ReferenceScore(st, c, Camera(), o)
              : (void)ScoreCandidates(st, c, Camera(), o);
        ADD_FAILURE() << "expected InputError mentioning " << needle;
      } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      }
    }
  };
  TargetState empty = s;
  empty.mesh_vertices_in_world.clear();
  expect_error(empty, {}, "mesh_vertices_in_world");
  TargetState nan_point = s;
  nan_point.background_points_in_world.push_back(Eigen::Vector3f(NAN, 0, 0));
  expect_error(nan_point, {}, "background_points_in_world");
  // Every coordinate is checked, wherever it sits in the arrays (the check
  // runs 4 floats at a time with a scalar tail), and the message names the
  // first bad point.
  for (const size_t n_bg : {size_t{1}, size_t{2}, size_t{3}, size_t{4}, size_t{7}}) {
    for (size_t bad_index = 0; bad_index < n_bg; ++bad_index) {
      for (int axis = 0; axis < 3; ++axis) {
        TargetState inf_point = s;
        inf_point.background_points_in_world.assign(n_bg, Eigen::Vector3f(1, 2, 3));
        inf_point.background_points_in_world[bad_index](axis) =
            axis == 1 ? -std::numeric_limits<float>::infinity()
                      : std::numeric_limits<float>::infinity();
        expect_error(inf_point, {},
                     ("point " + std::to_string(bad_index) + " is not finite").c_str());
      }
    }
  }
  TargetState nan_vertex = s;
  nan_vertex.mesh_vertices_in_world.back().z() = NAN;
  expect_error(nan_vertex, {}, "mesh_vertices_in_world");
  TargetState nan_target = s;
  nan_target.target_points_in_world.push_back(Eigen::Vector3f(0, NAN, 0));
  expect_error(nan_target, {}, "target_points_in_world");
  EvaluatorOptions neg;
  neg.w_v = -0.03;
  neg.w_o = 0.89;
  expect_error(s, neg, ">= 0");
  EvaluatorOptions sum;
  sum.w_o = 0.9;
  expect_error(s, sum, "sum to 1");
  EvaluatorOptions nan_w;
  nan_w.w_a = NAN;
  expect_error(s, nan_w, "finite");
  EvaluatorOptions fp;
  fp.max_footprint_px = 0.1;
  expect_error(s, fp, "footprint");
  EvaluatorOptions tau;
  tau.tau_abs = -1;
  expect_error(s, tau, "tolerance");

  // Weights that sum to 1 within 1e-6 are fine.
  EvaluatorOptions close;
  close.w_o = 0.83 + 5e-7;
  EXPECT_NO_THROW(ScoreCandidates(s, c, Camera(), close));

  std::vector<Candidate> bad = c;
  bad[0].world_from_camera.matrix()(0, 0) = 2.0;
  EXPECT_THROW(ScoreCandidates(s, bad, Camera(), {}), InputError);
  PinholeCamera cam = Camera();
  cam.fx = 0;
  EXPECT_THROW(ScoreCandidates(s, c, cam, {}), InputError);
  // No candidates is not an error: nothing to rank.
  const auto none = ScoreCandidates(s, {}, Camera(), {});
  EXPECT_EQ(none.best, -1);
}

TEST(Evaluator, NamesRoundTrip) {
  OcclusionEye e;
  ASSERT_TRUE(FromString("position", &e));
  EXPECT_EQ(e, OcclusionEye::kPosition);
  EXPECT_STREQ(ToString(OcclusionEye::kCamera), "camera");
  ScorerKind k;
  ASSERT_TRUE(FromString("oanbv", &k));
  EXPECT_STREQ(ToString(k), "oanbv");
  EXPECT_FALSE(FromString("volnbv", &k));
}

TEST(Evaluator, DescribesTheOcclusionTestItUses) {
  EvaluatorOptions o;
  EXPECT_EQ(DescribeOcclusionTest(o),
            "camera eye (each candidate's optical centre), background points (P_bg); s = 0.020 m, "
            "tau = 0.050 m + 1.0 % of range");
  o.eye = OcclusionEye::kPosition;
  o.occluders = OccluderSet::kAll;
  o.point_radius = 0.015;
  o.tau_rel = 0.02;
  const std::string d = DescribeOcclusionTest(o);
  EXPECT_NE(d.find("position eye"), std::string::npos) << d;
  EXPECT_NE(d.find("approximate"), std::string::npos) << d;
  EXPECT_NE(d.find("P_tgt and P_bg"), std::string::npos) << d;
  EXPECT_NE(d.find("s = 0.015 m"), std::string::npos) << d;
  EXPECT_NE(d.find("+ 2.0 %"), std::string::npos) << d;
}

}  // namespace
}  // namespace oanbv
