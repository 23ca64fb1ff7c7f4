#include "datasets/simulator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"
#include "core/geometry/point_cloud.h"
#include "core/planning/traversability.h"

namespace oanbv {
namespace fs = std::filesystem;
using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

// ----------------------------------------------------------------- options --

bool EstimatorNoiseOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  auto nonneg = [](double v, double hi) { return v >= 0 && v <= hi; };
  if (!nonneg(global_orient_sigma, 3.2) || !nonneg(global_orient_depth_sigma, 3.2) ||
      !nonneg(body_pose_sigma, 3.2) || !nonneg(occluded_pose_sigma, 3.2))
    s << "global_orient_sigma, global_orient_depth_sigma, body_pose_sigma and "
         "occluded_pose_sigma must be in [0, pi] rad";
  else if (!nonneg(size_sigma_rel, 0.5))
    s << "size_sigma_rel must be in [0, 0.5]";
  else if (!nonneg(betas_sigma, 5))
    s << "betas_sigma must be in [0, 5]";
  else if (!nonneg(depth_error_rel, 1) || !(std::abs(depth_bias_rel) < 0.9))
    s << "depth_error_rel must be in [0, 1] and |depth_bias_rel| < 0.9";
  else if (!nonneg(lateral_sigma, 2))
    s << "lateral_sigma must be in [0, 2] m";
  else if (!nonneg(bbox_jitter, 0.5) || !nonneg(score_sigma, 1))
    s << "bbox_jitter must be in [0, 0.5] and score_sigma in [0, 1]";
  else if (!(parts_precision > 0 && parts_precision <= 1) ||
           !(parts_recall > 0 && parts_recall <= 1))
    s << "parts_precision and parts_recall must be in (0, 1]";
  else if (part_min_visible_vertices < 1)
    s << "part_min_visible_vertices must be >= 1";
  else if (!nonneg(mask_boundary_px, 50) ||
           !(mask_noise_scale_px >= 1 && mask_noise_scale_px <= 500))
    s << "mask_boundary_px must be in [0, 50] and mask_noise_scale_px in [1, 500]";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

bool InitialViewOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!(min_visible >= 0 && max_visible <= 1 && min_visible <= max_visible))
    s << "need 0 <= min_visible <= max_visible <= 1 (got " << min_visible << ", " << max_visible
      << ")";
  else if (!(max_visible_surface >= 0 && max_visible_surface <= 1))
    s << "need 0 <= max_visible_surface <= 1 (got " << max_visible_surface << ")";
  else if (!(min_distance >= 0 && max_distance > min_distance && max_distance < 50))
    s << "need 0 <= min_distance < max_distance < 50 m (got " << min_distance << ", "
      << max_distance << ")";
  else if (!(yaw_jitter >= 0 && yaw_jitter < 1.6 && pitch_jitter >= 0 && pitch_jitter < 1.6))
    s << "yaw_jitter and pitch_jitter must be in [0, 1.6) rad";
  else if (max_tries < 1 || max_tries > 1000000)
    s << "max_tries must be in [1, 1000000]";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

bool SimulatorOptions::IsValid(std::string* error) const {
  std::string e;
  const char* part = nullptr;
  if (!scene.IsValid(&e))
    part = "scene";
  else if (!human.IsValid(&e))
    part = "human";
  else if (!sensor.IsValid(&e))
    part = "sensor";
  else if (!estimator.IsValid(&e))
    part = "estimator";
  else if (!initial_view.IsValid(&e))
    part = "initial_view";
  if (!part) return true;
  if (error) *error = std::string(part) + ": " + e;
  return false;
}

