#include "datasets/sim_sensor.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"
#include "datasets/sim_human.h"
#include "datasets/sim_oracle.h"
#include "datasets/sim_scene.h"

namespace oanbv {

// ------------------------------------------------------------------- robot --

bool Go2Options::IsValid(std::string* error) const {
  std::string e;
  if (!ToRobotModel().IsValid(&e)) {
    if (error) *error = e;
    return false;
  }
  if (!camera_in_base.allFinite() || !lidar_in_base.allFinite() || camera_in_base.norm() > 2 ||
      lidar_in_base.norm() > 2) {
    if (error) *error = "camera_in_base / lidar_in_base must be finite and within 2 m of the base";
    return false;
  }
  return true;
}

Rigid3d Go2Options::BaseFromCamera() const {
  Rigid3d base_from_camera = BodyFromOptical();
  base_from_camera.translation() = camera_in_base;
  return base_from_camera;
}

RobotParams Go2Options::ToRobotParams() const {
  RobotParams r;
  r.standing_height = standing_height;
  r.step_height = step_height;
  r.pitch_range = pitch_range;
  r.footprint_radius = footprint_radius;
  return r;
}

RobotModel Go2Options::ToRobotModel() const {
  RobotModel r;
  r.standing_height = standing_height;
  r.step_height = step_height;
  r.pitch_range = pitch_range;
  r.footprint_radius = footprint_radius;
  r.base_from_camera = BaseFromCamera();
  return r;
}

Rigid3d WorldFromBase(const RobotPose& pose, double terrain_z, const Go2Options& robot) {
  return BasePose(pose.x, pose.y, terrain_z + robot.standing_height, pose.yaw) *
         RotationY(pose.pitch);
}

// ----------------------------------------------------------------- options --

bool DepthCameraOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (width < 8 || height < 8 || width > 4096 || height > 4096)
    s << "image size must be in [8, 4096] px (got " << width << " x " << height << ")";
  else if (!(fx > 0 && fy > 0 && std::isfinite(fx) && std::isfinite(fy)))
    s << "fx, fy must be positive (got " << fx << ", " << fy << ")";
  else if (!(min_range > 0 && max_range > min_range && max_range <= 65.0))
    s << "need 0 < min_range < max_range <= 65 m (got " << min_range << ", " << max_range << ")";
  else if (!(subpixel >= 0 && baseline_m > 0 && depth_focal_px > 0 && depth_noise_scale >= 0))
    s << "subpixel, depth_noise_scale >= 0 and baseline_m, depth_focal_px > 0 required";
  else if (!(edge_jump_rel >= 0 && edge_jump_abs >= 0 && edge_hole_px >= 0 && edge_hole_px <= 20))
    s << "edge_jump_rel, edge_jump_abs >= 0 and edge_hole_px in [0, 20] required";
  else if (!(edge_hole_probability >= 0 && edge_hole_probability <= 1 && dropout_probability >= 0 &&
             dropout_probability <= 1))
    s << "edge_hole_probability and dropout_probability must be in [0, 1]";
  else if (!(rgb_noise_sigma >= 0 && rgb_noise_sigma <= 50))
    s << "rgb_noise_sigma must be in [0, 50] (got " << rgb_noise_sigma << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

PinholeCamera DepthCameraOptions::Camera() const {
  // fx, fy are given for 640 x 480 and scale with the width / height.
  PinholeCamera c;
  c.width = width;
  c.height = height;
  c.fx = fx * width / 640.0;
  c.fy = fy * height / 480.0;
  c.cx = width / 2.0;
  c.cy = height / 2.0;
  return c;
}

bool LidarOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (cells < 4 || cells > 2048)
    s << "cells must be in [4, 2048] (got " << cells << ")";
  else if (!(resolution > 0.005 && resolution < 2))
    s << "resolution must be in (0.005, 2) m";
  else if (rays_per_cell < 0 || rays_per_cell > 16)
    s << "rays_per_cell must be in [0, 16]";
  else if (!(up_fan_max_elevation >= 0 && up_fan_max_elevation <= 1.5 && up_fan_step > 0.001 &&
             azimuth_step > 0.001))
    s << "up_fan_max_elevation in [0, 1.5] rad, up_fan_step and azimuth_step > 0.001 rad";
  else if (!(range_sigma >= 0 && range_sigma < 1))
    s << "range_sigma must be in [0, 1) m";
  else if (!(max_range > 0 && max_height_above_lidar > 0))
    s << "max_range and max_height_above_lidar must be > 0";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

bool SensorOptions::IsValid(std::string* error) const {
  std::string e;
  if (!robot.IsValid(&e)) {
    if (error) *error = "robot: " + e;
    return false;
  }
  if (!camera.IsValid(&e)) {
    if (error) *error = "camera: " + e;
    return false;
  }
  if (!lidar.IsValid(&e)) {
    if (error) *error = "lidar: " + e;
    return false;
  }
  return true;
}

// ----------------------------------------------------------------- sensors --

cv::Mat SimulateDepth(const cv::Mat& depth_true_m, const DepthCameraOptions& o, uint32_t seed) {
  if (depth_true_m.type() != CV_32FC1)
    throw InputError("depth simulation", "depth", "CV_32FC1 expected");
  SimRandom rng(SubSeed(seed, 3001));
  const int W = depth_true_m.cols, H = depth_true_m.rows;
  // 1. Depth edges: a jump to a 4-neighbour above the threshold (no data counts as far).
  cv::Mat edge(H, W, CV_8UC1, cv::Scalar(0));
  auto z_at = [&](int r, int c) {
    const float z = depth_true_m.at<float>(r, c);
    return z > 0 ? static_cast<double>(z) : 1e3;
  };
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const double z = z_at(r, c);
      const int nb[4][2] = {{r, c + 1}, {r + 1, c}, {r, c - 1}, {r - 1, c}};
      for (const auto& n : nb) {
        if (n[0] < 0 || n[1] < 0 || n[0] >= H || n[1] >= W) continue;
        const double zn = z_at(n[0], n[1]);
        if (std::abs(zn - z) > o.edge_jump_rel * std::min(z, zn) + o.edge_jump_abs) {
          edge.at<uint8_t>(r, c) = 255;
          break;
        }
      }
    }
  const int reach = static_cast<int>(std::lround(o.edge_hole_px * W / 640.0));
  if (reach > 0) {
    const cv::Mat k = cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * reach + 1, 2 * reach + 1});
    cv::dilate(edge, edge, k);
  }
  // 2. Noise, range gate, holes; one draw sequence in raster order.
  cv::Mat out(H, W, CV_16UC1, cv::Scalar(0));
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const double z = depth_true_m.at<float>(r, c);
      const double n = rng.Normal();
      const double u = rng.Uniform();
      if (!(z >= o.min_range && z <= o.max_range)) continue;
      if (edge.at<uint8_t>(r, c) && u < o.edge_hole_probability) continue;
      if (u > 1.0 - o.dropout_probability) continue;
      const double zn = z + o.DepthSigma(z) * n;
      if (!(zn >= o.min_range && zn <= o.max_range)) continue;
      out.at<uint16_t>(r, c) =
          static_cast<uint16_t>(std::clamp(std::lround(zn * 1000.0), 1L, 65535L));
    }
  return out;
}

