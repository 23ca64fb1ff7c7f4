// The ICP of AlignMesh (core/perception/alignment.h, step 3) on constructed
// cases with known answers: a rigid motion recovered, robust losses against
// least squares on outliers, part weights, the rotation prior.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/geometry/error.h"
#include "core/perception/alignment.h"

namespace oanbv {
namespace {

// A closed triaxial ellipsoid (UV sphere scaled) centred at `centre`.
void AddEllipsoid(const Eigen::Vector3d& centre, const Eigen::Vector3d& radii, int rings,
                  int segments, std::vector<Eigen::Vector3d>* verts,
                  std::vector<Eigen::Vector3i>* faces) {
  const int base = static_cast<int>(verts->size());
  verts->push_back(centre + Eigen::Vector3d(0, 0, radii.z()));
  for (int i = 1; i < rings; ++i) {
    const double th = M_PI * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double ph = 2 * M_PI * j / segments;
      verts->push_back(centre + Eigen::Vector3d(radii.x() * std::sin(th) * std::cos(ph),
                                                radii.y() * std::sin(th) * std::sin(ph),
                                                radii.z() * std::cos(th)));
    }
  }
  verts->push_back(centre - Eigen::Vector3d(0, 0, radii.z()));
  auto idx = [&](int ring, int seg) { return base + 1 + (ring - 1) * segments + (seg % segments); };
  for (int j = 0; j < segments; ++j) faces->push_back({base, idx(1, j), idx(1, j + 1)});
  for (int i = 1; i < rings - 1; ++i)
    for (int j = 0; j < segments; ++j) {
      faces->push_back({idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)});
      faces->push_back({idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)});
    }
  const int last = static_cast<int>(verts->size()) - 1;
  for (int j = 0; j < segments; ++j)
    faces->push_back({last, idx(rings - 1, j + 1), idx(rings - 1, j)});
}

struct Body {
  MeshVertices vertices;
  MeshFaces faces;
  std::vector<int> part_a;  // vertices of the first ellipsoid (the "visible part")
};

Body MakeBody(const std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>& ellipsoids) {
  std::vector<Eigen::Vector3d> v;
  std::vector<Eigen::Vector3i> f;
  Body b;
  for (size_t k = 0; k < ellipsoids.size(); ++k) {
    const size_t before = v.size();
    AddEllipsoid(ellipsoids[k].first, ellipsoids[k].second, 30, 40, &v, &f);
    if (k == 0)
      for (size_t i = before; i < v.size(); ++i) b.part_a.push_back(static_cast<int>(i));
  }
  b.vertices.resize(static_cast<Eigen::Index>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i) b.vertices.row(static_cast<Eigen::Index>(i)) = v[i];
  b.faces.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) b.faces.row(static_cast<Eigen::Index>(i)) = f[i];
  return b;
}

const Eigen::Vector3d kCamera(0, 0, 1.0);  // looks along +x at the bodies at x ~ 3 m

// Points on the camera-facing faces of `faces` that use only `vertices`
// (all when empty), two per face, with Gaussian noise (m).
std::vector<Eigen::Vector3f> FrontSamples(const MeshVertices& v, const MeshFaces& f,
                                          const std::vector<int>& only, uint32_t seed,
                                          double noise) {
  std::vector<bool> use(static_cast<size_t>(v.rows()), only.empty());
  for (int i : only) use[static_cast<size_t>(i)] = true;
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, noise);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Eigen::Vector3f> out;
  for (Eigen::Index fi = 0; fi < f.rows(); ++fi) {
    if (!use[f(fi, 0)] || !use[f(fi, 1)] || !use[f(fi, 2)]) continue;
    const Eigen::Vector3d p0 = v.row(f(fi, 0)), p1 = v.row(f(fi, 1)), p2 = v.row(f(fi, 2));
    if ((p1 - p0).cross(p2 - p0).dot(kCamera - (p0 + p1 + p2) / 3) <= 0) continue;
    for (int k = 0; k < 2; ++k) {
      double s = u(rng), t = u(rng);
      if (s + t > 1) s = 1 - s, t = 1 - t;
      const Eigen::Vector3d p = p0 + s * (p1 - p0) + t * (p2 - p0);
      out.push_back((p + Eigen::Vector3d(g(rng), g(rng), g(rng))).cast<float>());
    }
  }
  return out;
}

MeshVertices Moved(const MeshVertices& v, const Rigid3d& motion) {
  MeshVertices out = v;
  for (Eigen::Index i = 0; i < v.rows(); ++i)
    out.row(i) = (motion * Eigen::Vector3d(v.row(i))).transpose();
  return out;
}

// Translation-only, least-squares ICP without a guess or trimming: the
// settings under which each test changes one thing.
AlignmentOptions PlainOptions() {
  AlignmentOptions o;
  o.mode = AlignmentMode::kFull;
  o.initial_guess = InitialGuess::kNone;
  o.dof = IcpDof::kTranslation;
  o.robust_loss = RobustLoss::kNone;
  o.trim_ratio = 1.0;
  o.correspondence_schedule = {0.15};
  o.max_iterations = 40;
  return o;
}

