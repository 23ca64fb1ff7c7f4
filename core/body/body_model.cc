#include "core/body/body_model.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "core/body/body_template.h"
#include "core/body/npz.h"
#include "core/geometry/error.h"

namespace oanbv {

const std::array<std::string, kNumBodyJoints>& BodyJointNames() {
  static const std::array<std::string, kNumBodyJoints> names = {
      "pelvis",     "left_hip",    "right_hip",    "spine1",      "left_knee",     "right_knee",
      "spine2",     "left_ankle",  "right_ankle",  "spine3",      "left_foot",     "right_foot",
      "neck",       "left_collar", "right_collar", "head",        "left_shoulder", "right_shoulder",
      "left_elbow", "right_elbow", "left_wrist",   "right_wrist", "left_hand",     "right_hand"};
  return names;
}

int BodyJointIndex(const std::string& name) {
  const auto& names = BodyJointNames();
  for (int i = 0; i < kNumBodyJoints; ++i)
    if (names[i] == name) return i;
  return -1;
}

const std::array<int, kNumBodyJoints>& BodyJointParents() {
  static const std::array<int, kNumBodyJoints> parents = {
      -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21};
  return parents;
}

bool IsJointInSubtree(int joint, int ancestor) {
  const auto& parents = BodyJointParents();
  for (int j = joint; j >= 0; j = parents[j])
    if (j == ancestor) return true;
  return false;
}

const std::array<std::string, kNumCocoKeypoints>& CocoKeypointNames() {
  static const std::array<std::string, kNumCocoKeypoints> names = {
      "nose",           "left_eye",   "right_eye",   "left_ear",   "right_ear",   "left_shoulder",
      "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
      "right_hip",      "left_knee",  "right_knee",  "left_ankle", "right_ankle"};
  return names;
}

// ---- coarse groups ------------------------------------------------------------

const std::array<CoarsePart, kNumCoarseParts>& AllCoarseParts() {
  static const std::array<CoarsePart, kNumCoarseParts> all = {
      CoarsePart::kHead,  CoarsePart::kTorso,     CoarsePart::kUpperArms, CoarsePart::kLowerArms,
      CoarsePart::kHands, CoarsePart::kUpperLegs, CoarsePart::kLowerLegs, CoarsePart::kFeet};
  return all;
}

const char* ToString(CoarsePart group) {
  switch (group) {
    case CoarsePart::kHead:
      return "head";
    case CoarsePart::kTorso:
      return "torso";
    case CoarsePart::kUpperArms:
      return "upper_arms";
    case CoarsePart::kLowerArms:
      return "lower_arms";
    case CoarsePart::kHands:
      return "hands";
    case CoarsePart::kUpperLegs:
      return "upper_legs";
    case CoarsePart::kLowerLegs:
      return "lower_legs";
    case CoarsePart::kFeet:
      return "feet";
  }
  return "?";
}

bool CoarsePartFromString(const std::string& name, CoarsePart* group) {
  for (const CoarsePart g : AllCoarseParts()) {
    if (name == ToString(g)) {
      *group = g;
      return true;
    }
  }
  return false;
}

CoarsePart GroupOfPart(int part) {
  // Indexed by part (BodyPartNames() order).
  static const std::array<CoarsePart, kNumBodyParts> group = {
      CoarsePart::kTorso,     CoarsePart::kUpperLegs, CoarsePart::kUpperLegs,
      CoarsePart::kTorso,     CoarsePart::kLowerLegs, CoarsePart::kLowerLegs,
      CoarsePart::kTorso,     CoarsePart::kFeet,      CoarsePart::kFeet,
      CoarsePart::kTorso,     CoarsePart::kFeet,      CoarsePart::kFeet,
      CoarsePart::kHead,      CoarsePart::kTorso,     CoarsePart::kTorso,
      CoarsePart::kHead,      CoarsePart::kUpperArms, CoarsePart::kUpperArms,
      CoarsePart::kLowerArms, CoarsePart::kLowerArms, CoarsePart::kHands,
      CoarsePart::kHands,     CoarsePart::kHands,     CoarsePart::kHands};
  return group[part];
}

std::vector<int> PartsOfGroup(CoarsePart g) {
  std::vector<int> parts;
  for (int p = 0; p < kNumBodyParts; ++p)
    if (GroupOfPart(p) == g) parts.push_back(p);
  return parts;
}

// ---- validation -------------------------------------------------------------------

bool BodyModel::IsValid(std::string* error) const {
  auto fail = [&](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  const int n = num_vertices();
  if (n < 3) return fail("v_template: expected at least 3 vertices");
  if (!v_template.allFinite()) return fail("v_template: non-finite entry");
  if (faces.rows() < 1) return fail("f: no faces");
  if (faces.minCoeff() < 0 || faces.maxCoeff() >= n)
    return fail("f: vertex index outside [0, " + std::to_string(n) + ")");
  if (shapedirs.rows() != 3 * n) return fail("shapedirs: expected 3N rows");
  if (!shapedirs.allFinite()) return fail("shapedirs: non-finite entry");
  if (posedirs.rows() != 3 * n || (posedirs.cols() != 0 && posedirs.cols() != kNumPoseBlend))
    return fail("posedirs: expected 3N x 207 (or 3N x 0)");
  if (!posedirs.allFinite()) return fail("posedirs: non-finite entry");
  if (J_regressor.rows() != kNumBodyJoints || J_regressor.cols() != n)
    return fail("J_regressor: expected 24 x N");
  if (weights.rows() != n || weights.cols() != kNumBodyJoints)
    return fail("weights: expected N x 24");
  if (!weights.allFinite()) return fail("weights: non-finite entry");
  for (int i = 0; i < n; ++i) {
    const double s = weights.row(i).sum();
    if (std::abs(s - 1.0) > 1e-4)
      return fail("weights: row " + std::to_string(i) + " sums to " + std::to_string(s) +
                  ", expected 1");
  }
  if (parents != BodyJointParents()) return fail("kintree_table: parents differ from SMPL's tree");
  return true;
}

// ---- derived data -------------------------------------------------------------------

void FinalizeBodyModel(BodyModel* model) {
  const int n = model->num_vertices();
  model->part_of_vertex.assign(n, 0);
  for (int i = 0; i < n; ++i) {
    int best = 0;
    for (int k = 1; k < kNumBodyJoints; ++k)
      if (model->weights(i, k) > model->weights(i, best)) best = k;
    model->part_of_vertex[i] = best;
  }

  // Joint keypoints (COCO order from index 5): shoulders, elbows, wrists,
  // hips, knees, ankles.
  static const int kJointOf[12] = {16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8};
  for (int k = 0; k < 12; ++k)
    model->keypoints[5 + k] = {KeypointSource::Kind::kJoint, kJointOf[k]};

  if (n == 6890) {
    // SMPL topology: the vertex ids commonly used for the SMPL face keypoints.
    static const int kSmplIds[5] = {332, 2800, 6260, 583, 4071};
    for (int k = 0; k < 5; ++k) model->keypoints[k] = {KeypointSource::Kind::kVertex, kSmplIds[k]};
    return;
  }
  // Any other topology: the head vertex nearest to a fixed offset from the
  // rest head joint (m, body frame: x left, y up, z forward), measured on
  // the open template's face.
  const int kHead = 15;
  const PosedBody rest = PoseBody(*model, BodyParams());
  const Eigen::Vector3d head = rest.joints[kHead];
  const Eigen::Vector3d kOffset[5] = {{0.0, 0.075, 0.125},     // nose tip
                                      {0.032, 0.100, 0.090},   // left eye
                                      {-0.032, 0.100, 0.090},  // right eye
                                      {0.085, 0.080, -0.010},  // left ear
                                      {-0.085, 0.080, -0.010}};
  for (int k = 0; k < 5; ++k) {
    const Eigen::Vector3d target = head + kOffset[k];
    int best = -1;
    double best_d = 1e300;
    for (int i = 0; i < n; ++i) {
      if (model->part_of_vertex[i] != kHead) continue;
      const double d = (model->v_template.row(i).transpose() - target).squaredNorm();
      if (d < best_d) {
        best_d = d;
        best = i;
      }
    }
    if (best < 0) {  // no head vertex at all: fall back to the head joint
      model->keypoints[k] = {KeypointSource::Kind::kJoint, kHead};
    } else {
      model->keypoints[k] = {KeypointSource::Kind::kVertex, best};
    }
  }
}

BodyParams BodyParamsFromSmpl(const SmplParams& smpl) {
  BodyParams p;
  p.betas = smpl.betas;
  p.pose[0] = Eigen::Vector3d(smpl.global_orient[0], smpl.global_orient[1], smpl.global_orient[2]);
  for (int j = 1; j < kNumBodyJoints; ++j)
    p.pose[j] = Eigen::Vector3d(smpl.body_pose[3 * (j - 1)], smpl.body_pose[3 * (j - 1) + 1],
                                smpl.body_pose[3 * (j - 1) + 2]);
  p.transl = Eigen::Vector3d(smpl.transl[0], smpl.transl[1], smpl.transl[2]);
  return p;
}

SmplParams SmplFromBodyParams(const BodyParams& p) {
  SmplParams s;
  for (int c = 0; c < 3; ++c) {
    s.global_orient[c] = p.pose[0][c];
    s.transl[c] = p.transl[c];
  }
  for (int j = 1; j < kNumBodyJoints; ++j)
    for (int c = 0; c < 3; ++c) s.body_pose[3 * (j - 1) + c] = p.pose[j][c];
  s.betas = p.betas;
  return s;
}

// ---- rotations ------------------------------------------------------------------------

Eigen::Matrix3d AxisAngleToRotation(const Eigen::Vector3d& r) {
  const double theta2 = r.squaredNorm();
  const double theta = std::sqrt(theta2);
  Eigen::Matrix3d K;
  K << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
  // R = I + a K + b K^2 with a = sin(t)/t, b = (1 - cos t)/t^2 (K built from
  // the unnormalised vector r, so both are smooth at t = 0).
  double a, b;
  if (theta < 1e-4) {
    a = 1.0 - theta2 / 6.0;
    b = 0.5 - theta2 / 24.0;
  } else {
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / theta2;
  }
  return Eigen::Matrix3d::Identity() + a * K + b * K * K;
}

Eigen::Vector3d RotationToAxisAngle(const Eigen::Matrix3d& R) {
  const double cos_t = std::clamp((R.trace() - 1.0) / 2.0, -1.0, 1.0);
  const Eigen::Vector3d w(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0),
                          R(1, 0) - R(0, 1));  // 2 sin(t) axis
  const double sin_t = 0.5 * w.norm();
  const double theta = std::atan2(sin_t, cos_t);
  if (theta < 1e-4)
    return 0.5 * (1.0 + theta * theta / 6.0) * w;  // t / (2 sin t) ~ (1 + t^2/6) / 2
  if (M_PI - theta > 1e-3) return theta / (2.0 * std::sin(theta)) * w;
  // Near pi the antisymmetric part vanishes: the symmetric part is
  // cos(t) I + (1 - cos t) a a^T, so a a^T is read from it (largest column)
  // and the sign of a from w.
  const Eigen::Matrix3d S = 0.5 * (R + R.transpose());
  const Eigen::Matrix3d B = (S - cos_t * Eigen::Matrix3d::Identity()) / (1.0 - cos_t);  // = a a^T
  int k = 0;
  B.diagonal().maxCoeff(&k);
  Eigen::Vector3d axis = B.col(k) / std::sqrt(std::max(B(k, k), 1e-300));
  axis.normalize();
  if (axis.dot(w) < 0) axis = -axis;
  return theta * axis;
}

Eigen::Vector3d ComposeAxisAngle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return RotationToAxisAngle(AxisAngleToRotation(a) * AxisAngleToRotation(b));
}

