// A stored plan re-ranked for other weights (GET /api/plans/P/ranking,
// docs/API.md): S_total recomputed by Eq. 2 from the plan's own S_v, S_a,
// S_o and the candidates ordered by the plan's rule, both by Reweighted
// (core/planning/plan.h). Nothing is re-evaluated (the components do not
// depend on the weights) and no plan context is needed, so an answer for
// 1,000 candidates takes well under a frame. The page asks here when the
// operator moves a weight slider rather than ranking by itself.
//
// Each plan is parsed from its store record (the plan JSON the page and the
// robot read) on first use and kept for the most recently used plans, with
// the part of its compact form (GET /api/plans/P/compact) that does not
// change: a stored plan is immutable, its decisions are not.
#pragma once

#include <cstddef>
#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <mutex>

#include <nlohmann/json.hpp>

#include "app/pipeline/operator.h"
#include "app/server/review.h"
#include "core/planning/plan.h"
#include "sessions/session_store.h"

namespace httplib {
struct Request;
}  // namespace httplib

namespace oanbv::app {

// The weights of a ranking request: query parameters w_v, w_a, w_o, each
// required and a finite number >= 0, together checked and normalised by
// WeightsFromJson (sum 1 within 1e-3). Throws HttpError 400 naming the
// parameter, or InputError (400) for a sum off 1.
Weights WeightsFromQuery(const httplib::Request& req);

// v rounded to 1/scale (scale 1e4: 4 decimals): the compact plan and the
// frusta are for drawing and reading, and full doubles triple their size.
double Cut(double v, double scale);

class PlanRankings {
 public:
  // Keeps at most `capacity` (>= 1) parsed plans.
  PlanRankings(SessionStore& store, size_t capacity);

  // {"plan": row, "plan_id", "weights": {"w_v", "w_a", "w_o"},
  //  "recommended_id": id or -1, "n_eligible": N,
  //  "candidates": [[id, rank, S_total], ...]} in rank order. The first N
  // candidates are eligible (reachable, n_in > 0, S_v >= min_in_frame);
  // eligibility does not depend on the weights. Throws HttpError 404 for an
  // unknown plan.
  nlohmann::json Ranking(int64_t row, const Weights& weights);

  // The compact plan's fixed members as JSON text without the braces:
  // "plan_json": the plan without its candidates (hypotheses with their
  // overlay_url), "ranking": Ranking for the plan's own weights, and
  // "candidates": {"columns", "rows"}, one row of numbers per candidate
  // (docs/API.md, "Compact plan"). Throws HttpError 404 for an unknown plan.
  std::shared_ptr<const std::string> CompactMembers(int64_t row);
  // The plan's summary facts (review.h), from the parsed plan.
  PlanFacts Facts(int64_t row);

 private:
  struct Entry {
    Plan plan;
    size_t n_eligible = 0;
    std::string compact_members;  // CompactMembers' text
  };
  static nlohmann::json RankingOf(const Entry& entry, int64_t row, const Weights& weights);
  std::shared_ptr<const Entry> Get(int64_t row);

  SessionStore& store_;
  const size_t capacity_;
  std::mutex mu_;
  std::map<int64_t, std::shared_ptr<const Entry>> plans_;
  std::list<int64_t> lru_;  // most recent first
};

}  // namespace oanbv::app
