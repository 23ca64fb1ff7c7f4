#include "core/planning/traversability.h"

#include <cmath>
#include <deque>
#include <limits>
#include <sstream>

#include "core/geometry/error.h"

namespace oanbv {

const char* ToString(CellState state) {
  switch (state) {
    case CellState::kNoData:
      return "no terrain data";
    case CellState::kStepTooHigh:
      return "step too high";
    case CellState::kFootprint:
      return "footprint does not fit";
    case CellState::kDisconnected:
      return "not connected to the robot";
    case CellState::kReachable:
      return "reachable";
  }
  return "unknown";
}

bool TraversabilityOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!std::isfinite(step_height) || !(step_height > 0)) {
    s << "step_height must be a positive number of metres (got " << step_height << ")";
  } else if (!(min_known_fraction >= 0 && min_known_fraction <= 1)) {
    s << "min_known_fraction must be in [0, 1] (got " << min_known_fraction << ")";
  } else if (!std::isfinite(footprint_radius) || footprint_radius < 0 || footprint_radius > 5) {
    s << "footprint_radius must be in [0, 5] m (got " << footprint_radius << ")";
  } else if (!std::isfinite(start_search_radius) || start_search_radius > 5) {
    s << "start_search_radius must be <= 5 m, or < 0 for footprint_radius (got "
      << start_search_radius << ")";
  } else {
    return true;
  }
  if (error) *error = s.str();
  return false;
}