namespace {

// ------------------------------------------------------------ JSON helpers --

ojson Vec(const Eigen::Vector3d& v) { return ojson::array({v.x(), v.y(), v.z()}); }
ojson ColorJson(const render::Color& c) { return ojson::array({c.r, c.g, c.b}); }

ojson SensorJson(const SensorOptions& s) {
  const auto& r = s.robot;
  const auto& c = s.camera;
  const auto& l = s.lidar;
  return {{"robot",
           {{"standing_height", r.standing_height},
            {"step_height", r.step_height},
            {"pitch_range", r.pitch_range},
            {"footprint_radius", r.footprint_radius},
            {"camera_in_base", Vec(r.camera_in_base)},
            {"lidar_in_base", Vec(r.lidar_in_base)}}},
          {"camera",
           {{"width", c.width},
            {"height", c.height},
            {"fx", c.fx},
            {"fy", c.fy},
            {"min_range", c.min_range},
            {"max_range", c.max_range},
            {"subpixel", c.subpixel},
            {"baseline_m", c.baseline_m},
            {"depth_focal_px", c.depth_focal_px},
            {"depth_noise_scale", c.depth_noise_scale},
            {"edge_jump_rel", c.edge_jump_rel},
            {"edge_jump_abs", c.edge_jump_abs},
            {"edge_hole_px", c.edge_hole_px},
            {"edge_hole_probability", c.edge_hole_probability},
            {"dropout_probability", c.dropout_probability},
            {"rgb_noise_sigma", c.rgb_noise_sigma}}},
          {"lidar",
           {{"cells", l.cells},
            {"resolution", l.resolution},
            {"rays_per_cell", l.rays_per_cell},
            {"up_fan_max_elevation", l.up_fan_max_elevation},
            {"up_fan_step", l.up_fan_step},
            {"azimuth_step", l.azimuth_step},
            {"range_sigma", l.range_sigma},
            {"max_range", l.max_range},
            {"max_height_above_lidar", l.max_height_above_lidar}}},
          {"background", ColorJson(s.background)}};
}

ojson EstimatorJson(const EstimatorNoiseOptions& e) {
  return {{"global_orient_sigma", e.global_orient_sigma},
          {"global_orient_depth_sigma", e.global_orient_depth_sigma},
          {"body_pose_sigma", e.body_pose_sigma},
          {"occluded_pose_sigma", e.occluded_pose_sigma},
          {"betas_sigma", e.betas_sigma},
          {"size_sigma_rel", e.size_sigma_rel},
          {"depth_follows_size", e.depth_follows_size},
          {"depth_error_rel", e.depth_error_rel},
          {"depth_bias_rel", e.depth_bias_rel},
          {"lateral_sigma", e.lateral_sigma},
          {"bbox_jitter", e.bbox_jitter},
          {"score_sigma", e.score_sigma},
          {"parts_precision", e.parts_precision},
          {"parts_recall", e.parts_recall},
          {"part_min_visible_vertices", e.part_min_visible_vertices},
          {"mask_boundary_px", e.mask_boundary_px},
          {"mask_noise_scale_px", e.mask_noise_scale_px}};
}

// Reads fields of a description with errors that name file and field.
struct Reader {
  std::string where;
  const json& At(const json& j, const std::string& key, const std::string& path) const {
    if (!j.is_object() || !j.contains(key)) throw InputError(where, path + key, "missing");
    return j.at(key);
  }
  double Num(const json& j, const std::string& key, const std::string& path) const {
    const json& v = At(j, key, path);
    if (!v.is_number()) throw InputError(where, path + key, "must be a number");
    return v.get<double>();
  }
  int Int(const json& j, const std::string& key, const std::string& path) const {
    const json& v = At(j, key, path);
    if (!v.is_number_integer()) throw InputError(where, path + key, "must be an integer");
    return v.get<int>();
  }
  std::string Str(const json& j, const std::string& key, const std::string& path) const {
    const json& v = At(j, key, path);
    if (!v.is_string()) throw InputError(where, path + key, "must be a string");
    return v.get<std::string>();
  }
  std::vector<double> Nums(const json& j, const std::string& key, const std::string& path,
                           size_t n) const {
    const json& v = At(j, key, path);
    if (!v.is_array() || (n && v.size() != n))
      throw InputError(where, path + key, "must be an array of " + std::to_string(n) + " numbers");
    std::vector<double> out;
    for (const auto& x : v) {
      if (!x.is_number()) throw InputError(where, path + key, "must hold numbers only");
      out.push_back(x.get<double>());
    }
    return out;
  }
  Eigen::Vector3d Vec3(const json& j, const std::string& key, const std::string& path) const {
    const auto v = Nums(j, key, path, 3);
    return {v[0], v[1], v[2]};
  }
  render::Color Color(const json& j, const std::string& key, const std::string& path) const {
    const auto v = Nums(j, key, path, 3);
    return {static_cast<uint8_t>(v[0]), static_cast<uint8_t>(v[1]), static_cast<uint8_t>(v[2])};
  }
};

SensorOptions SensorFromJson(const json& j, const Reader& r) {
  SensorOptions s;
  const json& rb = r.At(j, "robot", "sensor.");
  s.robot.standing_height = r.Num(rb, "standing_height", "sensor.robot.");
  s.robot.step_height = r.Num(rb, "step_height", "sensor.robot.");
  const auto pr = r.Nums(rb, "pitch_range", "sensor.robot.", 2);
  s.robot.pitch_range = {pr[0], pr[1]};
  s.robot.footprint_radius = r.Num(rb, "footprint_radius", "sensor.robot.");
  s.robot.camera_in_base = r.Vec3(rb, "camera_in_base", "sensor.robot.");
  s.robot.lidar_in_base = r.Vec3(rb, "lidar_in_base", "sensor.robot.");
  const json& c = r.At(j, "camera", "sensor.");
  const std::string cp = "sensor.camera.";
  s.camera.width = r.Int(c, "width", cp);
  s.camera.height = r.Int(c, "height", cp);
  s.camera.fx = r.Num(c, "fx", cp);
  s.camera.fy = r.Num(c, "fy", cp);
  s.camera.min_range = r.Num(c, "min_range", cp);
  s.camera.max_range = r.Num(c, "max_range", cp);
  s.camera.subpixel = r.Num(c, "subpixel", cp);
  s.camera.baseline_m = r.Num(c, "baseline_m", cp);
  s.camera.depth_focal_px = r.Num(c, "depth_focal_px", cp);
  s.camera.depth_noise_scale = r.Num(c, "depth_noise_scale", cp);
  s.camera.edge_jump_rel = r.Num(c, "edge_jump_rel", cp);
  s.camera.edge_jump_abs = r.Num(c, "edge_jump_abs", cp);
  s.camera.edge_hole_px = r.Num(c, "edge_hole_px", cp);
  s.camera.edge_hole_probability = r.Num(c, "edge_hole_probability", cp);
  s.camera.dropout_probability = r.Num(c, "dropout_probability", cp);
  s.camera.rgb_noise_sigma = r.Num(c, "rgb_noise_sigma", cp);
  const json& l = r.At(j, "lidar", "sensor.");
  const std::string lp = "sensor.lidar.";
  s.lidar.cells = r.Int(l, "cells", lp);
  s.lidar.resolution = r.Num(l, "resolution", lp);
  s.lidar.rays_per_cell = r.Int(l, "rays_per_cell", lp);
  s.lidar.up_fan_max_elevation = r.Num(l, "up_fan_max_elevation", lp);
  s.lidar.up_fan_step = r.Num(l, "up_fan_step", lp);
  s.lidar.azimuth_step = r.Num(l, "azimuth_step", lp);
  s.lidar.range_sigma = r.Num(l, "range_sigma", lp);
  s.lidar.max_range = r.Num(l, "max_range", lp);
  s.lidar.max_height_above_lidar = r.Num(l, "max_height_above_lidar", lp);
  s.background = r.Color(j, "background", "sensor.");
  return s;
}

EstimatorNoiseOptions EstimatorFromJson(const json& j, const Reader& r) {
  EstimatorNoiseOptions e;
  const std::string p = "estimator.";
  e.global_orient_sigma = r.Num(j, "global_orient_sigma", p);
  e.body_pose_sigma = r.Num(j, "body_pose_sigma", p);
  e.betas_sigma = r.Num(j, "betas_sigma", p);
  // Descriptions written before the regressor-like error model (a-c in
  // simulator.h) lack these fields; their values then give the older
  // model's distributions: isotropic root noise, occlusion-blind joint noise, no size error.
  auto num_or = [&](const char* key, double fallback) {
    return j.contains(key) ? r.Num(j, key, p) : fallback;
  };
  e.global_orient_depth_sigma = num_or("global_orient_depth_sigma", e.global_orient_sigma);
  e.occluded_pose_sigma = num_or("occluded_pose_sigma", e.body_pose_sigma);
  e.size_sigma_rel = num_or("size_sigma_rel", 0.0);
  if (j.contains("depth_follows_size")) {
    if (!j.at("depth_follows_size").is_boolean())
      throw InputError(r.where, p + "depth_follows_size", "must be true or false");
    e.depth_follows_size = j.at("depth_follows_size").get<bool>();
  } else {
    e.depth_follows_size = false;
  }
  e.depth_error_rel = r.Num(j, "depth_error_rel", p);
  e.depth_bias_rel = r.Num(j, "depth_bias_rel", p);
  e.lateral_sigma = r.Num(j, "lateral_sigma", p);
  e.bbox_jitter = r.Num(j, "bbox_jitter", p);
  e.score_sigma = r.Num(j, "score_sigma", p);
  e.parts_precision = r.Num(j, "parts_precision", p);
  e.parts_recall = r.Num(j, "parts_recall", p);
  e.part_min_visible_vertices = r.Int(j, "part_min_visible_vertices", p);
  e.mask_boundary_px = r.Num(j, "mask_boundary_px", p);
  e.mask_noise_scale_px = r.Num(j, "mask_noise_scale_px", p);
  return e;
}

// ------------------------------------------------------- support heights --

// [bottom, top] of the vertical line through (x, y) inside a box, if it meets it.
bool VerticalSpan(const SolidBox& b, double x, double y, double* bottom, double* top) {
  const Eigen::Matrix3d Rt = b.world_from_box.linear().transpose();
  const Eigen::Vector3d q0 = Rt * (Eigen::Vector3d(x, y, 0) - b.world_from_box.translation());
  const Eigen::Vector3d d = Rt.col(2);
  double lo = -std::numeric_limits<double>::infinity(),
         hi = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-12) {
      if (std::abs(q0[i]) > b.half[i]) return false;
      continue;
    }
    double t1 = (-b.half[i] - q0[i]) / d[i], t2 = (b.half[i] - q0[i]) / d[i];
    if (t1 > t2) std::swap(t1, t2);
    lo = std::max(lo, t1);
    hi = std::min(hi, t2);
  }
  if (lo > hi) return false;
  *bottom = lo;
  *top = hi;
  return true;
}

