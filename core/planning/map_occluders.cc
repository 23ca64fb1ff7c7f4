#include "core/planning/map_occluders.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <thread>

#include "core/geometry/error.h"

namespace oanbv {

bool MapOccluderOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!std::isfinite(min_face_height) || !(min_face_height > 0) || min_face_height > 10)
    s << "min_face_height must be in (0, 10] m (got " << min_face_height << ")";
  else if (!std::isfinite(spacing) || !(spacing > 0.001) || spacing > 1)
    s << "spacing must be in (0.001, 1] m (got " << spacing << ")";
  else if (!std::isfinite(keep_out_radius) || keep_out_radius < 0 || keep_out_radius > 10)
    s << "keep_out_radius must be in [0, 10] m (got " << keep_out_radius << ")";
  else if (max_points == 0)
    s << "max_points must be positive";
  if (s.str().empty()) return true;
  if (error) *error = s.str();
  return false;
}

std::string MapOccluders::Describe(const MapOccluderOptions& o) const {
  std::ostringstream s;
  s << "elevation map: " << n_faces << " faces and " << n_tops << " tops, " << points.size()
    << " points (faces over " << o.min_face_height << " m, spacing " << o.spacing << " m; "
    << n_cells_kept_out << " cells within " << o.keep_out_radius << " m of the person left out)";
  return s.str();
}

MapOccluders MapOccluderPoints(const ElevationMap& map,
                               const std::vector<Eigen::Vector3f>& keep_out,
                               const MapOccluderOptions& o) {
  std::string err, field;
  if (!o.IsValid(&err)) throw InputError("map occluders", "", err);
  if (!map.IsValid(&field, &err)) throw InputError("elevation map", field, err);
  if (o.spacing > map.resolution)
    throw InputError(
        "map occluders", "spacing",
        "must not exceed the map resolution (" + std::to_string(map.resolution) + " m)");
  for (const auto& p : keep_out)
    if (!p.allFinite()) throw InputError("map occluders", "keep_out", "holds a non-finite point");

  const int W = map.width, H = map.height;
  const double res = map.resolution;
  // Keep-out mask: every cell whose centre lies within r (xy) of a point.
  std::vector<std::uint8_t> out(static_cast<size_t>(W) * H, 0);
  const double r = o.keep_out_radius, r2 = r * r;
  const int reach = static_cast<int>(std::ceil(r / res)) + 1;
  for (const auto& p : keep_out) {
    const double fx = (p.x() - map.origin.x()) / res, fy = (p.y() - map.origin.y()) / res;
    const int cx = static_cast<int>(std::floor(fx + 0.5)),
              cy = static_cast<int>(std::floor(fy + 0.5));
    if (cx < -reach || cy < -reach || cx >= W + reach || cy >= H + reach) continue;
    for (int iy = std::max(0, cy - reach); iy <= std::min(H - 1, cy + reach); ++iy)
      for (int ix = std::max(0, cx - reach); ix <= std::min(W - 1, cx + reach); ++ix) {
        const Eigen::Vector2d c = map.CellCentre(ix, iy);
        const double dx = c.x() - p.x(), dy = c.y() - p.y();
        if (dx * dx + dy * dy <= r2) out[static_cast<size_t>(iy) * W + ix] = 1;
      }
  }

  MapOccluders m;
  for (int iy = 0; iy < H; ++iy)
    for (int ix = 0; ix < W; ++ix)
      if (out[static_cast<size_t>(iy) * W + ix] && map.Valid(ix, iy)) ++m.n_cells_kept_out;

  // Samples along an edge of length res: na + 1 points, both ends included.
  const int na = static_cast<int>(std::ceil(res / o.spacing - 1e-9));
  static constexpr int kDir[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  // Two passes: count (to refuse huge maps before allocating), then fill.
  for (int pass = 0; pass < 2; ++pass) {
    size_t count = 0;
    auto counted = [&](size_t n) {
      count += n;
      if (count > o.max_points)
        throw InputError("elevation map", "data",
                         "its obstacle faces would give more than " + std::to_string(o.max_points) +
                             " occluder points; raise min_face_height or spacing");
    };
    for (int iy = 0; iy < H; ++iy)
      for (int ix = 0; ix < W; ++ix) {
        if (!map.Valid(ix, iy) || out[static_cast<size_t>(iy) * W + ix]) continue;
        const double hc = map.At(ix, iy);
        const Eigen::Vector2d c = map.CellCentre(ix, iy);
        bool raised = false;
        for (const auto& d : kDir) {
          const int nx = ix + d[0], ny = iy + d[1];
          if (!map.Valid(nx, ny)) continue;
          const double hn = map.At(nx, ny);
          const double dh = hc - hn;
          if (!(dh > o.min_face_height)) continue;
          const int nz = static_cast<int>(std::ceil(dh / o.spacing - 1e-9));
          const size_t n_face = static_cast<size_t>(na + 1) * (nz + 1);
          raised = true;
          if (pass == 0) {
            ++m.n_faces;
            counted(n_face);
            continue;
          }
          // The shared edge: at c + d * res / 2, running along the other axis.
          const double ex = c.x() + 0.5 * res * d[0], ey = c.y() + 0.5 * res * d[1];
          for (int a = 0; a <= na; ++a) {
            const double t = -0.5 * res + res * a / na;
            const double x = d[0] != 0 ? ex : ex + t;
            const double y = d[0] != 0 ? ey + t : ey;
            for (int k = 0; k <= nz; ++k) {
              const double z = hn + dh * k / nz;
              m.points.emplace_back(static_cast<float>(x), static_cast<float>(y),
                                    static_cast<float>(z));
            }
          }
        }
        // The top of a cell with a face: a segment can enter it there and
        // leave through a step too low to be a face.
        if (!raised) continue;
        if (pass == 0) {
          ++m.n_tops;
          counted(static_cast<size_t>(na + 1) * (na + 1));
          continue;
        }
        for (int a = 0; a <= na; ++a)
          for (int b = 0; b <= na; ++b)
            m.points.emplace_back(static_cast<float>(c.x() - 0.5 * res + res * a / na),
                                  static_cast<float>(c.y() - 0.5 * res + res * b / na),
                                  static_cast<float>(hc));
      }
    if (pass == 0) m.points.reserve(count);
  }
  return m;
}

MapOccluders AddMapOccluders(const ElevationMap& map, const MapOccluderOptions& options,
                             TargetState* state) {
  std::vector<Eigen::Vector3f> keep_out = state->mesh_vertices_in_world;
  keep_out.insert(keep_out.end(), state->target_points_in_world.begin(),
                  state->target_points_in_world.end());
  MapOccluders m = MapOccluderPoints(map, keep_out, options);
  state->background_points_in_world.insert(state->background_points_in_world.end(),
                                           m.points.begin(), m.points.end());
  return m;
}

namespace {

void CheckUnmappedInputs(const ElevationMap& map, double min_length) {
  std::string err, field;
  if (!map.IsValid(&field, &err)) throw InputError("elevation map", field, err);
  if (!std::isfinite(min_length) || min_length < 0)
    throw InputError("unmapped line of sight", "min_length",
                     "must be a non-negative number of metres");
}

// UnmappedLineOfSightShare once the map and min_length are checked.
double UnmappedShareChecked(const ElevationMap& map, const Eigen::Vector3d& eye,
                            const std::vector<Eigen::Vector3f>& points, double min_length) {
  if (!eye.allFinite()) throw InputError("unmapped line of sight", "eye", "is not finite");
  if (points.empty()) return 0.0;
  const double step = 0.5 * map.resolution;
  size_t hidden = 0;
  for (const auto& q : points) {
    if (!q.allFinite())
      throw InputError("unmapped line of sight", "points", "holds a non-finite point");
    const Eigen::Vector2d a = eye.head<2>(), b = q.head<2>().cast<double>();
    const double len = (b - a).norm();
    const int n = std::max(1, static_cast<int>(std::ceil(len / step)));
    const double ds = len / n;
    double unknown = 0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2d p = a + (b - a) * ((k + 0.5) / n);
      const auto c = map.CellOf(p);
      if (c && !std::isfinite(map.At(c->x(), c->y()))) {
        unknown += ds;
        if (unknown >= min_length) break;  // decided: the sum only grows
      }
    }
    hidden += unknown > 0 && unknown >= min_length ? 1 : 0;
  }
  return static_cast<double>(hidden) / static_cast<double>(points.size());
}

}  // namespace

