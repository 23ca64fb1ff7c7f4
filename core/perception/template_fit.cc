#include "core/perception/template_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iomanip>
#include <limits>
#include <memory>
#include <numeric>
#include <sstream>
#include <unordered_set>

#include <opencv2/imgproc.hpp>

#include <Eigen/Dense>

#include "core/geometry/error.h"
#include "core/perception/extraction.h"

namespace oanbv {
namespace {

using Eigen::Vector3d;

// ---- step 3: distance field ------------------------------------------------

// Distance (m) to the voxelised surface of a mesh on a regular grid, read
// with trilinear interpolation. Outside the grid the distance grows by the
// distance to the grid (a lower bound that keeps the ICP pull pointing in).
class DistanceField {
 public:
  DistanceField(const MeshVertices& vertices, const MeshFaces& faces, double voxel, double margin) {
    voxel_ = voxel;
    const Vector3d lo = vertices.colwise().minCoeff().transpose() - Vector3d::Constant(margin);
    const Vector3d hi = vertices.colwise().maxCoeff().transpose() + Vector3d::Constant(margin);
    origin_ = lo;
    for (int k = 0; k < 3; ++k) n_[k] = static_cast<int>(std::ceil((hi[k] - lo[k]) / voxel)) + 1;
    const size_t cells = static_cast<size_t>(n_[0]) * n_[1] * n_[2];
    constexpr float kFar = 1e20f;
    std::vector<float> sq(cells, kFar);
    auto mark = [&](const Vector3d& x) {
      const Vector3d g = (x - origin_) / voxel_;
      const int i = static_cast<int>(std::lround(g.x()));
      const int j = static_cast<int>(std::lround(g.y()));
      const int k = static_cast<int>(std::lround(g.z()));
      if (i >= 0 && j >= 0 && k >= 0 && i < n_[0] && j < n_[1] && k < n_[2]) sq[Index(i, j, k)] = 0;
    };
    // Vertices and face centroids: the open model's edges (~2 cm) are below
    // the voxel, so this marks a closed surface.
    for (Eigen::Index v = 0; v < vertices.rows(); ++v) mark(vertices.row(v).transpose());
    for (Eigen::Index f = 0; f < faces.rows(); ++f)
      mark((vertices.row(faces(f, 0)) + vertices.row(faces(f, 1)) + vertices.row(faces(f, 2)))
               .transpose() /
           3.0);
    // Exact squared Euclidean distance transform, one axis at a time
    // (Felzenszwalb & Huttenlocher 2012), in voxel units.
    const int longest = std::max({n_[0], n_[1], n_[2]});
    std::vector<float> f(longest), d(longest), z(longest + 1);
    std::vector<int> v(longest);
    for (int axis = 0; axis < 3; ++axis) {
      const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
      for (int p = 0; p < n_[a1]; ++p)
        for (int q = 0; q < n_[a2]; ++q) {
          int ijk[3];
          ijk[a1] = p;
          ijk[a2] = q;
          const int n = n_[axis];
          for (int x = 0; x < n; ++x) {
            ijk[axis] = x;
            f[x] = sq[Index(ijk[0], ijk[1], ijk[2])];
          }
          Transform1d(f.data(), n, d.data(), v.data(), z.data());
          for (int x = 0; x < n; ++x) {
            ijk[axis] = x;
            sq[Index(ijk[0], ijk[1], ijk[2])] = d[x];
          }
        }
    }
    dist_.resize(cells);
    for (size_t c = 0; c < cells; ++c) dist_[c] = static_cast<float>(std::sqrt(sq[c]) * voxel_);
  }

