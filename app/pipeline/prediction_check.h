// Predicted vs actual after a move: what the plan said the approved view
// would show of the person, against what the capture taken there shows.
//
// A move is a plan P of a session with a goal (its latest decision is an
// approve or override, GoalOf) followed in the same session by a plan Q of
// another capture: Q's capture is the robot's view after the move. For it:
//
//   predicted (P's stored plan, the candidate the goal names;
//     core/planning/body_visibility.h): the COCO keypoints predicted
//     visible, whether the face is, and the visible share
//     S_v * S_o = (n_in - n_occ) / n_m (Eq. 3). A custom viewpoint has
//     scores (so a visible share) but no body prediction.
//   observed (ObserveCapture on Q's run, stored with Q): the same
//     quantities for Q's own camera (its world_from_camera) and Q's target
//     (the estimate aligned to Q's points, M_aligned), with what hides the
//     body read from Q's own image: a mesh vertex or keypoint is seen iff
//     it is in the image (the in-image test of n_in) and lands on a person
//     pixel of Q's segmentation (within kMaskSlackPx). The visible share is
//     then seen vertices / n_m, and the face test is the prediction's.
//     Also the paper's normalized target area A = person-mask pixels /
//     image pixels (Sec. IV). Like the prediction and the paper's R_vis,
//     the person's own body does not hide a keypoint.
//     Why not the planner's occlusion test from Q's camera: P_bg holds the
//     person's own outline (the eroded mask border, mask noise), which lies
//     nearer than the joints inside the body and hides them from the very
//     camera that saw them. On the simulated view the review test moves
//     to (tests/app/prediction_check_test.cc), where the simulator's ray
//     caster sees all 17 keypoints, that test saw 10 and the mask sees 15.
//     The keypoints are the aligned estimate's, not a 2D detector's.
//   held iff observed keypoints >= predicted keypoints - 2 and (the face
//     was not predicted, or it is observed) (PredictionHeld). Two
//     keypoints of slack: a keypoint next to an occluder's edge flips with
//     a few centimetres of estimate error or of where the robot stopped.
//     The area is shown, not judged: the plan predicts no pixel area (S_a
//     counts mesh vertices), so A is shown beside P's own A before the move.
//
// The check also says how far the after capture's camera is from the goal's
// (position, m; rotation angle, rad): a robot that stopped elsewhere saw
// another view than the one predicted.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/operator.h"
#include "app/pipeline/plan_path.h"
#include "core/planning/body_visibility.h"
#include "datasets/capture.h"
#include "sessions/session_store.h"

namespace oanbv::app {

// What a capture shows of the person from its own camera, measured on the
// plan run made on it (header comment, "observed").
struct ObservedView {
  Rigid3d world_from_camera = Rigid3d::Identity();  // the capture's camera
  size_t n_m = 0;                                   // mesh vertices (M_aligned)
  size_t n_in = 0;           // in the image (the in-image test of n_in, Eq. 3)
  size_t n_on_mask = 0;      // of those, on person pixels
  double visible_share = 0;  // n_on_mask / n_m
  // Body parts and keypoints seen; unset when the target has no part
  // labels (a mesh-file estimate), with body_note saying so.
  std::optional<BodyVisibility> body;
  std::string body_note;
  size_t mask_pixels = 0, image_pixels = 0;  // the segmentation the plan used
  double area = 0;                           // A = mask_pixels / image_pixels
  std::string mask_provider;                 // the plan's "mask: ..." provider, without "mask: "