void AddRgbNoise(cv::Mat* rgb, double sigma, uint32_t seed) {
  if (sigma <= 0) return;
  SimRandom rng(SubSeed(seed, 3002));
  for (int r = 0; r < rgb->rows; ++r) {
    uint8_t* p = rgb->ptr<uint8_t>(r);
    for (int i = 0; i < rgb->cols * 3; ++i)
      p[i] = static_cast<uint8_t>(std::clamp(std::lround(p[i] + sigma * rng.Normal()), 0L, 255L));
  }
}

ElevationMap SimulateLidarElevation(const VisibilityOracle& oracle, const Rigid3d& world_from_base,
                                    const Go2Options& robot, const LidarOptions& o, uint32_t seed,
                                    LidarStats* stats, const SimScene* scene) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("lidar options", "", error);
  SimRandom rng(SubSeed(seed, 3003));
  ElevationMap map;
  map.resolution = o.resolution;
  map.width = map.height = o.cells;
  const Eigen::Vector3d base = world_from_base.translation();
  // Snap to a world-aligned grid so maps from different poses share cells;
  // cell (cells/2, cells/2) holds the base.
  const double half = (o.cells / 2) * o.resolution;
  map.origin = Eigen::Vector2d(std::round(base.x() / o.resolution) * o.resolution - half,
                               std::round(base.y() / o.resolution) * o.resolution - half);
  map.data.assign(static_cast<size_t>(o.cells) * o.cells, std::numeric_limits<double>::quiet_NaN());
  const Eigen::Vector3d lidar = world_from_base * robot.lidar_in_base;
  const double feet_z = base.z() - robot.standing_height;
  LidarStats st;
  auto cast = [&](const Eigen::Vector3d& dir) {
    ++st.rays;
    const Eigen::Vector3d unit = dir.normalized();
    const RayCaster::Hit h = oracle.FirstHit(lidar, unit, o.max_range);
    if (!h.hit) return;
    ++st.hits;
    // The range error moves the point along the ray; it is binned by its
    // noiseless position (the horizontal part of the error, a few cm, would
    // only shuffle points between neighbouring cells).
    const double z = h.point_in_world.z() + o.range_sigma * rng.Normal() * unit.z();
    if (z > lidar.z() + o.max_height_above_lidar) return;
    const auto cell = map.CellOf(h.point_in_world.head<2>());
    if (!cell) return;
    double& v = map.At(cell->x(), cell->y());
    if (!std::isfinite(v) || z > v) v = z;
  };
  // (a) towards every cell centre on the feet plane, jittered within the cell.
  for (int iy = 0; iy < o.cells; ++iy)
    for (int ix = 0; ix < o.cells; ++ix)
      for (int k = 0; k < o.rays_per_cell; ++k) {
        const Eigen::Vector2d c =
            map.CellCentre(ix, iy) +
            o.resolution * Eigen::Vector2d(rng.Uniform(-0.5, 0.5), rng.Uniform(-0.5, 0.5));
        const double aim_z = scene ? scene->GroundHeightAt(c.x(), c.y()) : feet_z;
        cast(Eigen::Vector3d(c.x(), c.y(), aim_z) - lidar);
      }
  // (b) the upward fan.
  for (double el = 0; el <= o.up_fan_max_elevation + 1e-9; el += o.up_fan_step)
    for (double az = -M_PI; az < M_PI; az += o.azimuth_step)
      cast(Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)));
  st.cells_valid = map.CountValid();
  if (stats) *stats = st;
  return map;
}