  // Distance (m) at `x` and its gradient (unit length or zero).
  double Sample(const Vector3d& x, Vector3d* gradient) const {
    const Vector3d g = (x - origin_) / voxel_;
    Vector3d c;
    for (int k = 0; k < 3; ++k) c[k] = std::clamp(g[k], 0.0, n_[k] - 1.000001);
    const Vector3d outside = (g - c) * voxel_;
    const int i = static_cast<int>(c.x()), j = static_cast<int>(c.y()), k = static_cast<int>(c.z());
    const double fx = c.x() - i, fy = c.y() - j, fz = c.z() - k;
    const double c000 = At(i, j, k), c100 = At(i + 1, j, k), c010 = At(i, j + 1, k),
                 c110 = At(i + 1, j + 1, k), c001 = At(i, j, k + 1), c101 = At(i + 1, j, k + 1),
                 c011 = At(i, j + 1, k + 1), c111 = At(i + 1, j + 1, k + 1);
    const double c00 = c000 + fx * (c100 - c000), c10 = c010 + fx * (c110 - c010);
    const double c01 = c001 + fx * (c101 - c001), c11 = c011 + fx * (c111 - c011);
    const double c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
    double dist = c0 + fz * (c1 - c0);
    Vector3d grad;
    grad.x() = (1 - fz) * ((1 - fy) * (c100 - c000) + fy * (c110 - c010)) +
               fz * ((1 - fy) * (c101 - c001) + fy * (c111 - c011));
    grad.y() = (1 - fz) * (c10 - c00) + fz * (c11 - c01);
    grad.z() = c1 - c0;
    const double out = outside.norm();
    if (out > 0) {
      dist += out;
      grad = outside / out;
    } else {
      const double norm = grad.norm();
      grad = norm > 1e-9 ? Vector3d(grad / norm) : Vector3d::Zero();
    }
    if (gradient) *gradient = grad;
    return dist;
  }

 private:
  size_t Index(int i, int j, int k) const {
    return (static_cast<size_t>(k) * n_[1] + j) * n_[0] + i;
  }
  double At(int i, int j, int k) const { return dist_[Index(i, j, k)]; }

  // 1-D squared distance transform of f (lower envelope of parabolas).
  static void Transform1d(const float* f, int n, float* d, int* v, float* z) {
    constexpr float kInf = std::numeric_limits<float>::infinity();
    int k = 0;
    v[0] = 0;
    z[0] = -kInf;
    z[1] = kInf;
    for (int q = 1; q < n; ++q) {
      auto intersection = [&](int p) {
        return ((f[q] + static_cast<float>(q) * q) - (f[p] + static_cast<float>(p) * p)) /
               (2.0f * static_cast<float>(q - p));
      };
      float s = intersection(v[k]);
      while (s <= z[k]) s = intersection(v[--k]);  // z[0] = -inf ends it
      ++k;
      v[k] = q;
      z[k] = s;
      z[k + 1] = kInf;
    }
    k = 0;
    for (int q = 0; q < n; ++q) {
      while (z[k + 1] < q) ++k;
      const float dq = static_cast<float>(q - v[k]);
      d[q] = dq * dq + f[v[k]];
    }
  }

