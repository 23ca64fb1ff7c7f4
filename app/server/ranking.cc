#include "app/server/ranking.h"

#include <string>
#include <utility>

#include "app/server/http_util.h"
#include "core/geometry/error.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

using nlohmann::json;

namespace {

// How many candidates RankPlan puts in its eligible block. Eligibility is
// RankPlan's first key and does not depend on the weights; a candidate is
// eligible exactly when RankPlan, given it alone, recommends it. Asking
// RankPlan keeps the rule in core/planning/plan.cc only.
size_t CountEligible(const Plan& plan) {
  size_t n = 0;
  for (const RankedCandidate& r : plan.ranked)
    n += IsEligible(r, plan.options.evaluator.min_in_frame);
  return n;
}

}  // namespace

Weights WeightsFromQuery(const httplib::Request& req) {
  json j = json::object();
  for (const char* key : {"w_v", "w_a", "w_o"}) {
    if (!req.has_param(key))
      throw HttpError(400, std::string("query parameter '") + key +
                               "' is required (the Eq. 2 weights w_v, w_a, w_o, summing to 1)");
    const double w = ParamNumber(req, key, 0.0);
    if (w < 0)
      throw HttpError(400, std::string("query parameter '") + key + "' must be >= 0 (got '" +
                               req.get_param_value(key) + "')");
    j[key] = w;
  }
  return WeightsFromJson(j, "ranking");
}

PlanRankings::PlanRankings(SessionStore& store, size_t capacity)
    : store_(store), capacity_(capacity < 1 ? 1 : capacity) {}

json PlanRankings::Ranking(int64_t row, const Weights& w) {
  const std::shared_ptr<const Entry> entry = Get(row);
  const Plan plan = Reweighted(entry->plan, w.w_v, w.w_a, w.w_o);
  json candidates = json::array();
  candidates.get_ref<json::array_t&>().reserve(plan.ranked.size());
  for (const RankedCandidate& r : plan.ranked)
    candidates.push_back(json::array({r.candidate.id, r.rank, r.score.S_total}));
  return {{"plan", row},
          {"plan_id", plan.plan_id},
          {"weights", WeightsToJson(w)},
          {"recommended_id", plan.recommended_id},
          {"n_eligible", entry->n_eligible},
          {"candidates", std::move(candidates)}};
}

std::shared_ptr<const PlanRankings::Entry> PlanRankings::Get(int64_t row) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = plans_.find(row);
    if (it != plans_.end()) {
      lru_.remove(row);
      lru_.push_front(row);
      return it->second;
    }
  }
  // Parsed outside the lock; two first requests for one plan may both
  // parse it, and both get the same answer.
  const auto rec = store_.GetPlan(row);
  if (!rec) throw HttpError(404, "unknown plan " + std::to_string(row));
  auto entry = std::make_shared<Entry>();
  try {
    entry->plan = Plan::FromJson(json::parse(rec->plan_json));
  } catch (const std::exception& e) {
    throw RuntimeError("stored plan " + std::to_string(row) + " is unreadable: " + e.what());
  }
  entry->n_eligible = CountEligible(entry->plan);
  std::lock_guard<std::mutex> lock(mu_);
  plans_[row] = entry;
  lru_.remove(row);
  lru_.push_front(row);
  while (lru_.size() > capacity_) {
    plans_.erase(lru_.back());
    lru_.pop_back();
  }
  return entry;
}

}  // namespace oanbv::app
