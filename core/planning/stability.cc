#include "core/planning/stability.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "core/geometry/error.h"
#include "core/geometry/format.h"
#include "core/planning/plan.h"

namespace oanbv {

namespace {

using W = std::array<double, 3>;

double Dot(const W& a, const W& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

double Distance(const W& a, const W& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                   (a[2] - b[2]) * (a[2] - b[2]));
}

W Components(const RankedCandidate& r) { return {r.score.S_v, r.score.S_a, r.score.S_o}; }

}  // namespace

bool StabilityOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (!(near >= 0 && near <= 1)) return fail("near must be in [0, 1]");
  if (max_groups < 1 || max_groups > 1000) return fail("max_groups must be in 1..1000");
  if (max_per_group < 1 || max_per_group > 1000) return fail("max_per_group must be in 1..1000");
  return true;
}

W NearestOvertakingWeights(const W& w0, const W& d, bool* found, double k) {
  *found = false;
  if (Dot(w0, d) >= k) {
    *found = true;
    return w0;
  }
  W best{};
  double best_distance = std::numeric_limits<double>::infinity();
  auto consider = [&](const W& w) {
    const double dist = Distance(w, w0);
    if (dist < best_distance) best_distance = dist, best = w, *found = true;
  };
  // The projection onto w . d = 0 within the plane sum(w) = 1: along d'
  // (d less its mean), which keeps the sum, w . d changes at |d'|^2 per unit.
  const double mean = (d[0] + d[1] + d[2]) / 3;
  const W dp{d[0] - mean, d[1] - mean, d[2] - mean};
  const double n2 = Dot(dp, dp);
  if (n2 > 1e-30) {
    const double t = (k - Dot(w0, d)) / n2;
    const W p{w0[0] + t * dp[0], w0[1] + t * dp[1], w0[2] + t * dp[2]};
    if (p[0] >= 0 && p[1] >= 0 && p[2] >= 0) consider(p);
  }
  // Otherwise the nearest point is where the line w . d = 0 crosses an edge
  // of the simplex (an end of its segment inside the simplex).
  for (int a = 0; a < 3; ++a)
    for (int b = a + 1; b < 3; ++b) {
      if (d[a] == d[b]) continue;
      const double t = (d[a] - k) / (d[a] - d[b]);  // w = (1 - t) e_a + t e_b
      if (!(t >= 0 && t <= 1)) continue;
      W w{0, 0, 0};
      w[a] = 1 - t;
      w[b] = t;
      consider(w);
    }
  return best;
}

ChoiceStability AnalyzeChoice(const Plan& plan, const StabilityOptions& o) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("stability options", "", error);
  ChoiceStability s;
  s.near = o.near;
  const EvaluatorOptions& ev = plan.options.evaluator;
  s.weights = {ev.w_v, ev.w_a, ev.w_o};
  const RankedCandidate* rec = plan.Recommended();
  if (!rec) return s;
  s.recommended_id = rec->candidate.id;
  s.recommended_S_total = rec->score.S_total;
  const double floor = ev.min_in_frame, max_unmapped = plan.options.max_unmapped;
  const double travel = plan.options.travel_weight;
  // The ranking key and the travel penalty in it (0 without a travel weight).
  auto key = [&](const RankedCandidate& r) { return RankingScore(r, travel); };
  auto penalty = [&](const RankedCandidate& r) { return r.score.S_total - key(r); };
  auto mapped = [&](const RankedCandidate& r) {
    return max_unmapped > 0 && r.unmapped_share < max_unmapped;
  };
  const bool rec_mapped = mapped(*rec);
  const W si = Components(*rec);
  // Near groups, in rank order (the plan is ranked: best first).
  std::map<int, size_t> group_of;  // position_index -> index in near_groups
  std::vector<std::vector<int>> groups;
  for (const RankedCandidate& r : plan.ranked) {
    if (!IsEligible(r, floor) || mapped(r) != rec_mapped) continue;
    // 1. The runner-up: the best rival at another base position.
    if (s.runner_up_id < 0 && r.candidate.position_index != rec->candidate.position_index &&
        r.candidate.id != rec->candidate.id) {
      s.runner_up_id = r.candidate.id;
      s.margin = key(*rec) - key(r);
    }
    // 3. Within `near`.
    if (key(*rec) - key(r) <= o.near) {
      auto [it, added] = group_of.emplace(r.candidate.position_index, groups.size());
      if (added) groups.emplace_back();
      groups[it->second].push_back(r.candidate.id);
    }
    // 2. The flip distance over every rival of the tier.
    if (r.candidate.id == rec->candidate.id) continue;
    const W sj = Components(r);
    const W d{sj[0] - si[0], sj[1] - si[1], sj[2] - si[2]};
    // j can overtake i only where w . d > k (or = k when j has the lower
    // id: ties go to it), and on the simplex max(w . d) = max_k d_k.
    const double head_start = penalty(r) - penalty(*rec);
    const double most = std::max({d[0], d[1], d[2]});
    if (most < head_start || (most == head_start && r.candidate.id > rec->candidate.id)) continue;
    bool found = false;
    const W w = NearestOvertakingWeights(s.weights, d, &found, head_start);
    if (!found) continue;
    const double dist = Distance(w, s.weights);
    if (dist < s.flip_distance) {
      s.flip_distance = dist;
      s.flip_weights = w;
      s.flip_to = r.candidate.id;
    }
  }
  s.near_positions = static_cast<int>(groups.size());
  s.toss_up = s.near_positions > 1;
  for (size_t g = 0; g < groups.size() && static_cast<int>(g) < o.max_groups; ++g) {
    std::vector<int> ids = groups[g];
    if (static_cast<int>(ids.size()) > o.max_per_group) ids.resize(o.max_per_group);
    s.near_groups.push_back(std::move(ids));
  }
  return s;
}

