#include "core/baselines/baselines.h"

#include <octomap/OcTree.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>
#include <thread>

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

template <typename T>
bool Fail(std::string* error, const T& message) {
  if (error) *error = message;
  return false;
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Argmax of `utility` over reachable candidates (and `eligible` when given),
// ties to the lowest index; -1 when none.
int ArgmaxReachable(const std::vector<Candidate>& candidates, const std::vector<double>& utility,
                    const std::vector<bool>* eligible = nullptr) {
  int best = -1;
  for (size_t i = 0; i < candidates.size(); ++i) {
    if (!candidates[i].reachable || (eligible && !(*eligible)[i])) continue;
    if (best < 0 || utility[i] > utility[best]) best = static_cast<int>(i);
  }
  return best;
}

// Ray-box slab test: [t_enter, t_exit] along origin + t * dir (dir unit).
bool RayBox(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const TargetBox& box, double* t0,
            double* t1) {
  double lo = 0, hi = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-12) {
      if (o[k] < box.min[k] || o[k] > box.max[k]) return false;
      continue;
    }
    double a = (box.min[k] - o[k]) / d[k], b = (box.max[k] - o[k]) / d[k];
    if (a > b) std::swap(a, b);
    lo = std::max(lo, a);
    hi = std::min(hi, b);
    if (lo > hi) return false;
  }
  *t0 = lo;
  *t1 = hi;
  return true;
}

struct KeyLess {
  bool operator()(const octomap::OcTreeKey& a, const octomap::OcTreeKey& b) const {
    return a[0] != b[0] ? a[0] < b[0] : a[1] != b[1] ? a[1] < b[1] : a[2] < b[2];
  }
};

// Expected information of one candidate: unique unknown voxels inside the
// box met before the first occupied voxel, 1 bit each (H(0.5) = 1).
double CandidateInformation(const octomap::OcTree& tree, const TargetBox& box,
                            const Candidate& candidate, const PinholeCamera& camera,
                            const VolumetricOptions& options) {
  const Eigen::Vector3d eye = candidate.world_from_camera.translation();
  const Eigen::Matrix3d R = candidate.world_from_camera.linear();
  std::vector<octomap::OcTreeKey> unknown;
  octomap::KeyRay ray;
  for (int v = options.pixel_stride / 2; v < camera.height; v += options.pixel_stride) {
    for (int u = options.pixel_stride / 2; u < camera.width; u += options.pixel_stride) {
      const Eigen::Vector3d d =
          (R * Eigen::Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0))
              .normalized();
      double t_in = 0, t_out = 0;
      if (!RayBox(eye, d, box, &t_in, &t_out)) continue;
      t_out = std::min(t_out, options.max_range);
      if (t_in > t_out) continue;
      // Walk the ray from the candidate to where it leaves the box: an
      // occupied voxel anywhere before stops it (occlusion).
      const Eigen::Vector3d end = eye + d * t_out;
      if (!tree.computeRayKeys(octomap::point3d(eye.x(), eye.y(), eye.z()),
                               octomap::point3d(end.x(), end.y(), end.z()), ray))
        continue;
      for (const auto& key : ray) {
        const octomap::OcTreeNode* node = tree.search(key);
        if (node && tree.isNodeOccupied(node)) break;
        if (node) continue;
        const octomap::point3d c = tree.keyToCoord(key);
        if (box.Contains(Eigen::Vector3d(c.x(), c.y(), c.z()))) unknown.push_back(key);
      }
    }
  }
  std::sort(unknown.begin(), unknown.end(), KeyLess());
  const auto last = std::unique(unknown.begin(), unknown.end());
  return static_cast<double>(last - unknown.begin());
}

}  // namespace

const char* ToString(NbvMethod m) {
  switch (m) {
    case NbvMethod::kOaNbv:
      return "oanbv";
    case NbvMethod::kVolumetric:
      return "volumetric";
    case NbvMethod::kPredNbv:
      return "prednbv";
    case NbvMethod::kRandom:
      return "random";
  }
  return "?";
}