Rigid3d WorldFromSmpl() {
  Rigid3d world_from_smpl = Rigid3d::Identity();
  Eigen::Matrix3d R;
  R << 0, 0, 1, 1, 0, 0, 0, 1, 0;
  world_from_smpl.linear() = R;
  return world_from_smpl;
}

// ---- forward function ---------------------------------------------------------------

PosedBody PoseBody(const BodyModel& model, const BodyParams& params) {
  for (const double b : params.betas)
    if (!std::isfinite(b)) throw InputError("body params", "betas", "non-finite shape coefficient");
  for (int j = 0; j < kNumBodyJoints; ++j)
    if (!params.pose[j].allFinite())
      throw InputError("body params", "pose",
                       "non-finite axis-angle at joint " + BodyJointNames()[j]);
  if (!params.transl.allFinite())
    throw InputError("body params", "transl", "non-finite translation");

  const int n = model.num_vertices();
  PosedBody out;

  // 1. Shape blend (SMPL Eq. 2, B_S).
  Eigen::VectorXd v_shaped = Eigen::Map<const Eigen::VectorXd>(model.v_template.data(), 3 * n);
  const int nb = std::min<int>(model.num_betas(), static_cast<int>(params.betas.size()));
  for (int b = 0; b < nb; ++b)
    if (params.betas[b] != 0.0) v_shaped += params.betas[b] * model.shapedirs.col(b);

  // 2. Joint regression (SMPL Eq. 10, J(beta)).
  const Eigen::Map<const VertexMatrix> shaped(v_shaped.data(), n, 3);
  const Eigen::Matrix<double, kNumBodyJoints, 3> J = model.J_regressor * shaped;
  for (int k = 0; k < kNumBodyJoints; ++k) out.rest_joints[k] = J.row(k).transpose();

  // 3. Rodrigues (SMPL Eq. 1).
  std::array<Eigen::Matrix3d, kNumBodyJoints> R;
  for (int k = 0; k < kNumBodyJoints; ++k) R[k] = AxisAngleToRotation(params.pose[k]);

  // 4. Pose blend (SMPL Eq. 9, B_P): features (R_k - I) row-major, k = 1..23.
  if (model.has_pose_blend()) {
    Eigen::VectorXd feature(kNumPoseBlend);
    for (int k = 1; k < kNumBodyJoints; ++k)
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
          feature[9 * (k - 1) + 3 * r + c] = R[k](r, c) - (r == c ? 1.0 : 0.0);
    v_shaped += model.posedirs * feature;
  }
  const Eigen::Map<const VertexMatrix> v_posed(v_shaped.data(), n, 3);

  // 5. Forward kinematics (SMPL Eq. 4): G_k = G_parent * [R_k | J_k - J_parent].
  std::array<Eigen::Matrix3d, kNumBodyJoints> G_rot;
  std::array<Eigen::Vector3d, kNumBodyJoints> G_t;
  for (int k = 0; k < kNumBodyJoints; ++k) {
    const int p = model.parents[k];
    if (p < 0) {
      G_rot[k] = R[k];
      G_t[k] = out.rest_joints[k];
    } else {
      G_rot[k] = G_rot[p] * R[k];
      G_t[k] = G_rot[p] * (out.rest_joints[k] - out.rest_joints[p]) + G_t[p];
    }
    out.joints[k] = G_t[k] + params.transl;
    out.body_from_joint[k] = Rigid3d::Identity();
    out.body_from_joint[k].linear() = G_rot[k];
    out.body_from_joint[k].translation() = out.joints[k];
  }

  // 6. Linear blend skinning (SMPL Eq. 3) with the rest pose removed:
  // A_k = G_k [I | -J_k], so A_k x = G_rot x + (G_t - G_rot J_k).
  std::array<Eigen::Matrix<double, 3, 4>, kNumBodyJoints> A;
  for (int k = 0; k < kNumBodyJoints; ++k) {
    A[k].leftCols<3>() = G_rot[k];
    A[k].col(3) = G_t[k] - G_rot[k] * out.rest_joints[k];
  }
  out.vertices.resize(n, 3);
  for (int i = 0; i < n; ++i) {
    Eigen::Matrix<double, 3, 4> M = Eigen::Matrix<double, 3, 4>::Zero();
    for (int k = 0; k < kNumBodyJoints; ++k) {
      const double w = model.weights(i, k);
      if (w != 0.0) M += w * A[k];
    }
    const Eigen::Vector3d v =
        M.leftCols<3>() * v_posed.row(i).transpose() + M.col(3) + params.transl;
    out.vertices.row(i) = v.transpose();
  }
  return out;
}

