#include "core/perception/alignment.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>

#include <Eigen/Eigenvalues>

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include "core/geometry/error.h"

namespace oanbv {

const char* ToString(AlignmentMode m) {
  switch (m) {
    case AlignmentMode::kPart:
      return "part";
    case AlignmentMode::kFull:
      return "full";
    case AlignmentMode::kNone:
      return "none";
  }
  return "?";
}

bool AlignmentModeFromString(const std::string& s, AlignmentMode* m) {
  for (auto v : {AlignmentMode::kPart, AlignmentMode::kFull, AlignmentMode::kNone})
    if (s == ToString(v)) {
      *m = v;
      return true;
    }
  return false;
}

const char* ToString(InitialGuess g) {
  switch (g) {
    case InitialGuess::kNone:
      return "none";
    case InitialGuess::kCentroid:
      return "centroid";
    case InitialGuess::kRayDepth:
      return "ray-depth";
  }
  return "?";
}

bool InitialGuessFromString(const std::string& s, InitialGuess* g) {
  for (auto v : {InitialGuess::kNone, InitialGuess::kCentroid, InitialGuess::kRayDepth})
    if (s == ToString(v)) {
      *g = v;
      return true;
    }
  return false;
}

const char* ToString(IcpDof d) { return d == IcpDof::kTranslation ? "translation" : "rigid"; }

bool IcpDofFromString(const std::string& s, IcpDof* d) {
  for (auto v : {IcpDof::kTranslation, IcpDof::kRigid})
    if (s == ToString(v)) {
      *d = v;
      return true;
    }
  return false;
}

const char* ToString(RobustLoss l) {
  switch (l) {
    case RobustLoss::kNone:
      return "none";
    case RobustLoss::kHuber:
      return "huber";
    case RobustLoss::kCauchy:
      return "cauchy";
    case RobustLoss::kTukey:
      return "tukey";
  }
  return "?";
}

bool RobustLossFromString(const std::string& s, RobustLoss* l) {
  for (auto v : {RobustLoss::kNone, RobustLoss::kHuber, RobustLoss::kCauchy, RobustLoss::kTukey})
    if (s == ToString(v)) {
      *l = v;
      return true;
    }
  return false;
}

double RobustWeight(RobustLoss loss, double residual, double scale) {
  const double u = std::abs(residual) / scale;
  switch (loss) {
    case RobustLoss::kNone:
      return 1.0;
    case RobustLoss::kHuber:
      return u <= 1.0 ? 1.0 : 1.0 / u;
    case RobustLoss::kCauchy:
      return 1.0 / (1.0 + u * u);
    case RobustLoss::kTukey:
      return u < 1.0 ? (1.0 - u * u) * (1.0 - u * u) : 0.0;
  }
  return 1.0;
}

bool AlignmentOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (max_iterations < 1 || max_iterations > 10000)
    s << "max_iterations must be in 1..10000";
  else if (correspondence_schedule.empty())
    s << "correspondence_schedule must not be empty";
  else if (std::any_of(correspondence_schedule.begin(), correspondence_schedule.end(),
                       [](double d) { return !(d > 0 && d < 10); }))
    s << "correspondence distances must be in (0, 10) m";
  else if (!(inlier_distance > 0 && inlier_distance < 1))
    s << "inlier_distance must be in (0, 1) m";
  else if (!(trim_ratio > 0.1 && trim_ratio <= 1))
    s << "trim_ratio must be in (0.1, 1]";
  else if (max_icp_points < 100)
    s << "max_icp_points must be at least 100";
  else if (ray_iterations < 1 || ray_iterations > 100)
    s << "ray_iterations must be in 1..100";
  else if (!(ray_cell_px >= 1 && ray_cell_px <= 64))
    s << "ray_cell_px must be in [1, 64]";
  else if (!(robust_scale > 0 && robust_scale < 1))
    s << "robust_scale must be in (0, 1) m";
  else if (!(rotation_prior >= 0 && rotation_prior <= 3.2))
    s << "rotation_prior must be in [0, pi] rad";
  else if (!(unlisted_part_weight >= 0 && unlisted_part_weight <= 1))
    s << "unlisted_part_weight must be in [0, 1]";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

MeshVertices VertexNormals(const MeshVertices& v, const MeshFaces& f) {
  MeshVertices n = MeshVertices::Zero(v.rows(), 3);
  for (Eigen::Index i = 0; i < f.rows(); ++i) {
    const Eigen::Vector3d a = v.row(f(i, 0)), b = v.row(f(i, 1)), c = v.row(f(i, 2));
    const Eigen::Vector3d fn = (b - a).cross(c - a);  // length = 2 * area
    for (int k = 0; k < 3; ++k) n.row(f(i, k)) += fn.transpose();
  }
  for (Eigen::Index i = 0; i < n.rows(); ++i) {
    const double len = n.row(i).norm();
    if (len > 0) n.row(i) /= len;
  }
  return n;
}

double Mpvpe(const MeshVertices& a, const MeshVertices& b) {
  if (a.rows() == 0 || a.rows() != b.rows())
    throw InputError("MPVPE", "vertices",
                     "meshes must have the same, non-zero vertex count (got " +
                         std::to_string(a.rows()) + " and " + std::to_string(b.rows()) + ")");
  return (a - b).rowwise().norm().mean();
}

namespace {

using PN = pcl::PointNormal;

PN MakePN(const Eigen::Vector3d& v, const Eigen::Vector3d& n) {
  PN p;
  p.x = float(v.x()), p.y = float(v.y()), p.z = float(v.z());
  p.normal_x = float(n.x()), p.normal_y = float(n.y()), p.normal_z = float(n.z());
  return p;
}

struct Residual {
  double inlier_fraction = 0;
  double inlier_rmse = 0;
};

// How well the mesh source explains P_tgt: share of target points within
// `d` of their nearest source point, and the RMSE of those.
Residual Explain(const pcl::KdTreeFLANN<PN>& source_tree,
                 const std::vector<Eigen::Vector3d>& target, const Rigid3d& source_motion,
                 double d) {
  Residual r;
  if (target.empty()) return r;
  const Rigid3d inv = source_motion.inverse();  // move the targets instead of the tree
  pcl::Indices idx(1);
  std::vector<float> d2(1);
  size_t inliers = 0;
  double sum = 0;
  for (const Eigen::Vector3d& q : target) {
    const Eigen::Vector3d p = inv * q;
    if (source_tree.nearestKSearch(MakePN(p, Eigen::Vector3d::Zero()), 1, idx, d2) == 1 &&
        d2[0] <= d * d) {
      ++inliers;
      sum += d2[0];
    }
  }
  r.inlier_fraction = static_cast<double>(inliers) / target.size();
  r.inlier_rmse = inliers ? std::sqrt(sum / inliers) : 0.0;
  return r;
}

// One pass of step 1 (kRayDepth): the median of (observed depth - depth of
// the estimate's front surface) over the target points whose z-buffer cell
// holds the estimate. `target_cam` is P_tgt in the camera frame.
std::optional<double> DepthResidualMedian(const MeshVertices& v_world,
                                          const Rigid3d& camera_from_world,
                                          const PinholeCamera& cam, double cell,
                                          const std::vector<Eigen::Vector3d>& target_cam,
                                          int* matched, double* mad) {
  const int gw = static_cast<int>(std::ceil(cam.width / cell)) + 1;
  const int gh = static_cast<int>(std::ceil(cam.height / cell)) + 1;
  std::vector<double> zbuf(static_cast<size_t>(gw) * gh, std::numeric_limits<double>::infinity());
  auto cell_of = [&](const Eigen::Vector3d& p, int* k) {
    if (!(p.z() > 0.05)) return false;
    const double u = (cam.fx * p.x() / p.z() + cam.cx + 0.5) / cell;
    const double v = (cam.fy * p.y() / p.z() + cam.cy + 0.5) / cell;
    if (!(u >= 0 && v >= 0 && u < gw && v < gh)) return false;
    *k = static_cast<int>(v) * gw + static_cast<int>(u);
    return true;
  };
  for (Eigen::Index i = 0; i < v_world.rows(); ++i) {
    int k;
    const Eigen::Vector3d p = camera_from_world * Eigen::Vector3d(v_world.row(i));
    if (cell_of(p, &k)) zbuf[k] = std::min(zbuf[k], p.z());
  }
  std::vector<double> d;
  d.reserve(target_cam.size());
  for (const Eigen::Vector3d& p : target_cam) {
    int k;
    if (cell_of(p, &k) && std::isfinite(zbuf[k])) d.push_back(p.z() - zbuf[k]);
  }
  *matched = static_cast<int>(d.size());
  if (d.size() < 10) return std::nullopt;
  auto mid = d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2);
  std::nth_element(d.begin(), mid, d.end());
  const double median = *mid;
  for (double& x : d) x = std::abs(x - median);
  std::nth_element(d.begin(), mid, d.end());
  *mad = *mid;
  return median;
}

// Step 3: Gauss-Newton / IRLS point-to-plane ICP. `moving` (P_tgt in the
// centred frame) moves onto the fixed source (`source`, indexed by `tree`,
// with per-vertex part weights); the result maps P_tgt onto the mesh.
struct IcpOutcome {
  Rigid3d target_motion = Rigid3d::Identity();
  int iterations = 0;
  bool converged = true;
  double fitness = 0;
};

IcpOutcome PointToPlaneIcp(const pcl::PointCloud<PN>& source, const pcl::KdTreeFLANN<PN>& tree,
                           const std::vector<double>& source_weight,
                           const std::vector<Eigen::Vector3d>& moving, const AlignmentOptions& opt,
                           const CancelToken* cancel) {
  IcpOutcome out;
  const int dof = opt.dof == IcpDof::kRigid ? 6 : 3;
  const int per_stage =
      std::max(1, opt.max_iterations / static_cast<int>(opt.correspondence_schedule.size()));
  struct Match {
    Eigen::Vector3d p, v, n;
    double d2, weight;
  };
  std::vector<Match> matches;
  matches.reserve(moving.size());
  pcl::Indices idx(1);
  std::vector<float> d2(1);
  for (double dist : opt.correspondence_schedule) {
    ThrowIfCancelled(cancel);
    bool stage_converged = false;
    for (int it = 0; it < per_stage; ++it) {
      // a. Correspondences within the stage's distance.
      matches.clear();
      for (const Eigen::Vector3d& q : moving) {
        const Eigen::Vector3d p = out.target_motion * q;
        if (tree.nearestKSearch(MakePN(p, Eigen::Vector3d::Zero()), 1, idx, d2) != 1 ||
            d2[0] > dist * dist)
          continue;
        const PN& s = source[static_cast<size_t>(idx[0])];
        const Eigen::Vector3d nv(s.normal_x, s.normal_y, s.normal_z);
        if (!nv.allFinite() || nv.squaredNorm() < 0.25) continue;
        matches.push_back({p, Eigen::Vector3d(s.x, s.y, s.z), nv, double(d2[0]),
                           source_weight[static_cast<size_t>(idx[0])]});
      }
      // b. Trimming: the trim_ratio share nearest.
      if (opt.trim_ratio < 1 && !matches.empty()) {
        const size_t keep =
            std::max<size_t>(1, static_cast<size_t>(opt.trim_ratio * matches.size()));
        std::nth_element(matches.begin(), matches.begin() + static_cast<std::ptrdiff_t>(keep - 1),
                         matches.end(), [](const Match& a, const Match& b) { return a.d2 < b.d2; });
        matches.resize(keep);
      }
      if (matches.size() < 10) {
        out.converged = false;
        break;
      }
      // c-d. Weighted normal equations of r = n . (p - v), J = [p x n, n].
      Eigen::Matrix<double, 6, 6> h = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
      double sum_d2 = 0, sum_w = 0;
      for (const Match& m : matches) {
        const double res = m.n.dot(m.p - m.v);
        const double w = m.weight * RobustWeight(opt.robust_loss, res, opt.robust_scale);
        sum_d2 += m.d2;
        if (!(w > 0)) continue;
        sum_w += w;
        Eigen::Matrix<double, 6, 1> j;
        j << m.p.cross(m.n), m.n;
        h += w * j * j.transpose();
        g += w * j * res;
      }
      if (dof == 6 && opt.rotation_prior > 0 && sum_w > 0) {
        // lambda |theta + d theta|^2 about the rotation accumulated so far.
        const double lambda =
            sum_w * opt.robust_scale * opt.robust_scale / (opt.rotation_prior * opt.rotation_prior);
        const Eigen::AngleAxisd acc(out.target_motion.linear());
        h.topLeftCorner<3, 3>() += lambda * Eigen::Matrix3d::Identity();
        g.head<3>() += lambda * acc.angle() * acc.axis();
      }
      out.fitness = sum_d2 / matches.size();
      ++out.iterations;
      const Eigen::MatrixXd hd = h.bottomRightCorner(dof, dof);
      const Eigen::VectorXd gd = g.tail(dof);
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(hd);
      const double top = es.eigenvalues().maxCoeff();
      if (!(top > 0)) break;
      Eigen::VectorXd step = Eigen::VectorXd::Zero(dof);
      for (int k = 0; k < dof; ++k) {
        const double l = es.eigenvalues()(k);
        if (l > 1e-6 * top)
          step -= es.eigenvectors().col(k) * (es.eigenvectors().col(k).dot(gd) / l);
      }
      Eigen::Vector3d omega = Eigen::Vector3d::Zero(), t = step.tail(3);
      if (dof == 6) omega = step.head(3);
      Rigid3d delta = Rigid3d::Identity();
      const double angle = omega.norm();
      if (angle > 0) delta.linear() = Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix();
      delta.translation() = t;
      out.target_motion = delta * out.target_motion;
      // e. Stop below 1 mm and 1 mrad.
      if (t.norm() < 1e-3 && angle < 1e-3) {
        stage_converged = true;
        break;
      }
    }
    out.converged = out.converged && stage_converged;
  }
  return out;
}

}  // namespace

