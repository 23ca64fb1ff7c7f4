// The walk to a candidate: the shortest path over the traversability map
// (core/planning/traversability.h) from the robot to the candidate's base.
//
// The robot may only stand on reachable cells (traversable with its
// footprint, and connected to the start cell), so the walk is a shortest
// 8-connected path through reachable cells, found by Dijkstra from the
// start cell: a straight step costs one resolution, a diagonal step sqrt(2)
// resolutions. Its length in metres adds the straight legs from the robot's
// position to the start cell's centre and from the last cell's centre to
// the candidate's base. Reachable cells are connected to the start by
// construction, so every reachable candidate has a walk; the others have
// none (length -1).
//
// One search serves every candidate of a plan: ComputeWalks gives each cell
// its distance and the cell it is reached from.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "core/planning/elevation_map.h"
#include "core/planning/traversability.h"

namespace oanbv {

struct WalkField {
  int width = 0, height = 0;
  double resolution = 0;
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();
  Eigen::Vector2d robot_xy = Eigen::Vector2d::Zero();
  bool has_start = false;
  Eigen::Vector2i start_cell{-1, -1};
  std::vector<double> distance;    // m along cells from the start cell's centre; -1 = no walk
  std::vector<std::int32_t> from;  // index of the previous cell; -1 at the start or none
};

// Throws InputError when `traversability` is not of `map`'s grid.
WalkField ComputeWalks(const ElevationMap& map, const TraversabilityResult& traversability,
                       const Eigen::Vector2d& robot_xy_in_world);

struct Walk {
  bool found = false;
  double length_m = -1;             // robot -> start centre -> ... -> base, m
  std::vector<Eigen::Vector2d> xy;  // world xy: robot, cell centres, base
};

// The walk to a base at `base_xy_in_world`: through the cell that holds it;
// found = false when that cell is outside the map or has no walk.
Walk WalkTo(const WalkField& field, const Eigen::Vector2d& base_xy_in_world);

}  // namespace oanbv
