// Simulated robot and sensors: a Go2-like quadruped with a
// D435i-like RGB-D camera and a LiDAR-built elevation map.
//
// Robot: base frame REP-103 (x forward, y left, z up) at standing_height
// above the terrain under (x, y); the base pitches about its y axis to aim
// the camera (positive pitch = nose down, as in core/planning/candidates.h), so
//   world_from_base   = BasePose(x, y, terrain + standing_height, yaw) * T_y(pitch)
//   world_from_camera = world_from_base * base_from_camera
// and the capture's world_from_base includes the pitch (DESIGN.md).
// base_from_camera: optical frame at camera_in_base (default 0.28 m forward,
// 0.07 m up), looking along base +x.
//
// RGB-D camera (D435i-like), all from the renderer (render/renderer.h):
//   rgb    the shaded render (Lambert headlight + ambient) plus Gaussian
//          pixel noise (rgb_noise_sigma grey levels)
//   depth  the rendered metric depth z with Intel's RMS error model
//            sigma(z) = subpixel * z^2 / (depth_focal_px * baseline_m)
//          (RealSense "Depth RMS error" formula; defaults 0.08 px subpixel,
//          50 mm baseline, 383 px depth focal at 640x480 -> sigma = 4.2 mm
//          at 1 m, 16.7 mm at 2 m, 150 mm at 6 m), Gaussian per pixel,
//          quantised to mm; no data outside [min_range, max_range]
//          (0.3-6 m); holes at depth edges: pixels within edge_hole_px of a
//          jump larger than edge_jump_rel * z + edge_jump_abs are dropped
//          with probability edge_hole_probability (the stereo matcher fails
//          at occlusion boundaries); plus random dropout.
//   ids    the instance ids (ground truth only; never written as sensor data)
// The depth is registered to the rgb (same K), as the capture format says.
//
// LiDAR elevation map (Unitree L1-like, accumulated): a 128 x 128 grid at
// 0.06 m centred on the base (cell 64, 64 holds the base). Rays start at the
// LiDAR (lidar_in_base, pitched with the body) and go
//   (a) towards every cell's ground point (a seeded sub-cell jitter about
//       the centre, at the terrain height when the scene is given, else on
//       the plane of the robot's feet; rays_per_cell each), modelling the
//       dense non-repetitive pattern accumulated over a short dwell: the
//       pattern only chooses directions, what a ray returns is its first
//       hit, so a cell hidden behind an object stays empty, and
//   (b) in an upward fan (elevation 0 .. up_fan_max_elevation, step
//       up_fan_step; azimuth step azimuth_step) that sees wall faces.
// Each ray's first hit (scene and person, by exact ray casting) adds a
// point with Gaussian range noise along the ray (binned by its noiseless
// position); a cell's height is the highest point
// that fell into it, ignoring points more than max_height_above_lidar above
// the LiDAR (overhangs the robot passes under, e.g. tree crowns). Cells no
// ray hit are NaN (no data): the map is never filled from ground truth.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/rigid.h"
#include "core/planning/elevation_map.h"
#include "core/planning/robot.h"
#include "datasets/capture.h"
#include "render/renderer.h"

namespace oanbv {

struct SimScene;
struct PlacedHuman;
class VisibilityOracle;

struct Go2Options {
  double standing_height = 0.30;                    // m, base above terrain
  double step_height = 0.15;                        // m, h_step
  std::array<double, 2> pitch_range{-0.75, 0.75};   // rad
  double footprint_radius = 0.35;                   // m
  Eigen::Vector3d camera_in_base{0.28, 0.0, 0.07};  // m, optical centre in the base frame
  Eigen::Vector3d lidar_in_base{0.20, 0.0, 0.10};   // m, LiDAR origin in the base frame
  bool IsValid(std::string* error) const;

