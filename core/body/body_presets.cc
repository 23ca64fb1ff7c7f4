#include "core/body/body_presets.h"

#include <cmath>
#include <random>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

using Eigen::Vector3d;

constexpr double kDeg = M_PI / 180.0;

Vector3d X(double deg) { return {deg * kDeg, 0, 0}; }
Vector3d Y(double deg) { return {0, deg * kDeg, 0}; }
Vector3d Z(double deg) { return {0, 0, deg * kDeg}; }
// Right-side counterpart of a left-side rotation (mirror through x = 0).
Vector3d Mirror(const Vector3d& aa) { return {aa.x(), -aa.y(), -aa.z()}; }
// Rotation `first`, then `second` (both in the parent frame).
Vector3d Then(const Vector3d& first, const Vector3d& second) {
  return ComposeAxisAngle(second, first);
}

// Joint indices (SMPL order).
enum : int {
  kPelvis = 0,
  kLHip = 1,
  kRHip = 2,
  kSpine1 = 3,
  kLKnee = 4,
  kRKnee = 5,
  kSpine2 = 6,
  kLAnkle = 7,
  kRAnkle = 8,
  kSpine3 = 9,
  kLFoot = 10,
  kRFoot = 11,
  kNeck = 12,
  kLCollar = 13,
  kRCollar = 14,
  kHead = 15,
  kLShoulder = 16,
  kRShoulder = 17,
  kLElbow = 18,
  kRElbow = 19,
  kLWrist = 20,
  kRWrist = 21,
  kLHand = 22,
  kRHand = 23
};

// Arms hanging at the sides, elbows slightly bent.
void ArmsDown(BodyParams* p) {
  p->pose[kLShoulder] = Z(-78);
  p->pose[kRShoulder] = Mirror(p->pose[kLShoulder]);
  p->pose[kLElbow] = Y(-10);
  p->pose[kRElbow] = Mirror(p->pose[kLElbow]);
}

}  // namespace

const std::array<BodyPreset, kNumBodyPresets>& AllBodyPresets() {
  static const std::array<BodyPreset, kNumBodyPresets> all = {
      BodyPreset::kStanding,   BodyPreset::kWalking,   BodyPreset::kSitting,
      BodyPreset::kKneeling,   BodyPreset::kCrouching, BodyPreset::kLyingSupine,
      BodyPreset::kLyingProne, BodyPreset::kLyingSide, BodyPreset::kArmRaised};
  return all;
}

const char* ToString(BodyPreset preset) {
  switch (preset) {
    case BodyPreset::kStanding:
      return "standing";
    case BodyPreset::kWalking:
      return "walking";
    case BodyPreset::kSitting:
      return "sitting";
    case BodyPreset::kKneeling:
      return "kneeling";
    case BodyPreset::kCrouching:
      return "crouching";
    case BodyPreset::kLyingSupine:
      return "lying_supine";
    case BodyPreset::kLyingProne:
      return "lying_prone";
    case BodyPreset::kLyingSide:
      return "lying_side";
    case BodyPreset::kArmRaised:
      return "arm_raised";
  }
  return "?";
}

bool BodyPresetFromString(const std::string& name, BodyPreset* preset) {
  for (const BodyPreset p : AllBodyPresets())
    if (name == ToString(p)) {
      *preset = p;
      return true;
    }
  return false;
}

