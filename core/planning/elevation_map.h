// Height grid in the world frame (capture format v1, "elevation").
//
// data[iy * width + ix] is the terrain height (world z, m) of the cell centred
// at world (origin.x + ix * resolution, origin.y + iy * resolution); NaN marks
// a cell with no data (JSON null).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

namespace oanbv {

struct ElevationMap {
  double resolution = 0.06;                          // cell size, m
  int width = 0;                                     // cells along world x
  int height = 0;                                    // cells along world y
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  // world xy of cell (0, 0)'s centre, m
  std::vector<double> data;                          // width * height heights (m), NaN = no data

  bool InBounds(int ix, int iy) const { return ix >= 0 && iy >= 0 && ix < width && iy < height; }
  double At(int ix, int iy) const { return data[static_cast<size_t>(iy) * width + ix]; }
  double& At(int ix, int iy) { return data[static_cast<size_t>(iy) * width + ix]; }
  bool Valid(int ix, int iy) const { return InBounds(ix, iy) && std::isfinite(At(ix, iy)); }
  Eigen::Vector2d CellCentre(int ix, int iy) const {
    return origin + resolution * Eigen::Vector2d(ix, iy);
  }
  // Cell containing world (x, y), if inside the grid.
  std::optional<Eigen::Vector2i> CellOf(const Eigen::Vector2d& xy) const {
    const int ix = static_cast<int>(std::floor((xy.x() - origin.x()) / resolution + 0.5));
    const int iy = static_cast<int>(std::floor((xy.y() - origin.y()) / resolution + 0.5));
    if (!InBounds(ix, iy)) return std::nullopt;
    return Eigen::Vector2i(ix, iy);
  }
  size_t CountValid() const {
    size_t n = 0;
    for (double h : data) n += std::isfinite(h) ? 1 : 0;
    return n;
  }
  // resolution > 0 and finite, width/height > 0, data size = width * height,
  // origin finite, no Inf heights. Fills `error` with the field at fault.
  bool IsValid(std::string* field, std::string* error) const {
    auto fail = [&](const char* f, const std::string& e) {
      if (field) *field = f;
      if (error) *error = e;
      return false;
    };
    if (!(resolution > 0) || !std::isfinite(resolution))
      return fail("resolution",
                  "must be a positive number of metres (got " + std::to_string(resolution) + ")");
    if (width <= 0 || height <= 0 || width > 100000 || height > 100000)
      return fail("width", "width and height must be positive cell counts");
    if (data.size() != static_cast<size_t>(width) * height)
      return fail("data", "length " + std::to_string(data.size()) + " != width x height = " +
                              std::to_string(static_cast<size_t>(width) * height));
    if (!origin.allFinite()) return fail("origin", "must be two finite numbers");
    for (double h : data)
      if (std::isinf(h)) return fail("data", "holds an infinite height (use null for no data)");
    return true;
  }
};

}  // namespace oanbv