  Vector3d origin_;
  double voxel_ = 0;
  int n_[3] = {0, 0, 0};
  std::vector<float> dist_;
};

// ---- per-preset data ---------------------------------------------------------

// A preset posed once at the model's rest height in the "ground frame":
// REP-103 axes (WorldFromSmpl), lowest vertex at z = 0, pelvis at x = y = 0.
struct PresetModel {
  std::string name;
  BodyParams params;              // with PlaceOnGround's transl
  MeshVertices vertices;          // ground frame, m
  std::vector<int> sample;        // vertices tested for free space
  Eigen::Vector2d centroid_xy;    // vertex centroid, ground frame
  double centroid_z = 0;          // vertex centroid height, ground frame, m
  Eigen::Vector2d major_axis_xy;  // longest horizontal axis (unit), ground frame
  std::unique_ptr<DistanceField> field;
};

PresetModel MakePresetModel(const BodyModel& model, BodyPreset preset,
                            const TemplateFitOptions& o) {
  PresetModel pm;
  pm.name = ToString(preset);
  pm.params = PresetPose(preset);
  const PosedBody posed = PlaceOnGround(model, &pm.params);
  const Eigen::Matrix3d R = WorldFromSmpl().linear();
  pm.vertices = posed.vertices * R.transpose();
  const Eigen::Index n = pm.vertices.rows();
  const size_t stride = std::max<size_t>(
      1, (static_cast<size_t>(n) + o.max_free_space_vertices - 1) / o.max_free_space_vertices);
  for (Eigen::Index i = 0; i < n; i += static_cast<Eigen::Index>(stride))
    pm.sample.push_back(static_cast<int>(i));
  const Eigen::MatrixX2d xy = pm.vertices.leftCols<2>();
  pm.centroid_xy = xy.colwise().mean().transpose();
  pm.centroid_z = pm.vertices.col(2).mean();
  const Eigen::MatrixX2d centred = xy.rowwise() - pm.centroid_xy.transpose();
  const Eigen::Matrix2d cov = centred.transpose() * centred;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  pm.major_axis_xy = eig.eigenvectors().col(1).normalized();
  pm.field =
      std::make_unique<DistanceField>(pm.vertices, model.faces, o.field_voxel, o.field_margin);
  return pm;
}

// ---- step 4: one hypothesis ----------------------------------------------------

struct Candidate {
  int preset = 0;  // index into the PresetModel list
  int height = 0;  // index into options.heights it started from
  double yaw = 0;
  double scale = 1;
  Vector3d t = Vector3d::Zero();  // world translation of the ground frame
  double points_cost = 0, free_space_cost = 0, cost = 0;
};

struct Scene {
  std::vector<Vector3d> points;  // P_tgt subsample, world
  const cv::Mat* depth = nullptr;
  const PinholeCamera* camera = nullptr;
  Rigid3d camera_from_world = Rigid3d::Identity();
  double z_lo = 0, z_hi = 0;  // band of the lowest vertex's world z
};

Eigen::Matrix3d Yaw(double yaw) { return RotationZ(yaw).linear(); }

// Translation-only trimmed ICP on the distance field, then the costs.
void FitAndScore(const PresetModel& pm, const Scene& scene, const TemplateFitOptions& o,
                 int iterations, Candidate* c) {
  const Eigen::Matrix3d R = Yaw(c->yaw);
  const size_t n = scene.points.size();
  std::vector<double> dist(n);
  std::vector<Vector3d> normal(n);  // field gradient in world, unit
  std::vector<size_t> order(n);
  const size_t used = std::max<size_t>(1, static_cast<size_t>(std::ceil(o.trim_ratio * n)));
  auto evaluate = [&] {
    for (size_t i = 0; i < n; ++i) {
      Vector3d g;
      const Vector3d q = R.transpose() * (scene.points[i] - c->t) / c->scale;
      dist[i] = c->scale * pm.field->Sample(q, &g);
      normal[i] = R * g;  // from the nearest surface point towards p_i
    }
  };
  for (int it = 0; it < iterations; ++it) {
    evaluate();
    std::iota(order.begin(), order.end(), 0);
    std::nth_element(
        order.begin(), order.begin() + (used - 1), order.end(),
        [&](size_t a, size_t b) { return dist[a] < dist[b] || (dist[a] == dist[b] && a < b); });
    // Gauss-Newton on the field (point-to-plane): moving the mesh by delta
    // changes d_i by -g_i . delta, so minimise sum (d_i - g_i . delta)^2.
    // The damping keeps directions no normal constrains (sliding along a
    // limb) from running off.
    Eigen::Matrix3d H = 1e-3 * static_cast<double>(used) * Eigen::Matrix3d::Identity();
    Vector3d b = Vector3d::Zero();
    for (size_t k = 0; k < used; ++k) {
      const Vector3d& g = normal[order[k]];
      H += g * g.transpose();
      b += dist[order[k]] * g;
    }
    Vector3d step = H.ldlt().solve(b);
    constexpr double kMaxStep = 0.3;  // m, one iteration
    if (step.norm() > kMaxStep) step *= kMaxStep / step.norm();
    c->t += step;
    c->t.z() = std::clamp(c->t.z(), scene.z_lo, scene.z_hi);
    if (step.norm() < 1e-4) break;
  }
  evaluate();
  double sum = 0;
  for (size_t i = 0; i < n; ++i) sum += std::min(dist[i], o.outlier_distance);
  c->points_cost = sum / static_cast<double>(n);

  // Free space: the camera looked through a vertex when it saw a surface
  // clearly behind it.
  c->free_space_cost = 0;
  if (scene.depth && !scene.depth->empty()) {
    const Eigen::Matrix3d A = scene.camera_from_world.linear() * R * c->scale;
    const Vector3d b = scene.camera_from_world * c->t;
    const PinholeCamera& cam = *scene.camera;
    int through = 0;
    for (const int v : pm.sample) {
      const Vector3d x = A * pm.vertices.row(v).transpose() + b;
      if (x.z() <= 1e-3) continue;
      const double u = cam.fx * x.x() / x.z() + cam.cx, w = cam.fy * x.y() / x.z() + cam.cy;
      if (!(u >= -0.5 && w >= -0.5 && u < cam.width - 0.5 && w < cam.height - 0.5)) continue;
      const uint16_t mm = scene.depth->at<uint16_t>(static_cast<int>(std::lround(w)),
                                                    static_cast<int>(std::lround(u)));
      if (mm > 0 && 1e-3 * mm > x.z() + o.free_space_margin) ++through;
    }
    c->free_space_cost = static_cast<double>(through) / static_cast<double>(pm.sample.size());
  }
  c->cost = c->points_cost + o.free_space_weight * c->free_space_cost;
}

double AngleDiff(double a, double b) { return std::abs(std::remainder(a - b, 2 * M_PI)); }

bool Better(const Candidate& a, const Candidate& b) {
  if (a.cost != b.cost) return a.cost < b.cost;
  if (a.preset != b.preset) return a.preset < b.preset;
  if (a.height != b.height) return a.height < b.height;
  return a.yaw < b.yaw;
}

double Quantile(std::vector<double> v, double q) {
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

}  // namespace

double BodyRestHeight(const BodyModel& model) {
  return model.v_template.col(1).maxCoeff() - model.v_template.col(1).minCoeff();
}

bool TemplateFitOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  BodyPreset p;
  const auto bad_preset = std::find_if(presets.begin(), presets.end(), [&](const std::string& n) {
    return !BodyPresetFromString(n, &p);
  });
  if (presets.empty())
    s << "presets must not be empty";
  else if (bad_preset != presets.end())
    s << "unknown preset '" << *bad_preset << "' (names as in body_presets.h, e.g. lying_supine)";
  else if (yaw_steps < 1 || yaw_steps > 360)
    s << "yaw_steps must be in 1..360";
  else if (heights.empty() || std::any_of(heights.begin(), heights.end(),
                                          [](double h) { return !(h >= 0.3 && h <= 2.5); }))
    s << "heights must be non-empty, each in [0.3, 2.5] m";
  else if (std::any_of(translation_offsets.begin(), translation_offsets.end(),
                       [](double d) { return !(d > 0 && d < 2); }))
    s << "translation_offsets must each be in (0, 2) m";
  else if (icp_iterations < 0 || icp_iterations > 200)
    s << "icp_iterations must be in 0..200";
  else if (!(trim_ratio > 0 && trim_ratio <= 1))
    s << "trim_ratio must be in (0, 1]";
  else if (!(outlier_distance > 0 && outlier_distance < 2))
    s << "outlier_distance must be in (0, 2) m";
  else if (keep < 1)
    s << "keep must be >= 1";
  else if (refine_count < 0)
    s << "refine_count must be >= 0";
  else if (max_points < 10)
    s << "max_points must be >= 10";
  else if (max_free_space_vertices < 10)
    s << "max_free_space_vertices must be >= 10";
  else if (!(free_space_margin >= 0 && free_space_margin < 2))
    s << "free_space_margin must be in [0, 2) m";
  else if (!(free_space_weight >= 0 && free_space_weight < 100))
    s << "free_space_weight must be in [0, 100) m";
  else if (!(field_voxel >= 0.005 && field_voxel <= 0.2))
    s << "field_voxel must be in [0.005, 0.2] m";
  else if (!(field_margin >= 0.05 && field_margin <= 3))
    s << "field_margin must be in [0.05, 3] m";
  else if (!(ground_radius > 0 && ground_radius < 20))
    s << "ground_radius must be in (0, 20) m";
  else if (!(ground_percentile >= 0 && ground_percentile < 1))
    s << "ground_percentile must be in [0, 1)";
  else if (!(ground_below >= 0 && ground_below < 2) || !(ground_above >= 0 && ground_above < 2))
    s << "ground_below and ground_above must be in [0, 2) m";
  else if (free_space_erode_px < 0 || free_space_erode_px > 10)
    s << "free_space_erode_px must be in 0..10";
  else if (ground_pixel_stride < 1)
    s << "ground_pixel_stride must be >= 1";
  else if (min_target_points < 1)
    s << "min_target_points must be >= 1";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

std::string TemplateFitResult::Summary() const {
  std::ostringstream s;
  s << std::fixed << std::setprecision(3);
  s << "template fit    " << (ok ? "ok" : "no fit") << ", " << hypotheses_scored << " hypotheses, "
    << target_points_used << " target points, " << seconds << " s\n";
  s << "ground          z " << ground_z << " m from "
    << (ground_from_depth ? "the depth image" : "the target points") << ", free space "
    << (free_space_used ? "used" : "not used (no depth)") << "\n";
  for (size_t i = 0; i < hypotheses.size(); ++i) {
    const TemplateHypothesis& h = hypotheses[i];
    s << "hypothesis " << i + 1 << "    " << h.preset << " yaw " << h.yaw << " rad height "
      << h.height << " m: cost " << h.cost << " (points " << h.points_cost << " m, free space "
      << h.free_space_cost << ")\n";
  }
  s << "                " << message << "\n";
  return s.str();
}

TemplateFitResult FitTemplate(const BodyModel& model,
                              const std::vector<Eigen::Vector3f>& target_in_world,
                              const cv::Mat& depth_mm, const PinholeCamera& camera,
                              const Rigid3d& world_from_camera, const TemplateFitOptions& o,
                              const CancelToken* cancel) {
  const auto start = std::chrono::steady_clock::now();
  std::string err;
  if (!o.IsValid(&err)) throw InputError("template fit options", "", err);
  if (!model.IsValid(&err)) throw InputError("template fit", "body model", err);
  if (!camera.IsValid(&err)) throw InputError("template fit", "camera", err);
  if (!depth_mm.empty() && (depth_mm.type() != CV_16UC1 || depth_mm.cols != camera.width ||
                            depth_mm.rows != camera.height))
    throw InputError("template fit", "depth",
                     "expected a CV_16UC1 image (mm) of the camera's size, or none");
  for (const auto& p : target_in_world)
    if (!p.allFinite()) throw InputError("template fit", "target", "P_tgt holds NaN or Inf points");

  TemplateFitResult r;
  auto finish = [&] {
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return r;
  };
  if (target_in_world.size() < o.min_target_points) {
    std::ostringstream m;
    m << "no template fit: " << target_in_world.size() << " target points (P_tgt), at least "
      << o.min_target_points << " needed";
    r.message = m.str();
    return finish();
  }

  // 1. P_tgt subsample, centroid, low z.
  Scene scene;
  const size_t stride = (target_in_world.size() + o.max_points - 1) / o.max_points;
  for (size_t i = 0; i < target_in_world.size(); i += stride)
    scene.points.push_back(target_in_world[i].cast<double>());
  r.target_points_used = scene.points.size();
  Vector3d centroid = Vector3d::Zero();
  std::vector<double> zs;
  for (const auto& p : scene.points) {
    centroid += p;
    zs.push_back(p.z());
  }
  centroid /= static_cast<double>(scene.points.size());
  const double z_low = Quantile(zs, 0.02);

  // 2. Ground from the depth pixels around the person, leaving out the
  // person's own pixels (those in a cell of P_tgt): with the feet hidden the
  // lowest visible body point is not the ground.
  scene.camera = &camera;
  scene.camera_from_world = world_from_camera.inverse();
  auto cell_key = [](const Vector3d& x) {
    constexpr double kPersonCell = 0.08;  // m
    const int64_t i = static_cast<int64_t>(std::floor(x.x() / kPersonCell));
    const int64_t j = static_cast<int64_t>(std::floor(x.y() / kPersonCell));
    const int64_t k = static_cast<int64_t>(std::floor(x.z() / kPersonCell));
    return ((i & 0x1FFFFF) << 42) | ((j & 0x1FFFFF) << 21) | (k & 0x1FFFFF);
  };
  std::unordered_set<int64_t> person_cells;
  for (const auto& p : target_in_world) person_cells.insert(cell_key(p.cast<double>()));
  std::vector<double> ground;
  cv::Mat seen_mm;  // depth, min-filtered for the free-space test
  if (!depth_mm.empty()) {
    r.free_space_used = true;
    // The nearest surface within free_space_erode_px: a vertex on the
    // silhouette's edge that rounds onto the background pixel next to it
    // is not evidence against the body.
    seen_mm = depth_mm.clone();
    seen_mm.setTo(std::numeric_limits<uint16_t>::max(), depth_mm == 0);
    if (o.free_space_erode_px > 0)
      cv::erode(seen_mm, seen_mm,
                cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * o.free_space_erode_px + 1,
                                                                   2 * o.free_space_erode_px + 1)));
    seen_mm.setTo(0, seen_mm == std::numeric_limits<uint16_t>::max());
    scene.depth = &seen_mm;
    const int pixel_stride =
        std::max(1, static_cast<int>(std::lround(o.ground_pixel_stride * depth_mm.cols / 640.0)));
    for (int row = 0; row < depth_mm.rows; row += pixel_stride)
      for (int col = 0; col < depth_mm.cols; col += pixel_stride) {
        const uint16_t mm = depth_mm.at<uint16_t>(row, col);
        if (mm == 0) continue;
        const Vector3d x =
            world_from_camera * camera.Unproject(Eigen::Vector2d(col, row), 1e-3 * mm);
        if ((x.head<2>() - centroid.head<2>()).norm() <= o.ground_radius &&
            !person_cells.count(cell_key(x)))
          ground.push_back(x.z());
      }
  }
  constexpr size_t kMinGroundPixels = 30;
  const double ground_z = ground.size() >= kMinGroundPixels
                              ? Quantile(ground, o.ground_percentile)
                              : std::numeric_limits<double>::infinity();
  // A ground above the lowest person points is something else (a box top).
  if (ground_z <= z_low + o.ground_below) {
    r.ground_from_depth = true;
    r.ground_z = ground_z;
    scene.z_lo = std::min(r.ground_z, z_low) - o.ground_below;
    scene.z_hi =
        std::max(scene.z_lo, std::min(r.ground_z + o.ground_above, z_low + o.ground_below));
  } else {
    // Without a ground the legs may be hidden: the body may reach up to
    // 1 m below the lowest point seen, never stay above it.
    r.ground_z = z_low;
    scene.z_lo = z_low - 1.0;
    scene.z_hi = z_low + o.ground_below;
  }