bool FromString(const std::string& name, NbvMethod* m) {
  for (NbvMethod k :
       {NbvMethod::kOaNbv, NbvMethod::kVolumetric, NbvMethod::kPredNbv, NbvMethod::kRandom})
    if (name == ToString(k)) {
      *m = k;
      return true;
    }
  return false;
}

const char* DisplayName(NbvMethod m) {
  switch (m) {
    case NbvMethod::kOaNbv:
      return "OA-NBV";
    case NbvMethod::kVolumetric:
      return "Volumetric-NBV";
    case NbvMethod::kPredNbv:
      return "Pred-NBV";
    case NbvMethod::kRandom:
      return "Random";
  }
  return "?";
}

const char* ToString(PredictionSource s) {
  return s == PredictionSource::kAlignedMesh ? "mesh" : "symmetric";
}

bool FromString(const std::string& name, PredictionSource* s) {
  if (name == "mesh")
    *s = PredictionSource::kAlignedMesh;
  else if (name == "symmetric")
    *s = PredictionSource::kSymmetric;
  else
    return false;
  return true;
}

bool VolumetricOptions::IsValid(std::string* error) const {
  if (!(resolution >= 0.01 && resolution <= 1.0))
    return Fail(error, "volumetric.resolution must be in [0.01, 1] m");
  if (!(target_margin >= 0 && target_margin <= 5))
    return Fail(error, "volumetric.target_margin must be in [0, 5] m");
  if (!(max_range > 0 && max_range <= 100))
    return Fail(error, "volumetric.max_range must be in (0, 100] m");
  if (pixel_stride < 1 || pixel_stride > 64)
    return Fail(error, "volumetric.pixel_stride must be in [1, 64] px");
  if (max_insert_points < 1) return Fail(error, "volumetric.max_insert_points must be >= 1");
  if (num_threads < 1 || num_threads > 64)
    return Fail(error, "volumetric.num_threads must be in [1, 64]");
  return true;
}

bool PredNbvOptions::IsValid(std::string* error) const {
  if (!(observed_radius > 0 && observed_radius <= 1))
    return Fail(error, "prednbv.observed_radius must be in (0, 1] m");
  if (!(hpr_radius_factor > 1 && std::isfinite(hpr_radius_factor)))
    return Fail(error, "prednbv.hpr_radius_factor must be finite and > 1");
  if (!(lambda >= 0 && std::isfinite(lambda)))
    return Fail(error, "prednbv.lambda must be finite and >= 0");
  if (max_predicted_points < 4) return Fail(error, "prednbv.max_predicted_points must be >= 4");
  return true;
}

bool ScorerOptions::IsValid(std::string* error) const {
  return oanbv.IsValid(error) && volumetric.IsValid(error) && prednbv.IsValid(error);
}

TargetBox TargetRegion(const TargetState& state, double margin) {
  TargetBox box;
  if (state.mesh_vertices_in_world.empty()) return box;
  box.min = box.max = state.mesh_vertices_in_world[0].cast<double>();
  for (const auto& v : state.mesh_vertices_in_world) {
    box.min = box.min.cwiseMin(v.cast<double>());
    box.max = box.max.cwiseMax(v.cast<double>());
  }
  box.min.array() -= margin;
  box.max.array() += margin;
  return box;
}

