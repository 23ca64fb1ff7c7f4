// Why a bench step fails, from ground truth (app/experiments/benchmark.h).
//
// A step k >= 1 of the render-evaluate-move loop gets exactly one cause when
// its new view is not detected (BenchRow::success == false) or its pose is in
// collision; a detected, collision-free step and iteration 0 get none (the
// CSV column `cause` is empty). The cause is computed from what the
// simulator knows (the visibility oracle, the scene, the true mesh) and what
// the step's plan saw (the target state it scored, its P_bg, the elevation
// map of its capture, its candidates); nothing is guessed from the scores.
//
// Terms (all from the NEW view unless said otherwise; k = min_keypoints and
// a_min = min_area of the detector model, BenchOptions::detector):
//   n_in_view    COCO keypoints in front of the camera within range and inside
//                the image (VisibilityOracle::Keypoints, in_view);
//   n_visible    those of them whose line of sight meets no scene triangle;
//   A            person pixels / image pixels (rendered instance ids);
//   framed       n_in_view >= k: enough of the body is in the image for a
//                detection if nothing hid it;
//   good view    the person mask was written (SimObservation::person_detected),
//                n_visible >= k and A >= a_min: the detector model's rule, so
//                the model detector never fails on a good view;
//   seen point   a point the step's scorer was given: the target state's P_bg
//                (for OA-NBV with +map, the elevation map's occluder points
//                are part of it, core/planning/map_occluders.h);
//   unseen line of sight  of an occluded keypoint (in view, not visible): no
//                seen point lies within seen_radius_m of the segment camera
//                centre -> keypoint, leaving out the last keypoint_clearance_m
//                at the keypoint (the ground the person lies on);
//   estimate error  of the target state the step planned on (the latest
//                estimate, possibly from an earlier view): the distance of
//                its centroid (aligned-mesh vertex mean) from the true mesh's
//                vertex mean, m, and its MPVPE, mm;
//   unmapped distance  from the executed base (x, y) to the centre of the
//                nearest cell of the step's elevation map (the map of the
//                capture the plan was made on) with no data, a cell outside
//                the grid counting as no data, m.
//
// Causes, in priority order (the first that applies is the cause):
//   collision        the executed pose is in collision
//                    (SimObservation::pose_in_collision: the base over a step
//                    higher than step_height, the base point or the camera
//                    inside a solid); also for a detected view;
//   no_move          no candidate was chosen (no target estimate yet, or no
//                    eligible candidate): the robot stayed and the view there
//                    failed;
//   detector_failed  a good view that the deciding detector (HOG) rejected;
//                    n/a with the model detector, which decides by the same
//                    rule;
//   estimate_wrong   estimate error: centroid >= max_centroid_error_m or
//                    MPVPE >= max_mpvpe_mm;
//   pitch_missed     not framed; the move was an elevation-map base; none of
//                    the sampled pitches at that base (the step's candidates
//                    with its position_index) frames the person, while a pitch
//                    of the robot's pitch range (a grid of pitch_step_rad, both
//                    ends included) does. n/a for shell candidates;
//   cropped          not framed (any other case: a sampled pitch at the base
//                    framed the person and another was chosen, or no pitch of
//                    the range frames it from there);
//   border           framed, occluded (n_visible < k), most occluded lines of
//                    sight unseen (at least half of them), and the unmapped
//                    distance is <= footprint_radius + border_margin_m. n/a for
//                    free cameras (shell candidates by default: no base);
//   occluded_unseen  framed, occluded, at least half of the occluded lines of
//                    sight unseen: the view is hidden by something the step's
//                    capture did not see;
//   occluded_seen    framed, occluded, most occluded lines of sight pass a seen
//                    point: the scorer had the occluder and chose the view;
//   too_small        framed, n_visible >= k, but A < a_min or no mask: too few
//                    person pixels (far away, or the body hidden between
//                    visible keypoints);
//   other            none of the above (a failing step whose view is good under
//                    the model detector's rule, which cannot happen with the
//                    model deciding; counted, not hidden).
// Thresholds are set a priori in StepCauseOptions; a threshold is never tuned
// on the counts it produces.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/geometry/rigid.h"
#include "core/perception/target_state.h"
#include "core/planning/candidates.h"
#include "core/planning/elevation_map.h"
#include "core/planning/robot.h"

