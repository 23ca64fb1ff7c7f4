// The operator loop's shared pieces (DESIGN.md "Operator loop"), used by the
// web server (`oanbv serve`), the terminal mode (`oanbv plan --ask`) and the
// review / report commands, so a decision means the same thing everywhere:
//
//   * a PlanContext holds what one stored plan was made from (capture,
//     extraction, plan) and renders its images on demand, cached;
//   * a custom viewpoint (map cell + pitch) is built with Eq. 1, checked
//     against the traversability map and scored with Eq. 2-3 on the spot;
//   * a decision request (approve / override / reject / replan) is checked
//     against the plan and turned into a DecisionRecord with the robot's goal.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "app/pipeline/plan_path.h"
#include "core/body/body_model.h"
#include "core/planning/evaluator.h"
#include "core/planning/traversability.h"
#include "core/planning/walk.h"
#include "datasets/capture.h"
#include "sessions/session_store.h"

namespace oanbv::render {
class PreviewRenderer;
}

namespace oanbv::app {

// Eq. (2) weights as the operator set them.
struct Weights {
  double w_v = kDefaultWv, w_a = kDefaultWa, w_o = kDefaultWo;
};
// {"w_v", "w_a", "w_o"}: finite, >= 0, summing to 1 within 1e-3 (the page's
// sliders round); re-normalised to sum exactly 1. Throws InputError.
Weights WeightsFromJson(const nlohmann::json& j, const std::string& where);
nlohmann::json WeightsToJson(const Weights& w);
Weights PlanWeights(const Plan& plan);

// Find-or-create the mission and session with these names.
SessionRecord OpenOperatorSession(SessionStore& store, const std::string& mission,
                                  const std::string& session);

// A name a person typed (operator, mission, session): a string of 1 to
// `max_chars` characters (UTF-8 code points), none of them a control
// character (C0, DEL, C1), so that it cannot forge a line of a log or a
// terminal escape. Throws InputError naming `field`.
std::string NameFromJson(const nlohmann::json& j, const std::string& where,
                         const std::string& field, size_t max_chars);

// The store row for a plan: capture hash, robot pose, weights, the plan JSON.
PlanRecord PlanRecordFor(const Plan& plan);
// The same for a plan just made on `capture`, with what the capture shows
// of the person from its own camera (PlanRecord::observed,
// app/pipeline/prediction_check.h): the after view of the previous move.
PlanRecord PlanRecordFor(const Capture& capture, const PlanRun& run);

// A custom viewpoint proposed by the operator: a cell of the capture's
// elevation map and a camera pitch (rad, Eq. 1's alpha); yaw (rad, in
// (-pi, pi]) faces the target centroid unless given.
struct CustomViewpointRequest {
  int ix = 0, iy = 0;
  double pitch = 0;
  std::optional<double> yaw;
};
// {"cell": [ix, iy], "pitch": p, "yaw"?: y}: integer cells, finite numbers.
// Throws InputError. The ranges, which depend on the capture, are checked
// by PlanContext::EvaluateCustom.
CustomViewpointRequest CustomViewpointFromJson(const nlohmann::json& j, const std::string& where);

struct CustomViewpoint {
  CustomViewpointRequest request;
  Candidate candidate;   // id = -1; reachable = the cell is reachable
  CandidateScore score;  // Eq. 2-3 with the requested weights
  CellState cell_state = CellState::kNoData;
  std::string message;         // why it is (not) a valid goal
  double unmapped_share = -1;  // as RankedCandidate::unmapped_share; -1 = no map
  nlohmann::json ToJson() const;
};

// Everything one stored plan was made from, plus cached renders. Thread
// safe: renders serialise on an internal mutex.
class PlanContext {
 public:
  PlanContext(Capture capture, PlanRun run);
  ~PlanContext();

  const Capture& capture() const { return capture_; }
  const PlanRun& run() const { return run_; }
  const Plan& plan() const { return run_.plan; }

  // The capture's rgb with the aligned mesh drawn over it (PNG).
  std::string OverlayPng();
  // The capture's rgb with template-fit hypothesis `k` drawn over it (PNG;
  // plan_outputs.h HypothesisOverlayPng). Throws InputError when the plan
  // is not a template fit or has no hypothesis k.
  std::string HypothesisOverlayPng(int k);
  // The capture's rgb as it came (PNG).
  std::string CameraPng();
  // What the camera at `candidate` would see, `width` px wide (PNG), with
  // the vertices the evaluator counts as occluded in magenta. Cached by key.
  std::string PreviewPng(const Candidate& candidate, int width, const std::string& cache_key);
  // Rendered preview of a listed candidate; throws InputError if unknown.
  std::string CandidatePreviewPng(int candidate_id, int width);

  // The traversability map the generator used (recomputed; cheap).
  const TraversabilityResult& Traversability();
  // The walk from the robot to a base (core/planning/walk.h) over that map;
  // found = false without a map or for an unreachable base.
  Walk WalkToBase(double x, double y);
  // Builds and scores a custom viewpoint. Throws InputError when the capture
  // has no elevation map, the cell is outside it, the pitch is outside the
  // robot's pitch_range or the yaw outside (-pi, pi]; an unreachable cell is
  // data (candidate.reachable false). Errors name `where` and the field as
  // `prefix` + "cell" / "pitch" / "yaw".
  CustomViewpoint EvaluateCustom(const CustomViewpointRequest& request, const Weights& weights,
                                 const std::string& where = "custom viewpoint",
                                 const std::string& prefix = "");