double UnmappedLineOfSightShare(const ElevationMap& map, const Eigen::Vector3d& eye,
                                const std::vector<Eigen::Vector3f>& points, double min_length) {
  CheckUnmappedInputs(map, min_length);
  return UnmappedShareChecked(map, eye, points, min_length);
}

std::vector<double> UnmappedShares(const ElevationMap& map,
                                   const std::vector<Eigen::Vector3d>& eyes,
                                   const std::vector<Eigen::Vector3f>& mesh, size_t n_samples,
                                   const CancelToken* cancel) {
  std::vector<Eigen::Vector3f> sample;
  const size_t stride = std::max<size_t>(1, mesh.size() / std::max<size_t>(1, n_samples));
  for (size_t i = 0; i < mesh.size() && sample.size() < n_samples; i += stride)
    sample.push_back(mesh[i]);
  CheckUnmappedInputs(map, kMinUnmappedLength);  // once, not per candidate
  for (const auto& e : eyes)
    if (!e.allFinite()) throw InputError("unmapped line of sight", "eye", "is not finite");
  for (const auto& q : sample)
    if (!q.allFinite())
      throw InputError("unmapped line of sight", "points", "holds a non-finite point");
  // ~60 ms for 1,000 candidates on one core: the second half on a second
  // thread (each share is computed alone, so the result does not depend on it).
  std::vector<double> out(eyes.size());
  auto run = [&](size_t lo, size_t hi) {
    for (size_t i = lo; i < hi; ++i) {
      if (i % 64 == 0 && IsCancelled(cancel)) return;
      out[i] = UnmappedShareChecked(map, eyes[i], sample, kMinUnmappedLength);
    }
  };
  const size_t half = eyes.size() / 2;
  if (eyes.size() < 64) {
    run(0, eyes.size());
  } else {
    std::thread second(run, half, eyes.size());
    run(0, half);
    second.join();
  }
  ThrowIfCancelled(cancel);
  return out;
}

}  // namespace oanbv
