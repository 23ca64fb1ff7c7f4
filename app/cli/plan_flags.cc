#include "app/cli/plan_flags.h"

#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "app/pipeline/app_util.h"
#include "core/geometry/error.h"

namespace oanbv::app {

InitialViewOptions InitialViewRuleFlag(const std::string& text) {
  InitialViewRule rule;
  if (!FromString(text, &rule))
    throw InputError("--initial-view", "",
                     "must be \"hard\" or \"moderate\", got \"" + text + "\"");
  InitialViewOptions v;
  ApplyInitialViewRule(rule, &v);
  return v;
}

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

void AddPersonFlags(CLI::App* cmd, PersonFlags* f) {
  cmd->add_option("--person-box", f->box,
                  "For a capture without a mesh estimate: the person's box on the camera image, "
                  "x0,y0,x1,y1 px; used before the capture's own mask or box (without it: the "
                  "capture's mask or box, then the HOG detector)");
  cmd->add_option("--person-click", f->clicks,
                  "For a capture without a mesh estimate: a pixel u,v on the person "
                  "(repeatable)");
  cmd->add_option("--hypothesis", f->hypothesis,
                  "For a capture without a mesh estimate: plan on this hypothesis of the body "
                  "model's fit (0 = the best; the plan lists them)")
      ->capture_default_str();
}

PersonHint PersonHintFrom(const PersonFlags& f) {
  auto numbers = [](const std::string& text, size_t n, const char* flag) {
    std::vector<double> v;
    std::stringstream ss(text);
    std::string item;
    while (std::getline(ss, item, ',')) {
      size_t used = 0;
      double x = 0;
      try {
        x = std::stod(item, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used == 0 || used != item.size() || !std::isfinite(x))
        throw InputError(
            flag, "",
            "'" + text + "' is not " + std::to_string(n) + " comma-separated numbers (pixels)");
      v.push_back(x);
    }
    if (v.size() != n)
      throw InputError(
          flag, "",
          "'" + text + "' must be " + std::to_string(n) + " comma-separated numbers (pixels)");
    return v;
  };
  PersonHint h;
  if (!f.box.empty()) {
    const auto v = numbers(f.box, 4, "--person-box");
    h.box = std::array<double, 4>{v[0], v[1], v[2], v[3]};
  }
  for (const auto& c : f.clicks) {
    const auto v = numbers(c, 2, "--person-click");
    h.points.emplace_back(v[0], v[1]);
  }
  return h;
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
  auto* travel =
      cmd->add_option("--travel-weight", f->travel_weight,
                      "Rank views by S_total - this x the walk there in metres, so of two views "
                      "that score alike the nearer is recommended (S_total per metre, 0..1; 0 = "
                      "off, the paper's ranking; docs/EVALUATOR.md)")
          ->capture_default_str();
  cmd->add_flag("--paper", f->paper,
                "The paper's method exactly: --no-map-occluders --min-in-frame 0 --max-unmapped 0 "
                "--travel-weight 0")
      ->excludes(map)
      ->excludes(floor)
      ->excludes(unmapped)
      ->excludes(travel);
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
  o->travel_weight = f.paper ? 0.0 : share(f.travel_weight, "--travel-weight");
}

namespace {

// 20000000 -> "20M", 536870912 -> "512MiB": a default as a flag takes it.
std::string LimitText(uint64_t v) {
  const std::pair<uint64_t, const char*> units[] = {
      {uint64_t{1} << 30, "GiB"}, {uint64_t{1} << 20, "MiB"}, {uint64_t{1} << 10, "KiB"},
      {1'000'000'000, "G"},       {1'000'000, "M"},           {1'000, "k"}};
  for (const auto& [scale, name] : units)
    if (v >= scale && v % scale == 0) return std::to_string(v / scale) + name;
  return std::to_string(v);
}

uint64_t LimitOr(const std::optional<std::string>& text, const char* flag, uint64_t fallback) {
  return text ? ParseReaderLimit(*text, flag) : fallback;
}

}  // namespace

uint64_t ParseReaderLimit(const std::string& text, const std::string& flag) {
  size_t digits = 0;
  while (digits < text.size() && text[digits] >= '0' && text[digits] <= '9') ++digits;
  const std::string suffix = text.substr(digits);
  const std::pair<const char*, uint64_t> scales[] = {{"", 1},
                                                     {"k", 1'000},
                                                     {"K", 1'000},
                                                     {"M", 1'000'000},
                                                     {"G", 1'000'000'000},
                                                     {"KiB", uint64_t{1} << 10},
                                                     {"MiB", uint64_t{1} << 20},
                                                     {"GiB", uint64_t{1} << 30}};
  uint64_t scale = 0;
  for (const auto& [name, value] : scales)
    if (suffix == name) scale = value;
  // 13 digits hold every value up to 10^12 and cannot overflow below.
  if (digits > 0 && digits <= 13 && scale > 0) {
    const uint64_t v = std::stoull(text.substr(0, digits));
    if (v >= 1 && v <= kMaxReadLimit / scale) return v * scale;
  }
  throw InputError(flag, "",
                   "must be a whole number from 1 to 10^12, optionally with a suffix k, M, G "
                   "(x 1000^n) or KiB, MiB, GiB (x 1024^n) (got '" +
                       text.substr(0, 40) + "')");
}

void AddCaptureLimitFlags(CLI::App* cmd, ReaderFlags* f) {
  const CaptureReadOptions d;
  const std::string group = "Reader limits (docs/CAPTURE_FORMAT.md)";
  cmd->add_option("--max-points", f->max_points,
                  "Largest point count a cloud file may declare (default " +
                      LimitText(d.cloud.max_points) + ")")
      ->group(group);
  cmd->add_option("--max-pixels", f->max_pixels,
                  "Largest width x height of the camera and of each PNG (default " +
                      LimitText(d.max_pixels) + ")")
      ->group(group);
  cmd->add_option("--max-manifest-bytes", f->max_manifest_bytes,
                  "Largest capture.json (default " + LimitText(d.max_manifest_bytes) + ")")
      ->group(group);
  cmd->add_option(
         "--max-json-bytes", f->max_json_bytes,
         "Largest elevation.json and human.json (default " + LimitText(d.max_json_bytes) + ")")
      ->group(group);
  cmd->add_option("--max-mesh-vertices", f->max_mesh_vertices,
                  "Most vertices in a mesh file (default " + LimitText(d.mesh.max_vertices) + ")")
      ->group(group);
  cmd->add_option("--max-mesh-faces", f->max_mesh_faces,
                  "Most triangles in a mesh file (default " + LimitText(d.mesh.max_faces) + ")")
      ->group(group);
  cmd->add_option("--max-mesh-bytes", f->max_mesh_bytes,
                  "Largest mesh file (default " + LimitText(d.mesh.max_file_bytes) + ")")
      ->group(group);
}

void AddOutsideLinksFlag(CLI::App* cmd, ReaderFlags* f) {
  cmd->add_flag("--allow-outside-links", f->allow_outside_links,
                "Follow symbolic links that lead out of the capture directory (refused by "
                "default: a capture's files must lie inside it)")
      ->group("Reader limits (docs/CAPTURE_FORMAT.md)");
}

void AddBodyModelLimitFlag(CLI::App* cmd, ReaderFlags* f) {
  cmd->add_option("--max-body-model-bytes", f->max_body_model_bytes,
                  "Largest --body-model .npz file (default " +
                      LimitText(NpzReadOptions().max_file_bytes) + ")")
      ->group("Reader limits (docs/CAPTURE_FORMAT.md)");
}

CaptureReadOptions CaptureReadOptionsFrom(const ReaderFlags& f) {
  CaptureReadOptions o;
  o.cloud.max_points = LimitOr(f.max_points, "--max-points", o.cloud.max_points);
  o.max_pixels = LimitOr(f.max_pixels, "--max-pixels", o.max_pixels);
  o.max_manifest_bytes =
      LimitOr(f.max_manifest_bytes, "--max-manifest-bytes", o.max_manifest_bytes);
  o.max_json_bytes = LimitOr(f.max_json_bytes, "--max-json-bytes", o.max_json_bytes);
  o.mesh.max_vertices = LimitOr(f.max_mesh_vertices, "--max-mesh-vertices", o.mesh.max_vertices);
  o.mesh.max_faces = LimitOr(f.max_mesh_faces, "--max-mesh-faces", o.mesh.max_faces);
  o.mesh.max_file_bytes = LimitOr(f.max_mesh_bytes, "--max-mesh-bytes", o.mesh.max_file_bytes);
  o.allow_outside_links = f.allow_outside_links;
  return o;
}

NpzReadOptions BodyModelReadOptionsFrom(const ReaderFlags& f) {
  NpzReadOptions o;
  o.max_file_bytes = LimitOr(f.max_body_model_bytes, "--max-body-model-bytes", o.max_file_bytes);
  return o;
}

}  // namespace oanbv::app