  Rigid3d BaseFromCamera() const;  // optical frame looking along base +x
  RobotParams ToRobotParams() const;
  RobotModel ToRobotModel() const;
};

// A robot pose on the terrain: position (m), heading and body pitch (rad).
struct RobotPose {
  double x = 0, y = 0, yaw = 0, pitch = 0;
};
// BasePose(x, y, terrain_z + standing_height, yaw) * RotationY(pitch).
Rigid3d WorldFromBase(const RobotPose& pose, double terrain_z, const Go2Options& robot);

struct DepthCameraOptions {
  int width = 640, height = 480;            // px
  double fx = 615.0, fy = 615.0;            // px at 640 x 480 (scaled with the size)
  double min_range = 0.3, max_range = 6.0;  // m
  // Intel RMS model: sigma(z) = subpixel * z^2 / (depth_focal_px * baseline_m).
  double subpixel = 0.08;          // px, RMS disparity error
  double baseline_m = 0.050;       // m, D435i stereo baseline
  double depth_focal_px = 383.0;   // px, the depth imager's focal at 640 x 480
  double depth_noise_scale = 1.0;  // multiplies sigma (0 = noiseless)
  double edge_jump_rel = 0.05;     // a depth edge: |dz| > edge_jump_rel * z + edge_jump_abs
  double edge_jump_abs = 0.03;     // m
  double edge_hole_px = 2.0;       // px at 640 wide (scaled), holes reach this far from an edge
  double edge_hole_probability = 0.7;
  double dropout_probability = 0.002;  // random missing pixels
  double rgb_noise_sigma = 2.0;        // grey levels
  bool IsValid(std::string* error) const;

  PinholeCamera Camera() const;  // principal point at the image centre (w/2, h/2)
  double DepthSigma(double z) const {
    return depth_noise_scale * subpixel * z * z / (depth_focal_px * baseline_m);
  }
};

struct LidarOptions {
  int cells = 128;                      // grid is cells x cells
  double resolution = 0.06;             // m
  int rays_per_cell = 1;                // jittered rays aimed at each cell (a)
  double up_fan_max_elevation = 1.05;   // rad (60 deg)
  double up_fan_step = 0.035;           // rad (2 deg)
  double azimuth_step = 0.0175;         // rad (1 deg)
  double range_sigma = 0.02;            // m, L1-like range noise
  double max_range = 30.0;              // m
  double max_height_above_lidar = 1.5;  // m, higher points are ignored
  bool IsValid(std::string* error) const;
};

struct LidarStats {
  size_t rays = 0, hits = 0, cells_valid = 0;
};

struct SensorOptions {
  Go2Options robot;
  DepthCameraOptions camera;
  LidarOptions lidar;
  render::Color background{175, 200, 230};  // sky / nothing drawn (RGB)
  bool IsValid(std::string* error) const;
};

// One observation from a robot pose.
struct SensorFrame {
  Rigid3d world_from_base = Rigid3d::Identity();
  Rigid3d world_from_camera = Rigid3d::Identity();
  PinholeCamera camera;
  cv::Mat rgb;           // CV_8UC3 BGR
  cv::Mat depth_mm;      // CV_16UC1, noisy, holes = 0
  cv::Mat depth_true_m;  // CV_32FC1 rendered depth (ground truth), 0 = nothing
  cv::Mat ids;           // CV_16UC1 instance ids (ground truth)
  ElevationMap elevation;
  LidarStats lidar;
};

// Owns the GPU copy of a scene and its person; renders sensor frames.
class SensorRig {
 public:
  SensorRig(const SimScene& scene, const PlacedHuman& human, const VisibilityOracle& oracle,
            const SensorOptions& options);
  ~SensorRig();
  SensorRig(const SensorRig&) = delete;
  SensorRig& operator=(const SensorRig&) = delete;

  // Renders RGB-D and scans the elevation map from the robot base at
  // `world_from_base` (where the caller stands the robot: the simulator's
  // StandingHeight, or the base a free camera's mount implies). Noise from
  // `seed`.
  SensorFrame Observe(uint32_t seed, const Rigid3d& world_from_base) const;
  // Only the noiseless render (rgb, depth, ids) from any camera pose.
  render::RenderResult Render(const PinholeCamera& camera, const Rigid3d& world_from_camera) const;

  const SensorOptions& options() const { return options_; }

 private:
  const SimScene& scene_;
  const VisibilityOracle& oracle_;
  SensorOptions options_;
  std::unique_ptr<render::RenderScene> render_scene_;
  std::unique_ptr<render::Renderer> renderer_;
};

// The sensor models on their own (used by SensorRig, exposed for tests).
cv::Mat SimulateDepth(const cv::Mat& depth_true_m, const DepthCameraOptions& options,
                      uint32_t seed);
void AddRgbNoise(cv::Mat* rgb, double sigma, uint32_t seed);
ElevationMap SimulateLidarElevation(const VisibilityOracle& oracle, const Rigid3d& world_from_base,
                                    const Go2Options& robot, const LidarOptions& options,
                                    uint32_t seed, LidarStats* stats = nullptr,
                                    const SimScene* scene = nullptr);

}  // namespace oanbv
