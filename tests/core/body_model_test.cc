// Tests of the body model: forward function, open template
// topology, labelling, keypoints, presets and pose quality.
#include "core/body/body_model.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <map>
#include <numeric>
#include <set>

#include "core/body/body_presets.h"
#include "core/body/body_template.h"
#include "core/geometry/error.h"

namespace oanbv {
namespace {

using Eigen::Vector3d;

// Named tolerances.
constexpr double kExact = 1e-12;        // m, for results that must be bit-for-bit-ish
constexpr double kRotationTol = 1e-12;  // max abs entry difference of rotation matrices

const BodyModel& Model() { return OpenBodyModel(); }

Vector3d Row(const VertexMatrix& V, int i) { return V.row(i).transpose(); }

// ---- mesh helpers ---------------------------------------------------------------

double SignedVolume(const VertexMatrix& V, const FaceMatrix& F) {
  double vol = 0;
  for (int f = 0; f < F.rows(); ++f)
    vol += Row(V, F(f, 0)).dot(Row(V, F(f, 1)).cross(Row(V, F(f, 2)))) / 6.0;
  return vol;
}

// Generalised winding number of a closed mesh around x (1 inside, 0 outside),
// from the solid angles of the triangles (Van Oosterom & Strackee).
double WindingNumber(const VertexMatrix& V, const FaceMatrix& F, const Vector3d& x) {
  double total = 0;
  for (int f = 0; f < F.rows(); ++f) {
    const Vector3d a = Row(V, F(f, 0)) - x, b = Row(V, F(f, 1)) - x, c = Row(V, F(f, 2)) - x;
    const double la = a.norm(), lb = b.norm(), lc = c.norm();
    const double num = a.dot(b.cross(c));
    const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
    total += 2.0 * std::atan2(num, den);
  }
  return total / (4.0 * M_PI);
}

Vector3d FaceNormal(const VertexMatrix& V, const FaceMatrix& F, int f) {
  return (Row(V, F(f, 1)) - Row(V, F(f, 0))).cross(Row(V, F(f, 2)) - Row(V, F(f, 0)));
}

int TreeDistance(int a, int b) {
  const auto& parents = BodyJointParents();
  std::map<int, int> depth_a;
  int d = 0;
  for (int j = a; j >= 0; j = parents[j]) depth_a[j] = d++;
  d = 0;
  for (int j = b; j >= 0; j = parents[j], ++d)
    if (depth_a.count(j)) return depth_a[j] + d;
  return 99;
}

// Interpenetration measure: the fraction of vertices that lie inside the
// collision capsule of a part at least 3 joints away in the kinematic tree
// (so the overlap at a bent joint does not count). Collision capsules are the
// template's bone segments, posed rigidly with their part, with 60 % of the
// nominal flesh radius.
double InterpenetrationFraction(const BodyModel& model, const PosedBody& posed) {
  struct Capsule {
    int part;
    Vector3d a, b;
    double r;
  };
  std::vector<Capsule> caps;
  for (const BodySegment& s : OpenBodySegments()) {
    const Rigid3d& T = posed.body_from_joint[s.part];
    const Vector3d J = posed.rest_joints[s.part];
    caps.push_back({s.part, T * (s.a - J), T * (s.b - J), 0.6 * s.radius});
  }
  int inside = 0;
  for (int i = 0; i < model.num_vertices(); ++i) {
    const Vector3d x = Row(posed.vertices, i);
    for (const Capsule& c : caps) {
      if (TreeDistance(model.part_of_vertex[i], c.part) < 3) continue;
      const Vector3d ab = c.b - c.a;
      const double t = std::clamp((x - c.a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
      if ((x - (c.a + t * ab)).norm() < c.r) {
        ++inside;
        break;
      }
    }
  }
  return static_cast<double>(inside) / model.num_vertices();
}

// ---- forward function ----------------------------------------------------------------

TEST(BodyModel, OpenModelIsValid) {
  std::string error;
  EXPECT_TRUE(Model().IsValid(&error)) << error;
  EXPECT_EQ(Model().num_betas(), 2);
  EXPECT_FALSE(Model().has_pose_blend());
}

TEST(BodyModel, ZeroPoseIsTemplate) {
  const PosedBody posed = PoseBody(Model(), BodyParams());
  ASSERT_EQ(posed.vertices.rows(), Model().num_vertices());
  EXPECT_LE((posed.vertices - Model().v_template).cwiseAbs().maxCoeff(), kExact);
  for (int k = 0; k < kNumBodyJoints; ++k) {
    EXPECT_LE((posed.joints[k] - OpenRestJoints()[k]).norm(), 1e-9) << BodyJointNames()[k];
    EXPECT_LE(
        (posed.body_from_joint[k].linear() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(),
        kExact);
  }
  // Zero betas given explicitly (and extra betas beyond the model's two) change nothing.
  BodyParams params;
  params.betas.assign(10, 0.0);
  EXPECT_LE((PoseBody(Model(), params).vertices - Model().v_template).cwiseAbs().maxCoeff(),
            kExact);
}

TEST(BodyModel, TranslationIsAddedLast) {
  BodyParams params = PresetPose(BodyPreset::kWalking);
  const PosedBody a = PoseBody(Model(), params);
  params.transl = Vector3d(1.0, -2.0, 0.5);
  const PosedBody b = PoseBody(Model(), params);
  EXPECT_LE((b.vertices.rowwise() - params.transl.transpose() - a.vertices).cwiseAbs().maxCoeff(),
            1e-12);
}

// Rotating joint j moves only vertices skinned to j's subtree. Skinning
// overlap, stated: vertices with zero weight on the subtree do not move at
// all (1e-12 m); the vertices labelled outside the subtree that do move (the
// blend band at the joint, weight on the subtree < 0.5 by the argmax label)
// are fewer than 12 % of the non-descendant vertices, and each moves at most
// its subtree weight times the largest displacement of a rigidly attached
// point.
TEST(BodyModel, RotatingOneJointMovesOnlyDescendants) {
  const BodyModel& m = Model();
  const PosedBody rest = PoseBody(m, BodyParams());
  for (const char* name :
       {"left_elbow", "right_knee", "left_hip", "neck", "spine2", "left_collar", "right_wrist"}) {
    const int j = BodyJointIndex(name);
    ASSERT_GE(j, 0);
    BodyParams params;
    params.pose[j] = Vector3d(0.3, -0.6, 0.4);  // ~0.78 rad
    const PosedBody posed = PoseBody(m, params);
    const Eigen::Matrix3d R = AxisAngleToRotation(params.pose[j]);
    const Vector3d Jr = rest.rest_joints[j];
    int non_descendants = 0, overlap_moved = 0;
    for (int i = 0; i < m.num_vertices(); ++i) {
      double w_sub = 0;
      for (int k = 0; k < kNumBodyJoints; ++k)
        if (IsJointInSubtree(k, j)) w_sub += m.weights(i, k);
      const Vector3d x = Row(m.v_template, i);
      const double moved = (Row(posed.vertices, i) - x).norm();
      const double rigid = (R * (x - Jr) + Jr - x).norm();
      if (w_sub == 0) {
        EXPECT_LE(moved, kExact) << name << " vertex " << i;
      }
      EXPECT_LE(moved, w_sub * rigid + 1e-9) << name << " vertex " << i;
      if (!IsJointInSubtree(m.part_of_vertex[i], j)) {
        ++non_descendants;
        if (moved > 1e-6) ++overlap_moved;
      }
    }
    EXPECT_LT(overlap_moved, 0.12 * non_descendants)
        << name << ": " << overlap_moved << " of " << non_descendants;
    // Joints outside the subtree stay put; joints inside rotate rigidly.
    for (int k = 0; k < kNumBodyJoints; ++k) {
      const Vector3d expected =
          IsJointInSubtree(k, j) ? Vector3d(R * (rest.joints[k] - Jr) + Jr) : rest.joints[k];
      EXPECT_LE((posed.joints[k] - expected).norm(), 1e-12) << name << " joint " << k;
    }
  }
}

TEST(BodyModel, RodriguesNearZeroAndPi) {
  const Vector3d axis = Vector3d(0.3, -0.5, 0.8).normalized();
  for (const double angle : {0.0, 1e-12, 1e-8, 5e-5, 9.99e-5, 1.0001e-4, 1e-3, 0.5, 2.0,
                             M_PI - 1e-3, M_PI - 1e-6, M_PI - 1e-9, M_PI}) {
    const Eigen::Matrix3d R = AxisAngleToRotation(angle * axis);
    const Eigen::Matrix3d expected = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
    EXPECT_LE((R - expected).cwiseAbs().maxCoeff(), kRotationTol) << "angle " << angle;
    EXPECT_LE((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-14);
    // The inverse recovers the vector (at exactly pi, up to the sign of the axis).
    const Vector3d back = RotationToAxisAngle(R);
    const double err = std::min((back - angle * axis).norm(), (back + angle * axis).norm());
    const double tol = angle > M_PI - 1e-5 ? 1e-6 : 1e-10;  // the map is ill-conditioned at pi
    EXPECT_LE(err, tol) << "angle " << angle;
    EXPECT_LE((AxisAngleToRotation(back) - R).cwiseAbs().maxCoeff(), 1e-9) << "angle " << angle;
  }
  // Composition matches matrix products.
  const Vector3d a(0.4, 0.1, -0.2), b(-1.0, 0.7, 0.3);
  EXPECT_LE((AxisAngleToRotation(ComposeAxisAngle(a, b)) -
             AxisAngleToRotation(a) * AxisAngleToRotation(b))
                .cwiseAbs()
                .maxCoeff(),
            1e-12);
}

TEST(BodyModel, RejectsNonFiniteParams) {
  BodyParams params;
  params.pose[5] = Vector3d(NAN, 0, 0);
  EXPECT_THROW(PoseBody(Model(), params), InputError);
  params = BodyParams();
  params.betas = {INFINITY};
  EXPECT_THROW(PoseBody(Model(), params), InputError);
}

TEST(BodyModel, SmplParamsRoundTrip) {
  BodyParams params = RandomPose(7);
  params.betas = {0.5, -0.25};
  params.transl = Vector3d(1, 2, 3);
  const BodyParams back = BodyParamsFromSmpl(SmplFromBodyParams(params));
  for (int k = 0; k < kNumBodyJoints; ++k) EXPECT_EQ(back.pose[k], params.pose[k]);
  EXPECT_EQ(back.betas, params.betas);
  EXPECT_EQ(back.transl, params.transl);
}

TEST(BodyModel, JointTreeIsSmpl) {
  EXPECT_EQ(BodyJointNames()[0], "pelvis");
  EXPECT_EQ(BodyJointNames()[23], "right_hand");
  EXPECT_EQ(BodyJointParents()[15], 12);
  EXPECT_EQ(BodyJointParents()[20], 18);
  for (int k = 1; k < kNumBodyJoints; ++k)
    EXPECT_LT(BodyJointParents()[k], k);  // topological order
  EXPECT_TRUE(IsJointInSubtree(22, 16));
  EXPECT_FALSE(IsJointInSubtree(16, 22));
}

// ---- the open template --------------------------------------------------------------

TEST(BodyTemplate, WatertightOrientedOneComponent) {
  const BodyModel& m = Model();
  const int n = m.num_vertices(), nf = m.num_faces();
  EXPECT_GE(n, 5000);
  EXPECT_LE(n, 10000);
  std::map<std::pair<int, int>, int> directed, undirected;
  for (int f = 0; f < nf; ++f) {
    EXPECT_NE(m.faces(f, 0), m.faces(f, 1));
    EXPECT_NE(m.faces(f, 1), m.faces(f, 2));
    EXPECT_NE(m.faces(f, 2), m.faces(f, 0));
    EXPECT_GT(FaceNormal(m.v_template, m.faces, f).norm(), 1e-10) << "degenerate face " << f;
    for (int e = 0; e < 3; ++e) {
      const int a = m.faces(f, e), b = m.faces(f, (e + 1) % 3);
      ++directed[{a, b}];
      ++undirected[{std::min(a, b), std::max(a, b)}];
    }
  }
  int not_two = 0, repeated = 0;
  for (const auto& [e, c] : undirected) not_two += c != 2;
  for (const auto& [e, c] : directed) repeated += c != 1;
  EXPECT_EQ(not_two, 0) << "edges not in exactly two faces";
  EXPECT_EQ(repeated, 0) << "directed edges used twice (inconsistent orientation)";
  // Genus 0: V - E + F = 2.
  EXPECT_EQ(n - static_cast<int>(undirected.size()) + nf, 2);
  // One connected component.
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  std::function<int(int)> root = [&](int x) {
    return parent[x] == x ? x : parent[x] = root(parent[x]);
  };
  for (int f = 0; f < nf; ++f)
    for (int e = 0; e < 2; ++e) parent[root(m.faces(f, e))] = root(m.faces(f, e + 1));
  std::set<int> roots;
  for (int v = 0; v < n; ++v) roots.insert(root(v));
  EXPECT_EQ(roots.size(), 1u);
  // Outward orientation and a person's volume (60-75 litres for ~1.7 m).
  const double volume = SignedVolume(m.v_template, m.faces);
  EXPECT_GT(volume, 0.05);
  EXPECT_LT(volume, 0.08);
}

TEST(BodyTemplate, HumanProportions) {
  const BodyModel& m = Model();
  const double height = m.v_template.col(1).maxCoeff() - m.v_template.col(1).minCoeff();
  EXPECT_NEAR(height, 1.72, 0.04);
  const double span = m.v_template.col(0).maxCoeff() - m.v_template.col(0).minCoeff();
  EXPECT_NEAR(span, height, 0.08);  // T-pose arm span ~ height
  // Symmetric about x = 0 (the grid has a plane there).
  EXPECT_NEAR(m.v_template.col(0).maxCoeff(), -m.v_template.col(0).minCoeff(), 1e-3);
  // Normals point away from the body: the face centre moved along its normal
  // leaves the implicit surface's inside.
  int wrong = 0;
  for (int f = 0; f < m.num_faces(); ++f) {
    const Vector3d c = (Row(m.v_template, m.faces(f, 0)) + Row(m.v_template, m.faces(f, 1)) +
                        Row(m.v_template, m.faces(f, 2))) /
                       3.0;
    const Vector3d nrm = FaceNormal(m.v_template, m.faces, f).normalized();
    if (OpenBodyField(c + 0.003 * nrm) < OpenBodyField(c - 0.003 * nrm)) ++wrong;
  }
  EXPECT_LT(wrong, m.num_faces() / 1000) << wrong << " faces point inwards";
}

TEST(BodyTemplate, SkinningWeightsAreSparseConvex) {
  const BodyModel& m = Model();
  for (int i = 0; i < m.num_vertices(); ++i) {
    EXPECT_NEAR(m.weights.row(i).sum(), 1.0, 1e-12);
    EXPECT_GE(m.weights.row(i).minCoeff(), 0.0);
    EXPECT_LE((m.weights.row(i).array() > 0).count(), 4);
  }
}

TEST(BodyTemplate, LabellingIsAPartition) {
  const BodyModel& m = Model();
  ASSERT_EQ(static_cast<int>(m.part_of_vertex.size()), m.num_vertices());
  std::vector<int> count(kNumBodyParts, 0);
  for (const int p : m.part_of_vertex) {
    ASSERT_GE(p, 0);
    ASSERT_LT(p, kNumBodyParts);
    ++count[p];
  }
  for (int p = 0; p < kNumBodyParts; ++p) EXPECT_GT(count[p], 20) << BodyPartNames()[p];
  // Part names of the common segmentation, joint k drives part k.
  EXPECT_EQ(BodyPartNames()[BodyJointIndex("left_elbow")], "leftForeArm");
  EXPECT_EQ(BodyPartNames()[BodyJointIndex("left_hand")], "leftHandIndex1");
  // Left parts are on the left (+x).
  for (int i = 0; i < m.num_vertices(); ++i) {
    const std::string& name = BodyPartNames()[m.part_of_vertex[i]];
    if (name.rfind("left", 0) == 0) {
      EXPECT_GT(m.v_template(i, 0), 0.0) << name;
    } else if (name.rfind("right", 0) == 0) {
      EXPECT_LT(m.v_template(i, 0), 0.0) << name;
    }
  }
}

TEST(BodyTemplate, CoarseGroupsPartitionTheParts) {
  std::vector<int> seen(kNumBodyParts, 0);
  for (const CoarsePart g : AllCoarseParts()) {
    CoarsePart back;
    ASSERT_TRUE(CoarsePartFromString(ToString(g), &back));
    EXPECT_EQ(back, g);
    for (const int p : PartsOfGroup(g)) {
      ++seen[p];
      EXPECT_EQ(GroupOfPart(p), g);
    }
  }
  for (int p = 0; p < kNumBodyParts; ++p) EXPECT_EQ(seen[p], 1) << BodyPartNames()[p];
  EXPECT_EQ(PartsOfGroup(CoarsePart::kHands),
            (std::vector<int>{BodyPartIndex("leftHand"), BodyPartIndex("rightHand"),
                              BodyPartIndex("leftHandIndex1"), BodyPartIndex("rightHandIndex1")}));
  CoarsePart dummy;
  EXPECT_FALSE(CoarsePartFromString("tail", &dummy));
}

TEST(BodyTemplate, PartSubmeshesMapBackToTheFullMesh) {
  const BodyModel& m = Model();
  BodyParams params = PresetPose(BodyPreset::kSitting);
  const PosedBody posed = PoseBody(m, params);
  std::vector<int> vertex_seen(m.num_vertices(), 0), face_seen(m.num_faces(), 0);
  for (const CoarsePart g : AllCoarseParts()) {
    const PartSubmesh sub = ExtractPartSubmesh(m, posed.vertices, PartsOfGroup(g));
    ASSERT_EQ(sub.vertices.rows(), static_cast<int>(sub.full_vertex.size()));
    ASSERT_EQ(sub.faces.rows(), static_cast<int>(sub.full_face.size()));
    EXPECT_GT(sub.faces.rows(), 0) << ToString(g);
    for (int i = 0; i < sub.vertices.rows(); ++i) {
      const int full = sub.full_vertex[i];
      ++vertex_seen[full];
      EXPECT_EQ(sub.sub_vertex[full], i);
      EXPECT_EQ(sub.vertices.row(i), posed.vertices.row(full));
      EXPECT_EQ(GroupOfPart(m.part_of_vertex[full]), g);
    }
    for (int f = 0; f < sub.faces.rows(); ++f) {
      ++face_seen[sub.full_face[f]];
      for (int c = 0; c < 3; ++c)
        EXPECT_EQ(sub.full_vertex[sub.faces(f, c)], m.faces(sub.full_face[f], c));
    }
  }
  for (const int c : vertex_seen) EXPECT_EQ(c, 1);
  for (const int c : face_seen) EXPECT_LE(c, 1);
  // A face whose vertices all lie in one part is in that part's submesh.
  const PartSubmesh all = ExtractPartSubmesh(
      m, m.v_template, std::vector<int>{0,  1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11,
                                        12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23});
  EXPECT_EQ(all.faces.rows(), m.num_faces());
  EXPECT_THROW(ExtractPartSubmesh(m, m.v_template, {24}), InputError);
  EXPECT_THROW(ExtractPartSubmesh(m, VertexMatrix::Zero(3, 3), {0}), InputError);
}

TEST(BodyTemplate, ShapeDirections) {
  const BodyModel& m = Model();
  const PosedBody rest = PoseBody(m, BodyParams());
  auto height = [](const PosedBody& p) {
    return p.vertices.col(1).maxCoeff() - p.vertices.col(1).minCoeff();
  };
  BodyParams tall;
  tall.betas = {1.0};
  const PosedBody t = PoseBody(m, tall);
  EXPECT_NEAR(height(t) / height(rest), 1.05, 1e-9);
  // Joints follow the shape through the regressor.
  for (int k = 0; k < kNumBodyJoints; ++k)
    EXPECT_LE((t.joints[k] - 1.05 * rest.joints[k]).norm(), 1e-9);
  // Girth: the waist widens, the height does not change.
  BodyParams wide;
  wide.betas = {0.0, 1.0};
  const PosedBody w = PoseBody(m, wide);
  EXPECT_NEAR(height(w), height(rest), 0.01);
  auto waist_width = [](const PosedBody& p) {
    double lo = 0, hi = 0;
    for (int i = 0; i < p.vertices.rows(); ++i)
      if (std::abs(p.vertices(i, 1) - 0.12) < 0.01) {
        lo = std::min(lo, p.vertices(i, 0));
        hi = std::max(hi, p.vertices(i, 0));
      }
    return hi - lo;
  };
  EXPECT_NEAR(waist_width(w) / waist_width(rest), 1.08, 0.02);
  // Girth moves joints little (they stay on the bone axes).
  for (int k = 0; k < kNumBodyJoints; ++k)
    EXPECT_LE((w.joints[k] - rest.joints[k]).norm(), 0.02) << k;
}

// ---- keypoints ----------------------------------------------------------------------

TEST(BodyKeypoints, CocoOrderAndSources) {
  const auto& names = CocoKeypointNames();
  EXPECT_EQ(names[0], "nose");
  EXPECT_EQ(names[3], "left_ear");
  EXPECT_EQ(names[16], "right_ankle");
  const BodyModel& m = Model();
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(m.keypoints[k].kind, KeypointSource::Kind::kVertex) << names[k];
    EXPECT_EQ(m.part_of_vertex[m.keypoints[k].index], BodyPartIndex("head")) << names[k];
  }
  for (int k = 5; k < kNumCocoKeypoints; ++k) {
    EXPECT_EQ(m.keypoints[k].kind, KeypointSource::Kind::kJoint) << names[k];
    EXPECT_EQ(BodyJointNames()[m.keypoints[k].index].substr(0, 4), names[k].substr(0, 4))
        << names[k];
  }
  // Rest-pose geometry: nose in front, left eye/ear on the left.
  const auto kp = CocoKeypoints(m, PoseBody(m, BodyParams()));
  EXPECT_GT(kp[0].z(), 0.1);
  EXPECT_GT(kp[1].x(), 0.01);
  EXPECT_LT(kp[2].x(), -0.01);
  EXPECT_GT(kp[3].x(), 0.06);
  EXPECT_LT(kp[4].x(), -0.06);
  EXPECT_GT(kp[1].y(), kp[0].y());  // eyes above the nose tip
}

TEST(BodyKeypoints, OnOrInsideTheBody) {
  const BodyModel& m = Model();
  for (const BodyPreset preset :
       {BodyPreset::kStanding, BodyPreset::kCrouching, BodyPreset::kLyingSide}) {
    const PosedBody posed = PoseBody(m, PresetPose(preset));
    const auto kp = CocoKeypoints(m, posed);
    for (int k = 0; k < kNumCocoKeypoints; ++k) {
      if (m.keypoints[k].kind == KeypointSource::Kind::kVertex) {
        EXPECT_EQ(kp[k], Row(posed.vertices, m.keypoints[k].index));  // on the surface
      } else {
        EXPECT_NEAR(WindingNumber(posed.vertices, m.faces, kp[k]), 1.0, 0.02)
            << ToString(preset) << " " << CocoKeypointNames()[k] << " outside the body";
      }
    }
  }
  // Every rest joint lies inside the rest surface.
  for (int k = 0; k < kNumBodyJoints; ++k)
    EXPECT_NEAR(WindingNumber(m.v_template, m.faces, OpenRestJoints()[k]), 1.0, 0.02)
        << BodyJointNames()[k];
}

TEST(BodyKeypoints, FromAPosedMeshAloneMatchTheKinematicOnes) {
  // The plan path has M_aligned only: keypoints regressed from the mesh
  // must be where the forward function puts them.
  const BodyModel& m = Model();
  for (const BodyPreset preset :
       {BodyPreset::kStanding, BodyPreset::kCrouching, BodyPreset::kLyingSide}) {
    const PosedBody posed = PoseBody(m, PresetPose(preset));
    const auto kinematic = CocoKeypoints(m, posed);
    const auto regressed = CocoKeypointsOfMesh(m, posed.vertices);
    for (int k = 0; k < kNumCocoKeypoints; ++k)
      EXPECT_LT((regressed[k] - kinematic[k]).norm(), 0.03)
          << ToString(preset) << " " << CocoKeypointNames()[k];
  }
  EXPECT_THROW(CocoKeypointsOfMesh(m, VertexMatrix::Zero(10, 3)), InputError);
}

// ---- presets and random poses ----------------------------------------------------------

TEST(BodyPresets, NamesRoundTrip) {
  std::set<std::string> names;
  for (const BodyPreset p : AllBodyPresets()) {
    BodyPreset back;
    ASSERT_TRUE(BodyPresetFromString(ToString(p), &back));
    EXPECT_EQ(back, p);
    names.insert(ToString(p));
  }
  EXPECT_EQ(names.size(), 9u);
  EXPECT_TRUE(names.count("lying_side"));
  BodyPreset dummy;
  EXPECT_FALSE(BodyPresetFromString("flying", &dummy));
}

// Measure: InterpenetrationFraction (vertices inside a 60 %-radius capsule of
// a part >= 3 joints away). Bound: 1 % of the vertices for every preset
// (measured: 0 for most, ~0.5 % for crouching where the calves press on the
// thighs' far side).
TEST(BodyPresets, DoNotInterpenetrateBadly) {
  const BodyModel& m = Model();
  for (const BodyPreset preset : AllBodyPresets()) {
    BodyParams params = PresetPose(preset);
    EXPECT_TRUE(WithinJointLimits(params)) << ToString(preset);
    const PosedBody posed = PlaceOnGround(m, &params);
    EXPECT_NEAR(posed.vertices.col(1).minCoeff(), 0.0, 1e-12) << ToString(preset);
    const double fraction = InterpenetrationFraction(m, posed);
    EXPECT_LE(fraction, 0.01) << ToString(preset);
    RecordProperty(std::string("interpenetration_") + ToString(preset), std::to_string(fraction));
  }
}

TEST(BodyPresets, LyingPresetsAreLow) {
  const BodyModel& m = Model();
  for (const BodyPreset preset :
       {BodyPreset::kLyingSupine, BodyPreset::kLyingProne, BodyPreset::kLyingSide}) {
    BodyParams params = PresetPose(preset);
    const PosedBody posed = PlaceOnGround(m, &params);
    EXPECT_LT(posed.vertices.col(1).maxCoeff(), 0.6) << ToString(preset);
  }
  BodyParams standing = PresetPose(BodyPreset::kStanding);
  EXPECT_GT(PlaceOnGround(m, &standing).vertices.col(1).maxCoeff(), 1.6);
  // Supine faces up, prone faces down.
  for (const auto& [preset, sign] :
       {std::pair{BodyPreset::kLyingSupine, 1.0}, {BodyPreset::kLyingProne, -1.0}}) {
    BodyParams params = PresetPose(preset);
    const PosedBody posed = PoseBody(m, params);
    const Vector3d nose = CocoKeypoints(m, posed)[0];
    EXPECT_GT(sign * (nose.y() - posed.joints[BodyJointIndex("head")].y()), 0.03)
        << ToString(preset);
  }
}

TEST(BodyPresets, RandomPosesAreSeededAndWithinLimits) {
  for (uint32_t seed = 0; seed < 20; ++seed) {
    const BodyParams a = RandomPose(seed), b = RandomPose(seed);
    for (int k = 0; k < kNumBodyJoints; ++k) EXPECT_EQ(a.pose[k], b.pose[k]);
    EXPECT_TRUE(WithinJointLimits(a));
    EXPECT_EQ(a.pose[0], Vector3d::Zero());
  }
  EXPECT_NE(RandomPose(1).pose[16], RandomPose(2).pose[16]);
  // A fixed value pins the generator across platforms (mt19937's output
  // sequence is standardised; the mapping to [0, 1) is ours):
  // left_knee x = 2.2 * u_10 for seed 42.
  EXPECT_NEAR(RandomPose(42).pose[4].x(), 0.98083206652663657, 1e-15);
  RandomPoseOptions half;
  half.range_scale = 0.5;
  half.random_yaw = true;
  const BodyParams h = RandomPose(3, half);
  EXPECT_TRUE(WithinJointLimits(h));
  EXPECT_NE(h.pose[0].y(), 0.0);
  RandomPoseOptions rest;
  rest.range_scale = 0.0;
  const BodyParams r = RandomPose(3, rest);
  for (int k = 0; k < kNumBodyJoints; ++k) EXPECT_EQ(r.pose[k], Vector3d::Zero());
  RandomPoseOptions bad;
  bad.range_scale = 2.0;
  EXPECT_THROW(RandomPose(1, bad), InputError);
}

// Random poses at 60 % of the joint ranges: the mean interpenetration over
// 30 seeds stays below 1 % of the vertices (full-range poses can legitimately
// cross limbs; the limits are per joint, not collision-aware).
TEST(BodyPresets, RandomPosesMostlyFreeOfInterpenetration) {
  const BodyModel& m = Model();
  RandomPoseOptions options;
  options.range_scale = 0.6;
  double total = 0;
  for (uint32_t seed = 0; seed < 30; ++seed)
    total += InterpenetrationFraction(m, PoseBody(m, RandomPose(seed, options)));
  EXPECT_LT(total / 30, 0.01);
}

// 90 degree bends of elbow, knee and hip (flexion), and the shoulder
// lowering the arm. The inner side of a bend folds, as skin does; plain
// linear blend skinning (no pose correctives in the open model) compresses
// the innermost crease most. Bounds: at most 0.5 % of the triangles turn
// their normal against the rigid motion of their part; 99.5 % keep >= 20 %
// of their area; and no triangle degenerates: the smallest area ratio is
// >= 0.1 at elbows and knees, >= 0.002 in the groin and armpit folds, and
// edges keep >= 15 % (elbow, knee) / 5 % (hip, shoulder) of their length.
TEST(BodyPresets, NinetyDegreeBendsDoNotCollapse) {
  const BodyModel& m = Model();
  struct Bend {
    const char* joint;
    Vector3d axis_angle;
    double min_area_ratio, min_edge_ratio;
  };
  const double q = M_PI / 2;
  for (const Bend& bend :
       {Bend{"left_elbow", {0, -q, 0}, 0.1, 0.15}, Bend{"right_elbow", {0, q, 0}, 0.1, 0.15},
        Bend{"left_knee", {q, 0, 0}, 0.1, 0.15}, Bend{"right_knee", {q, 0, 0}, 0.1, 0.15},
        Bend{"left_hip", {-q, 0, 0}, 0.002, 0.05}, Bend{"right_hip", {-q, 0, 0}, 0.002, 0.05},
        Bend{"left_shoulder", {0, 0, -q}, 0.002, 0.05}}) {
    BodyParams params;
    params.pose[BodyJointIndex(bend.joint)] = bend.axis_angle;
    const PosedBody posed = PoseBody(m, params);
    std::vector<double> area_ratio;
    double min_edge_ratio = 1e9;
    int flipped = 0;
    for (int f = 0; f < m.num_faces(); ++f) {
      const Vector3d n0 = FaceNormal(m.v_template, m.faces, f),
                     n1 = FaceNormal(posed.vertices, m.faces, f);
      area_ratio.push_back(n1.norm() / n0.norm());
      for (int e = 0; e < 3; ++e) {
        const int a = m.faces(f, e), b = m.faces(f, (e + 1) % 3);
        min_edge_ratio =
            std::min(min_edge_ratio, (Row(posed.vertices, a) - Row(posed.vertices, b)).norm() /
                                         (Row(m.v_template, a) - Row(m.v_template, b)).norm());
      }
      const Eigen::Matrix3d& R = posed.body_from_joint[m.part_of_vertex[m.faces(f, 0)]].linear();
      if (n1.dot(R * n0) <= 0) ++flipped;
    }
    std::sort(area_ratio.begin(), area_ratio.end());
    EXPECT_GE(area_ratio.front(), bend.min_area_ratio) << bend.joint;
    EXPECT_GE(area_ratio[area_ratio.size() / 200], 0.2) << bend.joint;
    EXPECT_GE(min_edge_ratio, bend.min_edge_ratio) << bend.joint;
    EXPECT_LE(flipped, 0.005 * m.num_faces()) << bend.joint << ": " << flipped << " flipped";
  }
}

TEST(BodyTemplate, BuildOptionsAreValidated) {
  OpenBodyOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.voxel_size = 0.001;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_THROW(BuildOpenBodyModel(options), InputError);
  // The cached build reports its numbers.
  const OpenBodyReport& report = OpenBodyModelReport();
  EXPECT_GT(report.seconds, 0.0);
  EXPECT_EQ(report.raw_vertices - report.dropped_vertices, Model().num_vertices());
  RecordProperty("open_model_build_seconds", std::to_string(report.seconds));
}

}  // namespace
}  // namespace oanbv
