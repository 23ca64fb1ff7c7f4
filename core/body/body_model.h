// SMPL-structured body model and its forward function (DESIGN.md "The body
// model"). The same type holds the open procedurally generated model
// (core/body/body_template.h) and a real SMPL model loaded from an .npz
// conversion (LoadSmplNpz), so both go through one code path.
//
// Body frame ("SMPL frame"): the model's own frame, as in SMPL: metres,
// y up, z forward (the direction the face looks in the rest pose), x to the
// person's left. The rest pose is SMPL's T-pose (arms out along +-x, palms
// down). The open model puts the pelvis joint at the origin.
// WorldFromSmpl() maps this frame into REP-103 (x forward, y left, z up).
//
// Forward function (SMPL, Loper et al. 2015, Eq. 1-4), in this order:
//   1. shape blend     v_shaped = v_template + shapedirs * betas
//   2. joint regression J = J_regressor * v_shaped
//   3. Rodrigues       R_k = exp(pose_k), k = 0..23 (axis-angle, rad)
//   4. pose blend      v_posed = v_shaped + posedirs * vec(R_k - I, k >= 1)
//   5. forward kinematics G_k = G_parent(k) * [R_k | J_k - J_parent(k)]
//   6. linear blend skinning v = sum_k w_k G_k [I | -J_k] v_posed + transl
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <string>
#include <vector>

#include "core/body/body_parts.h"
#include "core/body/human_estimate.h"
#include "core/body/npz.h"
#include "core/geometry/rigid.h"

namespace oanbv {

inline constexpr int kNumBodyJoints = 24;  // SMPL joints, = kNumBodyParts
inline constexpr int kNumPoseBlend = 207;  // 23 joints x 9 entries of (R - I)
inline constexpr int kNumCocoKeypoints = 17;

// One row per vertex / face (row-major so a vertex matrix maps to SMPL's
// flattened (N*3) layout).
using VertexMatrix = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using FaceMatrix = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

// SMPL's joint names in SMPL order (pelvis, left_hip, ..., right_hand).
// Joint k drives part k of BodyPartNames() (hips = pelvis, leftUpLeg =
// left_hip, ..., leftHandIndex1 = left_hand).
const std::array<std::string, kNumBodyJoints>& BodyJointNames();
// Index of a joint name, or -1.
int BodyJointIndex(const std::string& name);
// SMPL's kinematic tree: parent of each joint, -1 for the pelvis (root).
const std::array<int, kNumBodyJoints>& BodyJointParents();
// True if `joint` == `ancestor` or `ancestor` lies on the path to the root.
bool IsJointInSubtree(int joint, int ancestor);

// ---- COCO-17 keypoints ------------------------------------------------------

// COCO's 17 keypoint names in COCO order (nose, left_eye, ..., right_ankle).
const std::array<std::string, kNumCocoKeypoints>& CocoKeypointNames();

// Where a keypoint is read from: a surface vertex (nose, eyes, ears) or an
// SMPL joint (shoulders, elbows, wrists, hips, knees, ankles).
struct KeypointSource {
  enum class Kind { kVertex, kJoint };
  Kind kind = Kind::kJoint;
  int index = 0;  // vertex index or joint index
};

// ---- CIHP-style coarse groups -------------------------------------------------

// The coarse groups a part classifier predicts. Every one of the 24 parts is
// in exactly one group (the neck counts as head).
enum class CoarsePart {
  kHead,
  kTorso,
  kUpperArms,
  kLowerArms,
  kHands,
  kUpperLegs,
  kLowerLegs,
  kFeet
};
inline constexpr int kNumCoarseParts = 8;
const std::array<CoarsePart, kNumCoarseParts>& AllCoarseParts();
const char* ToString(CoarsePart group);  // "head", "torso", "upper_arms", ...
// Parses ToString's names; false if unknown.
bool CoarsePartFromString(const std::string& name, CoarsePart* group);
// Part indices (BodyPartNames() order) of a group, ascending.
std::vector<int> PartsOfGroup(CoarsePart group);
// The group a part belongs to.
CoarsePart GroupOfPart(int part);

// ---- the model ------------------------------------------------------------------

struct BodyModel {
  std::string name;    // "oanbv-open-v1" or "smpl:<file>"
  std::string source;  // "procedural" or the .npz path

  VertexMatrix v_template;  // N x 3, m, rest pose, body frame
  FaceMatrix faces;         // F x 3, counter-clockwise seen from outside
  // 3N x B: column b is the per-vertex offset (m per unit beta_b) in SMPL's
  // flattened layout (row 3 i + c is coordinate c of vertex i).
  Eigen::MatrixXd shapedirs;
  // 3N x 207 pose correctives, or 3N x 0 when the model has none.
  Eigen::MatrixXd posedirs;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J_regressor;  // 24 x N
  Eigen::MatrixXd weights;                                   // N x 24, rows sum to 1
  std::array<int, kNumBodyJoints> parents{};                 // = BodyJointParents()

  // Derived, filled by FinalizeBodyModel():
  std::vector<int> part_of_vertex;  // N, argmax of the weights (a partition)
  std::array<KeypointSource, kNumCocoKeypoints> keypoints{};

  int num_vertices() const { return static_cast<int>(v_template.rows()); }
  int num_faces() const { return static_cast<int>(faces.rows()); }
  int num_betas() const { return static_cast<int>(shapedirs.cols()); }
  bool has_pose_blend() const { return posedirs.cols() == kNumPoseBlend; }