// An asymmetric "torso with a shoulder" so that a rotation is observable.
Body Torso() {
  return MakeBody(
      {{{3.0, 0.0, 1.0}, {0.15, 0.25, 0.45}}, {{2.98, 0.22, 1.35}, {0.10, 0.12, 0.10}}});
}

TEST(AlignmentIcp, RigidIcpRecoversAKnownRotationAndShift) {
  const Body truth = Torso();
  const Eigen::Vector3d c = truth.vertices.colwise().mean().transpose();
  // The estimate: the truth turned 10 degrees about a tilted axis through
  // its centroid and shifted 4 cm.
  Rigid3d estimate_from_truth = Rigid3d::Identity();
  estimate_from_truth.linear() =
      Eigen::AngleAxisd(0.175, Eigen::Vector3d(0.3, 0.2, 1.0).normalized()).toRotationMatrix();
  estimate_from_truth.translation() =
      c - estimate_from_truth.linear() * c + Eigen::Vector3d(0.01, -0.03, 0.025);
  AlignmentInput in;
  in.vertices_in_world = Moved(truth.vertices, estimate_from_truth);
  in.faces = truth.faces;
  in.target_in_world = FrontSamples(truth.vertices, truth.faces, {}, 11, 0.002);
  in.camera_in_world = kCamera;
  AlignmentOptions o = PlainOptions();
  o.dof = IcpDof::kRigid;
  o.rotation_prior = 0;  // no prior: the answer is the exact motion
  o.correspondence_schedule = {0.15, 0.05};
  o.max_iterations = 80;
  const AlignmentResult r = AlignMesh(in, o);
  ASSERT_TRUE(r.ran) << r.message;
  EXPECT_FALSE(r.kept_initial) << r.message;
  EXPECT_GT(Mpvpe(in.vertices_in_world, truth.vertices), 0.04);
  EXPECT_LT(Mpvpe(r.aligned_vertices, truth.vertices), 0.006) << r.message;
  // The recovered motion is the inverse of the one applied.
  const Rigid3d residual = r.world_from_estimate * estimate_from_truth;
  EXPECT_LT(Eigen::AngleAxisd(residual.linear()).angle(), 0.01);
  EXPECT_NEAR(r.icp_rotation, 0.175, 0.01);
  // Translation only cannot undo the turn.
  o.dof = IcpDof::kTranslation;
  const AlignmentResult t = AlignMesh(in, o);
  EXPECT_GT(Mpvpe(t.aligned_vertices, truth.vertices), 0.02);
  EXPECT_DOUBLE_EQ(t.icp_rotation, 0.0);
}

TEST(AlignmentIcp, RotationPriorShrinksTheRotation) {
  const Body truth = Torso();
  const Eigen::Vector3d c = truth.vertices.colwise().mean().transpose();
  Rigid3d turn = Rigid3d::Identity();
  turn.linear() = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  turn.translation() = c - turn.linear() * c;
  AlignmentInput in;
  in.vertices_in_world = Moved(truth.vertices, turn);
  in.faces = truth.faces;
  in.target_in_world = FrontSamples(truth.vertices, truth.faces, {}, 12, 0.002);
  in.camera_in_world = kCamera;
  AlignmentOptions o = PlainOptions();
  o.dof = IcpDof::kRigid;
  o.robust_scale = 0.03;
  double last = 1e9;
  for (double prior : {0.0, 0.1, 0.02}) {
    o.rotation_prior = prior;
    const AlignmentResult r = AlignMesh(in, o);
    ASSERT_TRUE(r.ran) << r.message;
    EXPECT_LT(r.icp_rotation, last) << "prior " << prior;
    last = r.icp_rotation;
  }
  EXPECT_LT(last, 0.1);  // a tight prior keeps most of the turn
}

TEST(AlignmentIcp, RobustLossIgnoresOutliersThatMoveLeastSquares) {
  // The estimate is the truth. 30 % of P_tgt is clutter 8 cm in front of
  // the body (towards the camera): least squares drags the mesh towards it,
  // a redescending loss does not move.
  const Body truth = Torso();
  AlignmentInput in;
  in.vertices_in_world = truth.vertices;
  in.faces = truth.faces;
  in.camera_in_world = kCamera;
  in.target_in_world = FrontSamples(truth.vertices, truth.faces, {}, 13, 0.002);
  const size_t n = in.target_in_world.size();
  for (size_t i = 0; i < n; i += 2) {
    if (in.target_in_world.size() > n + 3 * n / 10) break;
    const Eigen::Vector3d p = in.target_in_world[i].cast<double>();
    in.target_in_world.push_back((p + 0.08 * (kCamera - p).normalized()).cast<float>());
  }
  auto shift = [&](RobustLoss loss, double scale) {
    AlignmentOptions o = PlainOptions();
    o.robust_loss = loss;
    o.robust_scale = scale;
    o.inlier_distance = 0.2;  // the step-4 guard accepts every result here
    const AlignmentResult r = AlignMesh(in, o);
    EXPECT_TRUE(r.ran && !r.kept_initial) << r.message;
    return r.world_from_estimate.translation().norm();
  };
  const double least_squares = shift(RobustLoss::kNone, 0.03);
  EXPECT_GT(least_squares, 0.015);
  EXPECT_LT(shift(RobustLoss::kTukey, 0.04), 0.003);
  EXPECT_LT(shift(RobustLoss::kCauchy, 0.02), 0.006);
  EXPECT_LT(shift(RobustLoss::kHuber, 0.01), 0.6 * least_squares);
}