std::array<Eigen::Vector3d, kNumCocoKeypoints> CocoKeypoints(const BodyModel& model,
                                                             const PosedBody& posed) {
  std::array<Eigen::Vector3d, kNumCocoKeypoints> out;
  for (int k = 0; k < kNumCocoKeypoints; ++k) {
    const KeypointSource& s = model.keypoints[k];
    out[k] = s.kind == KeypointSource::Kind::kJoint
                 ? posed.joints[s.index]
                 : Eigen::Vector3d(posed.vertices.row(s.index).transpose());
  }
  return out;
}

std::array<Eigen::Vector3d, kNumCocoKeypoints> CocoKeypointsOfMesh(const BodyModel& model,
                                                                   const VertexMatrix& vertices) {
  if (vertices.rows() != model.num_vertices())
    throw InputError("keypoints", "mesh",
                     "has " + std::to_string(vertices.rows()) + " vertices, the body model " +
                         std::to_string(model.num_vertices()));
  std::array<Eigen::Vector3d, kNumCocoKeypoints> out;
  for (int k = 0; k < kNumCocoKeypoints; ++k) {
    const KeypointSource& s = model.keypoints[k];
    if (s.kind == KeypointSource::Kind::kVertex) {
      out[k] = vertices.row(s.index).transpose();
    } else {
      Eigen::Vector3d j = Eigen::Vector3d::Zero();
      for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(model.J_regressor,
                                                                          s.index);
           it; ++it)
        j += it.value() * vertices.row(it.col()).transpose();
      out[k] = j;
    }
  }
  return out;
}

