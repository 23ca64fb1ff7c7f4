// Traversability and reachability on an elevation map (paper Sec. III-B,
// "Elevation-Map-Based Viewpoint Generation").
//
// Steps, each a pass over the grid:
//   1. A cell is step-ok iff it has terrain data and its local step, the
//      largest |h - h_n| over its valid 8-neighbours, is <= step_height
//      (h_step = 0.15 m in the paper). Invalid neighbours do not count towards
//      the step (they are handled by step 2).
//   2. A cell is traversable iff it is step-ok and the robot's footprint fits:
//      every cell whose centre lies within footprint_radius of the cell's
//      centre is inside the map and not a step obstacle, and at least
//      min_known_fraction of them are step-ok (holes are unknown ground, see
//      TraversabilityOptions). Cells outside the map never count as fitting.
//   3. A cell is reachable iff it is traversable and 8-connected through
//      traversable cells to the start cell. The paper samples among all
//      traversable cells and does not check connectivity; we do, so that a
//      candidate behind a wall or across a gap is never proposed.
//
// Start cell rule: the start is the cell under the robot base. If that cell is
// not traversable (map noise under the robot, the robot's own legs in the
// map) the start is the nearest traversable cell whose centre lies within
// `start_search_radius` of the robot (ties: lowest iy, then lowest ix), and
// the result says so (`start_moved`). If there is none, nothing is reachable;
// that is an outcome (data), not an error.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/planning/elevation_map.h"

namespace oanbv {

// Why a cell is (not) reachable, from the first failing step above.
enum class CellState : std::uint8_t {
  kNoData = 0,        // NaN height
  kStepTooHigh = 1,   // local step > step_height
  kFootprint = 2,     // step-ok, but the footprint disc does not fit
  kDisconnected = 3,  // traversable, not connected to the start cell
  kReachable = 4,
};
const char* ToString(CellState state);

struct TraversabilityOptions {
  double step_height = 0.15;       // h_step, m; > 0
  double footprint_radius = 0.35;  // m; >= 0 (0 = the cell alone must be step-ok)
  // Where to look for a start cell when the robot's own cell is not
  // traversable, m; < 0 means 2 * footprint_radius (one bad cell under the
  // robot, with its step neighbours, erodes about footprint_radius + 1 cell
  // all around it).
  double start_search_radius = -1.0;
  // Share of the footprint disc's cells that must hold step-ok terrain. The
  // others may be holes (no data): a LiDAR map is speckled with unseen cells
  // at range, and counting every hole as an obstacle eroded a simulated
  // outdoor map from 6547 step-ok cells to 229 traversable ones. A hole is
  // unknown ground; a step obstacle anywhere under the disc still forbids it.
  double min_known_fraction = 0.6;

  bool IsValid(std::string* error) const;
};

struct TraversabilityResult {
  int width = 0, height = 0;           // same grid as the map
  std::vector<CellState> state;        // width * height, index iy * width + ix
  bool robot_in_map = false;           // the robot's xy lies inside the grid
  Eigen::Vector2i robot_cell{-1, -1};  // cell under the robot (if robot_in_map)
  bool has_start = false;              // a start cell was found
  Eigen::Vector2i start_cell{-1, -1};  // where the connectivity search started
  bool start_moved = false;            // start_cell != robot_cell (start cell rule)
  size_t n_valid = 0, n_step_ok = 0, n_traversable = 0, n_reachable = 0;
  std::string message;  // one line for logs and the operator

  CellState At(int ix, int iy) const { return state[static_cast<size_t>(iy) * width + ix]; }
  bool Reachable(int ix, int iy) const {
    return ix >= 0 && iy >= 0 && ix < width && iy < height && At(ix, iy) == CellState::kReachable;
  }
};

// Throws InputError if the map or the options are invalid.
TraversabilityResult ComputeTraversability(const ElevationMap& map,
                                           const Eigen::Vector2d& robot_xy_in_world,
                                           const TraversabilityOptions& options);

}  // namespace oanbv