// ------------------------------------------------------------- estimator ----

cv::Mat NoisyMask(const cv::Mat& gt, const EstimatorNoiseOptions& o, uint32_t seed) {
  if (o.mask_boundary_px <= 0) return gt.clone();
  const double scale = gt.cols / 640.0;
  const double amplitude = o.mask_boundary_px * scale;
  const double corr = std::max(2.0, o.mask_noise_scale_px * scale);
  cv::Mat inside, outside;
  cv::distanceTransform(gt, inside, cv::DIST_L2, 3);
  cv::Mat inv = 255 - gt;
  cv::distanceTransform(inv, outside, cv::DIST_L2, 3);
  // A smooth field: Gaussian values on a coarse grid, cubic-upsampled.
  const int gw = std::max(2, static_cast<int>(std::ceil(gt.cols / corr)) + 1);
  const int gh = std::max(2, static_cast<int>(std::ceil(gt.rows / corr)) + 1);
  cv::Mat coarse(gh, gw, CV_32FC1);
  SimRandom rng(SubSeed(seed, 6001));
  for (int r = 0; r < gh; ++r)
    for (int c = 0; c < gw; ++c) coarse.at<float>(r, c) = static_cast<float>(rng.Normal());
  cv::Mat field;
  cv::resize(coarse, field, gt.size(), 0, 0, cv::INTER_CUBIC);
  cv::Mat out(gt.size(), CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < gt.rows; ++r)
    for (int c = 0; c < gt.cols; ++c) {
      const double sd =
          gt.at<uint8_t>(r, c) ? inside.at<float>(r, c) - 0.5 : -(outside.at<float>(r, c) - 0.5);
      if (sd + amplitude * field.at<float>(r, c) > 0) out.at<uint8_t>(r, c) = 255;
    }
  return out;
}

std::string PngBytes(const cv::Mat& image) {
  std::vector<uint8_t> buf;
  if (!cv::imencode(".png", image, buf, {cv::IMWRITE_PNG_COMPRESSION, 3}))
    throw RuntimeError("could not encode a PNG");
  return std::string(buf.begin(), buf.end());
}

}  // namespace

// ---------------------------------------------------------------- simulator --

Simulator::Simulator(const SimulatorOptions& options) : options_(options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("simulator options", "", error);
  model_ = SelectBodyModel(options.body_model_path);
  scene_ = GenerateScene(options.scene);
  human_ = PlaceHuman(scene_, model_, options.human, options.scene.seed);
  Init();
}

Simulator::Simulator(const SimulatorOptions& options, BodyModel model, SimScene scene,
                     PlacedHuman human)
    : options_(options),
      model_(std::move(model)),
      scene_(std::move(scene)),
      human_(std::move(human)) {
  Init();
}

Simulator::~Simulator() = default;

void Simulator::Init() {
  oracle_ = std::make_unique<VisibilityOracle>(scene_, human_.mesh, human_.keypoints_in_world);
}

double Simulator::SupportHeight(double x, double y) const {
  const double ground = scene_.GroundHeightAt(x, y);
  const double clearance = ground + options_.sensor.robot.standing_height;
  double h = ground;
  for (const auto& o : scene_.objects) {
    for (const auto& b : o.boxes) {
      double lo, hi;
      if (VerticalSpan(b, x, y, &lo, &hi) && lo < clearance) h = std::max(h, hi);
    }
    for (const auto& c : o.cylinders)
      if ((Eigen::Vector2d(x, y) - c.base.head<2>()).norm() <= c.radius && c.base.z() < clearance)
        h = std::max(h, c.base.z() + c.height);
  }
  return h;
}

const ElevationMap& Simulator::GroundTruthMap() const {
  if (gt_map_) return *gt_map_;
  ElevationMap m;
  m.resolution = options_.sensor.lidar.resolution;
  const double half = options_.initial_view.max_distance + 1.0;
  const Eigen::Vector2d c = human_.centroid_in_world.head<2>();
  m.width = m.height = static_cast<int>(std::ceil(2 * half / m.resolution)) + 1;
  m.origin = c - Eigen::Vector2d::Constant(half);
  m.data.assign(static_cast<size_t>(m.width) * m.height, 0.0);
  // Bucket the solids by their 2-D bounds so each cell tests only nearby ones.
  struct Solid {
    const SolidBox* box;
    const SolidCylinder* cyl;
    Eigen::AlignedBox2d fp;
  };
  std::vector<Solid> solids;
  for (const auto& o : scene_.objects) {
    for (const auto& b : o.boxes) {
      Eigen::AlignedBox2d fp;
      for (int i = 0; i < 8; ++i)
        fp.extend((b.world_from_box * Eigen::Vector3d((i & 1 ? 1 : -1) * b.half.x(),
                                                      (i & 2 ? 1 : -1) * b.half.y(),
                                                      (i & 4 ? 1 : -1) * b.half.z()))
                      .head<2>());
      solids.push_back({&b, nullptr, fp});
    }
    for (const auto& cy : o.cylinders)
      solids.push_back({nullptr, &cy,
                        Eigen::AlignedBox2d(cy.base.head<2>().array() - cy.radius,
                                            cy.base.head<2>().array() + cy.radius)});
  }
  for (int iy = 0; iy < m.height; ++iy)
    for (int ix = 0; ix < m.width; ++ix) m.At(ix, iy) = -std::numeric_limits<double>::infinity();
  for (const auto& s : solids) {
    const int x0 =
        std::max(0, static_cast<int>(std::floor((s.fp.min().x() - m.origin.x()) / m.resolution)));
    const int x1 = std::min(
        m.width - 1, static_cast<int>(std::ceil((s.fp.max().x() - m.origin.x()) / m.resolution)));
    const int y0 =
        std::max(0, static_cast<int>(std::floor((s.fp.min().y() - m.origin.y()) / m.resolution)));
    const int y1 = std::min(
        m.height - 1, static_cast<int>(std::ceil((s.fp.max().y() - m.origin.y()) / m.resolution)));
    for (int iy = y0; iy <= y1; ++iy)
      for (int ix = x0; ix <= x1; ++ix) {
        const Eigen::Vector2d p = m.CellCentre(ix, iy);
        const double clearance =
            scene_.GroundHeightAt(p.x(), p.y()) + options_.sensor.robot.standing_height;
        double lo = 0, hi = 0;
        bool hit = false;
        if (s.box) {
          hit = VerticalSpan(*s.box, p.x(), p.y(), &lo, &hi);
        } else if ((p - s.cyl->base.head<2>()).norm() <= s.cyl->radius) {
          hit = true;
          lo = s.cyl->base.z();
          hi = lo + s.cyl->height;
        }
        if (hit && lo < clearance) m.At(ix, iy) = std::max(m.At(ix, iy), hi);
      }
  }
  for (int iy = 0; iy < m.height; ++iy)
    for (int ix = 0; ix < m.width; ++ix) {
      const Eigen::Vector2d p = m.CellCentre(ix, iy);
      m.At(ix, iy) = std::max(m.At(ix, iy), scene_.GroundHeightAt(p.x(), p.y()));
    }
  for (const auto& v : human_.mesh.vertices) {
    const auto cell = m.CellOf(v.head<2>().cast<double>());
    if (cell) m.At(cell->x(), cell->y()) = std::max(m.At(cell->x(), cell->y()), double(v.z()));
  }
  gt_map_ = std::move(m);
  return *gt_map_;
}