BodyParams PresetPose(BodyPreset preset) {
  BodyParams p;
  switch (preset) {
    case BodyPreset::kStanding:
      ArmsDown(&p);
      break;
    case BodyPreset::kWalking:
      // Left leg forward, right leg pushing off; arms swing opposite.
      p.pose[kLHip] = X(-25);
      p.pose[kRHip] = X(12);
      p.pose[kLKnee] = X(10);
      p.pose[kRKnee] = X(35);
      p.pose[kLAnkle] = X(-5);
      p.pose[kRAnkle] = X(12);
      p.pose[kLShoulder] = Then(Z(-78), X(18));
      p.pose[kRShoulder] = Then(Mirror(Z(-78)), X(-22));
      p.pose[kLElbow] = Y(-15);
      p.pose[kRElbow] = Mirror(Y(-30));
      break;
    case BodyPreset::kSitting:
      // On the ground, legs forward with the knees a little up, hands on
      // the ground beside and behind the hips.
      p.pose[kLHip] = Then(Z(6), X(-85));
      p.pose[kRHip] = Mirror(p.pose[kLHip]);
      p.pose[kLKnee] = X(25);
      p.pose[kRKnee] = X(25);
      p.pose[kSpine1] = X(-5);
      p.pose[kLShoulder] = Then(Z(-72), X(22));
      p.pose[kRShoulder] = Mirror(p.pose[kLShoulder]);
      p.pose[kLElbow] = Y(-5);
      p.pose[kRElbow] = Mirror(p.pose[kLElbow]);
      p.pose[kLWrist] = Z(30);
      p.pose[kRWrist] = Mirror(p.pose[kLWrist]);
      break;
    case BodyPreset::kKneeling:
      // Upright on both knees, shins and insteps on the ground.
      p.pose[kLHip] = X(-5);
      p.pose[kRHip] = X(-5);
      p.pose[kLKnee] = X(95);
      p.pose[kRKnee] = X(95);
      p.pose[kLAnkle] = X(40);
      p.pose[kRAnkle] = X(40);
      ArmsDown(&p);
      break;
    case BodyPreset::kCrouching:
      // Deep squat, knees apart, forearms reaching forward over the knees.
      p.pose[kLHip] = Then(Z(18), X(-100));
      p.pose[kRHip] = Mirror(p.pose[kLHip]);
      p.pose[kLKnee] = X(120);
      p.pose[kRKnee] = X(120);
      p.pose[kLAnkle] = X(-20);
      p.pose[kRAnkle] = X(-20);
      p.pose[kSpine1] = X(8);
      p.pose[kSpine2] = X(8);
      p.pose[kSpine3] = X(6);
      p.pose[kNeck] = X(-15);
      p.pose[kLShoulder] = Then(Z(-45), Y(-55));
      p.pose[kRShoulder] = Mirror(p.pose[kLShoulder]);
      p.pose[kLElbow] = Y(-25);
      p.pose[kRElbow] = Mirror(p.pose[kLElbow]);
      break;
    case BodyPreset::kLyingSupine:
      // On the back: the body's up axis turned to -z, the face to +y.
      p.pose[kPelvis] = X(-90);
      ArmsDown(&p);
      p.pose[kLShoulder] = Z(-70);
      p.pose[kRShoulder] = Mirror(p.pose[kLShoulder]);
      break;
    case BodyPreset::kLyingProne:
      // Face down, head turned to the left, arms along the body.
      p.pose[kPelvis] = X(90);
      ArmsDown(&p);
      p.pose[kLShoulder] = Z(-70);
      p.pose[kRShoulder] = Mirror(p.pose[kLShoulder]);
      p.pose[kNeck] = Y(35);
      p.pose[kHead] = Y(30);
      break;
    case BodyPreset::kLyingSide:
      // On the right side (recovery-like): upper leg bent forward, lower arm
      // forward, upper arm bent in front of the chest.
      p.pose[kPelvis] = Z(90);
      p.pose[kLHip] = X(-60);
      p.pose[kLKnee] = X(80);
      p.pose[kRHip] = X(-15);
      p.pose[kRKnee] = X(20);
      p.pose[kRShoulder] = Y(80);
      p.pose[kRElbow] = Y(20);
      p.pose[kLShoulder] = Then(Z(-60), Y(-45));
      p.pose[kLElbow] = Y(-70);
      break;
    case BodyPreset::kArmRaised:
      // Standing, right arm raised overhead (calling for help).
      ArmsDown(&p);
      p.pose[kRShoulder] = Mirror(Z(75));
      p.pose[kRElbow] = Mirror(Y(-10));
      break;
  }
  return p;
}