  // {"world_from_camera": [16], "n_m", "n_in", "n_on_mask",
  // "visible_share", "body": BodyVisibility JSON | null, "body_note",
  // "mask_pixels", "image_pixels", "area", "mask_provider"}. FromJson
  // throws InputError naming `where` and the field.
  nlohmann::json ToJson() const;
  static ObservedView FromJson(const nlohmann::json& j, const std::string& where);
};

// How far from a person pixel a projected vertex or keypoint may land and
// still count as seen, px: the aligned estimate's error at the outline,
// where thin limbs are a few pixels wide.
inline constexpr int kMaskSlackPx = 2;

// The view of `capture`'s own camera on the run made on it (PlanCapture or
// ReloadPlan): its aligned target and its segmentation. Cheap next to the
// plan (one projection of the mesh).
ObservedView ObserveCapture(const Capture& capture, const PlanRun& run);

// PlanRecord::observed for a plan just made: ObserveCapture as JSON, or
// {"error": message} when it cannot be measured (a plan is stored anyway).
std::string ObservationRecord(const Capture& capture, const PlanRun& run);

// The rule (header comment): observed keypoints >= predicted - 2, and a
// predicted face is observed. kPredictionRule says it in words.
inline constexpr const char* kPredictionRule =
    "held iff observed keypoints >= predicted keypoints - 2 and (face not predicted or face "
    "observed)";
bool PredictionHeld(int predicted_keypoints, bool predicted_face, int observed_keypoints,
                    bool observed_face);

// What the plan predicted for the goal's view.
struct PredictedView {
  int candidate_id = -1;  // -1: a custom viewpoint
  Rigid3d world_from_camera = Rigid3d::Identity();
  size_t n_in = 0, n_occ = 0;
  double S_v = 0, S_o = 0;
  double visible_share = 0;            // S_v * S_o = (n_in - n_occ) / n_m
  std::optional<BodyVisibility> body;  // unset for a custom view or a target without part labels
};

struct PredictionCheck {
  int64_t plan = 0, after_plan = 0;  // P and Q (store rows)
  int64_t decision = 0;              // P's goal decision
  std::string action;                // "approve" | "override"
  std::optional<PredictedView> predicted;
  std::optional<ObservedView> observed;  // Q's capture
  std::optional<ObservedView> before;    // P's own capture, before the move
  // After capture's camera against the goal's: distance (m), rotation angle (rad).
  std::optional<double> position_error_m, angle_error_rad;
  bool compared = false;  // a body prediction and an observation with body parts
  bool held = false;      // PredictionHeld; false when not compared
  // One line: "held: ..." / "not held: ..." / "not compared: <why>".
  std::string summary;

  // {"plan", "after_plan", "decision", "action", "candidate_id",
  // "predicted" {"candidate_id", "n_keypoints", "keypoints", "face",
  // "visible_share", "S_v", "S_o", "n_in", "n_occ", "body"} | null,
  // "observed" / "before" {ObservedView JSON + "n_keypoints", "keypoints",
  // "face"} | null, "pose_error" {"position_m", "angle_rad"} | null,
  // "compared", "held" (null when not compared), "rule", "summary"}.
  nlohmann::json ToJson() const;
};

// Moves counted over a session or a mission.
struct PredictionTotals {
  int moves = 0;     // moves with an after capture
  int compared = 0;  // of them, with a prediction and an observation
  int held = 0;
  void Add(const PredictionCheck& check);
  void Add(const PredictionTotals& other);
  // "predictions held on 7 of 9 moves" (+ "; 2 moves not compared"), or
  // "no move with an after capture".
  std::string Text() const;
  nlohmann::json ToJson() const;  // {"moves", "compared", "held", "text"}
};

// Where a plan's observation comes from: the one stored with it
// (PlanRecord::observed), else, when a loader is given, measured on the
// plan's context re-made through the plan path (plans stored before
// observations were recorded). Remembers what it read.
class Observations {
 public:
  using Loader = std::function<std::shared_ptr<PlanContext>(const PlanRecord&)>;
  explicit Observations(Loader load = nullptr) : load_(std::move(load)) {}
  // The observation, or nullopt with `why` (never throws for a bad record
  // or a failed reload: the reason is data).
  std::optional<ObservedView> Of(const PlanRecord& plan, std::string* why);

 private:
  struct Entry {
    std::optional<ObservedView> view;
    std::string why;
  };
  Loader load_;
  std::map<int64_t, Entry> memo_;
};

// The check of the move from plans[i] (a session's plans in store order):
// nullopt unless plans[i] has a goal and a later plan exists (the same
// rule as the timeline's after_move). A next plan of the same capture is a
// check that is not compared (no new view).
std::optional<PredictionCheck> CheckMove(SessionStore& store, const std::vector<PlanRecord>& plans,
                                         size_t i, Observations& observations);

// Every move of a session, in order.
std::vector<PredictionCheck> SessionPredictionChecks(SessionStore& store, int64_t session,
                                                     Observations& observations);
// The totals over every session of a mission.
PredictionTotals MissionPredictionTotals(SessionStore& store, int64_t mission,
                                         Observations& observations);

}  // namespace oanbv::app
