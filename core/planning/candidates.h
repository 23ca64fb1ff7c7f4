// Candidate viewpoint generators (paper Sec. III-B and Sec. IV baselines). One interface,
// GenerateCandidates(), two generators:
//
// * "elevation" (Eq. 1): M base positions sampled uniformly at random, without
//   replacement, among the reachable cells of the elevation map (cell
//   centres), base z = terrain + standing_height, yaw facing the target
//   centroid, P pitches spread uniformly over pitch_range (both endpoints
//   included), and
//       world_from_camera = world_from_base * T_y(pitch) * base_from_camera.
//   Pitch convention: T_y(pitch) is a rotation by +pitch about the base y axis
//   (REP-103: x forward, y left, z up), so a positive pitch turns the nose
//   (+x) DOWN: the forward axis becomes (cos p, 0, -sin p). The pitch rotates
//   the whole mount, offset included, about the base origin, so the camera
//   centre is world_from_base * R_y(pitch) * t_mount and its height is
//   terrain + standing_height + (-sin p * t_x + cos p * t_z).
//   If fewer reachable cells than M exist, every reachable cell is used once
//   (fewer positions; the message says so).
//
// * "shell" (the baselines' sampling in simulation): shells centred on the
//   target centroid with radii from radius_min to radius_max in radius_step,
//   `per_shell` viewpoints per shell placed on a Fibonacci sphere (uniform in
//   area), the upper hemisphere only by default (the lower half lies below the
//   centroid, mostly under the ground for radii >= 2 m), each camera looking
//   at the centroid (LookAt). Each shell is turned about z by an angle drawn
//   from the seed. Reachability is judged against the elevation map when one
//   is given: the camera's ground projection must fall on a reachable cell
//   (so the ablation can count candidates inside obstacles or unreachable).
//   Shell candidates carry the camera itself in x, y, z (there is no robot
//   chain); yaw is the camera heading and pitch the depression angle of its
//   optical axis (positive = looking down).
//
// Same inputs and seed -> identical candidates (std::mt19937 and our own
// integer sampling, independent of the standard library's distributions).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/rigid.h"
#include "core/planning/elevation_map.h"
#include "core/planning/robot.h"
#include "core/planning/traversability.h"

namespace oanbv {

enum class GeneratorKind { kElevation, kShell };
const char* ToString(GeneratorKind kind);  // "elevation" | "shell"
bool FromString(const std::string& name, GeneratorKind* kind);

struct Candidate {
  int id = 0;              // index in generation order
  int position_index = 0;  // base position (elevation) / viewpoint (shell); shared by its pitches
  GeneratorKind generator = GeneratorKind::kElevation;
  // Base pose in world (m, rad); for shell candidates the camera (see above).
  double x = 0, y = 0, z = 0, yaw = 0, pitch = 0;
  double terrain_z = 0;  // terrain height under (x, y), m; NaN if unknown
  Rigid3d world_from_camera = Rigid3d::Identity();
  // Camera centre of this base position at pitch 0 (= the camera centre for
  // shell candidates); the evaluator's "position" occlusion eye.
  Eigen::Vector3d position_eye_in_world = Eigen::Vector3d::Zero();
  bool reachable = true;
  // Why not reachable (CellState text, "outside the elevation map"), or a
  // note when reachability was not checked; empty when reachable and checked.
  std::string reason;
};

struct ElevationGeneratorOptions {
  int num_positions = 100;  // M, base positions; 1..100000
  int num_pitches = 10;     // pitches per position; 1..1000
  // Skip cells closer (horizontally) than this to the target centroid, m;
  // 0 = the paper's behaviour (cells under the person are already
  // untraversable because of the step).
  double min_target_distance = 0.0;
  // Look for a start cell this far when the robot's cell is not traversable
  // (see traversability.h); < 0 = 2 * footprint_radius.
  double start_search_radius = -1.0;
  bool IsValid(std::string* error) const;
};

struct ShellGeneratorOptions {
  double radius_min = 2.0, radius_max = 5.0, radius_step = 0.5;  // m
  int per_shell = 100;                                           // viewpoints per shell; 1..100000
  bool upper_hemisphere_only = true;  // only viewpoints at or above the centroid
  // The paper's simulation protocol: a shell viewpoint is a free camera
  // (Blender's camera flies there), so every one is selectable whatever the
  // map says. reachable becomes true after the map's verdict is counted in
  // n_reachable and kept in reason. The robot's planner leaves this off.
  bool free_camera = false;
  bool IsValid(std::string* error) const;
};

struct GeneratorOptions {
  GeneratorKind kind = GeneratorKind::kElevation;
  std::uint32_t seed = 0;  // same seed, same candidates
  ElevationGeneratorOptions elevation;
  ShellGeneratorOptions shell;
  bool IsValid(std::string* error) const;
};

struct GeneratorInput {
  Eigen::Vector3d target_centroid_in_world = Eigen::Vector3d::Zero();
  Rigid3d world_from_base = Rigid3d::Identity();  // the robot as it stands now
  RobotModel robot;
  const ElevationMap* elevation = nullptr;  // optional (required by "elevation")
};

struct CandidateSet {
  std::vector<Candidate> candidates;
  GeneratorKind generator = GeneratorKind::kElevation;
  int n_positions = 0;  // distinct position_index values
  int n_reachable = 0;  // candidates with reachable == true
  bool has_traversability = false;
  TraversabilityResult traversability;  // when an elevation map was used
  std::string message;                  // one line: counts, start-cell notes, shortfalls
};

// Dispatches on options.kind. Throws InputError on invalid options, robot,
// map or centroid, and for "elevation" without a map. No reachable cell is an
// outcome: an empty set with a message.
CandidateSet GenerateCandidates(const GeneratorInput& input, const GeneratorOptions& options);

// The two generators; GenerateCandidates calls these.
CandidateSet GenerateElevationCandidates(const GeneratorInput& input,
                                         const ElevationGeneratorOptions& options,
                                         std::uint32_t seed);
CandidateSet GenerateShellCandidates(const GeneratorInput& input,
                                     const ShellGeneratorOptions& options, std::uint32_t seed);

// world_from_base * T_y(pitch) * base_from_camera (Eq. 1).
Rigid3d CameraPoseFromBase(const Rigid3d& world_from_base, double pitch,
                           const Rigid3d& base_from_camera);

}  // namespace oanbv
