// A Plan: the candidates of one planning step, scored by OA-NBV (Eq. 2-3),
// ranked, with the recommendation i* = argmax S_total and a hash of every
// input, so a decision can be tied to exactly the plan it was made on.
// JSON schema: docs/PLAN_SCHEMA.md.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/geometry/hash.h"
#include "core/perception/target_state.h"
#include "core/planning/body_visibility.h"
#include "core/planning/candidates.h"
#include "core/planning/evaluator.h"
#include "core/planning/map_occluders.h"

namespace oanbv {

inline constexpr int kPlanSchemaVersion = 1;

// EvaluatorOptions with the operator tool's min_in_frame (0.25).
inline EvaluatorOptions OperatorEvaluatorDefaults() {
  EvaluatorOptions o;
  o.min_in_frame = 0.25;
  return o;
}

struct PlanOptions {
  GeneratorOptions generator;  // elevation (Eq. 1) or shell; seed
  // Weights (Eq. 2), occlusion test. The operator tool recommends only views
  // with at least a quarter of the body in frame (min_in_frame 0.25; the
  // paper: 0; docs/EVALUATOR.md, "In-frame floor").
  EvaluatorOptions evaluator = OperatorEvaluatorDefaults();
  int top_k = 12;  // previews in the contact sheet; 1..100
  // Add the elevation map's obstacle faces to P_bg (core/planning/map_occluders.h):
  // what the LiDAR saw and the camera did not. An extension of the paper,
  // whose test uses the camera cloud only. MakePlan scores `state` as
  // given and only records this; PlanCapture (app/pipeline/plan_path.h) adds the
  // points when the capture has an elevation map.
  bool map_occluders = true;
  MapOccluderOptions map;
  // Prefer views whose lines of sight are mapped: candidates whose
  // unmapped share (RankedCandidate::unmapped_share) is below this rank
  // ahead of eligible ones at or above it, so i* is the best mapped view
  // when there is one (docs/EVALUATOR.md, "Unmapped lines of sight"). 0 =
  // no preference (the paper). In [0, 1]. MakePlan computes the shares when
  // the input has an elevation map.
  double max_unmapped = 0.25;
  // Travel weight lambda, S_total per metre: the ranking orders eligible
  // views by S_total - lambda * walk_m (RankingScore), so of two views
  // that score alike the nearer is recommended. 0 = off, the paper's
  // ranking (the default). Candidates without a walk (no map) pay nothing.
  // In [0, 1]. Shown, never part of S_total.
  double travel_weight = 0.0;
  bool IsValid(std::string* error) const;
};

struct RankedCandidate {
  int rank = 0;  // 1 = best; unreachable or n_in = 0 candidates rank after all others
  Candidate candidate;
  CandidateScore score;
  // Share of the body's lines of sight that cross unmapped cells
  // (UnmappedLineOfSightShare over 64 mesh vertices); -1 = no map. Not part
  // of the score: it says how much of S_o rests on ground nobody saw.
  double unmapped_share = -1;
  // Length of the walk there from the robot over reachable cells
  // (core/planning/walk.h), m; -1 = no walk (unreachable, or no map).
  // Shown, not scored.
  double walk_m = -1;
  // Which body parts the view would show (core/planning/body_visibility.h),
  // for candidates with n_in > 0 when the target carries the body's
  // structure; unset otherwise. Shown, not scored.
  std::optional<BodyVisibility> body;
};

struct Plan {
  int schema_version = kPlanSchemaVersion;
  std::string plan_id;       // = inputs_hash (deterministic: same inputs, same id)
  std::string inputs_hash;   // FNV-1a of capture hash, options, target state
  std::string capture_hash;  // identifies the capture the plan was made on
  std::string capture_dir;
  double capture_stamp = 0;
  Rigid3d world_from_base = Rigid3d::Identity();  // robot pose the plan was made from
  PlanOptions options;
  std::vector<RankedCandidate> ranked;  // by rank
  int recommended_id = -1;              // candidate id of i*, -1 if none
  // The map's count of reachable candidates (CandidateSet::n_reachable; a
  // free-camera shell keeps it). Not in the JSON: FromJson leaves it 0.
  int n_reachable = 0;
  // Alg. 1's options the plan was extracted with, as the plan path records
  // them (ExtractionOptionsToJson; null = the defaults). Not part of
  // inputs_hash: the extracted state it produced is.
  nlohmann::json extraction_options;
  // When the capture had no mesh estimate: where the person was found, the
  // template fit's hypotheses and the plan's choice under each (the plan
  // path's TemplateFitJson; docs/PLAN_SCHEMA.md). Null otherwise. Not part
  // of inputs_hash: the target state the chosen hypothesis gave is.
  nlohmann::json template_fit;
  std::string generator_message, evaluator_message;
  std::vector<std::string> providers;  // "mask: capture", "human: sim-noisy-gt", ...
  std::vector<std::string> notes;      // fallbacks and other things the operator should know
  double seconds_generate = 0, seconds_score = 0, seconds_body = 0;

