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
#include <pcl/registration/correspondence_rejection_trimmed.h>
#include <pcl/registration/icp.h>
#include <pcl/registration/transformation_estimation.h>

#include "core/geometry/error.h"
#include "core/geometry/pcl_quiet.h"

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

// Step 3's solver for IcpDof::kTranslation, in PCL's estimation interface:
// the translation t minimising sum_i (n_i . (p_i + t - q_i))^2 over the
// correspondences (p_i in PCL's source = P_tgt, q_i and its normal n_i in
// PCL's target = the mesh). Normal equations (sum n n^T) t = -sum n (n.(p-q));
// directions the normals do not constrain (a flat patch constrains only its
// normal) get no motion: eigenvalues below 1e-6 of the largest are dropped.
class PointToPlaneTranslation : public pcl::registration::TransformationEstimation<PN, PN, float> {
 public:
  using Base = pcl::registration::TransformationEstimation<PN, PN, float>;
  using Matrix4 = Base::Matrix4;

  void estimateRigidTransformation(const pcl::PointCloud<PN>& src, const pcl::PointCloud<PN>& tgt,
                                   Matrix4& m) const override {
    const size_t n = std::min(src.size(), tgt.size());
    Solve(
        n, [&](size_t i) { return std::pair<const PN&, const PN&>(src[i], tgt[i]); }, m);
  }
  void estimateRigidTransformation(const pcl::PointCloud<PN>& src, const pcl::Indices& is,
                                   const pcl::PointCloud<PN>& tgt, Matrix4& m) const override {
    const size_t n = std::min(is.size(), tgt.size());
    Solve(
        n, [&](size_t i) { return std::pair<const PN&, const PN&>(src[is[i]], tgt[i]); }, m);
  }
  void estimateRigidTransformation(const pcl::PointCloud<PN>& src, const pcl::Indices& is,
                                   const pcl::PointCloud<PN>& tgt, const pcl::Indices& it,
                                   Matrix4& m) const override {
    const size_t n = std::min(is.size(), it.size());
    Solve(
        n, [&](size_t i) { return std::pair<const PN&, const PN&>(src[is[i]], tgt[it[i]]); }, m);
  }
  void estimateRigidTransformation(const pcl::PointCloud<PN>& src, const pcl::PointCloud<PN>& tgt,
                                   const pcl::Correspondences& c, Matrix4& m) const override {
    Solve(
        c.size(),
        [&](size_t i) {
          return std::pair<const PN&, const PN&>(src[c[i].index_query], tgt[c[i].index_match]);
        },
        m);
  }

 private:
  template <class Pair>
  static void Solve(size_t n, const Pair& pair, Matrix4& m) {
    Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < n; ++i) {
      const auto [p, q] = pair(i);
      const Eigen::Vector3d nq(q.normal_x, q.normal_y, q.normal_z);
      if (!nq.allFinite()) continue;
      const Eigen::Vector3d d(p.x - q.x, p.y - q.y, p.z - q.z);
      a += nq * nq.transpose();
      b += nq * nq.dot(d);
    }
    m.setIdentity();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(a);
    const double top = es.eigenvalues().maxCoeff();
    if (!(top > 0)) return;
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) {
      const double l = es.eigenvalues()(k);
      if (l > 1e-6 * top) t -= es.eigenvectors().col(k) * (es.eigenvectors().col(k).dot(b) / l);
    }
    m.block<3, 1>(0, 3) = t.cast<float>();
  }
};

// PCL keeps the iteration count protected.
class CountingIcp : public pcl::IterativeClosestPointWithNormals<PN, PN> {
 public:
  int Iterations() const { return nr_iterations_; }
};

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
  if (mode == AlignmentMode::kPart) {
    source_idx = in.part_vertices;
  } else {
    source_idx.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) source_idx[i] = static_cast<int>(i);
  }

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
    for (int i : used) src_centroid += Eigen::Vector3d(in.vertices_in_world.row(i));
    src_centroid /= static_cast<double>(used.size());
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
    // PCL reports "not enough correspondences" on its console; the outcome
    // is in the result instead.
    QuietPcl quiet;
    // At most max_icp_points of P_tgt (every k-th): a close person gives
    // 10k+ points that add time, not accuracy.
    auto current = std::make_shared<pcl::PointCloud<PN>>();
    const size_t stride = (target_c.size() + opt.max_icp_points - 1) / opt.max_icp_points;
    current->reserve(target_c.size() / stride + 1);
    for (size_t i = 0; i < target_c.size(); i += stride)
      current->push_back(MakePN(target_c[i], Eigen::Vector3d::Zero()));
    Eigen::Matrix4f total = Eigen::Matrix4f::Identity();  // moves P_tgt onto the mesh
    const int per_stage =
        std::max(1, opt.max_iterations / static_cast<int>(opt.correspondence_schedule.size()));
    bool converged = true;
    for (double dist : opt.correspondence_schedule) {
      ThrowIfCancelled(cancel);
      CountingIcp icp;
      icp.setUseSymmetricObjective(false);  // point-to-plane on the mesh normals
      if (opt.dof == IcpDof::kTranslation)
        icp.setTransformationEstimation(std::make_shared<PointToPlaneTranslation>());
      icp.setInputSource(current);
      icp.setInputTarget(mesh_c);
      icp.setMaxCorrespondenceDistance(dist);
      icp.setMaximumIterations(per_stage);
      icp.setTransformationEpsilon(1e-6);  // squared step: stop below a 1 mm move
      icp.setEuclideanFitnessEpsilon(1e-8);
      auto trim = std::make_shared<pcl::registration::CorrespondenceRejectorTrimmed>();
      trim->setOverlapRatio(static_cast<float>(opt.trim_ratio));
      icp.addCorrespondenceRejector(trim);
      pcl::PointCloud<PN> out;
      icp.align(out);
      converged = converged && icp.hasConverged();
      r.iterations += icp.Iterations();
      if (!icp.hasConverged() && out.empty()) break;
      const Eigen::Matrix4f step = icp.getFinalTransformation();
      if (!step.allFinite()) break;
      total = step * total;
      *current = out;
      r.fitness = icp.getFitnessScore(dist);
    }
    r.converged = converged;
    Rigid3d tgt_motion = Rigid3d::Identity();
    tgt_motion.matrix() = total.cast<double>();
    // Re-orthonormalize (float accumulation).
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(tgt_motion.linear(),
                                          Eigen::ComputeFullU | Eigen::ComputeFullV);
    tgt_motion.linear() = svd.matrixU() * svd.matrixV().transpose();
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
