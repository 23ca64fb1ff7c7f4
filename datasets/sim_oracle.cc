// The only translation unit with CGAL AABB-tree templates (compile time).
#include "datasets/sim_oracle.h"

#include <cmath>
#include <sstream>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Simple_cartesian.h>

#include "core/geometry/error.h"
#include "datasets/sim_scene.h"

namespace oanbv {
namespace {

using K = CGAL::Simple_cartesian<double>;
using Triangle = K::Triangle_3;
using TriangleIterator = std::vector<Triangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<K, TriangleIterator>;
using Traits = CGAL::AABB_traits<K, Primitive>;
using Tree = CGAL::AABB_tree<Traits>;

K::Point_3 P(const Eigen::Vector3d& x) { return {x.x(), x.y(), x.z()}; }
Eigen::Vector3d E(const K::Point_3& p) { return {p.x(), p.y(), p.z()}; }

}  // namespace

struct RayCaster::Impl {
  std::vector<Triangle> triangles;
  std::vector<uint16_t> ids;
  Tree tree;
  bool built = false;
};

RayCaster::RayCaster() : impl_(std::make_unique<Impl>()) {}
RayCaster::~RayCaster() = default;
RayCaster::RayCaster(RayCaster&&) noexcept = default;
RayCaster& RayCaster::operator=(RayCaster&&) noexcept = default;

void RayCaster::AddMesh(const render::TriangleMesh& mesh, uint16_t instance_id) {
  if (impl_->built) throw RuntimeError("RayCaster::AddMesh after Build");
  const int n = static_cast<int>(mesh.vertices.size());
  for (const auto& t : mesh.triangles) {
    if (t.minCoeff() < 0 || t.maxCoeff() >= n)
      throw InputError("ray caster", "mesh", "triangle index out of range");
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(),
                          b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    // Degenerate triangles break CGAL's predicates and never occlude.
    if ((b - a).cross(c - a).norm() < 1e-14) continue;
    impl_->triangles.emplace_back(P(a), P(b), P(c));
    impl_->ids.push_back(instance_id);
  }
}

void RayCaster::Build() {
  if (impl_->built) return;
  impl_->tree.insert(impl_->triangles.cbegin(), impl_->triangles.cend());
  if (!impl_->triangles.empty()) impl_->tree.build();
  impl_->built = true;
}

size_t RayCaster::num_triangles() const { return impl_->triangles.size(); }

RayCaster::Hit RayCaster::FirstHit(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                                   double max_distance) const {
  Hit h;
  if (impl_->triangles.empty() || !(direction.norm() > 0)) return h;
  const Eigen::Vector3d d = direction.normalized();
  const K::Ray_3 ray(P(origin), K::Vector_3(d.x(), d.y(), d.z()));
  const auto hit = impl_->tree.first_intersection(ray);
  if (!hit) return h;
  Eigen::Vector3d x;
  if (const K::Point_3* p = boost::get<K::Point_3>(&hit->first)) {
    x = E(*p);
  } else if (const K::Segment_3* s = boost::get<K::Segment_3>(&hit->first)) {
    const Eigen::Vector3d a = E(s->source()), b = E(s->target());
    x = (a - origin).squaredNorm() < (b - origin).squaredNorm() ? a : b;
  } else {
    return h;
  }
  const double t = (x - origin).dot(d);
  if (t > max_distance) return h;
  h.hit = true;
  h.distance = t;
  h.point_in_world = x;
  h.instance_id = impl_->ids[static_cast<size_t>(hit->second - impl_->triangles.cbegin())];
  return h;
}

bool RayCaster::SegmentBlocked(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
  if (impl_->triangles.empty() || (a - b).squaredNorm() < 1e-18) return false;
  return impl_->tree.do_intersect(K::Segment_3(P(a), P(b)));
}

RayCaster MakeSceneRayCaster(const SimScene& scene) {
  RayCaster caster;
  for (const auto& o : scene.objects) caster.AddMesh(o.mesh, o.instance_id);
  caster.Build();
  return caster;
}

// ------------------------------------------------------------------- oracle --

bool VisibilityOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!(min_range >= 0) || !(max_range > min_range) || !std::isfinite(max_range))
    s << "need 0 <= min_range < max_range < inf (got " << min_range << ", " << max_range << ")";
  else if (!(surface_epsilon >= 0 && surface_epsilon < 0.5))
    s << "surface_epsilon must be in [0, 0.5) m (got " << surface_epsilon << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

VisibilityOracle::VisibilityOracle(const SimScene& scene, const render::TriangleMesh& person,
                                   const std::array<Eigen::Vector3d, kNumCocoKeypoints>& keypoints)
    : scene_(MakeSceneRayCaster(scene)), keypoints_(keypoints) {
  person_.AddMesh(person, kSimPersonInstanceId);
  person_.Build();
  person_vertices_.reserve(person.vertices.size());
  for (const auto& v : person.vertices) person_vertices_.push_back(v.cast<double>());
}

VisibilityOracle::~VisibilityOracle() = default;

