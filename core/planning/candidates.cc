#include "core/planning/candidates.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Uniform integer in [0, n) from mt19937 by rejection; unlike
// std::uniform_int_distribution it gives the same sequence on every standard
// library.
std::uint32_t UniformIndex(std::mt19937& rng, std::uint32_t n) {
  const std::uint32_t limit =
      std::numeric_limits<std::uint32_t>::max() - std::numeric_limits<std::uint32_t>::max() % n;
  std::uint32_t v;
  do v = static_cast<std::uint32_t>(rng());
  while (v >= limit);
  return v % n;
}

double UniformAngle(std::mt19937& rng) {
  return 2.0 * kPi * (static_cast<double>(rng()) / 4294967296.0);
}

void CheckCommon(const GeneratorInput& input) {
  std::string error;
  if (!input.robot.IsValid(&error)) throw InputError("robot", "", error);
  if (!input.target_centroid_in_world.allFinite())
    throw InputError("target state", "target_centroid_in_world", "must be finite");
  if (!IsValidRigid(input.world_from_base.matrix(), &error))
    throw InputError("robot", "world_from_base", error);
}

}  // namespace

const char* ToString(GeneratorKind kind) {
  return kind == GeneratorKind::kElevation ? "elevation" : "shell";
}

bool FromString(const std::string& name, GeneratorKind* kind) {
  if (name == "elevation")
    *kind = GeneratorKind::kElevation;
  else if (name == "shell")
    *kind = GeneratorKind::kShell;
  else
    return false;
  return true;
}

bool ElevationGeneratorOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (num_positions < 1 || num_positions > 100000) {
    s << "num_positions (M) must be in 1..100000 (got " << num_positions << ")";
  } else if (num_pitches < 1 || num_pitches > 1000) {
    s << "num_pitches must be in 1..1000 (got " << num_pitches << ")";
  } else if (!std::isfinite(min_target_distance) || min_target_distance < 0) {
    s << "min_target_distance must be >= 0 m (got " << min_target_distance << ")";
  } else if (!std::isfinite(start_search_radius) || start_search_radius > 5) {
    s << "start_search_radius must be <= 5 m (got " << start_search_radius << ")";
  } else {
    return true;
  }
  if (error) *error = s.str();
  return false;
}

bool ShellGeneratorOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!std::isfinite(radius_min) || !std::isfinite(radius_max) || !std::isfinite(radius_step) ||
      !(radius_min > 0) || radius_max < radius_min || radius_max > 1000) {
    s << "shell radii must satisfy 0 < radius_min <= radius_max <= 1000 m (got " << radius_min
      << ".." << radius_max << ")";
  } else if (!(radius_step > 0) || (radius_max - radius_min) / radius_step > 1000) {
    s << "radius_step must be > 0 m and give at most 1000 shells (got " << radius_step << ")";
  } else if (per_shell < 1 || per_shell > 100000) {
    s << "per_shell must be in 1..100000 (got " << per_shell << ")";
  } else {
    return true;
  }
  if (error) *error = s.str();
  return false;
}

bool GeneratorOptions::IsValid(std::string* error) const {
  return kind == GeneratorKind::kElevation ? elevation.IsValid(error) : shell.IsValid(error);
}

Rigid3d CameraPoseFromBase(const Rigid3d& world_from_base, double pitch,
                           const Rigid3d& base_from_camera) {
  return world_from_base * RotationY(pitch) * base_from_camera;  // Eq. (1)
}

CandidateSet GenerateCandidates(const GeneratorInput& input, const GeneratorOptions& options) {
  std::string error;
  if (!options.IsValid(&error))
    throw InputError("generator options", ToString(options.kind), error);
  if (options.kind == GeneratorKind::kElevation)
    return GenerateElevationCandidates(input, options.elevation, options.seed);
  return GenerateShellCandidates(input, options.shell, options.seed);
}

