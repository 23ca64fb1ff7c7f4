// How stable a recommendation is (core/planning/stability.h): the margin
// over the best other view, the near groups, and the smallest weight change
// that recommends another candidate, checked against a brute-force search
// of the weight simplex with the plan's own ranking rule (Reweighted).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/planning/plan.h"
#include "core/planning/stability.h"

namespace oanbv {
namespace {

struct Spec {
  int position;
  double S_v, S_a, S_o;
  bool reachable = true;
};

// A plan of the given candidates (ids in order), ranked with weights w.
Plan MakeTestPlan(const std::vector<Spec>& specs, double w_v, double w_a, double w_o) {
  Plan p;
  p.options.evaluator.min_in_frame = 0;
  p.options.max_unmapped = 0;
  for (size_t i = 0; i < specs.size(); ++i) {
    RankedCandidate r;
    r.candidate.id = static_cast<int>(i);
    r.candidate.position_index = specs[i].position;
    r.candidate.reachable = specs[i].reachable;
    r.score.candidate_id = r.candidate.id;
    r.score.reachable = specs[i].reachable;
    r.score.n_in = 100;
    r.score.S_v = specs[i].S_v, r.score.S_a = specs[i].S_a, r.score.S_o = specs[i].S_o;
    p.ranked.push_back(r);
  }
  return Reweighted(p, w_v, w_a, w_o);
}

// The smallest distance from w0 to a grid point of the simplex where the
// plan recommends another candidate, and that grid's step.
double BruteForceFlip(const Plan& plan, double step, int* to) {
  const double w0v = plan.options.evaluator.w_v, w0a = plan.options.evaluator.w_a,
               w0o = plan.options.evaluator.w_o;
  double best = std::numeric_limits<double>::infinity();
  const int n = static_cast<int>(std::lround(1 / step));
  for (int i = 0; i <= n; ++i)
    for (int j = 0; i + j <= n; ++j) {
      const double wv = i * step, wa = j * step, wo = 1 - wv - wa;
      const Plan q = Reweighted(plan, wv, wa, std::max(0.0, wo));
      if (q.recommended_id == plan.recommended_id) continue;
      const double d =
          std::sqrt((wv - w0v) * (wv - w0v) + (wa - w0a) * (wa - w0a) + (wo - w0o) * (wo - w0o));
      if (d < best) best = d, *to = q.recommended_id;
    }
  return best;
}

TEST(Stability, AClearChoiceAndItsFlipAgreeWithABruteForceSearch) {
  // Candidate 0 leads on S_o; 1 is the same base position at another pitch;
  // 2 wins when S_v counts more; 3 is unreachable and can never win.
  const Plan plan = MakeTestPlan(
      {{0, 0.5, 0.1, 0.9}, {0, 0.45, 0.1, 0.88}, {1, 1.0, 0.2, 0.6}, {2, 1.0, 1.0, 1.0, false}},
      0.03, 0.14, 0.83);
  ASSERT_EQ(plan.recommended_id, 0);
  const ChoiceStability s = AnalyzeChoice(plan);
  EXPECT_EQ(s.recommended_id, 0);
  EXPECT_EQ(s.runner_up_id, 2);  // 1 is the same view at another pitch
  const double t0 = 0.03 * 0.5 + 0.14 * 0.1 + 0.83 * 0.9, t2 = 0.03 * 1 + 0.14 * 0.2 + 0.83 * 0.6;
  EXPECT_NEAR(s.margin, t0 - t2, 1e-12);
  EXPECT_FALSE(s.toss_up);
  ASSERT_EQ(s.near_groups.size(), 1u);
  EXPECT_EQ(s.near_groups[0], (std::vector<int>{0}));  // 1 scores 0.0185 below: not near
  int brute_to = -1;
  const double step = 0.0025;
  const double brute = BruteForceFlip(plan, step, &brute_to);
  ASSERT_TRUE(std::isfinite(s.flip_distance));
  EXPECT_LE(s.flip_distance, brute + 1e-12);
  EXPECT_GE(s.flip_distance, brute - 2 * step);
  EXPECT_EQ(s.flip_to, brute_to);
  // The flip point lies on the simplex, and there the rival ties i*.
  EXPECT_NEAR(s.flip_weights[0] + s.flip_weights[1] + s.flip_weights[2], 1, 1e-12);
  for (double w : s.flip_weights) EXPECT_GE(w, 0);
  const auto& f = s.flip_weights;
  const Spec a{0, 0.5, 0.1, 0.9}, b{1, 1.0, 0.2, 0.6};
  EXPECT_NEAR(f[0] * a.S_v + f[1] * a.S_a + f[2] * a.S_o,
              f[0] * b.S_v + f[1] * b.S_a + f[2] * b.S_o, 1e-12);
  EXPECT_NE(s.Summary().find("Clear choice: candidate 0 leads the best other view (candidate 2)"),
            std::string::npos)
      << s.Summary();
}

TEST(Stability, RandomPlansMatchTheBruteForceFlip) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  int compared = 0;
  for (int trial = 0; trial < 40; ++trial) {
    std::vector<Spec> specs;
    const int n = 3 + trial % 6;
    for (int i = 0; i < n; ++i) specs.push_back({i, u(rng), u(rng) * 0.3, u(rng)});
    double a = u(rng), b = u(rng), c = u(rng);
    const double sum = a + b + c;
    const Plan plan = MakeTestPlan(specs, a / sum, b / sum, c / sum);
    const ChoiceStability s = AnalyzeChoice(plan);
    int brute_to = -1;
    const double step = 0.005;
    const double brute = BruteForceFlip(plan, step, &brute_to);
    if (!std::isfinite(brute)) {
      // No grid point flips: either nothing can, or only a sliver the grid misses.
      if (std::isfinite(s.flip_distance)) {
        EXPECT_GT(s.flip_distance, 0) << "trial " << trial;
      }
      continue;
    }
    ASSERT_TRUE(std::isfinite(s.flip_distance)) << "trial " << trial;
    EXPECT_LE(s.flip_distance, brute + 1e-12) << "trial " << trial;
    EXPECT_GE(s.flip_distance, brute - 2 * step) << "trial " << trial;
    EXPECT_EQ(s.flip_to, brute_to) << "trial " << trial;
    ++compared;
  }
  EXPECT_GE(compared, 30);  // most random plans can be flipped
}

// With a travel weight the rule ranks by S_total - lambda * walk_m, and the
// margin, the near groups and the flip follow that key (brute force again).
TEST(Stability, WithATravelWeightTheNearerOfTwoAlikeViewsWinsAndTheFlipFollows) {
  std::vector<Spec> specs = {{0, 0.5, 0.1, 0.9}, {1, 0.52, 0.1, 0.9}, {2, 1.0, 0.2, 0.6}};
  Plan base = MakeTestPlan(specs, 0.03, 0.14, 0.83);
  ASSERT_EQ(base.recommended_id, 1);  // the higher S_total, without the travel weight
  const double walks[] = {1.0, 6.0, 2.0};
  for (auto& r : base.ranked) r.walk_m = walks[r.candidate.id];
  // Off: unchanged.
  EXPECT_EQ(Reweighted(base, 0.03, 0.14, 0.83).recommended_id, 1);
  base.options.travel_weight = 0.01;
  const Plan plan = Reweighted(base, 0.03, 0.14, 0.83);
  ASSERT_EQ(plan.recommended_id, 0);  // 0.0006 lower S_total, 5 m shorter walk
  const ChoiceStability s = AnalyzeChoice(plan);
  const double t0 = 0.03 * 0.5 + 0.14 * 0.1 + 0.83 * 0.9,
               t1 = 0.03 * 0.52 + 0.14 * 0.1 + 0.83 * 0.9;
  EXPECT_EQ(s.runner_up_id, 1);
  EXPECT_NEAR(s.margin, (t0 - 0.01) - (t1 - 0.06), 1e-12);
  int brute_to = -1;
  const double step = 0.0025;
  const double brute = BruteForceFlip(plan, step, &brute_to);
  ASSERT_TRUE(std::isfinite(brute));
  EXPECT_LE(s.flip_distance, brute + 1e-12);
  EXPECT_GE(s.flip_distance, brute - 2 * step);
  EXPECT_EQ(s.flip_to, brute_to);
  // Random plans and walks against the brute force.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0, 1);
  int compared = 0;
  for (int trial = 0; trial < 30; ++trial) {
    std::vector<Spec> sp;
    const int n = 3 + trial % 5;
    for (int i = 0; i < n; ++i) sp.push_back({i, u(rng), u(rng) * 0.3, u(rng)});
    Plan q = MakeTestPlan(sp, 0.2, 0.3, 0.5);
    for (auto& r : q.ranked) r.walk_m = 8 * u(rng);
    q.options.travel_weight = 0.02;
    q = Reweighted(q, 0.2, 0.3, 0.5);
    const ChoiceStability st = AnalyzeChoice(q);
    int to = -1;
    const double b = BruteForceFlip(q, 0.005, &to);
    if (!std::isfinite(b)) continue;
    ASSERT_TRUE(std::isfinite(st.flip_distance)) << "trial " << trial;
    EXPECT_LE(st.flip_distance, b + 1e-12) << "trial " << trial;
    EXPECT_GE(st.flip_distance, b - 2 * 0.005) << "trial " << trial;
    EXPECT_EQ(st.flip_to, to) << "trial " << trial;
    ++compared;
  }
  EXPECT_GE(compared, 15);
}

TEST(Stability, ATossUpBetweenBasePositionsIsSaidSo) {
  const Plan plan = MakeTestPlan({{0, 0.9, 0.1, 0.90},
                                  {1, 0.9, 0.1, 0.895},
                                  {1, 0.9, 0.1, 0.894},
                                  {2, 0.9, 0.1, 0.893},
                                  {3, 0.2, 0.1, 0.5}},
                                 0.03, 0.14, 0.83);
  const ChoiceStability s = AnalyzeChoice(plan);
  EXPECT_TRUE(s.toss_up);
  EXPECT_EQ(s.near_positions, 3);
  ASSERT_EQ(s.near_groups.size(), 3u);
  EXPECT_EQ(s.near_groups[1], (std::vector<int>{1, 2}));  // one base position, two pitches
  EXPECT_EQ(s.runner_up_id, 1);
  EXPECT_NEAR(s.margin, 0.83 * 0.005, 1e-12);
  EXPECT_NE(s.Summary().find("Toss-up: 2 other base positions score within 0.01 of candidate 0"),
            std::string::npos)
      << s.Summary();
  // The rivals differ from candidate 0 in S_o only, and are lower: with
  // w_o = 0 they tie, and ties go to the lower id, so no weights flip it.
  EXPECT_FALSE(std::isfinite(s.flip_distance));
  EXPECT_EQ(s.flip_to, -1);
  int brute_to = -1;
  EXPECT_FALSE(std::isfinite(BruteForceFlip(plan, 0.01, &brute_to)));
}

TEST(Stability, NoRecommendationAndNoRival) {
  const Plan none = MakeTestPlan({{0, 0.5, 0.1, 0.5, false}}, 0.03, 0.14, 0.83);
  EXPECT_EQ(AnalyzeChoice(none).recommended_id, -1);
  EXPECT_EQ(AnalyzeChoice(none).ToJson()["recommended_id"], -1);
  const Plan alone = MakeTestPlan({{0, 0.5, 0.1, 0.5}, {0, 0.4, 0.1, 0.4}}, 0.03, 0.14, 0.83);
  const ChoiceStability s = AnalyzeChoice(alone);
  EXPECT_EQ(s.runner_up_id, -1);
  EXPECT_FALSE(std::isfinite(s.flip_distance));  // 1 is worse in every component
  EXPECT_EQ(s.flip_to, -1);
  EXPECT_TRUE(s.ToJson()["flip"].is_null());
  EXPECT_NE(s.Summary().find("only base position"), std::string::npos) << s.Summary();
  StabilityOptions bad;
  bad.near = -1;
  EXPECT_THROW(AnalyzeChoice(alone, bad), std::exception);
}

}  // namespace
}  // namespace oanbv
