// The evaluator weight sweep of Sec. IV-B.
//
// Per trial: a simulated occluded initial view, Algorithm 1, the elevation
// generator's candidates (Eq. 1) and the OA-NBV components S_v, S_a, S_o of
// every candidate (they do not depend on the weights). The paper renders
// every candidate and runs RTMPose; here R_vis of a candidate is the
// ground-truth oracle's keypoint visibility from the candidate's camera pose
// (exact segment casting, datasets/sim_oracle.h), 0 when fewer than
// `min_keypoints` are visible (the detector model of the benchmark, without
// its area floor, which would need a render). Candidates that are
// unreachable or see no mesh vertex (n_in = 0) are "visually invalid" and
// excluded, as in the paper.
//
// For every (w_v, w_a, w_o) on the simplex grid of step `step`: per trial
// i* = argmax S_total over the valid candidates; SNR = mean / std of R_vis
// at i* over the trials (std with n - 1; SNR = 0 when std < 1e-9, i.e. the
// same R_vis in every trial, a degenerate optimum).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/experiments/benchmark.h"
#include "core/perception/extraction.h"
#include "core/planning/candidates.h"
#include "core/planning/evaluator.h"
#include "datasets/sim_scene.h"

namespace oanbv {

struct SweepOptions {
  std::vector<SceneFamily> families = {SceneFamily::kIndoor, SceneFamily::kOutdoor};
  int trials = 20;  // per family
  std::uint32_t seed = 0;
  int width = 320, height = 240;
  // The initial view (datasets/simulator.h); defaults: InitialViewRule::kHard.
  double min_visible = 0.05, max_visible = 0.20, max_visible_surface = 0.25;
  ElevationGeneratorOptions elevation;  // M = 100 positions x 10 pitches (the paper's)
  EvaluatorOptions evaluator;           // occlusion settings (weights unused)
  ExtractionOptions extraction;
  int min_keypoints = 3;
  int shard_index = 0, shard_count = 1;  // this process runs trials g with g mod count == index
  bool IsValid(std::string* error) const;
};

// Every option that changes a candidate row (the shard does not), for the
// shard record (app/experiments/benchmark.h, ShardRecord).
nlohmann::json SweepOptionsJson(const SweepOptions& options);

struct SweepCandidate {
  int trial = 0;  // index over all trials of all families
  std::string family;
  int candidate = 0;
  double S_v = 0, S_a = 0, S_o = 0, r_vis = 0;
};

std::vector<SweepCandidate> RunSweepTrials(
    const SweepOptions& options,
    const std::function<void(const BenchProgress&)>& progress = nullptr);

struct SweepCell {
  double w_v = 0, w_a = 0, w_o = 0;
  double mean = 0, std = 0, snr = 0;
};
struct SweepResult {
  double step = 0.02;
  int trials = 0;
  std::vector<SweepCell> cells;
  SweepCell best;
  SweepCell paper;  // the cell at the paper's weights (kDefaultWv, kDefaultWa, kDefaultWo) or the
                    // nearest grid point
};
// Throws InputError when step is not in (0, 0.5] or 1/step is not an integer.
SweepResult SweepWeights(const std::vector<SweepCandidate>& candidates, double step);

std::string SweepCandidatesCsv(const std::vector<SweepCandidate>& candidates);
std::vector<SweepCandidate> ReadSweepCandidatesCsv(const std::string& path);
std::string SweepGridCsv(const SweepResult& result);
// Heatmap (x = w_o, y = w_a, colour = SNR), optimum starred, the paper's
// optimum circled. Written as PNG.
void WriteSweepHeatmap(const SweepResult& result, const std::string& png_path);

}  // namespace oanbv