std::vector<double> VolumetricGains(const std::vector<Eigen::Vector3f>& points_in_world,
                                    const Eigen::Vector3d& origin, const TargetBox& region,
                                    const std::vector<Candidate>& candidates,
                                    const PinholeCamera& camera, const VolumetricOptions& options) {
  // 1. The occupancy map of the observation (Aleotti et al. build it from
  //    the sensor's scans): every point a ray from the sensor origin.
  octomap::OcTree tree(options.resolution);
  octomap::Pointcloud scan;
  const size_t n = points_in_world.size();
  const size_t stride =
      std::max<size_t>(1, (n + options.max_insert_points - 1) / options.max_insert_points);
  for (size_t i = 0; i < n; i += stride) {
    const auto& p = points_in_world[i];
    scan.push_back(p.x(), p.y(), p.z());
  }
  tree.insertPointCloud(scan, octomap::point3d(origin.x(), origin.y(), origin.z()),
                        options.max_range,
                        /*lazy_eval=*/false, /*discretize=*/true);
  // 2. Expected information per candidate, candidates split over threads
  //    (the tree is only read from here on).
  std::vector<double> gain(candidates.size(), 0.0);
  const int threads = std::min<int>(options.num_threads, std::max<size_t>(1, candidates.size()));
  auto work = [&](int t) {
    for (size_t i = t; i < candidates.size(); i += threads)
      gain[i] = CandidateInformation(tree, region, candidates[i], camera, options);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work, t);
  work(0);
  for (auto& th : pool) th.join();
  return gain;
}

std::vector<Eigen::Vector3d> PredictedCloud(const TargetState& state,
                                            const ObservationOrigin& origin,
                                            const PredNbvOptions& options) {
  std::vector<Eigen::Vector3d> out;
  if (options.prediction == PredictionSource::kAlignedMesh) {
    for (const auto& v : state.mesh_vertices_in_world) out.push_back(v.cast<double>());
  } else {
    // Front/back mirror of P_tgt about the vertical plane through the mesh
    // centroid whose normal is the horizontal viewing direction.
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& v : state.mesh_vertices_in_world) c += v.cast<double>();
    if (!state.mesh_vertices_in_world.empty()) c /= double(state.mesh_vertices_in_world.size());
    Eigen::Vector3d nrm = c - origin.camera_in_world;
    nrm.z() = 0;
    if (nrm.norm() < 1e-9) nrm = Eigen::Vector3d::UnitX();
    nrm.normalize();
    for (const auto& p : state.target_points_in_world) {
      const Eigen::Vector3d x = p.cast<double>();
      out.push_back(x);
      out.push_back(x - 2.0 * (x - c).dot(nrm) * nrm);
    }
  }
  if (out.size() > options.max_predicted_points) {
    const size_t stride =
        (out.size() + options.max_predicted_points - 1) / options.max_predicted_points;
    std::vector<Eigen::Vector3d> sub;
    for (size_t i = 0; i < out.size(); i += stride) sub.push_back(out[i]);
    out.swap(sub);
  }
  return out;
}