namespace oanbv {

class Simulator;        // datasets/simulator.h
struct SimObservation;  // datasets/simulator.h

enum class StepCause {
  kNone,  // a detected, collision-free step (empty in the CSV)
  kCollision,
  kNoMove,
  kDetectorFailed,
  kEstimateWrong,
  kPitchMissed,
  kCropped,
  kBorder,
  kOccludedUnseen,
  kOccludedSeen,
  kTooSmall,
  kOther,
};
// "" | "collision" | "no_move" | "detector_failed" | "estimate_wrong" |
// "pitch_missed" | "cropped" | "border" | "occluded_unseen" |
// "occluded_seen" | "too_small" | "other"
const char* ToString(StepCause cause);
bool FromString(const std::string& text, StepCause* cause);
// Every cause but kNone, in priority order.
const std::vector<StepCause>& AllStepCauses();

struct StepCauseOptions {
  // Estimate error above which the target estimate is "wrong". 0.5 m: at
  // 2 m (the nearest shell) a view aimed at the estimate then has the
  // person's centre about 14 degrees off axis, half the camera's half field
  // of view. 500 mm MPVPE: a mean vertex error of a third of a body length.
  // The centroid error is at most the MPVPE (the mean of the vertex errors'
  // vectors against the mean of their lengths), so at these values the
  // MPVPE decides; the centroid threshold matters only when set lower.
  double max_centroid_error_m = 0.5;
  double max_mpvpe_mm = 500.0;
  // A seen point within this distance of a line of sight blocks it, m: 2.5x
  // the evaluator's point footprint (EvaluatorOptions::point_radius, 0.02 m),
  // slack for the cloud's spacing at 320 x 240.
  double seen_radius_m = 0.05;
  // The last part of a line of sight at the keypoint that is not searched
  // for seen points, m (the ground and objects the person touches).
  double keypoint_clearance_m = 0.15;
  // "At the border": an unmapped cell within footprint_radius + this, m
  // (two cells of the 0.06 m map).
  double border_margin_m = 0.12;
  // Pitch grid over the robot's pitch range for "pitch_missed", rad.
  double pitch_step_rad = 0.05;
  bool IsValid(std::string* error) const;
};

// What the classification uses, gathered by GatherStepEvidence (or set by
// hand in tests). Counts < 0 mean "not available".
struct StepEvidence {
  // The detector model's thresholds the step is judged by.
  int min_keypoints = 3;
  double min_area = 0.002;
  // Outcome of the step.
  bool success = false;       // the deciding detector's verdict (BenchRow::success)
  bool in_collision = false;  // SimObservation::pose_in_collision
  bool moved = false;         // a candidate was chosen (BenchRow::chosen >= 0)
  // Ground truth of the new view.
  bool person_mask = false;  // SimObservation::person_detected
  int n_in_view = 0, n_visible = 0;
  double area = 0;
  // The estimate the step planned on (has_estimate false: none).
  bool has_estimate = false;
  double centroid_error_m = 0, mpvpe_mm = -1;
  // Pitches at the chosen base (pitch_applicable: an elevation candidate):
  // how many of the sampled ones, and of the range grid, frame the person.
  bool pitch_applicable = false;
  int sampled_pitches = 0, sampled_framing = 0;
  int range_pitches = 0, range_framing = 0;
  // Occluded keypoints (in view, not visible) and those with an unseen line of sight.
  int n_occluded = 0, n_occluded_unseen = 0;
  // The executed base (border_applicable: a robot pose and the step had a map).
  bool border_applicable = false;
  double unmapped_distance_m = 0;
  double footprint_radius = 0.35;
};

struct StepCauseResult {
  StepCause cause = StepCause::kNone;
  std::string detail;  // one line with the numbers that decided it
};

// The rule above on gathered evidence.
StepCauseResult ClassifyStep(const StepEvidence& evidence, const StepCauseOptions& options);

// What the step planned on and did, as the loop knows it.
struct StepPlanInfo {
  bool moved = false;
  bool free_camera = false;             // the move was a free camera (shell_free)
  Candidate chosen;                     // valid when moved
  std::vector<double> sampled_pitches;  // pitches of the chosen base's candidates
  const TargetState* state = nullptr;   // the state planned on; null: none
  const std::vector<Eigen::Vector3f>* seen_points = nullptr;  // the scorer's P_bg
  const ElevationMap* step_map = nullptr;  // the step's capture's map; null: none
  RobotModel robot;
};

// Evidence of one step: the new observation `ob` (made after the move
// described by `plan`) against the simulator's ground truth. `success` is the
// deciding detector's verdict on `ob`.
StepEvidence GatherStepEvidence(const Simulator& sim, const SimObservation& ob,
                                const StepPlanInfo& plan, bool success, int min_keypoints,
                                double min_area, const StepCauseOptions& options);

// Distance from world (x, y) to the centre of the nearest cell of `map`
// without data within `search_m` (cells outside the grid count as no data),
// m; search_m + resolution when there is none that near.
double UnmappedDistance(const ElevationMap& map, const Eigen::Vector2d& xy_in_world,
                        double search_m);

// Of the segments camera -> keypoint, how many have no point of `seen`
// within `radius` m, leaving out the last `clearance` m at the keypoint.
int CountUnseenLinesOfSight(const Eigen::Vector3d& camera_in_world,
                            const std::vector<Eigen::Vector3d>& keypoints_in_world,
                            const std::vector<Eigen::Vector3f>& seen, double radius,
                            double clearance);

}  // namespace oanbv