CandidateSet GenerateElevationCandidates(const GeneratorInput& input,
                                         const ElevationGeneratorOptions& options,
                                         std::uint32_t seed) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("generator options", "elevation", error);
  CheckCommon(input);
  if (!input.elevation)
    throw InputError("generator", "elevation",
                     "the elevation generator needs an elevation map; the capture has none "
                     "(use the \"shell\" generator instead)");
  const ElevationMap& map = *input.elevation;

  CandidateSet set;
  set.generator = GeneratorKind::kElevation;
  TraversabilityOptions topt;
  topt.step_height = input.robot.step_height;
  topt.footprint_radius = input.robot.footprint_radius;
  topt.start_search_radius = options.start_search_radius;
  set.traversability =
      ComputeTraversability(map, input.world_from_base.translation().head<2>(), topt);
  set.has_traversability = true;
  const TraversabilityResult& trav = set.traversability;

  // Reachable cells in row-major order (a fixed order, so the seed decides).
  const Eigen::Vector2d target_xy = input.target_centroid_in_world.head<2>();
  std::vector<Eigen::Vector2i> cells;
  for (int iy = 0; iy < map.height; ++iy)
    for (int ix = 0; ix < map.width; ++ix)
      if (trav.Reachable(ix, iy) &&
          (map.CellCentre(ix, iy) - target_xy).norm() >= options.min_target_distance)
        cells.emplace_back(ix, iy);

  // Uniform sampling without replacement: a partial Fisher-Yates shuffle.
  std::mt19937 rng(seed);
  const size_t m = std::min<size_t>(cells.size(), options.num_positions);
  for (size_t i = 0; i < m; ++i) {
    const size_t j = i + UniformIndex(rng, static_cast<std::uint32_t>(cells.size() - i));
    std::swap(cells[i], cells[j]);
  }

  const auto& range = input.robot.pitch_range;
  const int np = options.num_pitches;
  set.candidates.reserve(m * np);
  for (size_t i = 0; i < m; ++i) {
    const Eigen::Vector2d xy = map.CellCentre(cells[i].x(), cells[i].y());
    const double terrain = map.At(cells[i].x(), cells[i].y());
    const double z = terrain + input.robot.standing_height;
    // Face the target: the base x axis points at the centroid's ground projection.
    const Eigen::Vector2d to_target = target_xy - xy;
    const double yaw = to_target.squaredNorm() > 0 ? std::atan2(to_target.y(), to_target.x()) : 0;
    const Rigid3d world_from_base = BasePose(xy.x(), xy.y(), z, yaw);
    const Eigen::Vector3d eye0 = (world_from_base * input.robot.base_from_camera).translation();
    for (int k = 0; k < np; ++k) {
      Candidate c;
      c.id = static_cast<int>(set.candidates.size());
      c.position_index = static_cast<int>(i);
      c.generator = GeneratorKind::kElevation;
      c.x = xy.x();
      c.y = xy.y();
      c.z = z;
      c.yaw = yaw;
      c.pitch =
          np == 1 ? 0.5 * (range[0] + range[1]) : range[0] + (range[1] - range[0]) * k / (np - 1.0);
      c.terrain_z = terrain;
      c.world_from_camera =
          CameraPoseFromBase(world_from_base, c.pitch, input.robot.base_from_camera);
      c.position_eye_in_world = eye0;
      c.reachable = true;
      set.candidates.push_back(std::move(c));
    }
  }
  set.n_positions = static_cast<int>(m);
  set.n_reachable = static_cast<int>(set.candidates.size());
  std::ostringstream msg;
  msg << "elevation generator: " << m << " positions x " << np << " pitches from " << cells.size()
      << " eligible reachable cells";
  if (m < static_cast<size_t>(options.num_positions))
    msg << " (fewer than M = " << options.num_positions << ")";
  msg << "; " << trav.message;
  set.message = msg.str();
  return set;
}

CandidateSet GenerateShellCandidates(const GeneratorInput& input,
                                     const ShellGeneratorOptions& options, std::uint32_t seed) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("generator options", "shell", error);
  CheckCommon(input);

  CandidateSet set;
  set.generator = GeneratorKind::kShell;
  if (input.elevation) {
    TraversabilityOptions topt;
    topt.step_height = input.robot.step_height;
    topt.footprint_radius = input.robot.footprint_radius;
    set.traversability = ComputeTraversability(*input.elevation,
                                               input.world_from_base.translation().head<2>(), topt);
    set.has_traversability = true;
  }

  const Eigen::Vector3d& g = input.target_centroid_in_world;
  std::mt19937 rng(seed);
  const int n_shells =
      static_cast<int>(
          std::floor((options.radius_max - options.radius_min) / options.radius_step + 1e-9)) +
      1;
  const int n = options.per_shell;
  const double golden = kPi * (3.0 - std::sqrt(5.0));  // golden angle, rad
  for (int s = 0; s < n_shells; ++s) {
    const double radius = options.radius_min + s * options.radius_step;
    const double turn = UniformAngle(rng);
    for (int k = 0; k < n; ++k) {
      // Fibonacci sphere: equal-area bands in z (cos of the polar angle), the
      // golden angle in azimuth. Never exactly at a pole, so LookAt is defined.
      const double uz =
          options.upper_hemisphere_only ? 1.0 - (k + 0.5) / n : 1.0 - 2.0 * (k + 0.5) / n;
      const double rho = std::sqrt(std::max(0.0, 1.0 - uz * uz));
      const double phi = turn + golden * k;
      const Eigen::Vector3d eye =
          g + radius * Eigen::Vector3d(rho * std::cos(phi), rho * std::sin(phi), uz);
      Candidate c;
      c.id = static_cast<int>(set.candidates.size());
      c.position_index = c.id;
      c.generator = GeneratorKind::kShell;
      c.x = eye.x();
      c.y = eye.y();
      c.z = eye.z();
      const Eigen::Vector3d dir = (g - eye).normalized();
      c.yaw = std::atan2(dir.y(), dir.x());
      c.pitch = std::asin(std::clamp(-dir.z(), -1.0, 1.0));
      c.world_from_camera = LookAt(eye, g);
      c.position_eye_in_world = eye;
      c.terrain_z = std::numeric_limits<double>::quiet_NaN();
      if (!input.elevation) {
        c.reachable = true;
        c.reason = "not checked (no elevation map)";
      } else if (const auto cell = input.elevation->CellOf(eye.head<2>())) {
        if (input.elevation->Valid(cell->x(), cell->y()))
          c.terrain_z = input.elevation->At(cell->x(), cell->y());
        const CellState st = set.traversability.At(cell->x(), cell->y());
        c.reachable = st == CellState::kReachable;
        if (!c.reachable) c.reason = ToString(st);
      } else {
        c.reachable = false;
        c.reason = "outside the elevation map";
      }
      set.n_reachable += c.reachable ? 1 : 0;
      if (options.free_camera) c.reachable = true;
      set.candidates.push_back(std::move(c));
    }
  }
  set.n_positions = static_cast<int>(set.candidates.size());
  std::ostringstream msg;
  msg << "shell generator: " << n_shells << " shells x " << n << " viewpoints ("
      << (options.upper_hemisphere_only ? "upper hemisphere" : "full sphere") << "), "
      << set.n_reachable << " reachable";
  if (set.has_traversability)
    msg << "; " << set.traversability.message;
  else
    msg << " (no elevation map: reachability not checked)";
  set.message = msg.str();
  return set;
}

}  // namespace oanbv