bool Simulator::RobotPoseCollides(const RobotPose& pose) const {
  const Rigid3d world_from_camera = WorldFromCamera(pose);
  const Eigen::Vector3d eye = world_from_camera.translation();
  const Eigen::Vector3d base =
      (world_from_camera * options_.sensor.robot.BaseFromCamera().inverse()).translation();
  return SupportHeight(pose.x, pose.y) - scene_.GroundHeightAt(pose.x, pose.y) >
             options_.sensor.robot.step_height ||
         SupportHeight(eye.x(), eye.y()) > eye.z() - 0.05 || PenetrationDepth(scene_, base) > 0;
}

double Simulator::StandingHeight(double x, double y) const {
  const double ground = scene_.GroundHeightAt(x, y);
  const double support = SupportHeight(x, y);
  return support - ground <= options_.sensor.robot.step_height ? support : ground;
}

Rigid3d Simulator::WorldFromCamera(const RobotPose& pose) const {
  return WorldFromBase(pose, StandingHeight(pose.x, pose.y), options_.sensor.robot) *
         options_.sensor.robot.BaseFromCamera();
}

const char* ToString(InitialViewRule rule) {
  return rule == InitialViewRule::kHard ? "hard" : "moderate";
}

bool FromString(const std::string& text, InitialViewRule* rule) {
  if (text == "hard")
    *rule = InitialViewRule::kHard;
  else if (text == "moderate")
    *rule = InitialViewRule::kModerate;
  else
    return false;
  return true;
}

void ApplyInitialViewRule(InitialViewRule rule, InitialViewOptions* options) {
  if (rule == InitialViewRule::kHard) {
    options->min_visible = 0.05;  // 1 of 17 keypoints (0.059)
    options->max_visible = 0.20;  // 3 of 17 (0.176); 4 (0.235) is out
    options->max_visible_surface = 0.25;
  } else {
    const InitialViewOptions defaults;
    options->min_visible = defaults.min_visible;
    options->max_visible = defaults.max_visible;
    options->max_visible_surface = defaults.max_visible_surface;
  }
}

InitialView Simulator::SampleInitialView(uint32_t seed) const {
  const InitialViewOptions& o = options_.initial_view;
  InitialView out;
  const ElevationMap& map = GroundTruthMap();
  TraversabilityOptions to;
  to.step_height = options_.sensor.robot.step_height;
  to.footprint_radius = options_.sensor.robot.footprint_radius;
  const Eigen::Vector2d target = human_.centroid_in_world.head<2>();
  const TraversabilityResult trav = ComputeTraversability(map, target, to);
  std::vector<Eigen::Vector2i> cells;
  for (int iy = 0; iy < map.height; ++iy)
    for (int ix = 0; ix < map.width; ++ix) {
      const CellState s = trav.At(ix, iy);
      if (s != CellState::kReachable && s != CellState::kDisconnected) continue;
      const Eigen::Vector2d p = map.CellCentre(ix, iy);
      if (!scene_.bounds.contains(p)) continue;
      const double d = (p - target).norm();
      if (d >= o.min_distance && d <= o.max_distance) cells.emplace_back(ix, iy);
    }
  out.candidate_cells = static_cast<int>(cells.size());
  if (cells.empty()) {
    out.message = "no traversable cell within " + std::to_string(o.min_distance) + "-" +
                  std::to_string(o.max_distance) + " m of the person";
    return out;
  }
  SimRandom rng(SubSeed(seed, 4000));
  const PinholeCamera camera = this->camera();
  VisibilityOptions vo;
  vo.min_range = options_.sensor.camera.min_range;
  vo.max_range = options_.sensor.camera.max_range;
  const Go2Options& robot = options_.sensor.robot;
  double best_gap = std::numeric_limits<double>::infinity();
  for (int t = 0; t < o.max_tries; ++t) {
    const Eigen::Vector2i cell = cells[rng.Int(static_cast<int>(cells.size()))];
    const Eigen::Vector2d xy =
        map.CellCentre(cell.x(), cell.y()) +
        map.resolution * Eigen::Vector2d(rng.Uniform(-0.5, 0.5), rng.Uniform(-0.5, 0.5));
    RobotPose pose;
    pose.x = xy.x();
    pose.y = xy.y();
    const Eigen::Vector2d to_target = target - xy;
    pose.yaw = std::atan2(to_target.y(), to_target.x()) + rng.Normal(0, o.yaw_jitter);
    const double ground = StandingHeight(pose.x, pose.y);
    const double cam_z = ground + robot.standing_height + robot.camera_in_base.z();
    const double look = std::atan2(cam_z - human_.centroid_in_world.z(),
                                   std::max(0.1, to_target.norm() - robot.camera_in_base.x()));
    pose.pitch = std::clamp(look + rng.Normal(0, o.pitch_jitter), robot.pitch_range[0],
                            robot.pitch_range[1]);
    const Rigid3d world_from_camera = WorldFromCamera(pose);
    const Eigen::Vector3d eye = world_from_camera.translation();
    if (RobotPoseCollides(pose)) continue;  // base on a solid, base or camera inside one
    const KeypointVisibility kv = oracle_->Keypoints(camera, world_from_camera, vo);
    out.tries = t + 1;
    if (o.require_in_view && kv.n_in_view < kNumCocoKeypoints) continue;
    const double f = kv.fraction();
    double gap = std::max({0.0, o.min_visible - f, f - o.max_visible});
    // The surface bound is checked only for views in the keypoint band (it
    // casts a ray per vertex); an excess counts as a gap beyond the band's.
    double surface = -1;
    if (gap == 0 && o.max_visible_surface < 1) {
      const std::vector<uint8_t> vis = oracle_->Vertices(camera, world_from_camera, vo);
      const double n = static_cast<double>(
          std::count_if(vis.begin(), vis.end(), [](uint8_t v) { return v != 0; }));
      surface = vis.empty() ? 0.0 : n / static_cast<double>(vis.size());
      if (surface > o.max_visible_surface) gap = 1e-6 + (surface - o.max_visible_surface);
    }
    if (gap < best_gap) {
      best_gap = gap;
      out.pose = pose;
      out.keypoints = kv;
      out.visible_surface = surface;
      out.distance = (eye.head<2>() - target).norm();
    }
    if (gap == 0) {
      out.found = true;
      break;
    }
  }
  std::ostringstream msg;
  if (out.found) {
    msg << "initial view after " << out.tries << " tries: " << out.keypoints.n_visible
        << "/17 keypoints visible (" << std::lround(100 * out.keypoints.fraction()) << "%), ";
    if (out.visible_surface >= 0)
      msg << std::lround(100 * out.visible_surface) << "% of the body's surface, ";
    msg << std::fixed << std::setprecision(2) << out.distance << " m from the person";
  } else {
    msg << "no initial view with " << std::lround(100 * o.min_visible) << "-"
        << std::lround(100 * o.max_visible) << "% keypoints visible";
    if (o.max_visible_surface < 1)
      msg << " and at most " << std::lround(100 * o.max_visible_surface)
          << "% of the body's surface";
    msg << " found after " << o.max_tries << " tries (" << cells.size()
        << " traversable cells in range)";
  }
  out.message = msg.str();
  return out;
}