MethodScores ScoreWithMethod(const TargetState& state, const ObservationOrigin& origin,
                             const std::vector<Candidate>& candidates, const PinholeCamera& camera,
                             const ScorerOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("scorer options", "", error);
  if (!camera.IsValid(&error)) throw InputError("camera", "", error);
  if (state.mesh_vertices_in_world.empty()) throw InputError("target state", "mesh", "is empty");
  const auto t0 = std::chrono::steady_clock::now();
  MethodScores out;
  out.method = options.method;
  const size_t n = candidates.size();
  out.gain.assign(n, 0.0);
  std::ostringstream msg;
  switch (options.method) {
    case NbvMethod::kOaNbv: {
      out.oanbv = ScoreCandidates(state, candidates, camera, options.oanbv);
      for (size_t i = 0; i < n; ++i) out.gain[i] = out.oanbv.scores[i].S_total;
      out.utility = out.gain;
      out.best = out.oanbv.best;
      msg << out.oanbv.message;
      break;
    }
    case NbvMethod::kVolumetric: {
      std::vector<Eigen::Vector3f> points = state.background_points_in_world;
      points.insert(points.end(), state.target_points_in_world.begin(),
                    state.target_points_in_world.end());
      const TargetBox box = TargetRegion(state, options.volumetric.target_margin);
      out.gain = VolumetricGains(points, origin.camera_in_world, box, candidates, camera,
                                 options.volumetric);
      out.utility = out.gain;
      out.best = ArgmaxReachable(candidates, out.utility);
      msg << "volumetric: " << points.size() << " scene points, voxel "
          << options.volumetric.resolution << " m";
      break;
    }
    case NbvMethod::kPredNbv: {
      const std::vector<Eigen::Vector3d> predicted = PredictedCloud(state, origin, options.prednbv);
      // Unobserved = no P_tgt point within observed_radius.
      std::vector<bool> unobserved(predicted.size(), true);
      if (!state.target_points_in_world.empty()) {
        pcl::PointCloud<pcl::PointXYZ>::Ptr tgt(new pcl::PointCloud<pcl::PointXYZ>);
        for (const auto& p : state.target_points_in_world) tgt->push_back({p.x(), p.y(), p.z()});
        pcl::KdTreeFLANN<pcl::PointXYZ> kd;
        kd.setInputCloud(tgt);
        std::vector<int> idx(1);
        std::vector<float> d2(1);
        const float r2 =
            static_cast<float>(options.prednbv.observed_radius * options.prednbv.observed_radius);
        for (size_t i = 0; i < predicted.size(); ++i) {
          const pcl::PointXYZ q(float(predicted[i].x()), float(predicted[i].y()),
                                float(predicted[i].z()));
          if (kd.nearestKSearch(q, 1, idx, d2) > 0 && d2[0] <= r2) unobserved[i] = false;
        }
      }
      // Information gain: predicted-but-unobserved points visible (HPR) and
      // inside the candidate's image.
      std::vector<bool> eligible(n, false);
      for (size_t i = 0; i < n; ++i) {
        const Eigen::Vector3d eye = candidates[i].world_from_camera.translation();
        const Rigid3d cam_from_world = candidates[i].world_from_camera.inverse();
        const std::vector<int> vis =
            HiddenPointRemoval(predicted, eye, options.prednbv.hpr_radius_factor);
        int count = 0;
        for (int k : vis) {
          if (!unobserved[k]) continue;
          const auto uv = camera.Project(cam_from_world * predicted[k]);
          if (uv && camera.InImage(*uv)) ++count;
        }
        out.gain[i] = count;
        eligible[i] = count > 0;
      }
      // Pred-NBV's selection: information gain against control effort.
      double g_max = 0, d_max = 0;
      for (size_t i = 0; i < n; ++i) {
        if (!candidates[i].reachable) continue;
        g_max = std::max(g_max, out.gain[i]);
        d_max = std::max(
            d_max, (candidates[i].world_from_camera.translation() - origin.camera_in_world).norm());
      }
      out.utility.assign(n, 0.0);
      for (size_t i = 0; i < n; ++i) {
        const double d =
            (candidates[i].world_from_camera.translation() - origin.camera_in_world).norm();
        out.utility[i] = (g_max > 0 ? out.gain[i] / g_max : 0.0) -
                         options.prednbv.lambda * (d_max > 0 ? d / d_max : 0.0);
      }
      out.best = ArgmaxReachable(candidates, out.utility, g_max > 0 ? &eligible : nullptr);
      msg << "prednbv: " << predicted.size() << " predicted points ("
          << ToString(options.prednbv.prediction) << "), "
          << std::count(unobserved.begin(), unobserved.end(), true) << " unobserved";
      break;
    }
    case NbvMethod::kRandom: {
      // Our own mapping of mt19937 output (the std:: distributions differ
      // between standard libraries).
      std::mt19937 rng(options.random.seed);
      for (size_t i = 0; i < n; ++i) out.gain[i] = rng() / 4294967296.0;
      out.utility = out.gain;
      out.best = ArgmaxReachable(candidates, out.utility);
      msg << "random: seed " << options.random.seed;
      break;
    }
  }
  if (out.best < 0) msg << "; no reachable candidate to select";
  out.message = msg.str();
  out.seconds = Seconds(t0);
  return out;
}

}  // namespace oanbv