TraversabilityResult ComputeTraversability(const ElevationMap& map,
                                           const Eigen::Vector2d& robot_xy_in_world,
                                           const TraversabilityOptions& options) {
  std::string field, error;
  if (!map.IsValid(&field, &error)) throw InputError("elevation map", field, error);
  if (!options.IsValid(&error)) throw InputError("traversability options", "", error);
  if (!robot_xy_in_world.allFinite())
    throw InputError("traversability", "robot_xy", "robot position must be finite");

  const int w = map.width, h = map.height;
  TraversabilityResult r;
  r.width = w;
  r.height = h;
  r.state.assign(static_cast<size_t>(w) * h, CellState::kNoData);
  auto idx = [w](int ix, int iy) { return static_cast<size_t>(iy) * w + ix; };

  // 1. Step test over valid 8-neighbours.
  std::vector<std::uint8_t> step_ok(r.state.size(), 0);
  for (int iy = 0; iy < h; ++iy) {
    for (int ix = 0; ix < w; ++ix) {
      if (!map.Valid(ix, iy)) continue;
      ++r.n_valid;
      const double z = map.At(ix, iy);
      double step = 0;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx)
          if ((dx || dy) && map.Valid(ix + dx, iy + dy))
            step = std::max(step, std::abs(map.At(ix + dx, iy + dy) - z));
      if (step <= options.step_height) {
        step_ok[idx(ix, iy)] = 1;
        ++r.n_step_ok;
        r.state[idx(ix, iy)] = CellState::kFootprint;  // until step 2 says otherwise
      } else {
        r.state[idx(ix, iy)] = CellState::kStepTooHigh;
      }
    }
  }

  // 2. Erosion by the footprint disc (cell centres within the radius).
  const int reach = static_cast<int>(std::floor(options.footprint_radius / map.resolution + 1e-9));
  const double r2 = std::pow(options.footprint_radius / map.resolution, 2) + 1e-9;
  std::vector<Eigen::Vector2i> disc;
  for (int dy = -reach; dy <= reach; ++dy)
    for (int dx = -reach; dx <= reach; ++dx)
      if (dx * dx + dy * dy <= r2) disc.emplace_back(dx, dy);
  std::vector<std::uint8_t> traversable(r.state.size(), 0);
  for (int iy = 0; iy < h; ++iy) {
    for (int ix = 0; ix < w; ++ix) {
      if (!step_ok[idx(ix, iy)]) continue;
      // Holes (no data) under the footprint are unknown ground, not
      // obstacles: the disc fits when no cell under it is a step obstacle,
      // none lies outside the map, and enough of it is known.
      bool fits = true;
      size_t known = 0;
      for (const auto& d : disc) {
        const int jx = ix + d.x(), jy = iy + d.y();
        if (!map.InBounds(jx, jy) || r.state[idx(jx, jy)] == CellState::kStepTooHigh) {
          fits = false;
          break;
        }
        known += step_ok[idx(jx, jy)];
      }
      if (fits && known < options.min_known_fraction * static_cast<double>(disc.size()))
        fits = false;
      if (fits) {
        traversable[idx(ix, iy)] = 1;
        ++r.n_traversable;
        r.state[idx(ix, iy)] = CellState::kDisconnected;  // until step 3 reaches it
      }
    }
  }

  // Start cell rule (see header).
  std::ostringstream msg;
  if (const auto cell = map.CellOf(robot_xy_in_world)) {
    r.robot_in_map = true;
    r.robot_cell = *cell;
    if (traversable[idx(cell->x(), cell->y())]) {
      r.has_start = true;
      r.start_cell = *cell;
    } else {
      const double search = options.start_search_radius < 0 ? 2.0 * options.footprint_radius
                                                            : options.start_search_radius;
      const int sr = static_cast<int>(std::floor(search / map.resolution + 1e-9));
      const double s2 = std::pow(search / map.resolution, 2) + 1e-9;
      int best_d2 = std::numeric_limits<int>::max();
      for (int dy = -sr; dy <= sr; ++dy) {
        for (int dx = -sr; dx <= sr; ++dx) {
          const int jx = cell->x() + dx, jy = cell->y() + dy, d2 = dx * dx + dy * dy;
          if (d2 > s2 || !map.InBounds(jx, jy) || !traversable[idx(jx, jy)]) continue;
          // Row-major scan order makes the first of equal distances the lowest (iy, ix).
          if (d2 < best_d2) {
            best_d2 = d2;
            r.start_cell = Eigen::Vector2i(jx, jy);
          }
        }
      }
      if (best_d2 != std::numeric_limits<int>::max()) {
        r.has_start = true;
        r.start_moved = true;
        msg << "robot cell (" << cell->x() << ", " << cell->y() << ") is "
            << ToString(r.state[idx(cell->x(), cell->y())])
            << "; started from nearest traversable cell (" << r.start_cell.x() << ", "
            << r.start_cell.y() << ") " << std::sqrt(best_d2) * map.resolution << " m away. ";
      } else {
        msg << "robot cell (" << cell->x() << ", " << cell->y() << ") is "
            << ToString(r.state[idx(cell->x(), cell->y())])
            << " and no traversable cell lies within " << search << " m: nothing is reachable. ";
      }
    }
  } else {
    msg << "robot position (" << robot_xy_in_world.x() << ", " << robot_xy_in_world.y()
        << ") lies outside the elevation map: nothing is reachable. ";
  }

  // 3. 8-connected flood fill from the start cell.
  if (r.has_start) {
    std::deque<Eigen::Vector2i> queue{r.start_cell};
    r.state[idx(r.start_cell.x(), r.start_cell.y())] = CellState::kReachable;
    while (!queue.empty()) {
      const Eigen::Vector2i c = queue.front();
      queue.pop_front();
      ++r.n_reachable;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int jx = c.x() + dx, jy = c.y() + dy;
          if (!map.InBounds(jx, jy) || r.state[idx(jx, jy)] != CellState::kDisconnected) continue;
          r.state[idx(jx, jy)] = CellState::kReachable;
          queue.emplace_back(jx, jy);
        }
      }
    }
  }
  msg << r.n_reachable << " reachable of " << r.n_traversable << " traversable, " << r.n_step_ok
      << " step-ok, " << r.n_valid << " valid cells";
  r.message = msg.str();
  return r;
}

}  // namespace oanbv