  const RankedCandidate* Recommended() const;
  const RankedCandidate* FindCandidate(int candidate_id) const;
  nlohmann::json ToJson() const;
  // Throws InputError naming the field on malformed input.
  static Plan FromJson(const nlohmann::json& j);
};

// The key the ranking orders a tier by: S_total - travel_weight * walk_m
// (walk_m < 0, no walk, counts as 0). Equals S_total when the travel
// weight is 0.
double RankingScore(const RankedCandidate& candidate, double travel_weight);

// Ranks evaluated candidates: the eligible ones (reachable, n_in > 0 and
// S_v >= min_in_frame) by S_total descending (ties: lower id), then the rest
// by S_total.
std::vector<RankedCandidate> RankCandidates(const std::vector<Candidate>& candidates,
                                            const EvaluationResult& evaluation,
                                            double min_in_frame = 0.0);

// The ranking rule's eligibility: reachable, sees the target (n_in > 0)
// and at least `min_in_frame` of the body in frame (S_v). Only eligible
// candidates can be recommended; it does not depend on the weights.
bool IsEligible(const RankedCandidate& candidate, double min_in_frame);

// Orders plan->ranked by the plan's rule and renumbers the ranks: eligible
// candidates (reachable, n_in > 0, S_v >= options.evaluator.min_in_frame)
// first; among them those with unmapped_share < options.max_unmapped first
// (a share of -1, no map, counts as mapped); then by RankingScore (S_total
// less the travel penalty, options.travel_weight) descending, ties to the
// lower id. recommended_id becomes the first if it is eligible,
// else -1. MakePlan and Reweighted use it.
void RankPlan(Plan* plan);

// Index of i* under a preference for mapped views: the best (S_total, ties
// to the lower index) eligible candidate (reachable, n_in > 0, S_v >=
// min_in_frame) whose unmapped share is below max_unmapped, if there is
// one, else the best eligible candidate; -1 if none. The bench's method
// modifier "+mapped"; the same choice as RankPlan.
int BestPreferringMappedViews(const std::vector<Candidate>& candidates,
                              const EvaluationResult& evaluation,
                              const std::vector<double>& unmapped_share, double min_in_frame,
                              double max_unmapped);

// Generates, scores and ranks. Throws InputError for invalid options or an
// empty target mesh; "no reachable candidate" is data (recommended_id = -1,
// a note says why). Throws Cancelled when `cancel` is (core/geometry/cancel.h).
Plan MakePlan(const TargetState& state, const PinholeCamera& camera, const GeneratorInput& input,
              const PlanOptions& options, const std::string& capture_hash,
              const CancelToken* cancel = nullptr);

// Re-weights an existing plan's scores (Eq. 2) without re-evaluating: the
// components S_v, S_a, S_o do not depend on the weights.
Plan Reweighted(const Plan& plan, double w_v, double w_a, double w_o);

}  // namespace oanbv
