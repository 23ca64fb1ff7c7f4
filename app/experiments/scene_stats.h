// How cluttered the simulator's scenes are: the occluder densities behind
// the bench's trials (docs/RESULTS.md, "Protocol"), measured on the scenes
// themselves, not on the views.
//
// For one scene, on a grid of `cell` m over its walkable area (the room
// inside its walls; the outdoor scene's bounds):
//   objects       scene objects by kind (ObjectKind names), the ground left
//                 out (indoor walls count: the room's and the partitions);
//   covered_low   share of the cells with a solid `low_height` above the
//                 ground there (default 0.15 m, the Go2's step height; a
//                 vehicle's body, raised on its wheels, may miss it);
//   covered_tall  share with a solid `tall_height` above the ground
//                 (default 0.37 m, the Go2's camera height: the solid hides
//                 what lies behind it from the robot's camera);
//   near_*        the same within `near_radius` m of the person's pelvis
//                 (the site the scene reserved), where the occluders that
//                 matter stand.
// A cell is covered when the point (x, y, ground + h) lies inside a box or
// cylinder of a scene object (PenetrationDepth without the terrain).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "datasets/sim_scene.h"

namespace oanbv {

struct SceneDensityOptions {
  double cell = 0.10;         // m, grid step
  double low_height = 0.15;   // m above the ground
  double tall_height = 0.37;  // m above the ground
  double near_radius = 3.0;   // m around the person
  bool IsValid(std::string* error) const;
};

struct SceneDensity {
  SceneFamily family = SceneFamily::kIndoor;
  int env = 0;
  std::string env_name;
  uint32_t seed = 0;
  std::map<std::string, int> objects;  // kind -> count
  double area_m2 = 0;                  // walkable area
  double covered_low = 0, covered_tall = 0;
  double near_low = 0, near_tall = 0;
};

// Throws InputError on invalid options.
SceneDensity MeasureSceneDensity(const SimScene& scene, const Eigen::Vector2d& person_xy,
                                 const SceneDensityOptions& options = {});

// The scenes of `oanbv bench` trials 0..trials-1 of each family for a base
// seed (attempt 0 of each trial, TrialSeed), with the person placed as the
// bench places them. Trials whose person could not be placed are skipped.
std::vector<SceneDensity> MeasureBenchScenes(const std::vector<SceneFamily>& families, int trials,
                                             uint32_t base_seed,
                                             const SceneDensityOptions& options = {});

// Markdown: per family, one row per sub-environment (means over its
// scenes) and the family's mean; then objects per 100 m^2 by kind.
std::string SceneDensityMarkdown(const std::vector<SceneDensity>& rows,
                                 const SceneDensityOptions& options);
// One CSV row per scene.
std::string SceneDensityCsv(const std::vector<SceneDensity>& rows);

}  // namespace oanbv
