// The planning flags `plan` and `serve` share: candidate generator (Eq. 1),
// seed, Eq. 2 weights and the occlusion test (docs/EVALUATOR.md).
#pragma once

#include <cstdint>
#include <string>

#include <CLI/CLI.hpp>

#include "core/planning/plan.h"

namespace oanbv::app {

// "--shard i/n" -> (i, n) for bench, sweep and bench align; throws
// InputError naming --shard when malformed (the range is checked by the
// options' IsValid).
void ParseShard(const std::string& text, int* index, int* count);

// The default Eq. 2 weights as --weights takes them ("w_v,w_a,w_o").
std::string DefaultWeightsText();

struct PlanFlags {
  uint32_t seed = 0;
  std::string weights;  // "w_v,w_a,w_o"; empty: the defaults
  std::string generator = "elevation";
  int positions = ElevationGeneratorOptions().num_positions;
  int pitches = ElevationGeneratorOptions().num_pitches;
  std::string occlusion_eye = "camera";
  std::string occluders = "background";
  bool map_occluders = true;  // --map-occluders / --no-map-occluders
  double min_in_frame = OperatorEvaluatorDefaults().min_in_frame;  // --min-in-frame
  double max_unmapped = PlanOptions().max_unmapped;                // --max-unmapped
  bool paper = false;  // --paper: no map occluders, min_in_frame 0, max_unmapped 0
};

// Adds --seed, --weights, --generator, --positions, --pitches,
// --occlusion-eye, --occluders, --[no-]map-occluders, --min-in-frame,
// --max-unmapped and --paper to cmd.
void AddPlanFlags(CLI::App* cmd, PlanFlags* flags, const std::string& seed_help);

// Writes the flags into o; throws InputError naming the flag that is wrong.
void ApplyPlanFlags(const PlanFlags& flags, PlanOptions* o);

// --occlusion-eye and --occluders alone (for `bench`, whose other flags differ).
void AddOcclusionFlags(CLI::App* cmd, std::string* occlusion_eye, std::string* occluders);
void ApplyOcclusionFlags(const std::string& occlusion_eye, const std::string& occluders,
                         EvaluatorOptions* o);

}  // namespace oanbv::app