const std::array<JointLimits, kNumBodyJoints>& BodyJointLimits() {
  static const std::array<JointLimits, kNumBodyJoints> limits = [] {
    std::array<JointLimits, kNumBodyJoints> L;
    auto set = [&](int j, Vector3d lo, Vector3d hi) { L[j] = {lo, hi}; };
    const Vector3d spine_lo(-0.15, -0.20, -0.15), spine_hi(0.35, 0.20, 0.15);
    set(kSpine1, spine_lo, spine_hi);
    set(kSpine2, spine_lo, spine_hi);
    set(kSpine3, spine_lo, spine_hi);
    set(kNeck, {-0.40, -0.70, -0.35}, {0.60, 0.70, 0.35});
    set(kHead, {-0.30, -0.60, -0.30}, {0.40, 0.60, 0.30});
    // Left side; the right side is mirrored below.
    set(kLHip, {-2.00, -0.50, -0.20}, {0.35, 0.50, 0.70});
    set(kLKnee, {0.00, -0.05, -0.05}, {2.20, 0.05, 0.05});
    set(kLAnkle, {-0.35, -0.30, -0.20}, {0.70, 0.30, 0.20});
    set(kLFoot, {-0.30, -0.05, -0.05}, {0.50, 0.05, 0.05});
    set(kLCollar, {-0.15, -0.20, -0.20}, {0.15, 0.15, 0.35});
    set(kLShoulder, {-0.80, -1.40, -1.45}, {0.80, 0.50, 1.45});
    set(kLElbow, {-0.30, -2.40, -0.05}, {0.30, 0.00, 0.05});
    set(kLWrist, {-0.60, -0.30, -0.80}, {0.60, 0.30, 0.70});
    set(kLHand, {-0.10, -0.10, -0.90}, {0.10, 0.10, 0.20});
    for (const int left :
         {kLHip, kLKnee, kLAnkle, kLFoot, kLCollar, kLShoulder, kLElbow, kLWrist, kLHand}) {
      const Vector3d lo = L[left].lo, hi = L[left].hi;
      L[left + 1] = {Vector3d(lo.x(), -hi.y(), -hi.z()), Vector3d(hi.x(), -lo.y(), -lo.z())};
    }
    return L;
  }();
  return limits;
}

bool WithinJointLimits(const BodyParams& params, double tolerance) {
  const auto& L = BodyJointLimits();
  for (int j = 1; j < kNumBodyJoints; ++j)
    for (int c = 0; c < 3; ++c)
      if (params.pose[j][c] < L[j].lo[c] - tolerance || params.pose[j][c] > L[j].hi[c] + tolerance)
        return false;
  return true;
}

bool RandomPoseOptions::IsValid(std::string* error) const {
  if (!(range_scale >= 0.0 && range_scale <= 1.0)) {
    if (error) *error = "range_scale must be in [0, 1]";
    return false;
  }
  return true;
}

BodyParams RandomPose(uint32_t seed, const RandomPoseOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("random pose options", "range_scale", error);
  std::mt19937 rng(seed);
  auto uniform = [&rng]() { return static_cast<double>(rng()) / 4294967296.0; };  // [0, 1)
  const auto& L = BodyJointLimits();
  BodyParams p;
  for (int j = 1; j < kNumBodyJoints; ++j)
    for (int c = 0; c < 3; ++c) {
      const double lo = L[j].lo[c], hi = L[j].hi[c];
      const double centre = std::clamp(0.0, lo, hi);
      const double a = centre + options.range_scale * (lo - centre);
      const double b = centre + options.range_scale * (hi - centre);
      p.pose[j][c] = a + (b - a) * uniform();
    }
  if (options.random_yaw) p.pose[0] = Vector3d(0, -M_PI + 2 * M_PI * uniform(), 0);
  return p;
}

PosedBody PlaceOnGround(const BodyModel& model, BodyParams* params) {
  params->transl.setZero();
  PosedBody posed = PoseBody(model, *params);
  const double min_y = posed.vertices.col(1).minCoeff();
  params->transl = Vector3d(-posed.joints[0].x(), -min_y, -posed.joints[0].z());
  posed.vertices.rowwise() += params->transl.transpose();
  for (int k = 0; k < kNumBodyJoints; ++k) {
    posed.joints[k] += params->transl;
    posed.body_from_joint[k].translation() = posed.joints[k];
  }
  return posed;
}

}  // namespace oanbv