  // 3. Presets posed once, with their distance fields.
  std::vector<PresetModel> presets;
  for (const std::string& name : o.presets) {
    ThrowIfCancelled(cancel);
    BodyPreset p;
    BodyPresetFromString(name, &p);
    presets.push_back(MakePresetModel(model, p, o));
  }
  const double rest_height = BodyRestHeight(model);

  // 4. Every hypothesis.
  std::vector<Candidate> all;
  std::vector<double> offsets = {0.0};
  for (const double d : o.translation_offsets) {
    offsets.push_back(d);
    offsets.push_back(-d);
  }
  for (size_t pi = 0; pi < presets.size(); ++pi) {
    const PresetModel& pm = presets[pi];
    for (size_t hi = 0; hi < o.heights.size(); ++hi) {
      ThrowIfCancelled(cancel);
      const double s = o.heights[hi] / rest_height;
      for (int k = 0; k < o.yaw_steps; ++k) {
        const double yaw = 2 * M_PI * k / o.yaw_steps;
        const Eigen::Matrix3d R = Yaw(yaw);
        const Eigen::Vector2d c_xy = (R.topLeftCorner<2, 2>() * (s * pm.centroid_xy));
        const Eigen::Vector2d axis = R.topLeftCorner<2, 2>() * pm.major_axis_xy;
        for (const double off : offsets) {
          Candidate c;
          c.preset = static_cast<int>(pi);
          c.height = static_cast<int>(hi);
          c.yaw = yaw;
          c.scale = s;
          c.t.head<2>() = centroid.head<2>() - c_xy + off * axis;
          // On the ground; without one, the vertex centroid at P_tgt's height.
          c.t.z() = std::clamp(r.ground_from_depth ? r.ground_z : centroid.z() - s * pm.centroid_z,
                               scene.z_lo, scene.z_hi);
          FitAndScore(pm, scene, o, o.icp_iterations, &c);
          all.push_back(c);
        }
      }
    }
  }
  r.hypotheses_scored = static_cast<int>(all.size());

