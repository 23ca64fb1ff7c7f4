// `oanbv sweep` — the evaluator weight sweep of Sec. IV-B.
//
//   oanbv sweep --out DIR [--trials 20] [--families indoor,outdoor] [--step 0.02]
//   oanbv sweep --out DIR --from DIR/sweep_candidates.csv [--step 0.01]   (re-grid only)
//   oanbv sweep --out DIR/shard-i --shard i/n ...; oanbv sweep --out DIR --from DIR/shard-*
//
// Writes sweep_candidates.csv (S_v, S_a, S_o, R_vis per valid candidate),
// sweep_grid.csv (SNR per weight triple), heatmap.png and sweep.md.
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>
#include <vector>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/experiments/benchmark.h"
#include "app/experiments/sweep.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/version.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"

namespace oanbv::app {
namespace {
namespace fs = std::filesystem;

struct SweepArgs {
  std::string out;
  std::vector<std::string> from;  // candidate CSVs (or their directories) to re-grid or merge
  std::string shard = "0/1";
  bool partial = false;
  int trials = 20;
  uint32_t seed = 0;
  std::string families = "indoor,outdoor";
  int width = 320, height = 240;
  int positions = 100, pitches = 10;
  double step = 0.02;
  std::string initial_view = "hard";  // datasets/simulator.h InitialViewRule
  bool quiet = false;
};

int Run(const SweepArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<SweepCandidate> cands;
  if (!a.from.empty()) {
    // Re-grid stored candidates; several inputs are the shards of one run.
    std::vector<std::string> csvs;
    for (const auto& in : a.from)
      csvs.push_back(fs::is_directory(in) ? (fs::path(in) / "sweep_candidates.csv").string() : in);
    CheckShardSet(csvs, a.partial);
    for (const auto& csv : csvs) {
      const auto c = ReadSweepCandidatesCsv(csv);
      cands.insert(cands.end(), c.begin(), c.end());
    }
    // Trial order, as one process writes them (shards interleave trials).
    std::stable_sort(
        cands.begin(), cands.end(),
        [](const SweepCandidate& x, const SweepCandidate& y) { return x.trial < y.trial; });
  } else {
    SweepOptions o;
    o.families.clear();
    std::stringstream ss(a.families);
    std::string f;
    while (std::getline(ss, f, ',')) {
      SceneFamily fam;
      if (!SceneFamilyFromString(f, &fam))
        throw InputError("--families", "", "unknown family \"" + f + "\"");
      o.families.push_back(fam);
    }
    o.trials = a.trials;
    o.seed = a.seed;
    o.width = a.width;
    o.height = a.height;
    const InitialViewOptions view = InitialViewRuleFlag(a.initial_view);
    o.min_visible = view.min_visible;
    o.max_visible = view.max_visible;
    o.max_visible_surface = view.max_visible_surface;
    o.elevation.num_positions = a.positions;
    o.elevation.num_pitches = a.pitches;
    ParseShard(a.shard, &o.shard_index, &o.shard_count);
    std::string error;
    if (!o.IsValid(&error)) throw InputError("sweep", "", error);
    ShardRecord record;
    record.version = CodeVersion();
    record.options = SweepOptionsJson(o);
    record.index = o.shard_index;
    record.count = o.shard_count;
    WriteOrCheckShardRecord(a.out, "sweep_candidates.csv", record);
    std::unique_ptr<Progress> bar;
    if (!a.quiet) bar = std::make_unique<Progress>("sweep", o.families.size() * o.trials);
    cands = RunSweepTrials(o, [&](const BenchProgress& p) {
      if (bar) bar->Update(p.done);
    });
    if (bar) bar->Finish();
    if (o.shard_count > 1) {
      WriteFileAtomically((fs::path(a.out) / "sweep_candidates.csv").string(),
                          SweepCandidatesCsv(cands));
      std::cout << "shard " << a.shard << ": " << cands.size() << " candidates in " << a.out
                << "/sweep_candidates.csv (merge: oanbv sweep --out DIR --from SHARD_DIRS...)\n";
      return kExitOk;
    }
  }
  const SweepResult r = SweepWeights(cands, a.step);
  fs::create_directories(a.out);
  WriteFileAtomically((fs::path(a.out) / "sweep_candidates.csv").string(),
                      SweepCandidatesCsv(cands));
  WriteFileAtomically((fs::path(a.out) / "sweep_grid.csv").string(), SweepGridCsv(r));
  WriteSweepHeatmap(r, (fs::path(a.out) / "heatmap.png").string());
  std::ostringstream md;
  md << std::fixed << std::setprecision(3) << "trials " << r.trials << ", candidates "
     << cands.size() << ", step " << r.step << ", " << r.cells.size() << " weight triples\n\n"
     << "| | w_v | w_a | w_o | mean R_vis | std | SNR |\n|---|---|---|---|---|---|---|\n"
     << "| ours (best SNR) | " << r.best.w_v << " | " << r.best.w_a << " | " << r.best.w_o << " | "
     << r.best.mean << " | " << r.best.std << " | " << r.best.snr << " |\n"
     << "| paper's optimum (nearest grid point) | " << r.paper.w_v << " | " << r.paper.w_a << " | "
     << r.paper.w_o << " | " << r.paper.mean << " | " << r.paper.std << " | " << r.paper.snr
     << " |\n";
  WriteFileAtomically((fs::path(a.out) / "sweep.md").string(), md.str());
  std::cout << md.str() << "wall time " << std::fixed << std::setprecision(1)
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()
            << " s\n";
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "sweep", "Weight sweep of the OA-NBV evaluator (SNR of R_vis, paper Sec. IV-B)");
  auto a = std::make_shared<SweepArgs>();
  cmd->add_option("--out", a->out, "Output directory (required)");
  cmd->add_option("--from", a->from,
                  "Re-grid earlier sweep_candidates.csv files (or their directories) instead of "
                  "simulating; several = the shards of one run, merged");
  cmd->add_option("--shard", a->shard,
                  "Run shard i of n (trials g with g mod n == i); writes only "
                  "sweep_candidates.csv and shard.json (merge with --from)")
      ->capture_default_str();
  cmd->add_flag("--partial", a->partial, "With --from: merge even when some shards are missing");
  cmd->add_option("--trials", a->trials, "Trials per family")->capture_default_str();
  cmd->add_option("--seed", a->seed, "Base seed (same scenes as `oanbv bench`)")
      ->capture_default_str();
  cmd->add_option("--families", a->families, "Scene families, comma-separated")
      ->capture_default_str();
  cmd->add_option("--width", a->width, "Simulated image width, px")->capture_default_str();
  cmd->add_option("--height", a->height, "Simulated image height, px")->capture_default_str();
  cmd->add_option("--positions", a->positions, "Elevation candidates: base positions M")
      ->capture_default_str();
  cmd->add_option("--pitches", a->pitches, "Elevation candidates: pitches per position")
      ->capture_default_str();
  cmd->add_option("--step", a->step, "Weight grid step (<= 0.02 for the paper's sweep)")
      ->capture_default_str();
  cmd->add_option("--initial-view", a->initial_view,
                  "Initial-view rule: hard (1-3 of 17 keypoints and at most 25 % of the body's "
                  "surface visible) | moderate (10-60 % of the keypoints), as `oanbv bench`")
      ->capture_default_str();
  cmd->add_flag("--quiet", a->quiet, "No progress bar");
  cmd->callback([a, action] { *action = [a] { return Run(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(sweep, Setup);
}  // namespace oanbv::app
