// What the store holds, as the API shows it (docs/API.md, "Plans" and
// "Review"): plan summaries and full plans, a session's timeline with each
// decision's preview and the capture taken after the move, the missions.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/prediction_check.h"
#include "sessions/session_store.h"

namespace oanbv::app {

// The stored plan; throws HttpError 404 for an unknown row.
PlanRecord PlanOr404(SessionStore& store, int64_t row);
// The store row of the session's current (newest) plan; 0 if none.
int64_t CurrentRow(SessionStore& store, int64_t session);

// What a summary needs from the plan JSON, without its candidates.
struct PlanFacts {
  int recommended_id = -1;
  double capture_stamp = 0;
  size_t n_candidates = 0;
};
// Read from the stored plan JSON with a SAX pass (no document built: a plan
// of 1,000 candidates is ~0.7 MB). Missing members keep their defaults.
PlanFacts PlanFactsOf(const std::string& plan_json);

// A plan summary: ids, capture, state, weights, recommended_id,
// n_candidates and the plan's URLs. `current_row` is the session's newest
// plan. `facts` when the caller has them (else PlanFactsOf).
nlohmann::json PlanSummary(const PlanRecord& plan, const std::vector<DecisionRecord>& decisions,
                           int64_t current_row, const PlanFacts* facts = nullptr);
// A template-fit plan's hypotheses get their overlay_url
// (/api/plans/P/hypotheses/K/overlay.png); other plans are left as they are.
void AddHypothesisUrls(int64_t row, nlohmann::json* plan_json);
// The summary plus plan_json, decision_list and goal (GET /api/plans/P).
nlohmann::json FullPlan(SessionStore& store, const PlanRecord& plan);

// GET /api/sessions/S/timeline; throws HttpError 404 for an unknown session.
// Each move's prediction_check and the session's and mission's totals
// (app/pipeline/prediction_check.h) come from the observations stored with
// the plans; `load` re-makes the context of a plan stored without one.
nlohmann::json Timeline(SessionStore& store, int64_t session_id,
                        const Observations::Loader& load = nullptr);
// Every mission with its sessions (plan and decision counts; which is active).
nlohmann::json MissionsJson(SessionStore& store, int64_t active_session);

}  // namespace oanbv::app