SimObservation Simulator::ObserveCamera(const Rigid3d& world_from_camera, int view_index,
                                        uint32_t view_seed) const {
  const Rigid3d world_from_base =
      world_from_camera * options_.sensor.robot.BaseFromCamera().inverse();
  RobotPose pose;
  pose.x = world_from_base.translation().x();
  pose.y = world_from_base.translation().y();
  const Eigen::Vector3d forward = world_from_base.linear().col(0);
  pose.yaw = std::atan2(forward.y(), forward.x());
  pose.pitch = std::atan2(-forward.z(), std::hypot(forward.x(), forward.y()));
  return ObserveImpl(pose, view_index, view_seed, &world_from_base);
}

SimObservation Simulator::Observe(const RobotPose& pose, int view_index, uint32_t view_seed) const {
  return ObserveImpl(pose, view_index, view_seed, nullptr);
}

SimObservation Simulator::ObserveImpl(const RobotPose& pose, int view_index, uint32_t view_seed,
                                      const Rigid3d* world_from_base) const {
  const auto t0 = std::chrono::steady_clock::now();
  if (!rig_) rig_ = std::make_unique<SensorRig>(scene_, human_, *oracle_, options_.sensor);
  SimObservation ob;
  ob.pose = pose;
  ob.view_index = view_index;
  ob.view_seed = view_seed;
  const SensorOptions& so = options_.sensor;
  const EstimatorNoiseOptions& en = options_.estimator;

  // 4. Sensors. A robot pose stands where WorldFromCamera puts it (on a
  // solid within a step of the ground), as the initial view was sampled
  // and as the planner's map has it.
  const Rigid3d standing =
      WorldFromBase(pose, StandingHeight(pose.x, pose.y), options_.sensor.robot);
  SensorFrame f = rig_->Observe(view_seed, world_from_base ? *world_from_base : standing);
  ob.lidar = f.lidar;
  const PinholeCamera& camera = f.camera;
  const Rigid3d cam_from_world = f.world_from_camera.inverse();
  if (world_from_base) {  // a free camera: only the camera itself can collide
    const Eigen::Vector3d eye = f.world_from_camera.translation();
    ob.pose_in_collision =
        SupportHeight(eye.x(), eye.y()) > eye.z() - 0.05 || PenetrationDepth(scene_, eye) > 0;
  } else {
    ob.pose_in_collision = RobotPoseCollides(pose);
  }

  // Ground truth of this view.
  VisibilityOptions vo;
  vo.min_range = so.camera.min_range;
  vo.max_range = so.camera.max_range;
  ob.keypoints = oracle_->Keypoints(camera, f.world_from_camera, vo);
  const std::vector<uint8_t> vis = oracle_->Vertices(camera, f.world_from_camera, vo);
  std::vector<Eigen::Vector3d> person_vertices;
  person_vertices.reserve(human_.mesh.vertices.size());
  for (const auto& v : human_.mesh.vertices) person_vertices.push_back(v.cast<double>());
  ob.agreement = CompareWithInstanceMask(*oracle_, vis, person_vertices, camera,
                                         f.world_from_camera, f.ids, kSimPersonInstanceId, vo);
  size_t n_vis = 0;
  std::array<int, kNumBodyParts> part_visible{};
  for (size_t i = 0; i < vis.size(); ++i)
    if (vis[i]) {
      ++n_vis;
      if (i < model_.part_of_vertex.size()) ++part_visible[model_.part_of_vertex[i]];
    }
  ob.visible_vertex_fraction = vis.empty() ? 0.0 : n_vis / static_cast<double>(vis.size());
  ob.normalized_area = NormalizedTargetArea(f.ids, kSimPersonInstanceId);
  std::vector<int> visible_parts;
  for (int p = 0; p < kNumBodyParts; ++p)
    if (part_visible[p] >= en.part_min_visible_vertices) {
      visible_parts.push_back(p);
      ob.visible_parts.push_back(BodyPartNames()[p]);
    }
  cv::Mat gt_mask = f.ids == kSimPersonInstanceId;  // CV_8UC1, 255 = person
  const int person_pixels = cv::countNonZero(gt_mask);

  // 5. The capture.
  Capture& c = ob.capture;
  c.stamp = kSimStampOrigin + view_index;
  c.source = "sim";
  c.camera = camera;
  c.world_from_base = f.world_from_base;
  c.base_from_camera = so.robot.BaseFromCamera();
  c.robot = so.robot.ToRobotParams();
  c.rgb = f.rgb;
  c.depth = f.depth_mm;
  c.cloud = DepthToCloud(f.depth_mm, camera, f.world_from_camera, f.rgb);
  c.elevation = f.elevation;
  SimRandom rng(SubSeed(view_seed, 5000));

  const int min_detect = std::max(3, static_cast<int>(1e-4 * camera.width * camera.height));
  ob.person_detected = person_pixels >= min_detect;
  if (ob.person_detected) {
    c.mask = NoisyMask(gt_mask, en, view_seed);
    // SMPL parameters in the camera frame (see the header): the body frame
    // is mapped by cam_from_body; the root rotation absorbs its rotation and
    // transl the rest, pivoting about the rest pelvis joint J0.
    const Rigid3d cam_from_body = cam_from_world * human_.world_from_body;
    const Eigen::Matrix3d R = cam_from_body.linear();
    const Eigen::Vector3d J0 = human_.posed.rest_joints[0];
    const Eigen::Vector3d transl_cam =
        R * (J0 + human_.params.transl) + cam_from_body.translation() - J0;
    BodyParams est = human_.params;
    est.pose[0] = RotationToAxisAngle(R * AxisAngleToRotation(human_.params.pose[0]));
    est.transl = transl_cam;
    // Noise (header, a-c): root orientation in the pelvis' ray frame,
    // joints by occlusion, shape and size, then the depth.
    const Eigen::Vector3d pelvis = est.transl + J0;
    {
      const Eigen::Vector3d ray = pelvis.normalized();
      const Eigen::Vector3d across =
          (std::abs(ray.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY())
              .cross(ray)
              .normalized();
      Eigen::Matrix3d cam_from_ray;
      cam_from_ray << across, ray.cross(across), ray;
      const Eigen::Vector3d root_noise_in_ray(rng.Normal(0, en.global_orient_depth_sigma),
                                              rng.Normal(0, en.global_orient_depth_sigma),
                                              rng.Normal(0, en.global_orient_sigma));
      est.pose[0] = ComposeAxisAngle(cam_from_ray * root_noise_in_ray, est.pose[0]);
    }
    std::array<int, kNumBodyParts> part_size{};
    for (int p : model_.part_of_vertex) ++part_size[p];
    for (int j = 1; j < kNumBodyJoints; ++j) {
      const double occluded = j < kNumBodyParts && part_size[j] > 0
                                  ? 1.0 - double(part_visible[j]) / part_size[j]
                                  : 1.0;
      const double sigma =
          en.body_pose_sigma + (en.occluded_pose_sigma - en.body_pose_sigma) * occluded;
      for (int k = 0; k < 3; ++k) est.pose[j][k] += rng.Normal(0, sigma);
    }
    for (auto& b : est.betas) b += rng.Normal(0, en.betas_sigma);
    // Size: beta_0 moved so the body's size (mean vertex distance from the
    // centroid, unposed) is k times the noisy shape's; measured, so a model
    // whose beta_0 is not a pure size still gets the k it shows.
    double size_ratio = 1.0;
    if (model_.num_betas() > 0) {
      auto body_size = [&](const std::vector<double>& betas) {
        BodyParams rest;
        rest.betas = betas;
        const VertexMatrix v = PoseBody(model_, rest).vertices;
        return (v.rowwise() - v.colwise().mean()).rowwise().norm().mean();
      };
      std::vector<double> betas = est.betas;
      betas.resize(static_cast<size_t>(model_.num_betas()), 0.0);
      const double true_size = body_size(human_.params.betas);
      if (en.size_sigma_rel > 0) {
        const double k = std::clamp(1.0 + rng.Normal(0, en.size_sigma_rel), 0.6, 1.4);
        const double here = body_size(betas);
        std::vector<double> up = betas;
        up[0] += 1.0;
        const double per_unit = body_size(up) / here - 1.0;
        if (per_unit > 1e-3) betas[0] += (k - 1.0) / per_unit;
        est.betas = betas;
      }
      size_ratio = body_size(betas) / true_size;
    }
    const double rel = rng.Normal(en.depth_bias_rel, en.depth_error_rel);
    const double depth_ratio = (en.depth_follows_size ? size_ratio : 1.0) * (1.0 + rel);
    Eigen::Vector3d noisy_pelvis = pelvis * std::max(0.2, depth_ratio);
    noisy_pelvis.x() += rng.Normal(0, en.lateral_sigma);
    noisy_pelvis.y() += rng.Normal(0, en.lateral_sigma);
    est.transl = noisy_pelvis - J0;
    HumanEstimate h;
    h.frame = HumanEstimate::Frame::kCamera;
    SmplParams smpl = SmplFromBodyParams(est);
    if (smpl.betas.size() > 10) smpl.betas.resize(10);
    h.smpl = smpl;
    const cv::Rect box = cv::boundingRect(gt_mask);
    const double jw = en.bbox_jitter * box.width, jh = en.bbox_jitter * box.height;
    std::array<double, 4> bbox{box.x - 0.5 + rng.Normal(0, jw), box.y - 0.5 + rng.Normal(0, jh),
                               box.x + box.width - 0.5 + rng.Normal(0, jw),
                               box.y + box.height - 0.5 + rng.Normal(0, jh)};
    bbox[0] = std::clamp(bbox[0], -0.5, camera.width - 0.5);
    bbox[2] = std::clamp(bbox[2], bbox[0] + 1.0, camera.width - 0.5);
    bbox[1] = std::clamp(bbox[1], -0.5, camera.height - 0.5);
    bbox[3] = std::clamp(bbox[3], bbox[1] + 1.0, camera.height - 0.5);
    h.bbox = bbox;
    h.score = std::clamp(0.3 + 0.65 * ob.keypoints.fraction() + rng.Normal(0, en.score_sigma), 0.05,
                         0.99);
    // Parts at the classifier's precision: true positives kept with
    // parts_recall, then false positives (neighbours of visible parts
    // first) so that TP / (TP + FP) = parts_precision in expectation.
    std::vector<bool> report(kNumBodyParts, false);
    int tp = 0;
    for (int p : visible_parts)
      if (rng.Bernoulli(en.parts_recall)) {
        report[p] = true;
        ++tp;
      }
    if (tp == 0 && !visible_parts.empty()) {
      report[visible_parts[rng.Int(static_cast<int>(visible_parts.size()))]] = true;
      tp = 1;
    }
    const double want_fp = tp * (1.0 - en.parts_precision) / en.parts_precision;
    int fp = static_cast<int>(std::floor(want_fp)) +
             (rng.Uniform() < want_fp - std::floor(want_fp) ? 1 : 0);
    std::vector<bool> is_visible(kNumBodyParts, false);
    for (int p : visible_parts) is_visible[p] = true;
    std::vector<int> near, far;
    const auto& parents = BodyJointParents();
    for (int p = 0; p < kNumBodyParts; ++p) {
      if (is_visible[p]) continue;
      bool neighbour = parents[p] >= 0 && is_visible[parents[p]];
      for (int q = 0; q < kNumBodyParts; ++q)
        neighbour = neighbour || (parents[q] == p && is_visible[q]);
      (neighbour ? near : far).push_back(p);
    }
    for (auto* pool : {&near, &far})
      while (fp > 0 && !pool->empty()) {
        const int i = rng.Int(static_cast<int>(pool->size()));
        report[(*pool)[i]] = true;
        pool->erase(pool->begin() + i);
        --fp;
      }
    for (int p = 0; p < kNumBodyParts; ++p)
      if (report[p]) {
        h.parts.push_back(BodyPartNames()[p]);
        ob.reported_parts.push_back(BodyPartNames()[p]);
      }
    h.provider = kSimHumanProvider;
    c.human = h;
  }

  // truth/ and provenance.
  c.truth = "truth/";
  ojson prov = {
      {"mask", ob.person_detected ? ojson{{"provider", kSimMaskProvider},
                                          {"boundary_px", en.mask_boundary_px},
                                          {"noise_scale_px", en.mask_noise_scale_px}}
                                  : ojson(nullptr)},
      {"human", ob.person_detected ? ojson{{"provider", kSimHumanProvider}} : ojson(nullptr)},
      {"depth", "sim-d435i-rms"},
      {"elevation", "sim-lidar-raycast"}};
  c.extra_files["provenance.json"] = prov.dump(2) + "\n";
  for (auto& [name, bytes] :
       ExportMeshes({{"person", &human_.mesh, human_.clothing[1]}}, "plyb", "truth/person"))
    c.extra_files[name] = std::move(bytes);
  c.extra_files["truth/instance_mask.png"] = PngBytes(f.ids);
  {
    ojson kp;
    kp["names"] = CocoKeypointNames();
    ojson world = ojson::array(), cam = ojson::array(), px = ojson::array();
    for (const auto& k : human_.keypoints_in_world) {
      world.push_back(Vec(k));
      const Eigen::Vector3d kc = cam_from_world * k;
      cam.push_back(Vec(kc));
      const auto uv = camera.Project(kc);
      px.push_back(uv ? ojson::array({uv->x(), uv->y()}) : ojson(nullptr));
    }
    kp["world"] = world;
    kp["camera"] = cam;
    kp["pixel"] = px;
    kp["in_view"] = ob.keypoints.in_view;
    kp["visible"] = ob.keypoints.visible;
    kp["n_visible"] = ob.keypoints.n_visible;
    c.extra_files["truth/keypoints.json"] = kp.dump(1) + "\n";
  }
  if (options_.write_scene_meshes) {
    std::vector<NamedMesh> meshes;
    for (const auto& o : scene_.objects)
      meshes.push_back({o.name + "#" + std::to_string(o.instance_id), &o.mesh, o.color});
    for (auto& [name, bytes] : ExportMeshes(meshes, "glb2", "truth/scene"))
      c.extra_files[name] = std::move(bytes);
  }
  ojson desc = SceneDescription();
  desc["view"] = {{"index", view_index},
                  {"seed", view_seed},
                  {"x", pose.x},
                  {"y", pose.y},
                  {"yaw", pose.yaw},
                  {"pitch", pose.pitch},
                  {"world_from_camera", ToRowMajor(f.world_from_camera)},
                  {"in_collision", ob.pose_in_collision}};
  desc["ground_truth"] = {{"keypoints_visible", ob.keypoints.n_visible},
                          {"keypoints_in_view", ob.keypoints.n_in_view},
                          {"keypoint_visibility", ob.keypoints.fraction()},
                          {"normalized_area", ob.normalized_area},
                          {"visible_vertex_fraction", ob.visible_vertex_fraction},
                          {"visible_parts", ob.visible_parts},
                          {"reported_parts", ob.reported_parts},
                          {"oracle_mask_agreement", ob.agreement.visible_rate()},
                          {"person_detected", ob.person_detected}};
  c.extra_files["truth/scene.json"] = desc.dump(1) + "\n";
  ob.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return ob;
}

ojson Simulator::SceneDescription() const {
  ojson d;
  d["format"] = "oanbv-sim-scene";
  d["version"] = kSimSceneDescriptionVersion;
  d["scene"] = {{"family", ToString(options_.scene.family)},
                {"env", options_.scene.env},
                {"env_name", scene_.env_name},
                {"seed", options_.scene.seed},
                {"clutter_scale", options_.scene.clutter_scale}};
  ojson pose = ojson::array();
  for (const auto& p : human_.params.pose) pose.push_back(Vec(p));
  ojson clothing = ojson::array();
  for (const auto& c : human_.clothing) clothing.push_back(ColorJson(c));
  d["human"] = {{"body_model", model_.name},
                {"instance_id", kSimPersonInstanceId},
                {"mode", ToString(human_.mode)},
                {"site", human_.site},
                {"pose_name", human_.pose_name},
                {"placement_ok", human_.ok},
                {"max_penetration", human_.max_penetration},
                {"penetration_tolerance", options_.human.penetration_tolerance},
                {"pose", pose},
                {"betas", human_.params.betas},
                {"transl", Vec(human_.params.transl)},
                {"world_from_body", ToRowMajor(human_.world_from_body)},
                {"clothing", clothing}};
  d["sensor"] = SensorJson(options_.sensor);
  d["estimator"] = EstimatorJson(options_.estimator);
  d["initial_view"] = initial_view_json_;
  ojson objects = ojson::array();
  for (const auto& o : scene_.objects)
    objects.push_back(
        {{"name", o.name}, {"kind", ToString(o.kind)}, {"instance_id", o.instance_id}});
  d["objects"] = objects;
  return d;
}

std::unique_ptr<Simulator> Simulator::FromSceneDescription(const json& d,
                                                           const std::string& where) {
  const Reader r{where};
  if (!d.is_object() || d.value("format", "") != "oanbv-sim-scene")
    throw InputError(where, "format", "expected \"oanbv-sim-scene\"");
  if (r.Int(d, "version", "") != kSimSceneDescriptionVersion)
    throw InputError(where, "version",
                     "unsupported version (this build reads " +
                         std::to_string(kSimSceneDescriptionVersion) + ")");
  SimulatorOptions o;
  const json& s = r.At(d, "scene", "");
  if (!SceneFamilyFromString(r.Str(s, "family", "scene."), &o.scene.family))
    throw InputError(where, "scene.family", "must be \"indoor\" or \"outdoor\"");
  o.scene.env = r.Int(s, "env", "scene.");
  const double seed = r.Num(s, "seed", "scene.");
  if (!(seed >= 0 && seed <= 4294967295.0))
    throw InputError(where, "scene.seed", "must be a 32-bit unsigned integer");
  o.scene.seed = static_cast<uint32_t>(seed);
  o.scene.clutter_scale = r.Num(s, "clutter_scale", "scene.");
  o.sensor = SensorFromJson(r.At(d, "sensor", ""), r);
  o.estimator = EstimatorFromJson(r.At(d, "estimator", ""), r);
  std::string error;
  if (!o.IsValid(&error)) throw InputError(where, "", error);

  const json& h = r.At(d, "human", "");
  BodyModel model = SelectBodyModel("");
  const std::string model_name = r.Str(h, "body_model", "human.");
  if (model.name != model_name)
    throw InputError(where, "human.body_model",
                     "the capture used body model '" + model_name + "' but this run has '" +
                         model.name + "' (set OANBV_BODY_MODEL to the same model)");
  SimScene scene = GenerateScene(o.scene);
  const json& objs = r.At(d, "objects", "");
  bool same = objs.is_array() && objs.size() == scene.objects.size();
  for (size_t i = 0; same && i < scene.objects.size(); ++i)
    same = objs[i].value("name", "") == scene.objects[i].name;
  if (!same)
    throw InputError(where, "objects",
                     "the scene generated from the stored seed differs from the stored object list "
                     "(the generator changed since the capture was written)");
  BodyParams params;
  const json& pose = r.At(h, "pose", "human.");
  if (!pose.is_array() || pose.size() != kNumBodyJoints)
    throw InputError(where, "human.pose", "must be 24 axis-angle triples");
  for (int j = 0; j < kNumBodyJoints; ++j) {
    if (!pose[j].is_array() || pose[j].size() != 3)
      throw InputError(where, "human.pose", "must be 24 triples");
    for (int k = 0; k < 3; ++k) {
      if (!pose[j][k].is_number()) throw InputError(where, "human.pose", "must hold numbers");
      params.pose[j][k] = pose[j][k].get<double>();
    }
  }
  params.betas = r.Nums(h, "betas", "human.", 0);
  params.transl = r.Vec3(h, "transl", "human.");
  const auto wfb = r.Nums(h, "world_from_body", "human.", 16);
  std::array<double, 16> m{};
  std::copy(wfb.begin(), wfb.end(), m.begin());
  Rigid3d world_from_body;
  if (!FromRowMajor(m, &world_from_body, &error))
    throw InputError(where, "human.world_from_body", error);
  const json& clothing = r.At(h, "clothing", "human.");
  if (!clothing.is_array() || clothing.size() != 4)
    throw InputError(where, "human.clothing", "must be 4 colours");
  std::array<render::Color, 4> colors;
  for (int i = 0; i < 4; ++i) {
    json wrap = {{"c", clothing[i]}};
    colors[i] = r.Color(wrap, "c", "human.clothing.");
  }
  PlacedHuman human = RebuildHuman(scene, model, params, world_from_body, colors);
  PlacementModeFromString(r.Str(h, "mode", "human."), &human.mode);
  human.site = r.Int(h, "site", "human.");
  human.pose_name = r.Str(h, "pose_name", "human.");
  human.ok = h.value("placement_ok", true);
  o.human.penetration_tolerance = r.Num(h, "penetration_tolerance", "human.");
  std::unique_ptr<Simulator> sim(
      new Simulator(o, std::move(model), std::move(scene), std::move(human)));
  if (d.contains("initial_view")) sim->initial_view_json_ = d.at("initial_view");
  return sim;
}

// ------------------------------------------------------------ entry points --

SimulateResult SimulateCapture(const SimulatorOptions& options) {
  SimulateResult r;
  Simulator sim(options);
  r.initial_view = sim.SampleInitialView(options.scene.seed);
  r.message = sim.human().message + "; " + r.initial_view.message;
  if (!r.initial_view.found) return r;
  r.ok = true;
  // Record the achieved occlusion with the scene description.
  ojson iv = {{"keypoints_visible", r.initial_view.keypoints.n_visible},
              {"keypoint_visibility", r.initial_view.keypoints.fraction()},
              {"band", {options.initial_view.min_visible, options.initial_view.max_visible}},
              {"distance", r.initial_view.distance},
              {"tries", r.initial_view.tries}};
  if (options.initial_view.max_visible_surface < 1) {
    iv["max_visible_surface"] = options.initial_view.max_visible_surface;
    iv["visible_surface"] = r.initial_view.visible_surface;
  }
  SimObservation ob = sim.Observe(r.initial_view.pose, 0, SubSeed(options.scene.seed, 7000));
  {
    ojson od = ojson::parse(ob.capture.extra_files["truth/scene.json"]);
    od["initial_view"] = iv;
    ob.capture.extra_files["truth/scene.json"] = od.dump(1) + "\n";
  }
  r.observation = std::move(ob);
  return r;
}

SimObservation Reobserve(const std::string& capture_dir, const ReobserveOptions& options) {
  const Capture stored = ReadCapture(capture_dir);
  if (!stored.truth)
    throw InputError(capture_dir, "truth",
                     "not a simulated capture (no truth/ directory to re-observe)");
  const fs::path path = fs::path(capture_dir) / *stored.truth / "scene.json";
  std::ifstream in(path);
  if (!in)
    throw InputError(path.string(), "", "missing: re-observation needs the scene description");
  json d;
  try {
    d = json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(path.string(), "", std::string("not valid JSON: ") + e.what());
  }
  auto sim = Simulator::FromSceneDescription(d, path.string());
  int index = 1;
  if (d.contains("view") && d["view"].contains("index") && d["view"]["index"].is_number_integer())
    index = d["view"]["index"].get<int>() + 1;
  if (options.view_index) index = *options.view_index;
  if (!std::isfinite(options.pose.x) || !std::isfinite(options.pose.y) ||
      !std::isfinite(options.pose.yaw) || !std::isfinite(options.pose.pitch))
    throw InputError("re-observation", "pose", "x, y, yaw and pitch must be finite");
  const auto& pr = sim->options().sensor.robot.pitch_range;
  if (options.pose.pitch < pr[0] - 1e-9 || options.pose.pitch > pr[1] + 1e-9)
    throw InputError("re-observation", "pitch",
                     "must lie in the robot's pitch range [" + std::to_string(pr[0]) + ", " +
                         std::to_string(pr[1]) + "] rad");
  SimObservation ob =
      sim->Observe(options.pose, index,
                   SubSeed(sim->options().scene.seed, 7000u + static_cast<uint32_t>(index)));
  return ob;
}

std::string ObservationSummary(const SimObservation& ob) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << "view " << ob.view_index << " at (" << ob.pose.x
    << ", " << ob.pose.y << ") yaw " << ob.pose.yaw << " pitch " << ob.pose.pitch << ": "
    << ob.keypoints.n_visible << "/17 keypoints visible, A = " << std::setprecision(4)
    << ob.normalized_area << std::setprecision(2) << ", "
    << std::lround(100 * ob.visible_vertex_fraction) << "% vertices visible, oracle/mask agreement "
    << std::setprecision(1) << 100 * ob.agreement.visible_rate()
    << "% (3x3: " << 100 * ob.agreement.visible_rate_3x3() << "%)"
    << (ob.person_detected ? "" : ", person not detected (no mask, no human block)")
    << (ob.pose_in_collision ? ", WARNING: pose in collision" : "") << std::setprecision(3) << ", "
    << ob.seconds << " s";
  return s.str();
}

}  // namespace oanbv