// ---- parts ----------------------------------------------------------------------------

PartSubmesh ExtractPartSubmesh(const BodyModel& model, const VertexMatrix& vertices,
                               const std::vector<int>& parts) {
  const int n = model.num_vertices();
  if (vertices.rows() != n)
    throw InputError(
        "part submesh", "vertices",
        "has " + std::to_string(vertices.rows()) + " rows, the model " + std::to_string(n));
  std::array<bool, kNumBodyParts> wanted{};
  for (const int p : parts) {
    if (p < 0 || p >= kNumBodyParts)
      throw InputError("part submesh", "parts",
                       "part index " + std::to_string(p) + " outside [0, 24)");
    wanted[p] = true;
  }
  PartSubmesh sub;
  sub.sub_vertex.assign(n, -1);
  for (int i = 0; i < n; ++i) {
    if (!wanted[model.part_of_vertex[i]]) continue;
    sub.sub_vertex[i] = static_cast<int>(sub.full_vertex.size());
    sub.full_vertex.push_back(i);
  }
  sub.vertices.resize(static_cast<int>(sub.full_vertex.size()), 3);
  for (size_t i = 0; i < sub.full_vertex.size(); ++i)
    sub.vertices.row(i) = vertices.row(sub.full_vertex[i]);
  for (int f = 0; f < model.num_faces(); ++f) {
    const int a = sub.sub_vertex[model.faces(f, 0)], b = sub.sub_vertex[model.faces(f, 1)],
              c = sub.sub_vertex[model.faces(f, 2)];
    if (a >= 0 && b >= 0 && c >= 0) sub.full_face.push_back(f);
  }
  sub.faces.resize(static_cast<int>(sub.full_face.size()), 3);
  for (size_t f = 0; f < sub.full_face.size(); ++f)
    for (int c = 0; c < 3; ++c) sub.faces(f, c) = sub.sub_vertex[model.faces(sub.full_face[f], c)];
  return sub;
}