bool VisibilityOracle::InView(const PinholeCamera& camera, const Rigid3d& cam_from_world,
                              const Eigen::Vector3d& x_in_world,
                              const VisibilityOptions& options) const {
  const Eigen::Vector3d x_in_cam = cam_from_world * x_in_world;
  if (x_in_cam.z() < options.min_range || x_in_cam.z() > options.max_range) return false;
  const auto uv = camera.Project(x_in_cam);
  return uv && camera.InImage(*uv);
}

KeypointVisibility VisibilityOracle::Keypoints(const PinholeCamera& camera,
                                               const Rigid3d& world_from_camera,
                                               const VisibilityOptions& options) const {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("visibility options", "", error);
  const Rigid3d cam_from_world = world_from_camera.inverse();
  const Eigen::Vector3d eye = world_from_camera.translation();
  KeypointVisibility r;
  for (int k = 0; k < kNumCocoKeypoints; ++k) {
    r.in_view[k] = InView(camera, cam_from_world, keypoints_[k], options);
    r.visible[k] = r.in_view[k] && !scene_.SegmentBlocked(eye, keypoints_[k]);
    r.n_in_view += r.in_view[k];
    r.n_visible += r.visible[k];
  }
  return r;
}

std::vector<uint8_t> VisibilityOracle::Vertices(const PinholeCamera& camera,
                                                const Rigid3d& world_from_camera,
                                                const VisibilityOptions& options) const {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("visibility options", "", error);
  const Rigid3d cam_from_world = world_from_camera.inverse();
  const Eigen::Vector3d eye = world_from_camera.translation();
  std::vector<uint8_t> flags(person_vertices_.size(), 0);
  for (size_t i = 0; i < person_vertices_.size(); ++i) {
    const Eigen::Vector3d& v = person_vertices_[i];
    if (!InView(camera, cam_from_world, v, options)) continue;
    const Eigen::Vector3d d = v - eye;
    const double len = d.norm();
    if (len <= options.surface_epsilon) continue;
    const Eigen::Vector3d end = eye + d * ((len - options.surface_epsilon) / len);
    if (scene_.SegmentBlocked(eye, v)) continue;
    if (person_.SegmentBlocked(eye, end)) continue;
    flags[i] = 1;
  }
  return flags;
}

RayCaster::Hit VisibilityOracle::FirstHit(const Eigen::Vector3d& origin,
                                          const Eigen::Vector3d& direction,
                                          double max_distance) const {
  RayCaster::Hit a = scene_.FirstHit(origin, direction, max_distance);
  RayCaster::Hit b = person_.FirstHit(origin, direction, max_distance);
  if (!b.hit) return a;
  if (!a.hit) return b;
  return a.distance <= b.distance ? a : b;
}

double NormalizedTargetArea(const cv::Mat& ids, uint16_t person_id) {
  if (ids.empty()) return 0.0;
  if (ids.type() != CV_16UC1) throw InputError("instance ids", "", "must be CV_16UC1");
  size_t n = 0;
  for (int r = 0; r < ids.rows; ++r) {
    const uint16_t* row = ids.ptr<uint16_t>(r);
    for (int c = 0; c < ids.cols; ++c) n += row[c] == person_id;
  }
  return static_cast<double>(n) / (static_cast<double>(ids.rows) * ids.cols);
}

OracleAgreement CompareWithInstanceMask(const VisibilityOracle& oracle,
                                        const std::vector<uint8_t>& vertex_visible,
                                        const std::vector<Eigen::Vector3d>& person_vertices,
                                        const PinholeCamera& camera,
                                        const Rigid3d& world_from_camera, const cv::Mat& ids,
                                        uint16_t person_id, const VisibilityOptions& options) {
  if (vertex_visible.size() != person_vertices.size())
    throw InputError("oracle agreement", "vertex_visible", "one flag per vertex expected");
  if (ids.type() != CV_16UC1 || ids.cols != camera.width || ids.rows != camera.height)
    throw InputError("oracle agreement", "ids", "CV_16UC1 of camera size expected");
  const Rigid3d cam_from_world = world_from_camera.inverse();
  const Eigen::Vector3d eye = world_from_camera.translation();
  OracleAgreement a;
  for (size_t i = 0; i < person_vertices.size(); ++i) {
    const Eigen::Vector3d& v = person_vertices[i];
    if (!oracle.InView(camera, cam_from_world, v, options)) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*camera.Project(cam_from_world * v));
    const bool person_pixel = ids.at<uint16_t>(px.y(), px.x()) == person_id;
    if (vertex_visible[i]) {
      ++a.n_visible;
      a.n_visible_agree += person_pixel;
      bool near = person_pixel;
      for (int dy = -1; dy <= 1 && !near; ++dy)
        for (int dx = -1; dx <= 1 && !near; ++dx) {
          const int r = px.y() + dy, c = px.x() + dx;
          near = r >= 0 && c >= 0 && r < ids.rows && c < ids.cols &&
                 ids.at<uint16_t>(r, c) == person_id;
        }
      a.n_visible_agree_3x3 += near;
    } else if (oracle.scene_caster().SegmentBlocked(eye, v)) {
      ++a.n_hidden_in_view;
      a.n_hidden_agree += !person_pixel;
    }
  }
  return a;
}

}  // namespace oanbv
