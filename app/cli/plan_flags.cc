#include "app/cli/plan_flags.h"

#include <cstdio>
#include <stdexcept>

#include "app/pipeline/app_util.h"
#include "core/geometry/error.h"

namespace oanbv::app {

void ParseShard(const std::string& text, int* index, int* count) {
  const auto slash = text.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument(text);
    *index = std::stoi(text.substr(0, slash));
    *count = std::stoi(text.substr(slash + 1));
  } catch (const std::exception&) {
    throw InputError("--shard", "", "must be i/n (e.g. 0/4), got \"" + text + "\"");
  }
}

std::string DefaultWeightsText() {
  char text[64];
  std::snprintf(text, sizeof text, "%g,%g,%g", kDefaultWv, kDefaultWa, kDefaultWo);
  return text;
}

void AddOcclusionFlags(CLI::App* cmd, std::string* occlusion_eye, std::string* occluders) {
  cmd->add_option(
         "--occlusion-eye", *occlusion_eye,
         "Where occlusion is seen from: camera (each candidate's optical centre) or position "
         "(the pitch-0 camera centre, shared by a position's pitches: ~2.5x faster, approximate; "
         "docs/EVALUATOR.md)")
      ->capture_default_str();
  cmd->add_option(
         "--occluders", *occluders,
         "Scene points that can hide the person: background (P_bg) or all (P_tgt and P_bg, the "
         "paper's wording)")
      ->capture_default_str();
}

void ApplyOcclusionFlags(const std::string& occlusion_eye, const std::string& occluders,
                         EvaluatorOptions* o) {
  if (!FromString(occlusion_eye, &o->eye))
    throw InputError("--occlusion-eye", "",
                     "must be 'camera' or 'position' (got '" + occlusion_eye + "')");
  if (!FromString(occluders, &o->occluders))
    throw InputError("--occluders", "", "must be 'background' or 'all' (got '" + occluders + "')");
}

void AddPlanFlags(CLI::App* cmd, PlanFlags* f, const std::string& seed_help) {
  cmd->add_option("--seed", f->seed, seed_help)->capture_default_str();
  cmd->add_option("--weights", f->weights,
                  "w_v,w_a,w_o (Eq. 2; >= 0, sum 1; default " + DefaultWeightsText() + ")");
  cmd->add_option("--generator", f->generator, "elevation (Eq. 1) or shell")->capture_default_str();
  cmd->add_option("--positions", f->positions, "M base positions (elevation generator)")
      ->capture_default_str();
  cmd->add_option("--pitches", f->pitches, "pitches per position")->capture_default_str();
  AddOcclusionFlags(cmd, &f->occlusion_eye, &f->occluders);
  auto* map = cmd->add_flag(
      "--map-occluders,!--no-map-occluders", f->map_occluders,
      "Also let the elevation map's obstacle faces hide the person (what the LiDAR saw and "
      "the camera did not; default on; off = the paper's camera cloud only; "
      "docs/EVALUATOR.md)");
  auto* floor =
      cmd->add_option(
             "--min-in-frame", f->min_in_frame,
             "Recommend only views with at least this share of the body in frame (S_v, 0..1; "
             "0 = the paper, whose S_o rewards cropping the person away; docs/EVALUATOR.md)")
          ->capture_default_str();
  auto* unmapped =
      cmd->add_option(
             "--max-unmapped", f->max_unmapped,
             "Prefer views whose lines of sight to the body are mapped: recommend the best "
             "view with less than this share crossing unmapped ground, when there is one "
             "(0..1; 0 = no preference, the paper; docs/EVALUATOR.md)")
          ->capture_default_str();
  cmd->add_flag("--paper", f->paper,
                "The paper's method exactly: --no-map-occluders --min-in-frame 0 --max-unmapped 0")
      ->excludes(map)
      ->excludes(floor)
      ->excludes(unmapped);
}

void ApplyPlanFlags(const PlanFlags& f, PlanOptions* o) {
  if (!FromString(f.generator, &o->generator.kind))
    throw InputError("--generator", "",
                     "must be 'elevation' or 'shell' (got '" + f.generator + "')");
  o->generator.seed = f.seed;
  o->generator.elevation.num_positions = f.positions;
  o->generator.elevation.num_pitches = f.pitches;
  if (!f.weights.empty()) {
    const auto w = ParseNumberList(f.weights, "--weights", 3);
    o->evaluator.w_v = w[0];
    o->evaluator.w_a = w[1];
    o->evaluator.w_o = w[2];
  }
  ApplyOcclusionFlags(f.occlusion_eye, f.occluders, &o->evaluator);
  // Named by flag here; PlanOptions::IsValid checks the same ranges for the API.
  auto share = [](double v, const char* flag) {
    if (!(v >= 0 && v <= 1))
      throw InputError(flag, "", "must be a share in [0, 1] (got " + std::to_string(v) + ")");
    return v;
  };
  o->map_occluders = f.map_occluders && !f.paper;
  o->evaluator.min_in_frame = f.paper ? 0.0 : share(f.min_in_frame, "--min-in-frame");
  o->max_unmapped = f.paper ? 0.0 : share(f.max_unmapped, "--max-unmapped");
}

}  // namespace oanbv::app