// ---- real SMPL --------------------------------------------------------------------------

namespace {

// Reads `key` and checks its shape against `expected` (-1 = any size).
NpyArray ReadShaped(const NpzArchive& npz, const std::string& key,
                    const std::vector<int64_t>& expected, const std::string& expected_text) {
  NpyArray a = npz.Read(key);
  bool ok = a.ndim() == static_cast<int>(expected.size());
  for (size_t i = 0; ok && i < expected.size(); ++i)
    if (expected[i] >= 0 && a.shape[i] != expected[i]) ok = false;
  if (!ok)
    throw InputError(npz.where(), key,
                     "has shape " + a.ShapeString() + ", expected " + expected_text);
  for (const double v : a.data)
    if (!std::isfinite(v)) throw InputError(npz.where(), key, "has a non-finite entry");
  return a;
}

}  // namespace

BodyModel LoadSmplNpz(const std::string& path, const NpzReadOptions& options) {
  const NpzArchive npz = NpzArchive::Open(path, options);
  // Report every missing key at once.
  std::string missing;
  for (const char* key :
       {"v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f"})
    if (!npz.Has(key)) missing += (missing.empty() ? "" : ", ") + std::string(key);
  if (!missing.empty())
    throw InputError(path, missing,
                     "missing from the archive (an SMPL .npz needs v_template, shapedirs, "
                     "posedirs, J_regressor, weights, kintree_table, f)");

  BodyModel model;
  model.name =
      "smpl:" +
      path.substr(path.find_last_of('/') == std::string::npos ? 0 : path.find_last_of('/') + 1);
  model.source = path;

  const NpyArray v = ReadShaped(npz, "v_template", {-1, 3}, "(N, 3)");
  const int64_t n = v.shape[0];
  if (n < 3) throw InputError(path, "v_template", "needs at least 3 vertices");
  const std::string N = std::to_string(n);
  model.v_template = Eigen::Map<const VertexMatrix>(v.data.data(), n, 3);

  const NpyArray f = ReadShaped(npz, "f", {-1, 3}, "(F, 3)");
  model.faces.resize(f.shape[0], 3);
  for (int64_t i = 0; i < f.size(); ++i) {
    const double idx = f.data[i];
    if (idx < 0 || idx >= n || idx != std::floor(idx))
      throw InputError(path, "f",
                       "face " + std::to_string(i / 3) + " has vertex index " +
                           std::to_string(static_cast<long long>(idx)) + " outside [0, " + N + ")");
    model.faces(i / 3, i % 3) = static_cast<int>(idx);
  }
  if (model.faces.rows() == 0) throw InputError(path, "f", "has no faces");

  const NpyArray s = ReadShaped(npz, "shapedirs", {n, 3, -1}, "(" + N + ", 3, B)");
  model.shapedirs =
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          s.data.data(), 3 * n, s.shape[2]);

  const NpyArray pd = ReadShaped(npz, "posedirs", {n, 3, kNumPoseBlend}, "(" + N + ", 3, 207)");
  model.posedirs =
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          pd.data.data(), 3 * n, kNumPoseBlend);

  const NpyArray jr = ReadShaped(npz, "J_regressor", {kNumBodyJoints, n}, "(24, " + N + ")");
  std::vector<Eigen::Triplet<double>> triplets;
  for (int64_t i = 0; i < jr.size(); ++i)
    if (jr.data[i] != 0.0)
      triplets.emplace_back(static_cast<int>(i / n), static_cast<int>(i % n), jr.data[i]);
  model.J_regressor.resize(kNumBodyJoints, n);
  model.J_regressor.setFromTriplets(triplets.begin(), triplets.end());

  const NpyArray w = ReadShaped(npz, "weights", {n, kNumBodyJoints}, "(" + N + ", 24)");
  model.weights =
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          w.data.data(), n, kNumBodyJoints);
  for (int64_t i = 0; i < n; ++i) {
    const double sum = model.weights.row(i).sum();
    if (std::abs(sum - 1.0) > 1e-3)
      throw InputError(
          path, "weights",
          "row " + std::to_string(i) + " sums to " + std::to_string(sum) + ", expected 1");
    model.weights.row(i) /= sum;  // remove float32 rounding
  }

  const NpyArray kt = ReadShaped(npz, "kintree_table", {2, kNumBodyJoints}, "(2, 24)");
  for (int k = 0; k < kNumBodyJoints; ++k) {
    const double parent = kt.data[k];
    // SMPL stores the root's parent as -1 or as uint32 4294967295.
    model.parents[k] = (parent < 0 || parent >= kNumBodyJoints) ? -1 : static_cast<int>(parent);
    if (kt.data[kNumBodyJoints + k] != k)
      throw InputError(path, "kintree_table", "row 1 must list the joints 0..23 in order");
    if (model.parents[k] != BodyJointParents()[k])
      throw InputError(path, "kintree_table",
                       "parent of joint " + std::to_string(k) + " (" + BodyJointNames()[k] +
                           ") is " + std::to_string(model.parents[k]) + ", SMPL's is " +
                           std::to_string(BodyJointParents()[k]) + " (not an SMPL model?)");
  }

  std::string error;
  if (!model.IsValid(&error)) throw InputError(path, "", error);
  FinalizeBodyModel(&model);
  return model;
}

BodyModel SelectBodyModel(const std::string& path, const NpzReadOptions& options) {
  if (!path.empty()) {
    try {
      return LoadSmplNpz(path, options);
    } catch (const InputError& e) {
      throw InputError("--body-model", "", e.what());
    }
  }
  const char* env = std::getenv("OANBV_BODY_MODEL");
  if (env && *env) {
    try {
      return LoadSmplNpz(env, options);
    } catch (const InputError& e) {
      throw InputError("OANBV_BODY_MODEL", "", e.what());
    }
  }
  return OpenBodyModel();
}

}  // namespace oanbv