  // The page's 3D data: cloud (subsampled to at most max_points), aligned
  // mesh, elevation map with cell states, robot, camera intrinsics.
  nlohmann::json SceneJson(size_t max_points);

 private:
  render::PreviewRenderer& Previews();  // lazily created; call with render_mu_ held
  const OaNbvScorer& Scorer();          // lazily created, then immutable

  Capture capture_;
  PlanRun run_;
  // Two locks, so the 3D data and custom viewpoints are not held up behind a
  // queue of preview renders: mu_ guards the lazily built scorer,
  // traversability and scene JSON; render_mu_ the GL renderer and PNG cache.
  std::recursive_mutex mu_;
  std::mutex render_mu_;
  std::unique_ptr<render::PreviewRenderer> previews_;
  std::unique_ptr<OaNbvScorer> scorer_;
  std::optional<TraversabilityResult> traversability_;
  std::optional<WalkField> walks_;
  std::map<std::string, std::string> png_cache_;
  std::string scene_json_;
};

// Rebuilds the context of a stored plan through the one plan path: reads
// the capture from record.capture_dir (its hash must still match) and
// re-makes the plan from the options stored with it (ReloadPlan), so
// custom viewpoints and preview marks use the same P_bg as the ranked list
// the operator saw. Throws InputError when the capture is gone or changed,
// or when this build does not reproduce the stored plan; Cancelled when
// `cancel` is (a server stopping while it reloads).
std::shared_ptr<PlanContext> LoadPlanContext(const PlanRecord& record, const BodyModel& model,
                                             const CaptureReadOptions& read = CaptureReadOptions(),
                                             const CancelToken* cancel = nullptr);

// What an operator asked for, as parsed from the page, the API or --ask.
struct DecisionRequest {
  DecisionAction action = DecisionAction::kApprove;
  std::string operator_name;
  std::optional<int> candidate_id;               // approve: default recommendation
  std::optional<CustomViewpointRequest> custom;  // override with a custom viewpoint
  std::string reason;
  std::optional<Weights> weights;  // the operator's sliders, default the plan's
  // Replan only, for a plan whose target is a template fit (no mesh
  // estimate): where the operator marked the person, or which of the fit's
  // hypotheses to plan on (0 = best first). At most one of the two.
  std::optional<PersonHint> person;
  std::optional<int> hypothesis;
  // The client's idempotency key (1..64 of [A-Za-z0-9._:-]); "" = none.
  std::string request_id;
  // Who asked, recorded with the decision (never read from the body): the
  // server sets the credential the request was admitted with and the
  // client address; the default is the local terminal of `oanbv plan --ask`,
  // which has no network client.
  std::string credential = "terminal";
  std::string remote_addr;
};
// {"operator", "action", "candidate_id"?, "custom"?, "reason"?, "weights"?,
// "person"?, "hypothesis"?, "request_id"?}: operator 1..100 characters, no
// control characters; reason at most 2000 bytes; candidate_id an integer
// >= 0; weights finite, >= 0, summing to 1; person as PersonHint::FromJson;
// hypothesis an integer >= 0; not both person and hypothesis. Throws
// InputError naming the field.
DecisionRequest DecisionRequestFromJson(const nlohmann::json& j);
// The request as stored with its decision (DecisionRecord::request): the
// parsed fields, so the same request always gives the same text.
nlohmann::json DecisionRequestJson(const DecisionRequest& request);

// Checks the request against the plan (known candidate, reachable, sees the
// target; custom cell on the map, reachable, pitch and yaw in range) and
// builds the record with its goal JSON. Throws InputError; staleness is
// left to the store (SessionStore::Decide).
DecisionRecord BuildDecision(PlanContext& context, const PlanRecord& record,
                             const DecisionRequest& request);
// The record of a reject / replan, which needs no plan context: a reason
// and no candidate or custom viewpoint (it sends the robot nowhere).
// Throws InputError.
DecisionRecord BuildWithdrawal(const PlanRecord& record, const DecisionRequest& request);

// The robot's goal of a stored approve / override decision: base pose in
// world (x, y, z, yaw), camera pitch, world_from_camera (16 numbers),
// candidate id (null for a custom viewpoint), plan ids, operator.
nlohmann::json GoalJson(const PlanRecord& plan, const DecisionRecord& decision);

// A decision as JSON (the stored fields; goal and custom pose parsed).
nlohmann::json DecisionJson(const DecisionRecord& decision);

// Plan state for the page and the robot, from the latest decision:
// "approved" / "overridden" while that is the plan's goal (GoalOf),
// "rejected" / "replan" once one withdrew it; with no decision "superseded"
// (a newer plan arrived first) or "pending". docs/API.md has the table.
std::string PlanState(const PlanRecord& plan, const std::vector<DecisionRecord>& decisions);
// Why a plan has no goal, for the 404 of GET /api/plans/P/goal, e.g.
// "rejected by ana: wrong person"; "" when it has one.
std::string NoGoalReason(const PlanRecord& plan, const std::vector<DecisionRecord>& decisions);

}  // namespace oanbv::app
