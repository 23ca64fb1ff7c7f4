#include "core/planning/walk.h"

#include <cmath>
#include <functional>
#include <queue>
#include <utility>

#include "core/geometry/error.h"

namespace oanbv {

WalkField ComputeWalks(const ElevationMap& map, const TraversabilityResult& t,
                       const Eigen::Vector2d& robot_xy) {
  if (t.width != map.width || t.height != map.height ||
      t.state.size() != static_cast<size_t>(map.width) * static_cast<size_t>(map.height))
    throw InputError("walk", "traversability", "is not of the elevation map's grid");
  WalkField f;
  f.width = map.width;
  f.height = map.height;
  f.resolution = map.resolution;
  f.origin = map.origin;
  f.robot_xy = robot_xy;
  const size_t n = t.state.size();
  f.distance.assign(n, -1.0);
  f.from.assign(n, -1);
  if (!t.has_start || !t.Reachable(t.start_cell.x(), t.start_cell.y())) return f;
  f.has_start = true;
  f.start_cell = t.start_cell;
  // Dijkstra over reachable cells; ties pop in index order (deterministic).
  using Item = std::pair<double, std::int32_t>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> open;
  const std::int32_t s = t.start_cell.y() * map.width + t.start_cell.x();
  f.distance[s] = 0;
  open.emplace(0.0, s);
  const double straight = map.resolution, diagonal = std::sqrt(2.0) * map.resolution;
  while (!open.empty()) {
    const auto [d, i] = open.top();
    open.pop();
    if (d > f.distance[i]) continue;
    const int ix = i % map.width, iy = i / map.width;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        if (dx == 0 && dy == 0) continue;
        const int jx = ix + dx, jy = iy + dy;
        if (!t.Reachable(jx, jy)) continue;
        const std::int32_t j = jy * map.width + jx;
        const double nd = d + (dx != 0 && dy != 0 ? diagonal : straight);
        if (f.distance[j] < 0 || nd < f.distance[j] - 1e-12) {
          f.distance[j] = nd;
          f.from[j] = i;
          open.emplace(nd, j);
        }
      }
  }
  return f;
}

Walk WalkTo(const WalkField& f, const Eigen::Vector2d& base_xy) {
  Walk w;
  if (!f.has_start || f.width <= 0) return w;
  const int ix = static_cast<int>(std::floor((base_xy.x() - f.origin.x()) / f.resolution + 0.5));
  const int iy = static_cast<int>(std::floor((base_xy.y() - f.origin.y()) / f.resolution + 0.5));
  if (ix < 0 || iy < 0 || ix >= f.width || iy >= f.height) return w;
  std::int32_t i = iy * f.width + ix;
  if (f.distance[i] < 0) return w;
  const auto centre = [&](std::int32_t k) {
    return Eigen::Vector2d(f.origin + f.resolution * Eigen::Vector2d(k % f.width, k / f.width));
  };
  std::vector<Eigen::Vector2d> back{base_xy};
  const double along = f.distance[i];
  for (; i >= 0; i = f.from[i]) back.push_back(centre(i));
  back.push_back(f.robot_xy);
  w.xy.assign(back.rbegin(), back.rend());
  w.found = true;
  w.length_m = (w.xy[1] - w.xy[0]).norm() + along + (w.xy.back() - w.xy[w.xy.size() - 2]).norm();
  return w;
}

}  // namespace oanbv
