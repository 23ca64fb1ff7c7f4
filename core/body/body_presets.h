// Pose presets for people found in triage, and seeded random poses within
// joint limits. Poses are SMPL axis-angle vectors (core/body/body_model.h) in the
// SMPL body frame (x left, y up, z forward); PlaceOnGround puts the posed
// body on the ground plane y = 0 of that frame.
//
// Sign conventions of the joint rotations (rest pose = T-pose), used by the
// presets and the limits: hip flexion (thigh forward) is -x, knee flexion
// +x, ankle plantar flexion +x, trunk/neck forward bend +x, left arm down
// -z (right arm down +z), left arm forward -y (right +y), left elbow
// flexion -y (right +y). Right-side limits are the left ones mirrored
// through the sagittal plane: (x, y, z) -> (x, -y, -z).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>

#include "core/body/body_model.h"

namespace oanbv {

enum class BodyPreset {
  kStanding,
  kWalking,
  kSitting,
  kKneeling,
  kCrouching,
  kLyingSupine,
  kLyingProne,
  kLyingSide,
  kArmRaised
};
inline constexpr int kNumBodyPresets = 9;
const std::array<BodyPreset, kNumBodyPresets>& AllBodyPresets();
// "standing", "walking", "sitting", "kneeling", "crouching", "lying_supine",
// "lying_prone", "lying_side", "arm_raised".
const char* ToString(BodyPreset preset);
bool BodyPresetFromString(const std::string& name, BodyPreset* preset);

// The preset's joint rotations (betas empty, transl zero). "sitting" is
// sitting on the ground with the legs forward; "lying_side" lies on the
// right side in a recovery-like position.
BodyParams PresetPose(BodyPreset preset);

// Joint limits as a box on each joint's axis-angle components (rad).
struct JointLimits {
  Eigen::Vector3d lo = Eigen::Vector3d::Zero();
  Eigen::Vector3d hi = Eigen::Vector3d::Zero();
};
// Per joint in SMPL order; the pelvis (global orientation) is fixed at 0.
const std::array<JointLimits, kNumBodyJoints>& BodyJointLimits();
// True if every joint of `params` (except the pelvis) lies in its box,
// enlarged by `tolerance` rad.
bool WithinJointLimits(const BodyParams& params, double tolerance = 1e-9);

struct RandomPoseOptions {
  // Fraction of each limit interval used, centred on the interval's point
  // nearest to the rest pose (1 = the full box, 0 = rest pose).
  double range_scale = 1.0;
  bool random_yaw = false;  // also turn the whole body about the up axis, [-pi, pi)

  bool IsValid(std::string* error) const;
};

// A pose drawn uniformly from the (scaled) joint-limit boxes with
// std::mt19937(seed); the same seed gives the same pose on every platform
// (the generator's raw 32-bit output is mapped to [0, 1) by hand).
BodyParams RandomPose(uint32_t seed, const RandomPoseOptions& options = {});

// Sets params->transl so that the posed body's lowest vertex is at y = 0 and
// its pelvis joint at x = z = 0 (SMPL frame). Returns the posed body.
PosedBody PlaceOnGround(const BodyModel& model, BodyParams* params);

}  // namespace oanbv