std::string ChoiceStability::Summary() const {
  if (recommended_id < 0) return "No recommendation, so no choice to weigh.";
  std::string out;
  const std::string rec = "candidate " + std::to_string(recommended_id);
  if (toss_up) {
    out = "Toss-up: " + std::to_string(near_positions - 1) + " other base position" +
          (near_positions == 2 ? "" : "s") + " score within " + Fixed(near, 2) + " of " + rec +
          " (";
    for (size_t g = 1; g < near_groups.size(); ++g)
      out += (g > 1 ? ", " : "") + std::string("candidate ") + std::to_string(near_groups[g][0]);
    if (static_cast<int>(near_groups.size()) < near_positions) out += ", ...";
    out += "); the runner-up is " + Fixed(margin, 4) + " behind. Look at their previews.";
  } else if (runner_up_id >= 0) {
    out = "Clear choice: " + rec + " leads the best other view (candidate " +
          std::to_string(runner_up_id) + ") by " + Fixed(margin, 4) + " in S_total.";
  } else {
    out = "Clear choice: " + rec + " is the only base position that can be recommended.";
  }
  if (!near_groups.empty() && near_groups[0].size() > 1) {
    const size_t more = near_groups[0].size() - 1;
    out += " " + std::to_string(more) + (more == 1 ? " more pitch" : " more pitches") +
           " at its base position " + (more == 1 ? "scores" : "score") + " within " +
           Fixed(near, 2) + ".";
  }
  if (flip_to >= 0)
    out += " A change of the weights by " + Fixed(flip_distance, 3) + " (to w_v " +
           Fixed(flip_weights[0], 3) + ", w_a " + Fixed(flip_weights[1], 3) + ", w_o " +
           Fixed(flip_weights[2], 3) + ") recommends candidate " + std::to_string(flip_to) + ".";
  else
    out += " No change of the weights recommends another candidate.";
  return out;
}

nlohmann::json ChoiceStability::ToJson() const {
  using nlohmann::json;
  if (recommended_id < 0) return json{{"recommended_id", -1}, {"summary", Summary()}};
  json j = {{"recommended_id", recommended_id},
            {"near", near},
            {"runner_up_id", runner_up_id < 0 ? json(nullptr) : json(runner_up_id)},
            {"margin", runner_up_id < 0 ? json(nullptr) : json(margin)},
            {"near_positions", near_positions},
            {"near_groups", near_groups},
            {"toss_up", toss_up},
            {"summary", Summary()}};
  if (flip_to >= 0) {
    j["flip"] = {
        {"distance", flip_distance},
        {"weights", {{"w_v", flip_weights[0]}, {"w_a", flip_weights[1]}, {"w_o", flip_weights[2]}}},
        {"candidate_id", flip_to}};
  } else {
    j["flip"] = nullptr;
  }
  return j;
}

}  // namespace oanbv