  // Checks every array's shape, index range, finiteness, weight rows summing
  // to 1 (within 1e-4) and the kinematic tree. Fills `error` on failure.
  bool IsValid(std::string* error) const;
};

// Fills part_of_vertex (argmax of weights, ties to the lower index) and the
// keypoint sources. For a 6890-vertex model (SMPL topology) the face
// keypoints are SMPL's usual vertex ids; otherwise the head vertex nearest
// to fixed offsets from the head joint.
void FinalizeBodyModel(BodyModel* model);

// SMPL parameters for the forward function.
struct BodyParams {
  // Shape coefficients. Entries beyond model.num_betas() are ignored (a
  // 10-beta estimate poses a 2-beta model); missing ones count as 0.
  std::vector<double> betas;
  // Axis-angle (rad) per joint in SMPL order, in the parent joint's frame;
  // pose[0] is the global orientation of the pelvis in the body frame.
  std::array<Eigen::Vector3d, kNumBodyJoints> pose;
  Eigen::Vector3d transl = Eigen::Vector3d::Zero();  // m, added last

  BodyParams() { pose.fill(Eigen::Vector3d::Zero()); }
};

// From the capture format's SMPL parameters (global_orient + 69 body_pose).
BodyParams BodyParamsFromSmpl(const SmplParams& smpl);
SmplParams SmplFromBodyParams(const BodyParams& params);

struct PosedBody {
  VertexMatrix vertices;                                    // N x 3, body frame
  std::array<Eigen::Vector3d, kNumBodyJoints> joints;       // posed joints, m
  std::array<Eigen::Vector3d, kNumBodyJoints> rest_joints;  // J after shape blend
  // Rigid transform of each joint's frame (rotation R_global, origin at the
  // posed joint), body frame from joint frame.
  std::array<Rigid3d, kNumBodyJoints> body_from_joint;
};

// The forward function (steps 1-6 above). Throws InputError if `params`
// has a non-finite entry.
PosedBody PoseBody(const BodyModel& model, const BodyParams& params);

// The 17 COCO keypoints of a posed body (m, body frame), COCO order.
std::array<Eigen::Vector3d, kNumCocoKeypoints> CocoKeypoints(const BodyModel& model,
                                                             const PosedBody& posed);

// The 17 COCO keypoints of a mesh with the model's topology (N x 3, any
// frame): face keypoints are its vertices, joint keypoints J_regressor
// applied to it (SMPL's usual regression of joints from a posed mesh; for a
// rigidly moved PoseBody output it equals CocoKeypoints moved alike, to the
// regressor's accuracy). Throws InputError when the row count is not N.
std::array<Eigen::Vector3d, kNumCocoKeypoints> CocoKeypointsOfMesh(const BodyModel& model,
                                                                   const VertexMatrix& vertices);

// ---- rotations ------------------------------------------------------------------

// Rodrigues' formula: axis-angle (rad) -> rotation matrix, accurate near 0
// (Taylor series below 1e-4 rad) and at pi.
Eigen::Matrix3d AxisAngleToRotation(const Eigen::Vector3d& axis_angle);
// Inverse: rotation -> axis-angle with angle in [0, pi]; accurate near 0 and
// near pi (where the axis is read from R + I).
Eigen::Vector3d RotationToAxisAngle(const Eigen::Matrix3d& rotation);
// exp(a) * exp(b) as axis-angle ("first b, then a" in the parent frame).
Eigen::Vector3d ComposeAxisAngle(const Eigen::Vector3d& a, const Eigen::Vector3d& b);

// REP-103 world (x forward, y left, z up) from the SMPL body frame (x left,
// y up, z forward): x_world = z_smpl, y_world = x_smpl, z_world = y_smpl.
Rigid3d WorldFromSmpl();

// ---- parts ---------------------------------------------------------------------

// Vertices and faces of a set of parts. A face is kept when all three of its
// vertices are in the set. full_vertex[i] is the index in the full mesh of
// submesh vertex i, full_face[f] likewise for faces; sub_vertex maps a full
// index to the submesh index or -1.
struct PartSubmesh {
  VertexMatrix vertices;
  FaceMatrix faces;
  std::vector<int> full_vertex;
  std::vector<int> full_face;
  std::vector<int> sub_vertex;
};
// `vertices` are the (posed or rest) vertices of `model`. Throws InputError
// for a part index outside [0, 24) or a vertex count that does not match.
PartSubmesh ExtractPartSubmesh(const BodyModel& model, const VertexMatrix& vertices,
                               const std::vector<int>& parts);

// ---- real SMPL ------------------------------------------------------------------

// Loads an .npz conversion of an official SMPL model with keys v_template
// (N,3), shapedirs (N,3,B), posedirs (N,3,207), J_regressor (24,N), weights
// (N,24), kintree_table (2,24) and f (F,3). Throws InputError naming the file
// and key on a missing key, wrong shape, bad index or corrupt archive, or
// one larger than `options` allow (checked before anything is inflated).
BodyModel LoadSmplNpz(const std::string& path, const NpzReadOptions& options = NpzReadOptions());

// The model the CLI and the simulator use: `path` if non-empty, else the
// file named by $OANBV_BODY_MODEL if set, else the open model. Errors name
// the flag or the environment variable.
BodyModel SelectBodyModel(const std::string& path,
                          const NpzReadOptions& options = NpzReadOptions());

}  // namespace oanbv
