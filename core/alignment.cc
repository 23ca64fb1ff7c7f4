#include "core/alignment.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <pcl/features/normal_3d.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/correspondence_rejection_trimmed.h>
#include <pcl/registration/icp.h>
#include <pcl/search/kdtree.h>

#include "core/error.h"
#include "core/pcl_quiet.h"

namespace oanbv {

const char* ToString(AlignmentMode m) {
  switch (m) {
    case AlignmentMode::kPart: return "part";
    case AlignmentMode::kFull: return "full";
    case AlignmentMode::kNone: return "none";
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

bool AlignmentOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (max_iterations < 1 || max_iterations > 10000) s << "max_iterations must be in 1..10000";
  else if (correspondence_schedule.empty()) s << "correspondence_schedule must not be empty";
  else if (std::any_of(correspondence_schedule.begin(), correspondence_schedule.end(),
                       [](double d) { return !(d > 0 && d < 10); }))
    s << "correspondence distances must be in (0, 10) m";
  else if (!(inlier_distance > 0 && inlier_distance < 1)) s << "inlier_distance must be in (0, 1) m";
  else if (!(trim_ratio > 0.1 && trim_ratio <= 1)) s << "trim_ratio must be in (0.1, 1]";
  else if (normal_neighbours < 3 || normal_neighbours > 200) s << "normal_neighbours must be in 3..200";
  else return true;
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
    throw InputError("MPVPE", "vertices", "meshes must have the same, non-zero vertex count (got " +
                                              std::to_string(a.rows()) + " and " +
                                              std::to_string(b.rows()) + ")");
  return (a - b).rowwise().norm().mean();
}

namespace {

using PN = pcl::PointNormal;

struct Residual {
  double inlier_fraction = 0;
  double inlier_rmse = 0;
};

// How well a source point set explains P_tgt: share of target points within
// `d` of their nearest source point, and the RMSE of those.
Residual Explain(const pcl::PointCloud<PN>& source, const pcl::PointCloud<PN>& target, double d) {
  Residual r;
  if (source.empty() || target.empty()) return r;
  pcl::KdTreeFLANN<PN> tree;
  auto src = std::make_shared<pcl::PointCloud<PN>>(source);
  tree.setInputCloud(src);
  std::vector<int> idx(1);
  std::vector<float> d2(1);
  size_t inliers = 0;
  double sum = 0;
  for (const PN& p : target) {
    if (tree.nearestKSearch(p, 1, idx, d2) == 1 && d2[0] <= d * d) {
      ++inliers;
      sum += d2[0];
    }
  }
  r.inlier_fraction = static_cast<double>(inliers) / target.size();
  r.inlier_rmse = inliers ? std::sqrt(sum / inliers) : 0.0;
  return r;
}

}  // namespace

AlignmentResult AlignMesh(const AlignmentInput& in, const AlignmentOptions& opt) {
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

  AlignmentResult r;
  r.aligned_vertices = in.vertices_in_world;
  std::ostringstream msg;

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
    msg << "only " << in.target_in_world.size() << " target points (need "
        << opt.min_target_points << "); the estimate is used unaligned";
    r.message = msg.str();
    return r;
  }

  // Step 1: front-facing source vertices with normals.
  const MeshVertices normals = VertexNormals(in.vertices_in_world, in.faces);
  auto source = std::make_shared<pcl::PointCloud<PN>>();
  Eigen::Vector3d src_centroid = Eigen::Vector3d::Zero();
  for (int i : source_idx) {
    const Eigen::Vector3d v = in.vertices_in_world.row(i);
    const Eigen::Vector3d nn = normals.row(i);
    if (opt.front_facing_only && in.faces.rows() > 0 && nn.dot(in.camera_in_world - v) <= 0) continue;
    PN p;
    p.x = float(v.x()), p.y = float(v.y()), p.z = float(v.z());
    p.normal_x = float(nn.x()), p.normal_y = float(nn.y()), p.normal_z = float(nn.z());
    source->push_back(p);
    src_centroid += v;
  }
  if (source->size() < 10) {  // e.g. a part seen edge-on: use all its vertices
    source->clear();
    src_centroid.setZero();
    for (int i : source_idx) {
      const Eigen::Vector3d v = in.vertices_in_world.row(i), nn = normals.row(i);
      PN p;
      p.x = float(v.x()), p.y = float(v.y()), p.z = float(v.z());
      p.normal_x = float(nn.x()), p.normal_y = float(nn.y()), p.normal_z = float(nn.z());
      source->push_back(p);
      src_centroid += v;
    }
  }
  src_centroid /= static_cast<double>(source->size());
  r.source_points = source->size();

  // Target with normals oriented towards the camera.
  auto target = std::make_shared<pcl::PointCloud<PN>>();
  Eigen::Vector3d tgt_centroid = Eigen::Vector3d::Zero();
  {
    auto xyz = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    xyz->reserve(in.target_in_world.size());
    for (const auto& p : in.target_in_world) {
      xyz->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
      tgt_centroid += p.cast<double>();
    }
    tgt_centroid /= static_cast<double>(xyz->size());
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    ne.setInputCloud(xyz);
    ne.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
    ne.setKSearch(std::min<int>(opt.normal_neighbours, static_cast<int>(xyz->size()) - 1));
    ne.setViewPoint(float(in.camera_in_world.x()), float(in.camera_in_world.y()),
                    float(in.camera_in_world.z()));
    pcl::PointCloud<pcl::Normal> nrm;
    ne.compute(nrm);
    for (size_t i = 0; i < xyz->size(); ++i) {
      if (!std::isfinite(nrm[i].normal_x)) continue;
      PN p;
      p.x = (*xyz)[i].x, p.y = (*xyz)[i].y, p.z = (*xyz)[i].z;
      p.normal_x = nrm[i].normal_x, p.normal_y = nrm[i].normal_y, p.normal_z = nrm[i].normal_z;
      target->push_back(p);
    }
  }

  // Step 2: initial guess.
  Rigid3d init = Rigid3d::Identity();
  if (opt.initial_guess) init.translation() = tgt_centroid - src_centroid;
  pcl::PointCloud<PN> source_init;
  pcl::transformPointCloudWithNormals(*source, source_init, init.matrix().cast<float>());
  const Residual before = Explain(source_init, *target, opt.inlier_distance);
  r.initial_inlier_fraction = before.inlier_fraction;
  r.initial_inlier_rmse = before.inlier_rmse;

  Rigid3d world_from_estimate = init;
  if (mode == AlignmentMode::kNone || target->size() < opt.min_target_points) {
    r.mode = AlignmentMode::kNone;
    r.inlier_fraction = before.inlier_fraction;
    r.inlier_rmse = before.inlier_rmse;
    msg << "ICP skipped; initial guess only";
  } else {
    // Step 3: coarse-to-fine point-to-plane ICP.
    r.ran = true;
    r.mode = mode;
    // ICP runs in a frame centred on P_tgt's centroid: the point-to-plane
    // linearisation rotates about the origin, and world coordinates several
    // metres away turn small rotations into large slides (measured: the
    // solver diverged by 2 m on a simulated outdoor capture at 8 m).
    // PCL reports "not enough correspondences" on its console; the outcome
    // is in the result instead.
    QuietPcl quiet;
    Rigid3d centred_from_world = Rigid3d::Identity();
    centred_from_world.translation() = -tgt_centroid;
    auto current = std::make_shared<pcl::PointCloud<PN>>();
    pcl::transformPointCloudWithNormals(source_init, *current, centred_from_world.matrix().cast<float>());
    auto target_c = std::make_shared<pcl::PointCloud<PN>>();
    pcl::transformPointCloudWithNormals(*target, *target_c, centred_from_world.matrix().cast<float>());
    Eigen::Matrix4f total = Eigen::Matrix4f::Identity();
    const int per_stage =
        std::max(1, opt.max_iterations / static_cast<int>(opt.correspondence_schedule.size()));
    bool converged = true;
    for (double dist : opt.correspondence_schedule) {
      pcl::IterativeClosestPointWithNormals<PN, PN> icp;
      icp.setUseSymmetricObjective(false);  // point-to-plane on target normals
      icp.setInputSource(current);
      icp.setInputTarget(target_c);
      icp.setMaxCorrespondenceDistance(dist);
      icp.setMaximumIterations(per_stage);
      icp.setTransformationEpsilon(1e-8);
      icp.setEuclideanFitnessEpsilon(1e-8);
      auto trim = std::make_shared<pcl::registration::CorrespondenceRejectorTrimmed>();
      trim->setOverlapRatio(static_cast<float>(opt.trim_ratio));
      icp.addCorrespondenceRejector(trim);
      pcl::PointCloud<PN> out;
      icp.align(out);
      converged = converged && icp.hasConverged();
      r.iterations += per_stage;
      if (!icp.hasConverged() && out.empty()) break;
      const Eigen::Matrix4f step = icp.getFinalTransformation();
      if (!step.allFinite()) break;
      total = step * total;
      *current = out;
      r.fitness = icp.getFitnessScore(dist);
    }
    r.converged = converged;
    Rigid3d icp_centred = Rigid3d::Identity();
    icp_centred.matrix() = total.cast<double>();
    // Re-orthonormalize (float accumulation).
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(icp_centred.linear(), Eigen::ComputeFullU | Eigen::ComputeFullV);
    icp_centred.linear() = svd.matrixU() * svd.matrixV().transpose();
    const Rigid3d icp_t = centred_from_world.inverse() * icp_centred * centred_from_world;
    pcl::PointCloud<PN> source_final;
    pcl::transformPointCloudWithNormals(*source, source_final,
                                        (icp_t * init).matrix().cast<float>());
    const Residual after = Explain(source_final, *target, opt.inlier_distance);
    // Step 4: keep the initial guess if ICP made things worse.
    if (after.inlier_fraction + 1e-9 < before.inlier_fraction) {
      r.kept_initial = true;
      r.inlier_fraction = before.inlier_fraction;
      r.inlier_rmse = before.inlier_rmse;
      msg << "ICP (" << ToString(mode) << ") ended worse than it started (inlier fraction "
          << after.inlier_fraction << " < " << before.inlier_fraction
          << "); kept the initial guess";
    } else {
      world_from_estimate = icp_t * init;
      r.inlier_fraction = after.inlier_fraction;
      r.inlier_rmse = after.inlier_rmse;
      msg << "ICP (" << ToString(mode) << ", " << source->size() << " source vertices, "
          << target->size() << " target points): inliers " << before.inlier_fraction << " -> "
          << after.inlier_fraction << ", inlier RMSE " << after.inlier_rmse << " m";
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
