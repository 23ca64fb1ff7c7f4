// Placement of the body model in a simulated scene: a
// preset or random pose put plausibly against the geometry at one of the
// scene's person sites (datasets/sim_scene.h):
//   floor         lying (supine / prone / on the side) on the ground; on
//                 uneven terrain the body is tilted to the plane fitted under it
//   against_wall  sitting on the ground with the back touching the wall
//   under_table   lying with head and torso under a table, legs out
//
// Contact and interpenetration (the stated tolerance): after posing, the body
// is lowered until its lowest vertex is `contact_depth` (default 5 mm) below
// the terrain surface, so it rests on the ground; a sitting body is moved
// back until its rearmost vertex is `contact_depth` inside the wall face. A
// placement is accepted only when no vertex lies deeper than
// `penetration_tolerance` (default 0.02 m) inside any solid of the scene
// (terrain, boxes, cylinders; PenetrationDepth). Otherwise the pose jitter,
// heading and position are resampled (up to max_tries); if nothing fits the
// result says so (ok = false) and carries the least-penetrating attempt.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>

#include "core/body/body_model.h"
#include "core/body/body_presets.h"
#include "datasets/sim_scene.h"
#include "render/renderer.h"

namespace oanbv {

enum class PoseSource { kPreset, kRandom };
const char* ToString(PoseSource source);  // "preset" | "random"
bool PoseSourceFromString(const std::string& name, PoseSource* source);

struct HumanPlacementOptions {
  // kPreset: the mode's preset (lying_* for floor/under_table, sitting for
  // against_wall) plus jitter. kRandom: the preset's root orientation with
  // every other joint drawn from RandomPose and blended in by random_mix.
  PoseSource pose_source = PoseSource::kPreset;
  // Forces one preset (name as in core/body/body_presets.h); empty = by mode.
  std::string preset;
  double pose_jitter = 0.12;            // rad, sigma per joint component (clamped to joint limits)
  double random_mix = 0.5;              // [0, 1], share of the random pose for kRandom
  double beta_sigma = 0.8;              // betas ~ N(0, sigma), clipped to +-2
  double heading_jitter = 0.35;         // rad, sigma of the heading about the site's
  double penetration_tolerance = 0.02;  // m, deepest allowed vertex inside a solid
  double contact_depth = 0.005;         // m, how far the contact vertex sinks in
  int max_tries = 60;
  bool IsValid(std::string* error) const;
};

struct PlacedHuman {
  bool ok = false;
  std::string message;
  PlacementMode mode = PlacementMode::kFloor;
  int site = 0;                                   // index in SimScene::sites
  std::string pose_name;                          // preset name, or "random(<preset>)"
  BodyParams params;                              // SMPL body frame; transl from PlaceOnGround
  Rigid3d world_from_body = Rigid3d::Identity();  // SMPL body frame -> world
  PosedBody posed;                                // body frame
  render::TriangleMesh mesh;                      // world frame, clothing colours per vertex
  std::array<Eigen::Vector3d, kNumCocoKeypoints> keypoints_in_world{};
  Eigen::Vector3d centroid_in_world = Eigen::Vector3d::Zero();  // vertex mean
  double max_penetration = 0;  // m, deepest vertex inside any scene solid
  int tries = 0;
  std::array<render::Color, 4> clothing{};  // skin, shirt, trousers, shoes
};

// Places a person at a site of `scene`, seeded.
PlacedHuman PlaceHuman(const SimScene& scene, const BodyModel& model,
                       const HumanPlacementOptions& options, uint32_t seed);

// Rebuilds the placed person from stored parameters (re-observation): the
// same mesh, keypoints and penetration as when it was placed.
PlacedHuman RebuildHuman(const SimScene& scene, const BodyModel& model, const BodyParams& params,
                         const Rigid3d& world_from_body,
                         const std::array<render::Color, 4>& clothing);

// World mesh of a posed body, coloured by part group with `clothing`.
render::TriangleMesh PersonMesh(const BodyModel& model, const PosedBody& posed,
                                const Rigid3d& world_from_body,
                                const std::array<render::Color, 4>& clothing);

// Deepest scene-solid penetration (m) of a set of world points, with a
// bounding-box pre-filter (fast for a whole body).
double MaxPenetration(const SimScene& scene, const std::vector<Eigen::Vector3d>& points_in_world);

}  // namespace oanbv