TEST(AlignmentIcp, PartWeightsDecideWhichVerticesPullTheFit) {
  // The estimate's visible part (the torso) is 4 cm too far from the
  // camera; an occluded limb was guessed lying in front of it, its surface
  // where nearly all observed torso points are. With the limb's vertices at
  // weight 1 (full mesh) they take those correspondences and hold the fit
  // back; with weight 0 (m_part) the torso alone recovers the offset, and
  // so does a small weight (0.05), which no longer outweighs the torso.
  const Body truth = MakeBody({{{3.0, 0.0, 1.0}, {0.15, 0.25, 0.45}}});
  const Body estimate =
      MakeBody({{{3.04, 0.0, 1.0}, {0.15, 0.25, 0.45}}, {{3.0, 0.0, 1.0}, {0.15, 0.245, 0.445}}});
  AlignmentInput in;
  in.vertices_in_world = estimate.vertices;
  in.faces = estimate.faces;
  in.part_vertices = estimate.part_a;
  in.camera_in_world = kCamera;
  in.target_in_world = FrontSamples(truth.vertices, truth.faces, {}, 14, 0.002);
  auto torso_error = [&](AlignmentMode mode, double unlisted_weight) {
    AlignmentOptions o = PlainOptions();
    o.mode = mode;
    o.unlisted_part_weight = unlisted_weight;
    o.inlier_distance = 0.2;  // the step-4 guard accepts every result here
    const AlignmentResult r = AlignMesh(in, o);
    EXPECT_TRUE(r.ran && !r.kept_initial) << r.message;
    const Eigen::Vector3d moved = r.world_from_estimate * Eigen::Vector3d(3.04, 0.0, 1.0);
    return (moved - Eigen::Vector3d(3.0, 0.0, 1.0)).norm();
  };
  const double part = torso_error(AlignmentMode::kPart, 0.0);
  const double weighted = torso_error(AlignmentMode::kPart, 0.05);
  const double full = torso_error(AlignmentMode::kFull, 0.0);
  EXPECT_LT(part, 0.005);
  EXPECT_GT(full, 0.015);
  EXPECT_LT(weighted, 0.01);
  EXPECT_GT(torso_error(AlignmentMode::kPart, 0.3), 0.015);  // 0.3 still holds it back
  // Weight 1 on every part is the full mesh.
  EXPECT_NEAR(torso_error(AlignmentMode::kPart, 1.0), full, 1e-9);
}

TEST(AlignmentIcp, RobustWeightsAndNames) {
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kNone, 5.0, 0.03), 1.0);
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kHuber, 0.02, 0.03), 1.0);
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kHuber, -0.09, 0.03), 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kCauchy, 0.03, 0.03), 0.5);
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kTukey, 0.0, 0.03), 1.0);
  EXPECT_NEAR(RobustWeight(RobustLoss::kTukey, 0.015, 0.03), 0.5625, 1e-12);
  EXPECT_DOUBLE_EQ(RobustWeight(RobustLoss::kTukey, 0.031, 0.03), 0.0);
  for (auto l : {RobustLoss::kNone, RobustLoss::kHuber, RobustLoss::kCauchy, RobustLoss::kTukey}) {
    RobustLoss back = RobustLoss::kNone;
    ASSERT_TRUE(RobustLossFromString(ToString(l), &back));
    EXPECT_EQ(back, l);
  }
  RobustLoss l;
  EXPECT_FALSE(RobustLossFromString("l2", &l));
}

TEST(AlignmentIcp, NewOptionsAreValidated) {
  std::string error;
  EXPECT_TRUE(AlignmentOptions().IsValid(&error)) << error;
  AlignmentOptions o;
  o.robust_scale = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("robust_scale"), std::string::npos);
  o = AlignmentOptions();
  o.unlisted_part_weight = 1.5;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("unlisted_part_weight"), std::string::npos);
  o = AlignmentOptions();
  o.rotation_prior = -0.1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("rotation_prior"), std::string::npos);
}

}  // namespace
}  // namespace oanbv