// --------------------------------------------------------------------- rig --

SensorRig::SensorRig(const SimScene& scene, const PlacedHuman& human,
                     const VisibilityOracle& oracle, const SensorOptions& options)
    : scene_(scene), oracle_(oracle), options_(options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("sensor options", "", error);
  render_scene_ = std::make_unique<render::RenderScene>();
  for (const auto& o : scene.objects) {
    render::MeshStyle style;
    style.color = o.color;
    style.instance_id = o.instance_id;
    render_scene_->AddMesh(o.mesh, style);
  }
  render::MeshStyle person;
  person.instance_id = kSimPersonInstanceId;
  render_scene_->AddMesh(human.mesh, person);
  renderer_ = std::make_unique<render::Renderer>();
}

SensorRig::~SensorRig() = default;

render::RenderResult SensorRig::Render(const PinholeCamera& camera,
                                       const Rigid3d& world_from_camera) const {
  render::RenderOptions ro;
  ro.background = options_.background;
  ro.ambient = 0.35;
  return renderer_->Render(*render_scene_, camera, world_from_camera.inverse(), ro);
}

SensorFrame SensorRig::Observe(uint32_t seed, const Rigid3d& world_from_base) const {
  SensorFrame f;
  f.camera = options_.camera.Camera();
  f.world_from_base = world_from_base;
  f.world_from_camera = f.world_from_base * options_.robot.BaseFromCamera();
  render::RenderResult r = Render(f.camera, f.world_from_camera);
  f.rgb = r.rgb;
  AddRgbNoise(&f.rgb, options_.camera.rgb_noise_sigma, seed);
  f.depth_true_m = r.depth_m;
  f.ids = r.ids;
  f.depth_mm = SimulateDepth(r.depth_m, options_.camera, seed);
  f.elevation = SimulateLidarElevation(oracle_, f.world_from_base, options_.robot, options_.lidar,
                                       seed, &f.lidar, &scene_);
  return f;
}

}  // namespace oanbv
