// How stable a plan's recommendation is: whether the operator is looking at
// a clear choice or a toss-up between views that score alike.
//
// Three numbers, all from the plan's own ranking rule (RankPlan) and Eq. 2
// (S_total = w_v S_v + w_a S_a + w_o S_o) with the plan's weights w0:
//
// With a travel weight (PlanOptions::travel_weight) the rule orders by
// RankingScore = S_total - lambda * walk_m, and the three numbers use it:
// j overtakes i where w . d >= lambda (walk_j - walk_i).
//
//   1. The margin: S_total of the recommendation i* minus that of the best
//      other view. "Other view" means another base position
//      (Candidate::position_index): the same base at a neighbouring pitch is
//      nearly the same picture, and is listed with i* as its group instead.
//   2. The flip distance: the smallest Euclidean change of (w_v, w_a, w_o),
//      staying on the simplex (each >= 0, sum 1), after which another
//      candidate is recommended. Only candidates in i*'s tier of the rule
//      can overtake it (eligible, and mapped when i* is: a weight change
//      moves no candidate between tiers). For a rival j with
//      d = s_j - s_i (s = (S_v, S_a, S_o)), j overtakes i where w . d >= 0;
//      the nearest such w on the simplex is the projection of w0 onto the
//      line w . d = 0 within the simplex plane when it lies in the simplex,
//      else the nearer end of that line's segment inside the simplex (where
//      it crosses an edge). The flip distance is the minimum over rivals.
//   3. The near groups: views within `near` of i*'s S_total, one group per
//      base position, best first; the first group is i*'s own.
//
// A choice is a toss-up when another base position scores within `near`
// of i* (default 0.01, the margin the template fit's hypotheses note uses
// for "as good a view").
#pragma once

#include <array>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace oanbv {

struct Plan;

struct StabilityOptions {
  double near = 0.01;     // S_total within this of i* counts as as good a view
  int max_groups = 6;     // near groups listed (i*'s own included)
  int max_per_group = 4;  // candidate ids listed per group
  bool IsValid(std::string* error) const;
};

struct ChoiceStability {
  int recommended_id = -1;  // -1: the plan has no recommendation (nothing else is set)
  double recommended_S_total = 0;
  std::array<double, 3> weights{};  // (w_v, w_a, w_o) the plan ranks with
  // The best candidate at another base position in i*'s tier; -1 if none.
  int runner_up_id = -1;
  double margin = 0;  // S_total(i*) - S_total(runner-up); 0 when there is none
  // The smallest change of the weights that recommends another candidate,
  // and the weights and candidate there; infinity (and -1) when no
  // candidate can overtake i* by any weights.
  double flip_distance = std::numeric_limits<double>::infinity();
  std::array<double, 3> flip_weights{};
  int flip_to = -1;
  // Views within `near` of i*, by base position: candidate ids, best first.
  std::vector<std::vector<int>> near_groups;
  int near_positions = 0;  // base positions within `near` (i*'s own included), all of them
  bool toss_up = false;    // another base position within `near`
  double near = 0.01;

  // In words, for the page, the plan table and reports: "Clear choice: ..."
  // or "Toss-up: ...".
  std::string Summary() const;
  nlohmann::json ToJson() const;
};

// Throws InputError for invalid options.
ChoiceStability AnalyzeChoice(const Plan& plan, const StabilityOptions& options = {});

// The nearest point to w0 (on the simplex) of {w on the simplex : w . d >= k};
// `found` false when there is none. w0 must lie on the simplex. k is the
// rival's head start in the ranking key: 0 without a travel weight, else
// travel_weight * (walk_j - walk_i).
std::array<double, 3> NearestOvertakingWeights(const std::array<double, 3>& w0,
                                               const std::array<double, 3>& d, bool* found,
                                               double k = 0.0);

}  // namespace oanbv
