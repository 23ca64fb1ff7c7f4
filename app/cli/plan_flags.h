// The flags commands share: the planning flags of `plan` and `serve`
// (candidate generator (Eq. 1), seed, Eq. 2 weights, the occlusion test;
// docs/EVALUATOR.md) and the reader limits of every command that reads
// captures, meshes or body models (docs/CAPTURE_FORMAT.md, "Limits").
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "app/pipeline/person_finder.h"
#include "core/body/npz.h"
#include "core/planning/plan.h"
#include "datasets/capture.h"
#include "datasets/simulator.h"

namespace oanbv::app {

// "--shard i/n" -> (i, n) for bench, sweep and bench align; throws
// InputError naming --shard when malformed (the range is checked by the
// options' IsValid).
void ParseShard(const std::string& text, int* index, int* count);

// The bounds of an --initial-view rule name ("hard" | "moderate",
// datasets/simulator.h InitialViewRule); InputError naming the flag when
// it is neither.
InitialViewOptions InitialViewRuleFlag(const std::string& text);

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
  double travel_weight = PlanOptions().travel_weight;              // --travel-weight
  bool paper = false;  // --paper: no map occluders, min_in_frame 0, max_unmapped 0
};

// Adds --seed, --weights, --generator, --positions, --pitches,
// --occlusion-eye, --occluders, --[no-]map-occluders, --min-in-frame,
// --max-unmapped and --paper to cmd.
void AddPlanFlags(CLI::App* cmd, PlanFlags* flags, const std::string& seed_help);

// Writes the flags into o; throws InputError naming the flag that is wrong.
void ApplyPlanFlags(const PlanFlags& flags, PlanOptions* o);

// Where the operator marked the person, for a capture without a mesh
// estimate: --person-box x0,y0,x1,y1 and --person-click u,v (repeatable),
// in camera pixels (app/pipeline/person_finder.h).
struct PersonFlags {
  std::string box;
  std::vector<std::string> clicks;
  int hypothesis = 0;  // --hypothesis: which template-fit hypothesis is m*
};
void AddPersonFlags(CLI::App* cmd, PersonFlags* flags);
// Throws InputError naming the flag.
PersonHint PersonHintFrom(const PersonFlags& flags);

// --occlusion-eye and --occluders alone (for `bench`, whose other flags differ).
void AddOcclusionFlags(CLI::App* cmd, std::string* occlusion_eye, std::string* occluders);
void ApplyOcclusionFlags(const std::string& occlusion_eye, const std::string& occluders,
                         EvaluatorOptions* o);

// What the readers may accept, as typed (unset = the reader's default). A
// value is a whole number in [1, 10^12], optionally with a suffix: k, M, G
// (x 1000^n) or KiB, MiB, GiB (x 1024^n), e.g. 20M, 512MiB.
struct ReaderFlags {
  std::optional<std::string> max_points;            // CloudReadOptions::max_points
  std::optional<std::string> max_pixels;            // CaptureReadOptions::max_pixels
  std::optional<std::string> max_manifest_bytes;    // CaptureReadOptions::max_manifest_bytes
  std::optional<std::string> max_json_bytes;        // CaptureReadOptions::max_json_bytes
  std::optional<std::string> max_mesh_vertices;     // MeshReadOptions::max_vertices
  std::optional<std::string> max_mesh_faces;        // MeshReadOptions::max_faces
  std::optional<std::string> max_mesh_bytes;        // MeshReadOptions::max_file_bytes
  std::optional<std::string> max_body_model_bytes;  // NpzReadOptions::max_file_bytes
  bool allow_outside_links = false;                 // CaptureReadOptions::allow_outside_links
};

// --max-points, --max-pixels, --max-manifest-bytes, --max-json-bytes,
// --max-mesh-vertices, --max-mesh-faces, --max-mesh-bytes (help text
// gives each default).
void AddCaptureLimitFlags(CLI::App* cmd, ReaderFlags* flags);
// --allow-outside-links: follow symbolic links that leave the capture
// directory (refused by default; the server has no such flag).
void AddOutsideLinksFlag(CLI::App* cmd, ReaderFlags* flags);
// --max-body-model-bytes: the largest SMPL .npz file (--body-model).
void AddBodyModelLimitFlag(CLI::App* cmd, ReaderFlags* flags);

// The options the flags give; throws InputError naming the flag for a
// value that is not a whole number in [1, 10^12] (0, negative, text).
CaptureReadOptions CaptureReadOptionsFrom(const ReaderFlags& flags);
NpzReadOptions BodyModelReadOptionsFrom(const ReaderFlags& flags);

// One reader limit: `text` as above; else InputError naming `flag`.
uint64_t ParseReaderLimit(const std::string& text, const std::string& flag);

}  // namespace oanbv::app
