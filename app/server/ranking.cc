#include "app/server/ranking.h"

#include <cmath>
#include <string>
#include <utility>

#include "app/server/http_util.h"
#include "app/server/review.h"
#include "core/geometry/error.h"
#include "core/planning/body_visibility.h"
#include "core/planning/stability.h"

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

// The compact plan's "plan_json" and "candidates" members (JSON text, no
// braces) from the stored plan JSON.
std::string CompactCandidates(int64_t row, json plan) {
  const json candidates = plan.contains("candidates") ? plan["candidates"] : json::array();
  plan.erase("candidates");
  AddHypothesisUrls(row, &plan);
  json rows = json::array();
  for (const json& c : candidates) {
    const auto num = [&](const char* k, double scale) {
      return c.contains(k) && c[k].is_number() ? json(Cut(c[k].get<double>(), scale))
                                               : json(nullptr);
    };
    const json& b = c["base"];
    // Which body parts the view would show (core/planning/body_visibility.h):
    // the face, the COCO keypoints as a bit mask, the six regions' shares.
    json face = nullptr, keypoints = nullptr, regions = nullptr;
    if (c.contains("body") && c["body"].is_object()) {
      const BodyVisibility body = BodyVisibility::FromJson(c["body"]);
      face = body.face;
      keypoints = body.keypoints;
      regions = json::array();
      for (const double share : body.region_share) regions.push_back(Cut(share, 1e3));
    }
    rows.push_back({c["id"],
                    c["rank"],
                    c["position_index"],
                    c["reachable"],
                    Cut(b["x"].get<double>(), 1e4),
                    Cut(b["y"].get<double>(), 1e4),
                    Cut(b["z"].get<double>(), 1e4),
                    Cut(b["yaw"].get<double>(), 1e4),
                    num("pitch", 1e4),
                    num("S_v", 1e6),
                    num("S_a", 1e6),
                    num("S_o", 1e6),
                    num("S_total", 1e6),
                    c["n_in"],
                    c["n_occ"],
                    num("unmapped_share", 1e4),
                    num("walk_m", 1e3),
                    face,
                    keypoints,
                    regions});
  }
  const json cols = {"id",
                     "rank",
                     "position_index",
                     "reachable",
                     "x",
                     "y",
                     "z",
                     "yaw",
                     "pitch",
                     "S_v",
                     "S_a",
                     "S_o",
                     "S_total",
                     "n_in",
                     "n_occ",
                     "unmapped_share",
                     "walk_m",
                     "face",
                     "keypoints",
                     "regions"};
  const auto text = [](const json& j) {
    return j.dump(-1, ' ', false, json::error_handler_t::replace);
  };
  return "\"plan_json\":" + text(plan) +
         ",\"candidates\":" + text(json{{"columns", cols}, {"rows", std::move(rows)}});
}

}  // namespace

double Cut(double v, double scale) { return std::round(v * scale) / scale; }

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

json PlanRankings::Ranking(int64_t row, const Weights& w) { return RankingOf(*Get(row), row, w); }

json PlanRankings::RankingOf(const Entry& entry, int64_t row, const Weights& w) {
  const Plan plan = Reweighted(entry.plan, w.w_v, w.w_a, w.w_o);
  json candidates = json::array();
  candidates.get_ref<json::array_t&>().reserve(plan.ranked.size());
  for (const RankedCandidate& r : plan.ranked)
    candidates.push_back(json::array({r.candidate.id, r.rank, r.score.S_total}));
  return {{"plan", row},
          {"plan_id", plan.plan_id},
          {"weights", WeightsToJson(w)},
          {"recommended_id", plan.recommended_id},
          {"n_eligible", entry.n_eligible},
          {"stability", AnalyzeChoice(plan).ToJson()},
          {"candidates", std::move(candidates)}};
}

std::shared_ptr<const std::string> PlanRankings::CompactMembers(int64_t row) {
  const std::shared_ptr<const Entry> entry = Get(row);
  return std::shared_ptr<const std::string>(entry, &entry->compact_members);
}

PlanFacts PlanRankings::Facts(int64_t row) {
  const std::shared_ptr<const Entry> entry = Get(row);
  PlanFacts f;
  f.recommended_id = entry->plan.recommended_id;
  f.capture_stamp = entry->plan.capture_stamp;
  f.n_candidates = entry->plan.ranked.size();
  return f;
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
    json parsed = json::parse(rec->plan_json);
    entry->plan = Plan::FromJson(parsed);
    entry->compact_members = CompactCandidates(row, std::move(parsed));
  } catch (const std::exception& e) {
    throw RuntimeError("stored plan " + std::to_string(row) + " is unreadable: " + e.what());
  }
  entry->n_eligible = CountEligible(entry->plan);
  const EvaluatorOptions& ev = entry->plan.options.evaluator;
  entry->compact_members +=
      ",\"ranking\":" + RankingOf(*entry, row, Weights{ev.w_v, ev.w_a, ev.w_o}).dump();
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
