// Re-ranking a plan for the operator's weights (core Reweighted: Eq. 2 and
// the ranking rule), as GET /api/plans/{id}/ranking does for every slider
// move, and the compact answer it sends. Results in docs/BENCHMARKS.md.
//
// Workload: a plan of N synthetic candidates (ids 0..N-1; reachable 90 %,
// n_in > 0 for 80 %, S_v, S_a, S_o uniform from seed 1; unmapped shares
// uniform), the operator defaults for min_in_frame and max_unmapped.
#include <benchmark/benchmark.h>

#include <random>

#include <nlohmann/json.hpp>

#include "core/planning/plan.h"

namespace oanbv {
namespace {

Plan SyntheticPlan(int n) {
  Plan p;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < n; ++i) {
    RankedCandidate r;
    r.candidate.id = i;
    r.candidate.reachable = u(rng) < 0.9;
    r.score.n_in = u(rng) < 0.8 ? 1 + static_cast<size_t>(u(rng) * 5000) : 0;
    r.score.S_v = u(rng);
    r.score.S_a = 0.1 * r.score.S_v;
    r.score.S_o = u(rng);
    r.unmapped_share = u(rng);
    p.ranked.push_back(r);
  }
  return Reweighted(p, kDefaultWv, kDefaultWa, kDefaultWo);
}

void BM_Reweighted(benchmark::State& st) {
  const Plan plan = SyntheticPlan(static_cast<int>(st.range(0)));
  double w_v = 0.0;
  for (auto _ : st) {
    w_v = w_v > 0.5 ? 0.0 : w_v + 0.01;  // a slider moving
    const Plan p = Reweighted(plan, w_v, 0.14, 0.86 - w_v);
    benchmark::DoNotOptimize(p.recommended_id);
  }
}
BENCHMARK(BM_Reweighted)->Arg(1000)->Arg(10000)->Unit(benchmark::kMicrosecond);

// Reweighted plus the endpoint's answer body ([id, rank, S_total] per candidate).
void BM_RerankAnswer(benchmark::State& st) {
  const Plan plan = SyntheticPlan(static_cast<int>(st.range(0)));
  for (auto _ : st) {
    const Plan p = Reweighted(plan, 0.2, 0.14, 0.66);
    nlohmann::json c = nlohmann::json::array();
    for (const auto& r : p.ranked) c.push_back({r.candidate.id, r.rank, r.score.S_total});
    const std::string body =
        nlohmann::json{{"recommended_id", p.recommended_id}, {"candidates", c}}.dump();
    benchmark::DoNotOptimize(body.data());
  }
}
BENCHMARK(BM_RerankAnswer)->Arg(1000)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace oanbv

BENCHMARK_MAIN();
