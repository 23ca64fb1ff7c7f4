// Procedural fixtures for the planning tests and the evaluator benchmark:
// a person-shaped ellipsoid mesh, its visible surface points, boxes and
// ground as scene points, elevation maps with walls, a Go2-like robot.
// Everything is made by code from explicit seeds.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "core/geometry/rigid.h"
#include "core/planning/elevation_map.h"
#include "core/planning/robot.h"

namespace oanbv::test {

inline constexpr double kFixturePi = 3.14159265358979323846;

// n vertices on the ellipsoid (centre, radii) by a Fibonacci spiral (even
// spread, deterministic). SMPL has 6,890 vertices; a standing person is
// about radii (0.18, 0.25, 0.85).
inline std::vector<Eigen::Vector3f> EllipsoidMesh(const Eigen::Vector3d& centre,
                                                  const Eigen::Vector3d& radii, int n) {
  std::vector<Eigen::Vector3f> v;
  v.reserve(n);
  const double golden = kFixturePi * (3.0 - std::sqrt(5.0));
  for (int k = 0; k < n; ++k) {
    const double z = 1.0 - 2.0 * (k + 0.5) / n;
    const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
    const Eigen::Vector3d u(r * std::cos(golden * k), r * std::sin(golden * k), z);
    v.push_back((centre + radii.cwiseProduct(u)).cast<float>());
  }
  return v;
}

// n random points on the half of the ellipsoid surface that faces `seen_from`
// (what a depth camera there would capture of the person: P_tgt).
inline std::vector<Eigen::Vector3f> VisibleEllipsoidPoints(const Eigen::Vector3d& centre,
                                                           const Eigen::Vector3d& radii,
                                                           const Eigen::Vector3d& seen_from, int n,
                                                           std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Vector3f> pts;
  pts.reserve(n);
  while (static_cast<int>(pts.size()) < n) {
    Eigen::Vector3d u(g(rng), g(rng), g(rng));
    if (u.norm() < 1e-9) continue;
    u.normalize();
    const Eigen::Vector3d p = centre + radii.cwiseProduct(u);
    const Eigen::Vector3d normal = u.cwiseQuotient(radii).normalized();
    if (normal.dot(seen_from - p) <= 0) continue;
    pts.push_back(p.cast<float>());
  }
  return pts;
}

// n random points on the surface of the axis-aligned box [lo, hi] (area
// weighted), appended to `out`.
inline void AddBoxPoints(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, int n,
                         std::mt19937* rng, std::vector<Eigen::Vector3f>* out) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const Eigen::Vector3d d = hi - lo;
  const double areas[3] = {d.y() * d.z(), d.x() * d.z(), d.x() * d.y()};  // faces normal to x, y, z
  const double total = 2 * (areas[0] + areas[1] + areas[2]);
  for (int i = 0; i < n; ++i) {
    double pick = u01(*rng) * total;
    int axis = 0;
    while (axis < 2 && pick >= 2 * areas[axis]) pick -= 2 * areas[axis++];
    Eigen::Vector3d p(lo.x() + u01(*rng) * d.x(), lo.y() + u01(*rng) * d.y(),
                      lo.z() + u01(*rng) * d.z());
    p(axis) = u01(*rng) < 0.5 ? lo(axis) : hi(axis);
    out->push_back(p.cast<float>());
  }
}

// n random ground points at height z over [x0, x1] x [y0, y1].
inline void AddGroundPoints(double x0, double x1, double y0, double y1, double z, int n,
                            std::mt19937* rng, std::vector<Eigen::Vector3f>* out) {
  std::uniform_real_distribution<double> ux(x0, x1), uy(y0, y1);
  for (int i = 0; i < n; ++i)
    out->push_back(Eigen::Vector3f(float(ux(*rng)), float(uy(*rng)), float(z)));
}

// A flat map of nx x ny cells at `resolution`, centred on `centre_xy`, all at
// height z.
inline ElevationMap FlatMap(int nx, int ny, double resolution, const Eigen::Vector2d& centre_xy,
                            double z = 0.0) {
  ElevationMap m;
  m.resolution = resolution;
  m.width = nx;
  m.height = ny;
  m.origin = centre_xy - 0.5 * resolution * Eigen::Vector2d(nx - 1, ny - 1);
  m.data.assign(static_cast<size_t>(nx) * ny, z);
  return m;
}

// Raises every cell whose centre lies in [x0, x1] x [y0, y1] to height z.
inline void RaiseBox(ElevationMap* m, double x0, double x1, double y0, double y1, double z) {
  for (int iy = 0; iy < m->height; ++iy)
    for (int ix = 0; ix < m->width; ++ix) {
      const Eigen::Vector2d c = m->CellCentre(ix, iy);
      if (c.x() >= x0 && c.x() <= x1 && c.y() >= y0 && c.y() <= y1) m->At(ix, iy) = z;
    }
}

// Go2-like robot: camera 0.28 m ahead of and 0.07 m above the base origin,
// tilted down 0.2 rad (as datasets/fixture_scene.cc).
inline RobotModel Go2Robot() {
  RobotModel r;
  Rigid3d mount = RotationY(0.2);
  mount.translation() = Eigen::Vector3d(0.28, 0.0, 0.07);
  r.base_from_camera = mount * BodyFromOptical();
  return r;
}

}  // namespace oanbv::test
