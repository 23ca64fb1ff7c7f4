// Which body parts a candidate view would show, predicted before the move
// from the aligned mesh and the evaluator's own occlusion test
// (core/planning/evaluator.h, the options the plan scores with).
//
// For a candidate with camera pose world_from_camera and the body structure
// of TargetState (part_of_mesh_vertex, keypoints_in_world):
//   a mesh vertex or keypoint is predicted visible iff it is in the image
//   (the in-image test of n_in) and not occluded (the occlusion test of
//   n_occ, from the same eye, by the same scene points);
//   region share = predicted-visible vertices of the region / vertices of
//     the region (the whole region, in frame or not);
//   predicted R_vis = predicted-visible COCO keypoints / 17, the paper's
//     R_vis (Sec. IV metrics) before the move. Like the paper's R_vis and
//     the simulator's oracle (datasets/sim_oracle.h), a keypoint is hidden
//     by the scene, not by the person's own body: keypoints are joints
//     inside the body;
//   face visible = the nose is predicted visible and the face turns
//     towards the camera: (nose - mid-ear) . (eye - nose) > 0. The body's
//     own occlusion is what decides a face, so it is tested here.
// With the default occluders (P_bg) the regions, too, count occlusion by
// the scene only: a region in plain view scores 1 although its far side is
// hidden by the body itself.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/geometry/cancel.h"
#include "core/perception/target_state.h"
#include "core/planning/evaluator.h"

namespace oanbv {

// Coarse regions an operator names: each of the 24 parts is in one.
enum class BodyRegion { kHead, kTorso, kLeftArm, kRightArm, kLeftLeg, kRightLeg };
inline constexpr int kNumBodyRegions = 6;
// "head" (neck and head), "torso" (hips, spine, chest, shoulders),
// "left_arm", "right_arm" (upper arm to hand), "left_leg", "right_leg"
// (thigh to toes).
const char* ToString(BodyRegion region);
bool FromString(const std::string& name, BodyRegion* region);
// The region of a part (BodyPartNames() index, 0..23).
BodyRegion RegionOfPart(int part);

struct BodyVisibility {
  std::array<double, kNumBodyRegions> region_share{};  // in [0, 1], BodyRegion order
  std::uint32_t keypoints = 0;                         // bit k: COCO keypoint k visible
  bool face = false;                                   // see the header comment
  int num_keypoints() const;
  double r_vis() const;  // num_keypoints() / 17
  // e.g. "face; head 100 %, torso 84 %, left arm 0 %, ...; 12 of 17 keypoints"
  std::string Describe() const;
  // {"head": share, ..., "right_leg": share, "face": bool, "keypoints":
  // [COCO indices], "r_vis": r} (docs/PLAN_SCHEMA.md); shares rounded to
  // 1e-4. FromJson reads it back (r_vis is derived) and throws InputError
  // naming the field on malformed input.
  nlohmann::json ToJson() const;
  static BodyVisibility FromJson(const nlohmann::json& j);
};

// Predicts for candidates of one target. Builds the evaluator's scene index
// once (constructor); Predict is then cheap per candidate. Throws
// InputError as OaNbvScorer does, and when the state's body structure is
// missing or inconsistent (HasBodyStructure false).
class BodyVisibilityPredictor {
 public:
  BodyVisibilityPredictor(const TargetState& state, const PinholeCamera& camera,
                          const EvaluatorOptions& options);
  ~BodyVisibilityPredictor();
  BodyVisibilityPredictor(BodyVisibilityPredictor&&) noexcept;
  BodyVisibilityPredictor& operator=(BodyVisibilityPredictor&&) noexcept;

  BodyVisibility Predict(const Candidate& candidate) const;
  // One per candidate, input order; polls `cancel` between candidates.
  std::vector<BodyVisibility> PredictAll(const std::vector<Candidate>& candidates,
                                         const CancelToken* cancel = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// True iff the state carries one part label (0..23) per mesh vertex and the
// 17 keypoints.
bool HasBodyStructure(const TargetState& state);

}  // namespace oanbv