  // 6 (first pass). Sorted, near-duplicates dropped.
  const double yaw_step = 2 * M_PI / o.yaw_steps;
  // Neighbouring yaw steps are one mode; bodies turned by more than 90 deg never are.
  const double dup_yaw = std::min(1.5 * yaw_step, 0.5 * M_PI);
  // by_height: the same mode at another height is distinct (the refine
  // pool, so the local height search starts from each grid height).
  auto distinct = [&](std::vector<Candidate> v, size_t limit, bool by_height) {
    std::sort(v.begin(), v.end(), Better);
    std::vector<Candidate> out;
    for (const Candidate& c : v) {
      const bool dup = std::any_of(out.begin(), out.end(), [&](const Candidate& b) {
        return b.preset == c.preset && (!by_height || b.height == c.height) &&
               AngleDiff(b.yaw, c.yaw) < dup_yaw && (b.t - c.t).head<2>().norm() < 0.25;
      });
      if (!dup) out.push_back(c);
      if (out.size() >= limit) break;
    }
    return out;
  };
  std::vector<Candidate> best = distinct(
      all,
      std::max(static_cast<size_t>(o.keep) * o.heights.size(), static_cast<size_t>(o.refine_count)),
      true);

  // 5. Local search around the best ones: yaw and height (each followed by
  // ICP, turning and scaling about the mesh centroid so the fit stays in
  // place), then the horizontal position on the full cost (no ICP: this is
  // where the free space moves a fit that the points leave loose).
  const double rest_h = rest_height;
  for (size_t i = 0; i < best.size() && static_cast<int>(i) < o.refine_count; ++i) {
    ThrowIfCancelled(cancel);
    Candidate& c = best[i];
    const PresetModel& pm = presets[c.preset];
    auto centroid_xy = [&](const Candidate& x) -> Eigen::Vector2d {
      return Yaw(x.yaw).topLeftCorner<2, 2>() * (x.scale * pm.centroid_xy);
    };
    for (const double f : {1.0 / 3, 1.0 / 9}) {
      for (const int move : {0, 1, 2, 3, 4, 5, 6, 7}) {
        const double sign = move % 2 == 0 ? -1.0 : 1.0;
        Candidate trial = c;
        int iterations = o.icp_iterations;
        if (move < 2) {
          trial.yaw = c.yaw + sign * f * yaw_step;
        } else if (move < 4) {
          trial.scale = std::clamp(c.scale * (1 + sign * 0.18 * f), 0.3 / rest_h, 2.5 / rest_h);
        } else {
          trial.t[move < 6 ? 0 : 1] += sign * 0.18 * f;  // m
          iterations = 0;
        }
        if (move < 4) trial.t.head<2>() += centroid_xy(c) - centroid_xy(trial);
        FitAndScore(pm, scene, o, iterations, &trial);
        ++r.hypotheses_scored;
        if (Better(trial, c)) c = trial;
      }
    }
    c.yaw = std::remainder(c.yaw, 2 * M_PI);
    if (c.yaw < 0) c.yaw += 2 * M_PI;
  }
  best = distinct(best, static_cast<size_t>(o.keep), false);

