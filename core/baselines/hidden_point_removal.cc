// Hidden-point removal (Katz, Tal & Basri 2007) with CGAL's 3D convex hull.
// The only translation unit that includes the hull templates (compile time).
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "core/baselines/baselines.h"

namespace oanbv {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point3 = Kernel::Point_3;

struct PointHash {
  size_t operator()(const Point3& p) const {
    const std::hash<double> h;
    return h(p.x()) ^ (h(p.y()) * 31) ^ (h(p.z()) * 1009);
  }
};

}  // namespace

std::vector<int> HiddenPointRemoval(const std::vector<Eigen::Vector3d>& points_in_world,
                                    const Eigen::Vector3d& viewpoint_in_world,
                                    double radius_factor) {
  std::vector<int> visible;
  const int n = static_cast<int>(points_in_world.size());
  // Points in the viewpoint's frame; those at the viewpoint are dropped.
  std::vector<Eigen::Vector3d> p(n);
  double max_norm = 0;
  for (int i = 0; i < n; ++i) {
    p[i] = points_in_world[i] - viewpoint_in_world;
    max_norm = std::max(max_norm, p[i].norm());
  }
  if (n < 4 || max_norm <= 0) {
    for (int i = 0; i < n; ++i) visible.push_back(i);
    return visible;
  }
  // Spherical flipping: p' = p + 2 (R - |p|) p / |p|  (Katz et al., Eq. 1).
  const double R = radius_factor * max_norm;
  std::vector<Point3> flipped;
  flipped.reserve(n + 1);
  std::unordered_map<Point3, int, PointHash> index_of;
  index_of.reserve(n);
  for (int i = 0; i < n; ++i) {
    const double r = p[i].norm();
    if (r < 1e-9) continue;
    const Eigen::Vector3d q = p[i] + 2.0 * (R - r) * p[i] / r;
    const Point3 pt(q.x(), q.y(), q.z());
    if (index_of.emplace(pt, i).second) flipped.push_back(pt);
  }
  flipped.emplace_back(0.0, 0.0, 0.0);  // the viewpoint itself
  if (flipped.size() < 4) {
    for (int i = 0; i < n; ++i) visible.push_back(i);
    return visible;
  }
  CGAL::Surface_mesh<Point3> hull;
  CGAL::convex_hull_3(flipped.begin(), flipped.end(), hull);
  for (const auto v : hull.vertices()) {
    const auto it = index_of.find(hull.point(v));
    if (it != index_of.end()) visible.push_back(it->second);
  }
  std::sort(visible.begin(), visible.end());
  return visible;
}

}  // namespace oanbv