AlignmentResult AlignMesh(const AlignmentInput& in, const AlignmentOptions& opt,
                          const CancelToken* cancel) {
  std::string err;
  if (!opt.IsValid(&err)) throw InputError("alignment options", "", err);
  const Eigen::Index n = in.vertices_in_world.rows();
  if (n == 0) throw InputError("alignment", "mesh", "the estimated mesh has no vertices");
  if (!in.vertices_in_world.allFinite())
    throw InputError("alignment", "mesh", "the estimated mesh holds NaN or Inf vertices");
  for (int i : in.part_vertices)
    if (i < 0 || i >= n) throw InputError("alignment", "part_vertices", "index out of range");
  for (Eigen::Index i = 0; i < in.faces.rows(); ++i)
    for (int k = 0; k < 3; ++k)
      if (in.faces(i, k) < 0 || in.faces(i, k) >= n)
        throw InputError("alignment", "faces", "vertex index out of range");
  if (in.camera && !in.camera->IsValid(&err)) throw InputError("alignment", "camera", err);
  for (const auto& p : in.target_in_world)
    if (!p.allFinite()) throw InputError("alignment", "target", "P_tgt holds NaN or Inf points");

  AlignmentResult r;
  r.aligned_vertices = in.vertices_in_world;
  std::ostringstream msg;
  const Eigen::Vector3d camera_in_world =
      in.camera ? in.world_from_camera.translation() : in.camera_in_world;

  // Which vertices form the source (m_part or m*).
  AlignmentMode mode = opt.mode;
  std::vector<int> source_idx;
  if (mode == AlignmentMode::kPart && in.part_vertices.empty()) {
    mode = AlignmentMode::kFull;
    msg << "no visible parts given; aligned the full mesh. ";
  }
  // Step 2's part weight of every vertex.
  std::vector<double> part_weight(static_cast<size_t>(n), 1.0);
  if (mode == AlignmentMode::kPart) {
    std::fill(part_weight.begin(), part_weight.end(), opt.unlisted_part_weight);
    for (int i : in.part_vertices) part_weight[static_cast<size_t>(i)] = 1.0;
  }
  for (Eigen::Index i = 0; i < n; ++i)
    if (part_weight[static_cast<size_t>(i)] > 0) source_idx.push_back(static_cast<int>(i));

  if (in.target_in_world.size() < opt.min_target_points) {
    r.mode = AlignmentMode::kNone;
    msg << "only " << in.target_in_world.size() << " target points (need " << opt.min_target_points
        << "); the estimate is used unaligned";
    r.message = msg.str();
    return r;
  }
  std::vector<Eigen::Vector3d> target(in.target_in_world.size());
  Eigen::Vector3d tgt_centroid = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < target.size(); ++i) {
    target[i] = in.target_in_world[i].cast<double>();
    tgt_centroid += target[i];
  }
  tgt_centroid /= static_cast<double>(target.size());

  // Step 1: initial guess T_init.
  Rigid3d init = Rigid3d::Identity();
  InitialGuess guess = opt.initial_guess;
  if (guess == InitialGuess::kRayDepth && !in.camera) {
    guess = InitialGuess::kCentroid;
    msg << "no camera given for the ray-depth guess; used the centroid guess. ";
  }
  if (guess == InitialGuess::kRayDepth) {
    const Rigid3d camera_from_world = in.world_from_camera.inverse();
    std::vector<Eigen::Vector3d> target_cam(target.size());
    for (size_t i = 0; i < target.size(); ++i) target_cam[i] = camera_from_world * target[i];
    const double cell = std::max(1.0, opt.ray_cell_px * in.camera->width / 640.0);
    MeshVertices current = in.vertices_in_world;
    bool any = false;
    for (int it = 0; it < opt.ray_iterations; ++it) {
      ThrowIfCancelled(cancel);
      int matched = 0;
      double mad = 0;
      const auto dz = DepthResidualMedian(current, camera_from_world, *in.camera, cell, target_cam,
                                          &matched, &mad);
      if (it == 0 || dz) r.ray_matched_pixels = matched;
      if (!dz) break;
      r.depth_residual_mad = mad;
      any = true;
      // Slide along the ray through the current centroid so that the
      // centroid's depth changes by dz (the centroid stays on that ray).
      const Eigen::Vector3d c = current.colwise().mean().transpose();
      const double depth = (camera_from_world * c).z();
      if (!(depth > 0.05)) break;
      Rigid3d step = Rigid3d::Identity();
      step.translation() = (c - camera_in_world) * (*dz / depth);
      init = step * init;
      r.ray_shift += *dz * (c - camera_in_world).norm() / depth;
      for (Eigen::Index i = 0; i < n; ++i) current.row(i) += step.translation().transpose();
      if (std::abs(*dz) < 0.005) break;
    }
    if (any) {
      msg << "ray-depth guess: slid " << r.ray_shift << " m along the viewing ray ("
          << r.ray_matched_pixels << " target points matched the estimate's front surface). ";
    } else {
      guess = InitialGuess::kCentroid;
      msg << "ray-depth guess: only " << r.ray_matched_pixels
          << " target points fall on the estimate's silhouette; used the centroid guess. ";
    }
  }

  // Step 2: front-facing source vertices with normals, after T_init.
  const MeshVertices normals = VertexNormals(in.vertices_in_world, in.faces);
  auto collect = [&](bool front_only) {
    std::vector<int> out;
    for (int i : source_idx) {
      const Eigen::Vector3d v = init * Eigen::Vector3d(in.vertices_in_world.row(i));
      if (front_only && Eigen::Vector3d(normals.row(i)).dot(camera_in_world - v) <= 0) continue;
      out.push_back(i);
    }
    return out;
  };
  std::vector<int> used = collect(opt.front_facing_only && in.faces.rows() > 0);
  if (used.size() < 10) used = collect(false);  // e.g. a part seen edge-on: use all its vertices
  if (guess == InitialGuess::kCentroid) {
    Eigen::Vector3d src_centroid = Eigen::Vector3d::Zero();
    double weight_sum = 0;
    for (int i : used) {
      src_centroid += part_weight[i] * Eigen::Vector3d(in.vertices_in_world.row(i));
      weight_sum += part_weight[i];
    }
    src_centroid /= weight_sum;
    init = Rigid3d::Identity();
    init.translation() = tgt_centroid - src_centroid;
  }
  r.initial_guess = guess;
  r.world_from_initial = init;
  r.source_points = used.size();

  // The mesh source in a frame centred on P_tgt's centroid, after T_init.
  // ICP runs there: the point-to-plane linearisation rotates about the
  // origin, and world coordinates several metres away turn small rotations
  // into large slides (measured: PCL's solver diverged by 2 m at 8 m).
  Rigid3d centred_from_world = Rigid3d::Identity();
  centred_from_world.translation() = -tgt_centroid;
  const Rigid3d centred_from_estimate = centred_from_world * init;
  auto mesh_c = std::make_shared<pcl::PointCloud<PN>>();
  mesh_c->reserve(used.size());
  for (int i : used)
    mesh_c->push_back(MakePN(centred_from_estimate * Eigen::Vector3d(in.vertices_in_world.row(i)),
                             centred_from_estimate.linear() * Eigen::Vector3d(normals.row(i))));
  auto tree = std::make_shared<pcl::KdTreeFLANN<PN>>();
  tree->setInputCloud(mesh_c);
  std::vector<Eigen::Vector3d> target_c(target.size());
  for (size_t i = 0; i < target.size(); ++i) target_c[i] = centred_from_world * target[i];
  // Inlier distance of the step-4 check: at least inlier_distance, widened to
  // 2.5 robust sigmas (1.4826 MAD) of the depth residuals when the
  // ray-depth guess measured them (far targets are noisy: 57 mm RMS at 3.7 m
  // for a D435i).
  r.inlier_distance = std::max(opt.inlier_distance, 2.5 * 1.4826 * r.depth_residual_mad);
  const Residual before = Explain(*tree, target_c, Rigid3d::Identity(), r.inlier_distance);
  r.initial_inlier_fraction = before.inlier_fraction;
  r.initial_inlier_rmse = before.inlier_rmse;

  Rigid3d world_from_estimate = init;
  if (mode == AlignmentMode::kNone) {
    r.mode = AlignmentMode::kNone;
    r.inlier_fraction = before.inlier_fraction;
    r.inlier_rmse = before.inlier_rmse;
    msg << "ICP skipped; initial guess only (" << ToString(guess) << ")";
  } else {
    // Step 3: coarse-to-fine point-to-plane ICP, P_tgt onto the mesh.
    r.ran = true;
    r.mode = mode;
    std::vector<double> source_weight;
    source_weight.reserve(used.size());
    for (int i : used) source_weight.push_back(part_weight[i]);
    // At most max_icp_points of P_tgt (every k-th): a close person gives
    // 10k+ points that add time, not accuracy.
    std::vector<Eigen::Vector3d> moving;
    const size_t stride = (target_c.size() + opt.max_icp_points - 1) / opt.max_icp_points;
    moving.reserve(target_c.size() / stride + 1);
    for (size_t i = 0; i < target_c.size(); i += stride) moving.push_back(target_c[i]);
    const IcpOutcome icp = PointToPlaneIcp(*mesh_c, *tree, source_weight, moving, opt, cancel);
    r.iterations = icp.iterations;
    r.converged = icp.converged;
    r.fitness = icp.fitness;
    const Rigid3d tgt_motion = icp.target_motion;
    r.icp_rotation = Eigen::AngleAxisd(tgt_motion.linear()).angle();
    const Rigid3d mesh_motion_c =
        tgt_motion.inverse();  // the same motion applied to the mesh instead
    const Residual after = Explain(*tree, target_c, mesh_motion_c, r.inlier_distance);
    // Step 4: keep the initial guess if ICP made things worse.
    if (after.inlier_fraction + 1e-9 < before.inlier_fraction) {
      r.kept_initial = true;
      r.inlier_fraction = before.inlier_fraction;
      r.inlier_rmse = before.inlier_rmse;
      msg << "ICP (" << ToString(mode) << ", " << ToString(opt.dof)
          << ") ended worse than it started (inlier fraction " << after.inlier_fraction << " < "
          << before.inlier_fraction << "); kept the initial guess";
    } else {
      world_from_estimate =
          centred_from_world.inverse() * mesh_motion_c * centred_from_world * init;
      r.inlier_fraction = after.inlier_fraction;
      r.inlier_rmse = after.inlier_rmse;
      msg << "ICP (" << ToString(mode) << ", " << ToString(opt.dof) << ", " << used.size()
          << " source vertices, " << target.size() << " target points): inliers "
          << before.inlier_fraction << " -> " << after.inlier_fraction << ", inlier RMSE "
          << after.inlier_rmse << " m";
    }
  }
  r.world_from_estimate = world_from_estimate;
  for (Eigen::Index i = 0; i < n; ++i)
    r.aligned_vertices.row(i) =
        (world_from_estimate * Eigen::Vector3d(in.vertices_in_world.row(i))).transpose();
  r.message = msg.str();
  return r;
}

}  // namespace oanbv