  // 6. The kept hypotheses with their meshes.
  for (const Candidate& c : best) {
    const PresetModel& pm = presets[c.preset];
    TemplateHypothesis h;
    h.preset = pm.name;
    h.yaw = c.yaw;
    h.height = c.scale * rest_height;
    h.scale = c.scale;
    h.params = pm.params;
    h.world_from_body = Eigen::Translation3d(c.t) * RotationZ(c.yaw) * WorldFromSmpl();
    const Eigen::Matrix3d A = Yaw(c.yaw) * c.scale;
    h.vertices_in_world = (pm.vertices * A.transpose()).rowwise() + c.t.transpose();
    h.faces = model.faces;
    h.part_of_vertex = model.part_of_vertex;
    h.points_cost = c.points_cost;
    h.free_space_cost = c.free_space_cost;
    h.cost = c.cost;
    r.hypotheses.push_back(std::move(h));
  }
  r.ok = !r.hypotheses.empty();
  std::ostringstream m;
  m << std::fixed << std::setprecision(3);
  if (r.ok) {
    const TemplateHypothesis& h = r.hypotheses.front();
    m << "best " << h.preset << " at yaw " << h.yaw << " rad, height " << h.height << " m: points "
      << h.points_cost << " m, free space " << h.free_space_cost;
  } else {
    m << "no hypothesis scored";
  }
  if (!r.free_space_used) m << "; no depth image, ranked by the points alone";
  r.message = m.str();
  return finish();
}

EstimatedMesh EstimateFromHypothesis(const TemplateHypothesis& h,
                                     const Rigid3d& world_from_camera) {
  if (h.vertices_in_world.rows() == 0)
    throw InputError("template fit", "hypothesis", "the hypothesis carries no vertices");
  EstimatedMesh e;
  const Rigid3d camera_from_world = world_from_camera.inverse();
  const Eigen::Matrix3d R = camera_from_world.linear();
  e.vertices_in_camera =
      (h.vertices_in_world * R.transpose()).rowwise() + camera_from_world.translation().transpose();
  e.faces = h.faces;
  e.part_of_vertex = h.part_of_vertex;
  e.source = "template-fit:" + h.preset;
  std::ostringstream m;
  m << std::fixed << std::setprecision(3) << "template fit " << h.preset << ", yaw " << h.yaw
    << " rad, height " << h.height << " m, cost " << h.cost;
  e.message = m.str();
  return e;
}

}  // namespace oanbv
