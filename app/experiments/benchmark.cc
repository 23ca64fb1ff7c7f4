#include "app/experiments/benchmark.h"

#include <optional>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include <opencv2/imgcodecs.hpp>

#include "app/pipeline/plan_path.h"
#include "core/geometry/error.h"
#include "core/planning/map_occluders.h"
#include "core/planning/walk.h"
#include "datasets/simulator.h"

namespace oanbv {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

}  // namespace

uint32_t TrialSeed(uint32_t base, SceneFamily family, int trial, int attempt) {
  return SubSeed(SubSeed(base, 1 + static_cast<uint32_t>(family)),
                 static_cast<uint32_t>(trial) * 16u + static_cast<uint32_t>(attempt));
}

namespace {

SimulatorOptions TrialSimulatorOptions(SceneFamily family, int env, uint32_t seed, int width,
                                       int height, double min_visible, double max_visible,
                                       double max_visible_surface, const std::string& preset) {
  SimulatorOptions so;
  so.human.preset = preset;
  so.scene.family = family;
  so.scene.env = env;
  so.scene.seed = seed;
  so.sensor.camera.width = width;
  so.sensor.camera.height = height;
  so.initial_view.min_visible = min_visible;
  so.initial_view.max_visible = max_visible;
  so.initial_view.max_visible_surface = max_visible_surface;
  so.write_scene_meshes = false;
  return so;
}

// A simulator with an initial view in the band: up to 8 scene seeds.
struct TrialScene {
  std::unique_ptr<Simulator> sim;
  InitialView view;
  uint32_t seed = 0;
  int env = 0;
};
TrialScene MakeTrialScene(SceneFamily family, int trial, uint32_t base_seed, int width, int height,
                          double min_visible, double max_visible, double max_visible_surface,
                          const std::string& preset = "") {
  TrialScene ts;
  ts.env = trial % kNumSubEnvironments;
  for (int attempt = 0; attempt < 8; ++attempt) {
    ts.seed = TrialSeed(base_seed, family, trial, attempt);
    ts.sim = std::make_unique<Simulator>(TrialSimulatorOptions(family, ts.env, ts.seed, width,
                                                               height, min_visible, max_visible,
                                                               max_visible_surface, preset));
    if (!ts.sim->human().ok) continue;
    ts.view = ts.sim->SampleInitialView(ts.seed);
    if (ts.view.found) return ts;
  }
  ts.sim.reset();
  return ts;
}

MeshVertices TruthVertices(const Simulator& sim) {
  const auto& v = sim.human().mesh.vertices;
  MeshVertices m(static_cast<Eigen::Index>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i)
    m.row(static_cast<Eigen::Index>(i)) = v[i].cast<double>().transpose();
  return m;
}

double MpvpeMm(const MeshVertices& estimate, const MeshVertices& truth) {
  if (estimate.rows() != truth.rows() || estimate.rows() == 0) return -1;
  return 1000.0 * Mpvpe(estimate, truth);
}

// The robot pose that executes a candidate (see the header, "Moving").
RobotPose PoseFromCandidate(const Candidate& c, const RobotModel& robot,
                            const Eigen::Vector3d& target) {
  RobotPose p;
  if (c.generator == GeneratorKind::kElevation) {
    p.x = c.x;
    p.y = c.y;
    p.yaw = c.yaw;
    p.pitch = c.pitch;
    return p;
  }
  const Eigen::Vector3d eye = c.world_from_camera.translation();
  const double yaw = std::atan2(target.y() - eye.y(), target.x() - eye.x());
  const double ahead = robot.base_from_camera.translation().x();
  p.x = eye.x() - ahead * std::cos(yaw);
  p.y = eye.y() - ahead * std::sin(yaw);
  p.yaw = yaw;
  p.pitch = std::clamp(c.pitch, robot.pitch_range[0], robot.pitch_range[1]);
  return p;
}

bool Detected(const SimObservation& ob, const DetectorModelOptions& d) {
  return ob.person_detected && ob.keypoints.n_visible >= d.min_keypoints &&
         ob.normalized_area >= d.min_area;
}

struct ViewEstimate {
  bool has_state = false;
  TargetExtraction target;  // Algorithm 1 on the view (the plan path's step 1)
  double mpvpe_mm = -1;
};

ViewEstimate Estimate(const SimObservation& ob, const Simulator& sim, const MeshVertices& truth,
                      const ExtractionOptions& options, bool estimator) {
  ViewEstimate e;
  if (!estimator) {
    // No mesh estimator at all: every view goes to the plan path without
    // the simulated estimate (whether or not the simulated estimator saw
    // someone), which finds the person (app/pipeline/person_finder.h) and
    // fits the body model to their points. A view where it finds no one,
    // or no depth, is a view without an estimate.
    Capture c = ob.capture;
    c.human.reset();
    std::string source;
    const Cloud::ConstPtr cloud = SceneCloud(c, &source);
    if (!cloud || cloud->empty()) return e;
    try {
      e.target = ExtractFromCapture(c, sim.body_model(), options, cloud);
    } catch (const InputError&) {
      return e;
    }
    e.has_state = true;
    e.mpvpe_mm = MpvpeMm(e.target.extraction.aligned_in_world, truth);
    return e;
  }
  if (!ob.capture.human) return e;  // the simulated estimator saw no one
  // A view can see a person in the image but give no depth at all (e.g. a
  // robot pose pressed against a wall: every pixel closer than the sensor's
  // 0.3 m minimum). That is an observation without a usable estimate, like
  // no person at all, not a reason to stop the run.
  std::string source;
  const Cloud::ConstPtr cloud = SceneCloud(ob.capture, &source);
  if (!cloud || cloud->empty()) return e;
  e.target = ExtractFromCapture(ob.capture, sim.body_model(), options, cloud);
  e.has_state = true;
  e.mpvpe_mm = MpvpeMm(e.target.extraction.aligned_in_world, truth);
  return e;
}

// The plan path's options for an OA-NBV method of the bench: the method's
// generator and the operator tool's extensions it names (PlanOptions'
// defaults for each), on the bench's evaluator settings.
PipelineOptions OaNbvPlanOptions(const BenchOptions& o, const BenchMethod& method,
                                 const GeneratorOptions& generator) {
  const PlanOptions tool;
  PipelineOptions p;
  p.extraction = o.extraction;
  p.plan.generator = generator;
  p.plan.evaluator = o.scorers.oanbv;
  p.plan.evaluator.min_in_frame =
      method.in_frame_floor ? tool.evaluator.min_in_frame : o.scorers.oanbv.min_in_frame;
  p.plan.map_occluders = method.map_occluders;
  p.plan.map = tool.map;
  p.plan.max_unmapped = method.prefer_mapped ? tool.max_unmapped : 0.0;
  return p;
}

// The detector whose verdict is `success` (kBoth: the model decides).
const char* DecidingDetector(const BenchOptions& o) {
  return o.success_detector == SuccessDetector::kHog ? "hog" : "model";
}

BenchRow RowOf(const TrialScene& ts, SceneFamily family, int trial, const std::string& method,
               int it, const SimObservation& ob, const BenchOptions& o, double mpvpe_mm) {
  BenchRow r;
  r.family = ToString(family);
  r.env = ts.env;
  r.seed = ts.seed;
  r.trial = trial;
  r.method = method;
  r.iteration = it;
  r.success_model = Detected(ob, o.detector);
  if (o.success_detector != SuccessDetector::kModel) {
    const HogDetectionResult hog = DetectHog(ob, o.hog);
    r.success_hog = hog.success ? 1 : 0;
    r.hog_boxes = static_cast<int>(hog.boxes.size());
  }
  r.detector = DecidingDetector(o);
  r.success = o.success_detector == SuccessDetector::kHog ? r.success_hog == 1 : r.success_model;
  r.area = r.success ? ob.normalized_area : 0.0;
  r.r_vis = r.success ? ob.keypoints.fraction() : 0.0;
  r.n_visible = ob.keypoints.n_visible;
  r.mpvpe_mm = mpvpe_mm;
  r.in_collision = ob.pose_in_collision;
  r.seconds_observe = ob.seconds;
  return r;
}

std::vector<BenchRow> RunMethodLoop(const BenchOptions& o, const TrialScene& ts, SceneFamily family,
                                    int trial, const BenchMethod& method, const SimObservation& ob0,
                                    const ViewEstimate& est0, const MeshVertices& truth) {
  std::vector<BenchRow> rows;
  const Simulator& sim = *ts.sim;
  const std::string label = method.Label();
  rows.push_back(RowOf(ts, family, trial, label, 0, ob0, o, est0.mpvpe_mm));
  SimObservation ob = ob0;
  ViewEstimate est = est0;
  ViewEstimate last = est0;
  for (int it = 1; it <= o.iterations; ++it) {
    const auto t0 = Clock::now();
    if (est.has_state) last = est;
    RobotPose pose = ob.pose;
    std::optional<Rigid3d> free_camera;  // a shell viewpoint executed as a free camera
    int chosen = -1;
    int n_cand = 0, n_reach = 0, n_obst = 0;
    double predicted_r_vis = -1, walk_m = -1;  // of the chosen view (-1: none)
    // What the step's failure cause is judged against (step_cause.h).
    StepPlanInfo step;
    step.robot = RobotFromCapture(ob.capture);
    const std::optional<ElevationMap> step_map = ob.capture.elevation;
    step.step_map = step_map ? &*step_map : nullptr;
    std::vector<Eigen::Vector3f> seen_points;  // the scorer's P_bg
    if (last.has_state) {
      // 1-2. Candidates around the (latest) target estimate.
      const Capture& c = ob.capture;
      const TargetState& state = last.target.extraction.state;
      const RobotModel robot = RobotFromCapture(c);
      GeneratorOptions go;
      go.kind = method.generator;
      go.seed = SubSeed(ts.seed, 100u + static_cast<uint32_t>(it));
      go.shell = o.shell;
      // The paper's simulation protocol: shell viewpoints are free cameras,
      // selectable whatever the elevation map says (n_reachable keeps the
      // map's verdict for the ablation).
      go.shell.free_camera = o.shell_free;
      go.elevation = o.elevation;
      std::vector<Candidate> candidates;
      if (method.scorer == NbvMethod::kOaNbv) {
        // 3. OA-NBV through the operator tool's plan path (the same
        // candidates, scores, occluders and ranking rule as `oanbv plan`).
        PlanRun run = PlanOnTarget(c, "", last.target, OaNbvPlanOptions(o, method, go));
        seen_points = std::move(run.extraction.state.background_points_in_world);
        for (const auto& r : run.plan.ranked) candidates.push_back(r.candidate);
        std::sort(candidates.begin(), candidates.end(),
                  [](const Candidate& x, const Candidate& y) { return x.id < y.id; });
        n_reach = run.plan.n_reachable;
        chosen = run.plan.recommended_id;
        if (const RankedCandidate* rec = run.plan.Recommended()) {
          if (rec->body) predicted_r_vis = rec->body->r_vis();
          walk_m = rec->walk_m;
        }
      } else {
        GeneratorInput gi;
        gi.target_centroid_in_world = state.target_centroid_in_world;
        gi.world_from_base = c.world_from_base;
        gi.robot = robot;
        gi.elevation = c.elevation ? &*c.elevation : nullptr;
        CandidateSet cs = GenerateCandidates(gi, go);
        n_reach = cs.n_reachable;
        std::optional<WalkField> walks;  // the walk to the chosen base, as the plan has it
        if (c.elevation && cs.has_traversability)
          walks = ComputeWalks(*c.elevation, cs.traversability,
                               c.world_from_base.translation().head<2>());
        candidates = std::move(cs.candidates);
        seen_points = state.background_points_in_world;
        // 3. The baseline's choice.
        ScorerOptions so = o.scorers;
        so.method = method.scorer;
        so.random.seed = SubSeed(ts.seed, 200u + static_cast<uint32_t>(it));
        chosen =
            ScoreWithMethod(state, {c.world_from_camera().translation()}, candidates, c.camera, so)
                .best;
        if (chosen >= 0 && walks && candidates[static_cast<size_t>(chosen)].reachable) {
          const Candidate& best = candidates[static_cast<size_t>(chosen)];
          const Walk w = WalkTo(*walks, Eigen::Vector2d(best.x, best.y));
          if (w.found) walk_m = w.length_m;
        }
      }
      n_cand = static_cast<int>(candidates.size());
      for (const auto& cand : candidates) {
        const Eigen::Vector3d eye = cand.world_from_camera.translation();
        if (sim.SupportHeight(eye.x(), eye.y()) > eye.z() || PenetrationDepth(sim.scene(), eye) > 0)
          ++n_obst;
      }
      if (chosen >= 0) {
        const Candidate& best = candidates.at(static_cast<size_t>(chosen));
        pose = PoseFromCandidate(best, robot, state.target_centroid_in_world);
        if (best.generator == GeneratorKind::kShell && o.shell_free)
          free_camera = best.world_from_camera;
        step.moved = true;
        step.free_camera = free_camera.has_value();
        step.chosen = best;
        for (const auto& cand : candidates)
          if (cand.position_index == best.position_index)
            step.sampled_pitches.push_back(cand.pitch);
      }
      step.state = &state;
      step.seen_points = &seen_points;
    }
    const double plan_s = Since(t0);
    // 4. Move and observe (same noise stream per iteration for every method).
    const uint32_t view_seed = SubSeed(ts.seed, 7000u + static_cast<uint32_t>(it));
    ob = free_camera ? sim.ObserveCamera(*free_camera, it, view_seed)
                     : sim.Observe(pose, it, view_seed);
    // 5. Metrics (and the estimate the next step plans on).
    est = Estimate(ob, sim, truth, o.extraction, o.estimator);
    BenchRow r = RowOf(ts, family, trial, label, it, ob, o, est.mpvpe_mm);
    r.n_candidates = n_cand;
    r.n_reachable = n_reach;
    r.n_in_obstacle = n_obst;
    r.chosen = chosen;
    r.predicted_r_vis = predicted_r_vis;
    r.walk_m = walk_m;
    r.seconds_plan = plan_s;
    if (!r.success || r.in_collision) {
      const StepEvidence evidence = GatherStepEvidence(
          sim, ob, step, r.success, o.detector.min_keypoints, o.detector.min_area, o.causes);
      r.cause = ToString(ClassifyStep(evidence, o.causes).cause);
    }
    rows.push_back(r);
  }
  return rows;
}

std::string Num(double v, int digits = 6) {
  std::ostringstream s;
  s << std::setprecision(digits) << v;
  return s.str();
}

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(item);
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

constexpr int kBenchColumns = 26;
constexpr int kBenchColumnsV1 = 19;  // before the detector columns
constexpr int kBenchColumnsV2 = 23;  // before predicted_r_vis and walk_m
constexpr int kBenchColumnsV3 = 25;  // before cause
// The header before cause; still read.
const char* kBenchHeaderV3 =
    "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
    "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,seconds_observe,"
    "detector,success_model,success_hog,hog_boxes,predicted_r_vis,walk_m,end";
// The header before predicted_r_vis and walk_m; still read.
const char* kBenchHeaderV2 =
    "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
    "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,seconds_observe,"
    "detector,success_model,success_hog,hog_boxes,end";
// The header before the detector columns; still read (docs/results/ holds such files).
const char* kBenchHeaderV1 =
    "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
    "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,seconds_observe,end";

// Normal-approximation CI of the mean, clipped to the metric's range (a
// share cannot have a negative lower bound, whatever the approximation says).
MetricStat MeanCi(const std::vector<double>& v, double min_value, double max_value) {
  MetricStat s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / v.size();
  double var = 0;
  for (double x : v) var += (x - s.mean) * (x - s.mean);
  const double sd = v.size() > 1 ? std::sqrt(var / (v.size() - 1)) : 0.0;
  const double h = 1.96 * sd / std::sqrt(double(v.size()));
  s.lo = std::max(min_value, s.mean - h);
  s.hi = std::min(max_value, s.mean + h);
  return s;
}

MetricStat WilsonCi(int successes, int n) {
  MetricStat s;
  s.n = n;
  if (n == 0) return s;
  const double p = successes / double(n), z = 1.96, z2 = z * z;
  const double centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double half = z * std::sqrt(p * (1 - p) / n + z2 / (4.0 * n * n)) / (1 + z2 / n);
  s.mean = p;
  s.lo = centre - half;
  s.hi = centre + half;
  return s;
}

nlohmann::ordered_json StatJson(const MetricStat& s) {
  return {{"n", s.n}, {"mean", s.mean}, {"ci95", {s.lo, s.hi}}};
}

std::string Pct(const MetricStat& s) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(1) << 100 * s.mean << " [" << 100 * s.lo << ", "
    << 100 * s.hi << "]";
  return o.str();
}

}  // namespace

BenchViewTarget EstimateBenchView(const SimObservation& observation, const Simulator& sim,
                                  const BenchOptions& options) {
  const ViewEstimate e =
      Estimate(observation, sim, TruthVertices(sim), options.extraction, options.estimator);
  BenchViewTarget t;
  t.has_state = e.has_state;
  if (e.has_state) t.estimate_source = e.target.estimate_source;
  t.mpvpe_mm = e.mpvpe_mm;
  return t;
}

// ------------------------------------------------------------------ options --

std::string BenchMethod::Label() const {
  return std::string(ToString(scorer)) + (map_occluders ? "+map" : "") +
         (in_frame_floor ? "+frame" : "") + (prefer_mapped ? "+mapped" : "") + ":" +
         ToString(generator);
}

bool FromString(const std::string& text, BenchMethod* m) {
  const auto colon = text.find(':');
  BenchMethod out;
  const std::string head = text.substr(0, colon);
  size_t plus = head.find('+');
  if (!FromString(head.substr(0, plus), &out.scorer)) return false;
  while (plus != std::string::npos) {
    const size_t next = head.find('+', plus + 1);
    const std::string mod =
        head.substr(plus + 1, next == std::string::npos ? std::string::npos : next - plus - 1);
    bool* flag = mod == "map"      ? &out.map_occluders
                 : mod == "frame"  ? &out.in_frame_floor
                 : mod == "mapped" ? &out.prefer_mapped
                                   : nullptr;
    if (!flag || *flag) return false;  // unknown or repeated
    *flag = true;
    plus = next;
  }
  if ((out.map_occluders || out.in_frame_floor || out.prefer_mapped) &&
      out.scorer != NbvMethod::kOaNbv)
    return false;
  out.generator = GeneratorKind::kShell;
  if (colon != std::string::npos && !FromString(text.substr(colon + 1), &out.generator))
    return false;
  *m = out;
  return true;
}

bool DetectorModelOptions::IsValid(std::string* error) const {
  if (min_keypoints < 0 || min_keypoints > kNumCocoKeypoints)
    return Fail(error, "detector.min_keypoints must be in [0, 17]");
  if (!(min_area >= 0 && min_area < 1)) return Fail(error, "detector.min_area must be in [0, 1)");
  return true;
}

const char* ToString(SuccessDetector d) {
  switch (d) {
    case SuccessDetector::kModel:
      return "model";
    case SuccessDetector::kHog:
      return "hog";
    case SuccessDetector::kBoth:
      return "both";
  }
  return "model";
}

bool FromString(const std::string& text, SuccessDetector* d) {
  for (SuccessDetector c : {SuccessDetector::kModel, SuccessDetector::kHog, SuccessDetector::kBoth})
    if (text == ToString(c)) {
      *d = c;
      return true;
    }
  return false;
}

// ------------------------------------------------------------ shard record --

nlohmann::json BenchOptionsJson(const BenchOptions& o) {
  using json = nlohmann::json;
  json families = json::array(), methods = json::array();
  for (SceneFamily f : o.families) families.push_back(ToString(f));
  for (const BenchMethod& m : o.methods) methods.push_back(m.Label());
  const EvaluatorOptions& e = o.scorers.oanbv;
  const VolumetricOptions& v = o.scorers.volumetric;
  const PredNbvOptions& pn = o.scorers.prednbv;
  const HogDetectorOptions& h = o.hog;
  return {{"families", families},
          {"trials", o.trials},
          {"iterations", o.iterations},
          {"seed", o.seed},
          {"methods", methods},
          {"width", o.width},
          {"height", o.height},
          {"visible_band", {o.min_visible, o.max_visible}},
          {"max_visible_surface", o.max_visible_surface},
          {"shell",
           {{"radius", {o.shell.radius_min, o.shell.radius_max, o.shell.radius_step}},
            {"per_shell", o.shell.per_shell},
            {"upper_hemisphere_only", o.shell.upper_hemisphere_only},
            {"free", o.shell_free}}},
          {"elevation",
           {{"positions", o.elevation.num_positions},
            {"pitches", o.elevation.num_pitches},
            {"min_target_distance", o.elevation.min_target_distance},
            {"start_search_radius", o.elevation.start_search_radius}}},
          {"oanbv",
           {{"weights", {e.w_v, e.w_a, e.w_o}},
            {"point_radius", e.point_radius},
            {"footprint_px", {e.min_footprint_px, e.max_footprint_px}},
            {"tau", {e.tau_abs, e.tau_rel}},
            {"eye", ToString(e.eye)},
            {"occluders", ToString(e.occluders)},
            {"min_in_frame", e.min_in_frame}}},
          {"volumetric",
           {{"resolution", v.resolution},
            {"target_margin", v.target_margin},
            {"max_range", v.max_range},
            {"pixel_stride", v.pixel_stride},
            {"max_insert_points", v.max_insert_points}}},
          {"prednbv",
           {{"prediction", ToString(pn.prediction)},
            {"observed_radius", pn.observed_radius},
            {"hpr_radius_factor", pn.hpr_radius_factor},
            {"lambda", pn.lambda},
            {"max_predicted_points", pn.max_predicted_points}}},
          {"random_seed", o.scorers.random.seed},
          {"extraction", ExtractionOptionsToJson(o.extraction)},
          {"estimator", o.estimator ? "sim-noisy-gt" : "none"},
          {"detector",
           {{"success", ToString(o.success_detector)},
            {"min_keypoints", o.detector.min_keypoints},
            {"min_area", o.detector.min_area}}},
          {"hog",
           {{"upscale", h.upscale},
            {"border", h.border},
            {"hit_threshold", h.hit_threshold},
            {"win_stride", h.win_stride},
            {"scale_step", h.scale_step},
            {"group_threshold", h.group_threshold},
            {"min_truth_coverage", h.min_truth_coverage},
            {"min_box_fill", h.min_box_fill}}},
          {"person_preset", o.person_preset},
          {"causes",
           {{"max_centroid_error_m", o.causes.max_centroid_error_m},
            {"max_mpvpe_mm", o.causes.max_mpvpe_mm},
            {"seen_radius_m", o.causes.seen_radius_m},
            {"keypoint_clearance_m", o.causes.keypoint_clearance_m},
            {"border_margin_m", o.causes.border_margin_m},
            {"pitch_step_rad", o.causes.pitch_step_rad}}}};
}

nlohmann::json ShardRecord::ToJson() const {
  return {{"format", "oanbv-bench-shard"},
          {"version", version},
          {"shard", {index, count}},
          {"options", options}};
}

ShardRecord ShardRecord::FromJson(const nlohmann::json& j, const std::string& where) {
  if (!j.is_object() || j.value("format", "") != "oanbv-bench-shard")
    throw InputError(where, "format", "is not a bench shard record (oanbv-bench-shard)");
  ShardRecord r;
  if (!j.contains("version") || !j["version"].is_string())
    throw InputError(where, "version", "must be a string");
  r.version = j["version"].get<std::string>();
  const auto& sh = j.contains("shard") ? j["shard"] : nlohmann::json();
  if (!sh.is_array() || sh.size() != 2 || !sh[0].is_number_integer() || !sh[1].is_number_integer())
    throw InputError(where, "shard", "must be [index, count]");
  r.index = sh[0].get<int>();
  r.count = sh[1].get<int>();
  if (!j.contains("options") || !j["options"].is_object())
    throw InputError(where, "options", "must be an object");
  r.options = j["options"];
  return r;
}

namespace {
// The first key path where two JSON values differ, with both values.
std::string FirstDifference(const nlohmann::json& a, const nlohmann::json& b,
                            const std::string& path) {
  if (a.is_object() && b.is_object()) {
    for (const auto& [k, v] : a.items()) {
      const std::string p = path + "." + k;
      if (!b.contains(k)) return p + ": " + v.dump() + " vs (absent)";
      const std::string d = FirstDifference(v, b[k], p);
      if (!d.empty()) return d;
    }
    for (const auto& [k, v] : b.items())
      if (!a.contains(k)) return path + "." + k + ": (absent) vs " + v.dump();
    return "";
  }
  return a == b ? "" : path + ": " + a.dump() + " vs " + b.dump();
}
}  // namespace

std::string ShardDifference(const ShardRecord& a, const ShardRecord& b) {
  if (a.version != b.version) return "version: " + a.version + " vs " + b.version;
  if (a.count != b.count)
    return "shard count: " + std::to_string(a.count) + " vs " + std::to_string(b.count);
  return FirstDifference(a.options, b.options, "options");
}

namespace {
std::string ReadWhole(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path, "", "cannot be read");
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

ShardRecord ReadShardRecord(const std::string& path) {
  return ShardRecord::FromJson(nlohmann::json::parse(ReadWhole(path), nullptr, false), path);
}
}  // namespace

void WriteOrCheckShardRecord(const std::string& dir, const std::string& data_file,
                             const ShardRecord& record) {
  const std::string path = (fs::path(dir) / "shard.json").string();
  if (fs::exists(path)) {
    const ShardRecord before = ReadShardRecord(path);
    const std::string diff = ShardDifference(before, record);
    if (!diff.empty() || before.index != record.index)
      throw InputError(path, "",
                       "this output directory holds another run (" +
                           (diff.empty() ? "shard index " + std::to_string(before.index) : diff) +
                           "); use a new --out or delete it");
    return;
  }
  if (fs::exists(fs::path(dir) / data_file))
    throw InputError((fs::path(dir) / data_file).string(), "",
                     "holds results without a shard record (shard.json), so they cannot be "
                     "checked against these options; use a new --out");
  fs::create_directories(dir);
  WriteFileAtomically(path, record.ToJson().dump(1) + "\n");
}

std::optional<ShardRecord> CheckShardSet(const std::vector<std::string>& data_files,
                                         bool allow_partial, std::vector<int>* out_indices) {
  std::optional<ShardRecord> first;
  std::string first_where;
  std::set<int> indices;
  int unrecorded = 0;
  for (const auto& file : data_files) {
    const fs::path record_path = fs::path(file).parent_path() / "shard.json";
    if (!fs::exists(record_path)) {
      ++unrecorded;
      continue;
    }
    const ShardRecord r = ReadShardRecord(record_path.string());
    if (!first) {
      first = r;
      first_where = record_path.string();
    } else if (const std::string d = ShardDifference(*first, r); !d.empty()) {
      throw InputError(record_path.string(), "",
                       "was made by a different run than " + first_where + " (" + d +
                           "); shards of different options or code versions are not merged");
    }
    if (!indices.insert(r.index).second)
      throw InputError(record_path.string(), "shard",
                       "shard " + std::to_string(r.index) + " is given twice");
  }
  if (first && unrecorded > 0)
    throw InputError("merge", "",
                     std::to_string(unrecorded) +
                         " input(s) have no shard record (shard.json) and cannot be checked "
                         "against the others");
  if (first && !allow_partial) {
    std::string missing;
    for (int i = 0; i < first->count; ++i)
      if (!indices.count(i)) missing += (missing.empty() ? "" : ", ") + std::to_string(i);
    if (!missing.empty())
      throw InputError("merge", "",
                       "shard(s) " + missing + " of " + std::to_string(first->count) +
                           " are missing (resubmit them, or --partial to merge what is there)");
  }
  if (!first && !data_files.empty())
    std::cerr << "warning: the inputs have no shard records (shard.json): options and code "
                 "versions were not checked\n";
  if (out_indices) out_indices->assign(indices.begin(), indices.end());
  return first;
}

bool BenchOptions::IsValid(std::string* error) const {
  if (families.empty()) return Fail(error, "families must not be empty");
  if (trials < 1 || trials > 100000) return Fail(error, "trials must be in [1, 100000]");
  if (iterations < 1 || iterations > 20) return Fail(error, "iterations must be in [1, 20]");
  if (methods.empty()) return Fail(error, "methods must not be empty");
  if (width < 32 || height < 24 || width > 4096 || height > 4096)
    return Fail(error, "width x height must be within [32 x 24, 4096 x 4096] px");
  if (!(0 <= min_visible && min_visible <= max_visible && max_visible <= 1))
    return Fail(error, "need 0 <= min_visible <= max_visible <= 1");
  if (!(0 <= max_visible_surface && max_visible_surface <= 1))
    return Fail(error, "need 0 <= max_visible_surface <= 1");
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count)
    return Fail(error, "shard must be i/n with 0 <= i < n");
  std::set<std::string> labels;
  for (const auto& m : methods)
    if (!labels.insert(m.Label()).second)
      return Fail(error, "method " + m.Label() + " given twice");
  if (!person_preset.empty()) {
    BodyPreset p;
    if (!BodyPresetFromString(person_preset, &p))
      return Fail(error, "person_preset \"" + person_preset +
                             "\" is not a body preset (core/body/body_presets.h)");
  }
  return shell.IsValid(error) && elevation.IsValid(error) && scorers.IsValid(error) &&
         extraction.IsValid(error) && detector.IsValid(error) && hog.IsValid(error) &&
         causes.IsValid(error);
}

bool AlignmentAblationOptions::IsValid(std::string* error) const {
  if (trials < 1 || trials > 100000) return Fail(error, "trials must be in [1, 100000]");
  if (!(0 <= min_visible && min_visible <= max_visible && max_visible <= 1))
    return Fail(error, "need 0 <= min_visible <= max_visible <= 1");
  if (width < 32 || height < 24) return Fail(error, "image too small");
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count)
    return Fail(error, "shard must be i/n with 0 <= i < n");
  return extraction.IsValid(error);
}

// ---------------------------------------------------------------------- CSV --

std::string BenchCsvHeader() {
  return "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
         "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,seconds_observe,"
         "detector,success_model,success_hog,hog_boxes,predicted_r_vis,walk_m,cause,end";
}

std::string ToCsvLine(const BenchRow& r) {
  std::ostringstream s;
  s << r.family << ',' << r.env << ',' << r.seed << ',' << r.trial << ',' << r.method << ','
    << r.iteration << ',' << (r.success ? 1 : 0) << ',' << Num(r.area) << ',' << Num(r.r_vis) << ','
    << r.n_visible << ',' << (r.mpvpe_mm >= 0 ? Num(r.mpvpe_mm) : "") << ',' << r.n_candidates
    << ',' << r.n_reachable << ',' << r.n_in_obstacle << ',' << r.chosen << ','
    << (r.in_collision ? 1 : 0) << ',' << Num(r.seconds_plan, 4) << ',' << Num(r.seconds_observe, 4)
    << ',' << r.detector << ',' << (r.success_model ? 1 : 0) << ','
    << (r.success_hog >= 0 ? std::to_string(r.success_hog) : "") << ','
    << (r.hog_boxes >= 0 ? std::to_string(r.hog_boxes) : "") << ','
    << (r.predicted_r_vis >= 0 ? Num(r.predicted_r_vis) : "") << ','
    << (r.walk_m >= 0 ? Num(r.walk_m, 4) : "") << ',' << r.cause << ",1";
  return s.str();
}

std::vector<BenchRow> ReadBenchCsv(const std::string& path, int* skipped) {
  std::vector<BenchRow> rows;
  int bad = 0;
  std::ifstream in(path);
  if (!in) throw InputError(path, "", "cannot open the bench CSV");
  std::string line;
  if (!std::getline(in, line) || (line != BenchCsvHeader() && line != kBenchHeaderV1 &&
                                  line != kBenchHeaderV2 && line != kBenchHeaderV3))
    throw InputError(path, "header", "not a bench CSV (expected \"" + BenchCsvHeader() + "\")");
  const bool v1 = line == kBenchHeaderV1, v2 = line == kBenchHeaderV2, v3 = line == kBenchHeaderV3;
  const int columns = v1   ? kBenchColumnsV1
                      : v2 ? kBenchColumnsV2
                      : v3 ? kBenchColumnsV3
                           : kBenchColumns;
  while (std::getline(in, line)) {
    const auto f = SplitCsv(line);
    // The trailing "end" column guards against torn lines.
    if (static_cast<int>(f.size()) != columns || f.back() != "1") {
      ++bad;
      continue;
    }
    try {
      BenchRow r;
      r.family = f[0];
      r.env = std::stoi(f[1]);
      r.seed = static_cast<uint32_t>(std::stoul(f[2]));
      r.trial = std::stoi(f[3]);
      r.method = f[4];
      r.iteration = std::stoi(f[5]);
      r.success = f[6] == "1";
      r.area = std::stod(f[7]);
      r.r_vis = std::stod(f[8]);
      r.n_visible = std::stoi(f[9]);
      r.mpvpe_mm = f[10].empty() ? -1 : std::stod(f[10]);
      r.n_candidates = std::stoi(f[11]);
      r.n_reachable = std::stoi(f[12]);
      r.n_in_obstacle = std::stoi(f[13]);
      r.chosen = std::stoi(f[14]);
      r.in_collision = f[15] == "1";
      r.seconds_plan = std::stod(f[16]);
      r.seconds_observe = std::stod(f[17]);
      if (v1) {
        r.success_model = r.success;
      } else {
        if (f[18] != "model" && f[18] != "hog") throw std::invalid_argument(f[18]);
        r.detector = f[18];
        r.success_model = f[19] == "1";
        r.success_hog = f[20].empty() ? -1 : std::stoi(f[20]);
        r.hog_boxes = f[21].empty() ? -1 : std::stoi(f[21]);
      }
      if (!v1 && !v2) {
        r.predicted_r_vis = f[22].empty() ? -1 : std::stod(f[22]);
        r.walk_m = f[23].empty() ? -1 : std::stod(f[23]);
      }
      if (!v1 && !v2 && !v3) {
        StepCause cause;
        if (!FromString(f[24], &cause)) throw std::invalid_argument(f[24]);
        r.cause = f[24];
      }
      rows.push_back(r);
    } catch (const std::exception&) {
      ++bad;
    }
  }
  if (skipped) *skipped = bad;
  return rows;
}

std::vector<BenchRow> Deduplicated(const std::vector<BenchRow>& rows) {
  std::map<std::tuple<std::string, int, std::string, int>, BenchRow> by_key;
  for (const auto& r : rows) by_key[{r.family, r.trial, r.method, r.iteration}] = r;
  std::vector<BenchRow> out;
  for (auto& [k, r] : by_key) out.push_back(r);
  return out;
}

std::vector<TrialId> ShardTrials(const BenchOptions& o) {
  std::vector<TrialId> out;
  int g = 0;
  for (SceneFamily f : o.families)
    for (int t = 0; t < o.trials; ++t, ++g)
      if (g % o.shard_count == o.shard_index) out.push_back({f, t, g});
  return out;
}

// --------------------------------------------------------------------- loop --

std::vector<BenchRow> RunTrial(const BenchOptions& o, const TrialId& id) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("bench options", "", error);
  std::vector<BenchRow> rows;
  TrialScene ts = MakeTrialScene(id.family, id.trial, o.seed, o.width, o.height, o.min_visible,
                                 o.max_visible, o.max_visible_surface, o.person_preset);
  if (!ts.sim) return rows;  // no scene with a view in the band (rare): no rows
  const MeshVertices truth = TruthVertices(*ts.sim);
  const SimObservation ob0 = ts.sim->Observe(ts.view.pose, 0, SubSeed(ts.seed, 7000));
  const ViewEstimate est0 = Estimate(ob0, *ts.sim, truth, o.extraction, o.estimator);
  for (const auto& m : o.methods) {
    auto r = RunMethodLoop(o, ts, id.family, id.trial, m, ob0, est0, truth);
    rows.insert(rows.end(), r.begin(), r.end());
  }
  return rows;
}

cv::Mat TruthPersonMask(const SimObservation& ob) {
  const auto it = ob.capture.extra_files.find("truth/instance_mask.png");
  if (it == ob.capture.extra_files.end()) return cv::Mat();
  const std::vector<uchar> bytes(it->second.begin(), it->second.end());
  const cv::Mat ids = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  if (ids.empty() || ids.type() != CV_16UC1)
    throw RuntimeError("truth/instance_mask.png is not a 16-bit PNG");
  return ids == kSimPersonInstanceId;
}

HogDetectionResult DetectHog(const SimObservation& ob, const HogDetectorOptions& options) {
  return DetectPersonHog(ob.capture.rgb, TruthPersonMask(ob), options);
}

int RunBenchmark(const BenchOptions& o, const std::string& csv_path,
                 const std::function<void(const BenchProgress&)>& progress) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("bench options", "", error);
  // Resume: complete (family, trial, method) units already in the file.
  std::set<std::tuple<std::string, int, std::string>> done;
  if (fs::exists(csv_path)) {
    {
      // Cut a torn last line (interrupted write) so appends start clean.
      std::ifstream in(csv_path, std::ios::binary);
      std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      const auto last_nl = all.find_last_of('\n');
      const size_t keep = last_nl == std::string::npos ? 0 : last_nl + 1;
      if (keep != all.size()) fs::resize_file(csv_path, keep);
    }
    if (fs::file_size(csv_path) == 0) {
      std::ofstream(csv_path) << BenchCsvHeader() << "\n";
    } else {
      const std::vector<BenchRow> old_rows = ReadBenchCsv(csv_path);
      // Rows of another detector setting would be mixed into one summary.
      const std::string deciding = DecidingDetector(o);
      const bool want_hog = o.success_detector != SuccessDetector::kModel;
      for (const auto& r : old_rows)
        if (r.detector != deciding || (r.success_hog >= 0) != want_hog)
          throw InputError(csv_path, "detector",
                           "was written with another --detector setting (rows decided by \"" +
                               r.detector + "\", HOG " + (r.success_hog >= 0 ? "run" : "not run") +
                               "); rerun with that setting or use another --out");
      std::map<std::tuple<std::string, int, std::string>, std::set<int>> its;
      for (const auto& r : old_rows) its[{r.family, r.trial, r.method}].insert(r.iteration);
      for (const auto& [k, s] : its)
        if (static_cast<int>(s.size()) == o.iterations + 1) done.insert(k);
      // A file with the older header is rewritten in the current format
      // before rows are appended to it.
      std::ifstream in(csv_path);
      std::string header;
      std::getline(in, header);
      if (header != BenchCsvHeader()) {
        std::string text = BenchCsvHeader() + "\n";
        for (const auto& r : old_rows) text += ToCsvLine(r) + "\n";
        WriteFileAtomically(csv_path, text);
      }
    }
  } else {
    if (fs::path(csv_path).has_parent_path())
      fs::create_directories(fs::path(csv_path).parent_path());
    std::ofstream out(csv_path);
    if (!out) throw InputError(csv_path, "", "cannot create the bench CSV");
    out << BenchCsvHeader() << "\n";
  }
  const std::vector<TrialId> trials = ShardTrials(o);
  BenchProgress p;
  p.total = trials.size() * o.methods.size();
  for (const auto& t : trials)
    for (const auto& m : o.methods) p.done += done.count({ToString(t.family), t.trial, m.Label()});
  if (progress) progress(p);
  int ran = 0;
  std::ofstream out(csv_path, std::ios::app);
  for (const auto& t : trials) {
    BenchOptions todo = o;
    todo.methods.clear();
    for (const auto& m : o.methods)
      if (!done.count({ToString(t.family), t.trial, m.Label()})) todo.methods.push_back(m);
    if (todo.methods.empty()) continue;
    const std::vector<BenchRow> rows = RunTrial(todo, t);
    // One write per method unit, flushed: an interruption loses at most the
    // unit in flight.
    for (const auto& m : todo.methods) {
      std::string block;
      for (const auto& r : rows)
        if (r.method == m.Label()) block += ToCsvLine(r) + "\n";
      out << block << std::flush;
      ++ran;
      ++p.done;
      p.label =
          std::string(ToString(t.family)) + " trial " + std::to_string(t.trial) + " " + m.Label();
      if (progress) progress(p);
    }
  }
  return ran;
}

// ------------------------------------------------------------------ summary --

std::vector<MethodSummary> Summarize(const std::vector<BenchRow>& all_rows) {
  const std::vector<BenchRow> rows = Deduplicated(all_rows);
  std::map<std::pair<std::string, std::string>, std::map<int, std::vector<const BenchRow*>>> groups;
  for (const auto& r : rows) groups[{r.family, r.method}][r.iteration].push_back(&r);
  std::vector<MethodSummary> out;
  for (const auto& [key, by_it] : groups) {
    MethodSummary s;
    s.family = key.first;
    s.method = key.second;
    const int max_it = by_it.rbegin()->first;
    s.iterations.resize(max_it + 1);
    std::set<int> trials;
    std::set<std::string> detectors;
    for (const auto& [it, rs] : by_it) {
      IterationStat& st = s.iterations[it];
      int succ = 0, succ_model = 0, succ_hog = 0, n_hog = 0;
      std::vector<double> a, rv, mp;
      double cand = 0, reach = 0, obst = 0;
      for (const BenchRow* r : rs) {
        trials.insert(r->trial);
        detectors.insert(r->detector);
        if (it >= 1) {
          ++s.cause_steps;
          if (!r->cause.empty()) {
            ++s.caused_steps;
            ++s.causes[r->cause];
          } else if (!r->success || r->in_collision) {
            ++s.cause_unrecorded;
          }
        }
        succ += r->success;
        succ_model += r->success_model;
        if (r->success_hog >= 0) {
          ++n_hog;
          succ_hog += r->success_hog;
          ++st.hog_steps;
          const bool h = r->success_hog == 1;
          st.hog_both += h && r->success_model;
          st.hog_model_only += !h && r->success_model;
          st.hog_only += h && !r->success_model;
        }
        a.push_back(r->area);
        rv.push_back(r->r_vis);
        if (r->mpvpe_mm >= 0) mp.push_back(r->mpvpe_mm);
        cand += r->n_candidates;
        reach += r->n_reachable;
        obst += r->n_in_obstacle;
      }
      st.success = WilsonCi(succ, static_cast<int>(rs.size()));
      st.success_model = WilsonCi(succ_model, static_cast<int>(rs.size()));
      st.success_hog = WilsonCi(succ_hog, n_hog);
      st.area = MeanCi(a, 0, 1);
      st.r_vis = MeanCi(rv, 0, 1);
      st.mpvpe_mm = MeanCi(mp, 0, std::numeric_limits<double>::infinity());
      st.candidates = cand / rs.size();
      st.reachable_share = cand > 0 ? reach / cand : 0;
      st.in_obstacle_share = cand > 0 ? obst / cand : 0;
    }
    s.trials = static_cast<int>(trials.size());
    s.detector = detectors.size() == 1 ? *detectors.begin() : "mixed";
    for (int it = 1; it <= max_it; ++it) {
      const IterationStat& st = s.iterations[it];
      if (st.success_hog.n > 0 &&
          (s.peak_success_hog.n == 0 || st.success_hog.mean > s.peak_success_hog.mean))
        s.peak_success_hog = st.success_hog, s.peak_success_hog_it = it;
      if (it == 1 || st.success.mean > s.peak_success.mean)
        s.peak_success = st.success, s.peak_success_it = it;
      if (it == 1 || st.area.mean > s.peak_area.mean) s.peak_area = st.area, s.peak_area_it = it;
      if (it == 1 || st.r_vis.mean > s.peak_r_vis.mean)
        s.peak_r_vis = st.r_vis, s.peak_r_vis_it = it;
    }
    out.push_back(s);
  }
  return out;
}

bool CauseApplies(StepCause cause, const MethodSummary& m) {
  const auto has = [&](StepCause c) {
    const auto it = m.causes.find(ToString(c));
    return it != m.causes.end() && it->second > 0;
  };
  const bool elevation =
      m.method.size() >= 10 && m.method.compare(m.method.size() - 10, 10, ":elevation") == 0;
  switch (cause) {
    case StepCause::kPitchMissed:
      return elevation || has(cause);
    case StepCause::kBorder:
      return elevation || has(cause);  // shell: free cameras by default, no base
    case StepCause::kDetectorFailed:
      return m.detector != "model" || has(cause);
    default:
      return true;
  }
}

namespace {
std::string CauseMarkdown(const std::vector<MethodSummary>& summary) {
  bool any = false;
  int unrecorded = 0;
  for (const auto& m : summary) {
    any |= m.caused_steps > 0;
    unrecorded += m.cause_unrecorded;
  }
  if (!any) return "";
  std::ostringstream s;
  s << "\nWhy steps fail (iterations 1-K; app/experiments/step_cause.h): the steps whose view "
       "was not detected or whose pose was in collision, one cause each from ground truth, in "
       "priority order; count (share of those steps). n/a: the cause cannot occur in this mode.\n\n"
       "| family | method | steps | failed or collided |";
  for (StepCause c : AllStepCauses()) s << ' ' << ToString(c) << " |";
  s << "\n|---|---|---|---|";
  for (size_t i = 0; i < AllStepCauses().size(); ++i) s << "---|";
  s << "\n";
  for (const auto& m : summary) {
    const int failed = m.caused_steps;
    s << "| " << m.family << " | " << m.method << " | " << m.cause_steps << " | " << failed << " |";
    for (StepCause c : AllStepCauses()) {
      if (!CauseApplies(c, m)) {
        s << " n/a |";
        continue;
      }
      const auto it = m.causes.find(ToString(c));
      const int n = it == m.causes.end() ? 0 : it->second;
      s << ' ' << n;
      if (failed > 0) s << " (" << std::lround(100.0 * n / failed) << " %)";
      s << " |";
    }
    s << "\n";
  }
  if (unrecorded > 0)
    s << "\n"
      << unrecorded
      << " failing or colliding steps have no cause (rows written before the cause column).\n";
  return s.str();
}
}  // namespace

std::string SummaryMarkdown(const std::vector<MethodSummary>& summary) {
  std::ostringstream s;
  std::set<std::string> detectors;
  bool any_hog = false;
  for (const auto& m : summary) {
    detectors.insert(m.detector);
    for (const auto& st : m.iterations) any_hog |= st.success_hog.n > 0;
  }
  std::string deciding;
  for (const auto& d : detectors) deciding += (deciding.empty() ? "" : ", ") + d;
  s << "Success detector: " << deciding
    << (detectors.count("model")
            ? " (model = the visibility-based detector model: person mask written, >= 3 "
              "oracle-visible keypoints, A >= 0.2 %)"
            : "")
    << (detectors.count("hog")
            ? " (hog = OpenCV HOG people detector on the rendered RGB, matched to the "
              "ground-truth mask box)"
            : "")
    << "; it also gates A and R_vis."
    << (any_hog && !detectors.count("hog") ? " HOG also ran (table below)." : "") << "\n\n";
  s << "Peak over iterations 1-K of the mean (%, 95 % CI; @k = iteration of the peak).\n\n";
  s << "| family | method | trials | keypoint visibility R_vis | normalized area A | success rate "
       "| "
       "iteration-0 success |\n|---|---|---|---|---|---|---|\n";
  for (const auto& m : summary) {
    s << "| " << m.family << " | " << m.method << " | " << m.trials << " | " << Pct(m.peak_r_vis)
      << " @" << m.peak_r_vis_it << " | " << Pct(m.peak_area) << " @" << m.peak_area_it << " | "
      << Pct(m.peak_success) << " @" << m.peak_success_it << " | "
      << (m.iterations.empty() ? std::string("-") : Pct(m.iterations[0].success)) << " |\n";
  }
  s << "\nPer iteration (mean): success / A / R_vis / MPVPE mm / candidates / reachable share / "
       "in-obstacle share\n\n| family | method | it | success | A | R_vis | MPVPE mm | cand | "
       "reach | "
       "in obst |\n|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : summary)
    for (size_t it = 0; it < m.iterations.size(); ++it) {
      const auto& st = m.iterations[it];
      s << "| " << m.family << " | " << m.method << " | " << it << " | " << std::fixed
        << std::setprecision(1) << 100 * st.success.mean << " | " << std::setprecision(2)
        << 100 * st.area.mean << " | " << std::setprecision(1) << 100 * st.r_vis.mean << " | "
        << std::setprecision(0) << st.mpvpe_mm.mean << " | " << st.candidates << " | "
        << std::setprecision(2) << st.reachable_share << " | " << st.in_obstacle_share << " |\n";
    }
  if (any_hog) {
    s << "\nHOG people detector vs the detector model, over every step with both verdicts "
         "(iterations "
         "0-K): success rates, agreement (same verdict) and the peak HOG success over 1-K.\n\n"
         "| family | method | steps | model success | HOG success | agreement | both | model only "
         "| HOG only | "
         "peak HOG success |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& m : summary) {
      int n = 0, both = 0, model_only = 0, hog_only = 0;
      for (const auto& st : m.iterations) {
        n += st.hog_steps;
        both += st.hog_both;
        model_only += st.hog_model_only;
        hog_only += st.hog_only;
      }
      if (n == 0) continue;
      s << "| " << m.family << " | " << m.method << " | " << n << " | " << std::fixed
        << std::setprecision(1) << 100.0 * (both + model_only) / n << " | "
        << 100.0 * (both + hog_only) / n << " | " << 100.0 * (n - model_only - hog_only) / n
        << " | " << both << " | " << model_only << " | " << hog_only << " | "
        << Pct(m.peak_success_hog) << " @" << m.peak_success_hog_it << " |\n";
    }
  }
  s << CauseMarkdown(summary);
  return s.str();
}

nlohmann::ordered_json SummaryJson(const std::vector<MethodSummary>& summary) {
  nlohmann::ordered_json j = nlohmann::ordered_json::array();
  for (const auto& m : summary) {
    nlohmann::ordered_json its = nlohmann::ordered_json::array();
    for (const auto& st : m.iterations)
      its.push_back({{"success", StatJson(st.success)},
                     {"area", StatJson(st.area)},
                     {"r_vis", StatJson(st.r_vis)},
                     {"mpvpe_mm", StatJson(st.mpvpe_mm)},
                     {"success_model", StatJson(st.success_model)},
                     {"success_hog", StatJson(st.success_hog)},
                     {"hog_confusion",
                      {{"steps", st.hog_steps},
                       {"both", st.hog_both},
                       {"model_only", st.hog_model_only},
                       {"hog_only", st.hog_only}}},
                     {"candidates", st.candidates},
                     {"reachable_share", st.reachable_share},
                     {"in_obstacle_share", st.in_obstacle_share}});
    j.push_back({{"family", m.family},
                 {"method", m.method},
                 {"trials", m.trials},
                 {"detector", m.detector},
                 {"peak",
                  {{"r_vis", StatJson(m.peak_r_vis)},
                   {"r_vis_iteration", m.peak_r_vis_it},
                   {"area", StatJson(m.peak_area)},
                   {"area_iteration", m.peak_area_it},
                   {"success", StatJson(m.peak_success)},
                   {"success_iteration", m.peak_success_it},
                   {"success_hog", StatJson(m.peak_success_hog)},
                   {"success_hog_iteration", m.peak_success_hog_it}}},
                 {"causes",
                  [&] {
                    nlohmann::ordered_json counts;
                    for (StepCause c : AllStepCauses()) {
                      const auto it = m.causes.find(ToString(c));
                      if (!CauseApplies(c, m))
                        counts[ToString(c)] = nullptr;  // n/a in this mode
                      else
                        counts[ToString(c)] = it == m.causes.end() ? 0 : it->second;
                    }
                    return nlohmann::ordered_json{{"steps", m.cause_steps},
                                                  {"failed_or_collided", m.caused_steps},
                                                  {"unrecorded", m.cause_unrecorded},
                                                  {"counts", counts}};
                  }()},
                 {"iterations", its}});
  }
  return j;
}

std::string MetricPlotSvg(const std::vector<MethodSummary>& summary, const std::string& metric) {
  // Our own minimal SVG: one panel per family, one polyline per method.
  std::vector<std::string> families;
  for (const auto& m : summary)
    if (std::find(families.begin(), families.end(), m.family) == families.end())
      families.push_back(m.family);
  auto value = [&](const IterationStat& st) {
    return metric == "success" ? st.success.mean : metric == "area" ? st.area.mean : st.r_vis.mean;
  };
  double ymax = 0;
  int xmax = 1;
  for (const auto& m : summary) {
    xmax = std::max<int>(xmax, static_cast<int>(m.iterations.size()) - 1);
    for (const auto& st : m.iterations) ymax = std::max(ymax, value(st));
  }
  ymax = metric == "area" ? std::max(0.01, std::ceil(ymax * 100 / 2) * 2 / 100) : 1.0;
  const int pw = 380, ph = 260, ml = 55, mt = 35, mb = 40, gap = 30;
  const int W = ml + static_cast<int>(families.size()) * (pw + gap) + 150, H = mt + ph + mb;
  const char* colors[] = {"#d62728", "#1f77b4", "#2ca02c", "#9467bd",
                          "#ff7f0e", "#8c564b", "#e377c2"};
  const std::string title = metric == "success" ? "Success rate"
                            : metric == "area"  ? "Normalized target area A"
                                                : "Keypoint visibility R_vis";
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" "
       "fill=\"white\"/>\n";
  std::vector<std::string> methods;
  for (const auto& m : summary)
    if (std::find(methods.begin(), methods.end(), m.method) == methods.end())
      methods.push_back(m.method);
  for (size_t f = 0; f < families.size(); ++f) {
    const int x0 = ml + static_cast<int>(f) * (pw + gap), y0 = mt;
    auto X = [&](double it) { return x0 + it / xmax * pw; };
    auto Y = [&](double v) { return y0 + ph - v / ymax * ph; };
    s << "<text x=\"" << x0 + pw / 2 << "\" y=\"" << y0 - 12
      << "\" text-anchor=\"middle\" font-weight=\"bold\">" << title << " — " << families[f]
      << "</text>\n";
    s << "<rect x=\"" << x0 << "\" y=\"" << y0 << "\" width=\"" << pw << "\" height=\"" << ph
      << "\" fill=\"none\" stroke=\"#444\"/>\n";
    for (int k = 0; k <= 5; ++k) {
      const double v = ymax * k / 5;
      s << "<line x1=\"" << x0 << "\" x2=\"" << x0 + pw << "\" y1=\"" << Y(v) << "\" y2=\"" << Y(v)
        << "\" stroke=\"#ddd\"/>\n<text x=\"" << x0 - 6 << "\" y=\"" << Y(v) + 4
        << "\" text-anchor=\"end\">" << std::fixed << std::setprecision(metric == "area" ? 1 : 0)
        << 100 * v << "</text>\n";
    }
    for (int it = 0; it <= xmax; ++it)
      s << "<text x=\"" << X(it) << "\" y=\"" << y0 + ph + 16 << "\" text-anchor=\"middle\">" << it
        << "</text>\n";
    s << "<text x=\"" << x0 + pw / 2 << "\" y=\"" << y0 + ph + 34
      << "\" text-anchor=\"middle\">iteration</text>\n";
    for (const auto& m : summary) {
      if (m.family != families[f]) continue;
      const size_t ci = std::find(methods.begin(), methods.end(), m.method) - methods.begin();
      s << "<polyline fill=\"none\" stroke-width=\"2\" stroke=\"" << colors[ci % 7]
        << "\" points=\"";
      for (size_t it = 0; it < m.iterations.size(); ++it)
        s << X(it) << "," << Y(value(m.iterations[it])) << " ";
      s << "\"/>\n";
      for (size_t it = 0; it < m.iterations.size(); ++it)
        s << "<circle cx=\"" << X(it) << "\" cy=\"" << Y(value(m.iterations[it]))
          << "\" r=\"3\" fill=\"" << colors[ci % 7] << "\"/>\n";
    }
  }
  const int lx = ml + static_cast<int>(families.size()) * (pw + gap);
  for (size_t ci = 0; ci < methods.size(); ++ci) {
    const int ly = mt + 10 + static_cast<int>(ci) * 20;
    s << "<line x1=\"" << lx << "\" x2=\"" << lx + 20 << "\" y1=\"" << ly << "\" y2=\"" << ly
      << "\" stroke=\"" << colors[ci % 7] << "\" stroke-width=\"2\"/><text x=\"" << lx + 26
      << "\" y=\"" << ly + 4 << "\">" << methods[ci] << "</text>\n";
  }
  s << "<text x=\"12\" y=\"" << mt + ph / 2 << "\" transform=\"rotate(-90 12 " << mt + ph / 2
    << ")\" text-anchor=\"middle\">%</text>\n</svg>\n";
  return s.str();
}

void WriteFileAtomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw RuntimeError("cannot write " + tmp);
    out << text;
    if (!out) throw RuntimeError("write failed: " + tmp);
  }
  fs::rename(tmp, path);
}

double SpearmanCorrelation(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.size() < 2) return 0;
  auto ranks = [](const std::vector<double>& v) {
    std::vector<size_t> order(v.size());
    for (size_t i = 0; i < v.size(); ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](size_t x, size_t y) { return v[x] < v[y]; });
    std::vector<double> r(v.size());
    for (size_t i = 0; i < order.size();) {
      size_t j = i;
      while (j + 1 < order.size() && v[order[j + 1]] == v[order[i]]) ++j;
      for (size_t k = i; k <= j; ++k) r[order[k]] = 0.5 * double(i + j) + 1;  // average rank
      i = j + 1;
    }
    return r;
  };
  const std::vector<double> ra = ranks(a), rb = ranks(b);
  const double n = double(a.size());
  double ma = 0, mb = 0;
  for (size_t i = 0; i < ra.size(); ++i) ma += ra[i] / n, mb += rb[i] / n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - ma) * (rb[i] - mb);
    saa += (ra[i] - ma) * (ra[i] - ma);
    sbb += (rb[i] - mb) * (rb[i] - mb);
  }
  return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
}

std::vector<PredictionCalibration> CalibratePredictions(const std::vector<BenchRow>& rows) {
  std::map<std::pair<std::string, std::string>, std::vector<const BenchRow*>> groups;
  for (const BenchRow& r : rows)
    if (r.iteration > 0) groups[{r.family, r.method}].push_back(&r);
  std::vector<PredictionCalibration> out;
  for (const auto& [key, list] : groups) {
    PredictionCalibration c;
    c.family = key.first;
    c.method = key.second;
    std::vector<double> pred, obs, walks;
    c.bins.resize(5);
    for (int b = 0; b < 5; ++b) c.bins[b].lo = 0.2 * b, c.bins[b].hi = 0.2 * (b + 1);
    int within = 0;
    for (const BenchRow* r : list) {
      if (r->walk_m >= 0) walks.push_back(r->walk_m);
      if (r->predicted_r_vis < 0) continue;
      const double o = r->n_visible / double(kNumCocoKeypoints);
      pred.push_back(r->predicted_r_vis);
      obs.push_back(o);
      within += std::abs(std::lround(r->predicted_r_vis * kNumCocoKeypoints) - r->n_visible) <= 2;
      CalibrationBin& bin = c.bins[std::min(4, static_cast<int>(r->predicted_r_vis / 0.2))];
      ++bin.n;
      bin.mean_predicted += r->predicted_r_vis;
      bin.mean_observed += o;
    }
    c.n = static_cast<int>(pred.size());
    for (size_t i = 0; i < pred.size(); ++i) {
      c.mean_predicted += pred[i] / c.n;
      c.mean_observed += obs[i] / c.n;
      c.mean_abs_error += std::abs(pred[i] - obs[i]) / c.n;
    }
    c.share_within_2 = c.n ? double(within) / c.n : 0;
    c.spearman = SpearmanCorrelation(pred, obs);
    for (CalibrationBin& bin : c.bins)
      if (bin.n) bin.mean_predicted /= bin.n, bin.mean_observed /= bin.n;
    c.walks = static_cast<int>(walks.size());
    if (!walks.empty()) {
      std::sort(walks.begin(), walks.end());
      for (double w : walks) c.walk_mean_m += w / walks.size();
      c.walk_median_m = walks.size() % 2
                            ? walks[walks.size() / 2]
                            : 0.5 * (walks[walks.size() / 2 - 1] + walks[walks.size() / 2]);
    }
    out.push_back(std::move(c));
  }
  return out;
}

std::string CalibrationMarkdown(const std::vector<PredictionCalibration>& calibration) {
  std::ostringstream s;
  s << "Predicted R_vis of the chosen view (from the plan, before the move: "
       "core/planning/body_visibility.h) against the oracle's after the move (visible COCO "
       "keypoints / 17, detected or not), over every step with a prediction; and the walk to "
       "the chosen base (core/planning/walk.h).\n\n"
    << "| family | method | steps | Spearman | mean predicted | mean observed | mean abs error "
       "| keypoints within 2 | walks | walk mean m | walk median m |\n"
    << "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& c : calibration) {
    s << "| " << c.family << " | " << c.method << " | " << c.n << " | ";
    if (c.n) {
      s << std::fixed << std::setprecision(3) << c.spearman << " | " << c.mean_predicted << " | "
        << c.mean_observed << " | " << c.mean_abs_error << " | " << std::setprecision(1)
        << 100 * c.share_within_2 << " % | ";
    } else {
      s << "- | - | - | - | - | ";
    }
    s << c.walks << " | ";
    if (c.walks)
      s << std::fixed << std::setprecision(2) << c.walk_mean_m << " | " << c.walk_median_m
        << " |\n";
    else
      s << "- | - |\n";
    s.unsetf(std::ios::floatfield);
  }
  s << "\nCalibration (predicted R_vis bin: steps, mean predicted -> mean observed):\n\n";
  for (const auto& c : calibration) {
    if (!c.n) continue;
    s << "- " << c.family << ", " << c.method << ":";
    for (const auto& b : c.bins) {
      if (!b.n) continue;
      s << " [" << std::fixed << std::setprecision(1) << b.lo << ", " << b.hi << "): " << b.n
        << ", " << std::setprecision(2) << b.mean_predicted << " -> " << b.mean_observed << ";";
    }
    s.unsetf(std::ios::floatfield);
    s << "\n";
  }
  return s.str();
}

std::string CalibrationPlotSvg(const std::vector<PredictionCalibration>& calibration) {
  std::vector<std::string> families;
  for (const auto& c : calibration)
    if (std::find(families.begin(), families.end(), c.family) == families.end())
      families.push_back(c.family);
  const int W = 300, H = 300, pad = 40;
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\""
    << W * std::max<size_t>(1, families.size()) << "\" height=\"" << H + 40
    << "\" font-family=\"sans-serif\" font-size=\"11\">\n";
  const char* colours[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"};
  for (size_t f = 0; f < families.size(); ++f) {
    const int x0 = static_cast<int>(f) * W + pad, y0 = pad / 2, side = W - 2 * pad + 20;
    auto X = [&](double v) { return x0 + v * side; };
    auto Y = [&](double v) { return y0 + (1 - v) * side; };
    s << "<rect x=\"" << x0 << "\" y=\"" << y0 << "\" width=\"" << side << "\" height=\"" << side
      << "\" fill=\"none\" stroke=\"#999\"/>\n"
      << "<line x1=\"" << X(0) << "\" y1=\"" << Y(0) << "\" x2=\"" << X(1) << "\" y2=\"" << Y(1)
      << "\" stroke=\"#bbb\" stroke-dasharray=\"4 3\"/>\n"
      << "<text x=\"" << x0 << "\" y=\"" << y0 + side + 28 << "\">" << families[f]
      << ": observed (y) vs predicted (x) R_vis</text>\n";
    int k = 0;
    for (const auto& c : calibration) {
      if (c.family != families[f] || !c.n) continue;
      const char* col = colours[k % 6];
      std::string path;
      for (const auto& b : c.bins) {
        if (!b.n) continue;
        path += (path.empty() ? "M" : " L") + Num(X(b.mean_predicted), 5) + " " +
                Num(Y(b.mean_observed), 5);
        s << "<circle cx=\"" << X(b.mean_predicted) << "\" cy=\"" << Y(b.mean_observed) << "\" r=\""
          << 2 + std::min(6.0, std::sqrt(double(b.n)) / 2) << "\" fill=\"" << col << "\"/>\n";
      }
      if (!path.empty())
        s << "<path d=\"" << path << "\" fill=\"none\" stroke=\"" << col << "\"/>\n";
      s << "<text x=\"" << x0 + 4 << "\" y=\"" << y0 + 14 + 13 * k << "\" fill=\"" << col << "\">"
        << c.method << " (n " << c.n << ", rho " << Num(c.spearman, 2) << ")</text>\n";
      ++k;
    }
  }
  s << "</svg>\n";
  return s.str();
}

void WriteBenchReports(const std::vector<BenchRow>& rows, const std::string& dir) {
  fs::create_directories(dir);
  const auto calibration = CalibratePredictions(rows);
  WriteFileAtomically((fs::path(dir) / "calibration.md").string(),
                      CalibrationMarkdown(calibration));
  WriteFileAtomically((fs::path(dir) / "calibration.svg").string(),
                      CalibrationPlotSvg(calibration));
  const auto summary = Summarize(rows);
  WriteFileAtomically((fs::path(dir) / "summary.md").string(), SummaryMarkdown(summary));
  WriteFileAtomically((fs::path(dir) / "summary.json").string(),
                      SummaryJson(summary).dump(1) + "\n");
  for (const std::string m : {"success", "area", "r_vis"})
    WriteFileAtomically((fs::path(dir) / (m + ".svg")).string(), MetricPlotSvg(summary, m));
}

// ---------------------------------------------------------------- ablation --

Distribution Describe(std::vector<double> v) {
  Distribution d;
  d.n = static_cast<int>(v.size());
  if (v.empty()) return d;
  std::sort(v.begin(), v.end());
  auto q = [&](double p) {
    const double pos = p * (v.size() - 1);
    const size_t i = static_cast<size_t>(std::floor(pos));
    const double f = pos - i;
    return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
  };
  double sum = 0;
  for (double x : v) sum += x;
  d.mean = sum / v.size();
  d.q25 = q(0.25);
  d.median = q(0.5);
  d.q75 = q(0.75);
  d.min = v.front();
  d.max = v.back();
  return d;
}

std::vector<AlignmentAblationRow> RunAlignmentAblation(
    const AlignmentAblationOptions& o, const std::function<void(const BenchProgress&)>& progress) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("alignment ablation options", "", error);
  std::vector<AlignmentAblationRow> rows;
  BenchProgress p;
  p.total = static_cast<size_t>((o.trials - o.shard_index + o.shard_count - 1) / o.shard_count);
  for (int t = 0; t < o.trials; ++t) {
    if (t % o.shard_count != o.shard_index) continue;
    TrialScene ts =
        MakeTrialScene(o.family, t, o.seed, o.width, o.height, o.min_visible, o.max_visible, 1.0);
    ++p.done;
    p.label = "trial " + std::to_string(t);
    if (progress) progress(p);
    if (!ts.sim) continue;
    const SimObservation ob = ts.sim->Observe(ts.view.pose, 0, SubSeed(ts.seed, 7000));
    if (!ob.capture.human) continue;
    const MeshVertices truth = TruthVertices(*ts.sim);
    ExtractionOptions eo = o.extraction;
    eo.alignment.mode = AlignmentMode::kPart;
    const ExtractionResult ex = ExtractFromCapture(ob.capture, ts.sim->body_model(), eo).extraction;
    AlignmentAblationRow r;
    r.trial = t;
    r.env = ts.env;
    r.seed = ts.seed;
    r.keypoint_visibility = ob.keypoints.fraction();
    r.n_parts = static_cast<int>(ob.capture.human->parts.size());
    r.n_target_points = static_cast<int>(ex.state.target_points_in_world.size());
    r.mpvpe_unaligned_mm = MpvpeMm(ex.estimate_in_world, truth);
    // The same inputs through AlignMesh in both modes, timed alone.
    AlignmentInput ai;
    ai.vertices_in_world = ex.estimate_in_world;
    ai.faces = ex.faces;
    ai.part_vertices = ex.part_vertices;
    ai.target_in_world = ex.state.target_points_in_world;
    ai.camera_in_world = ob.capture.world_from_camera().translation();
    ai.camera = ob.capture.camera;
    ai.world_from_camera = ob.capture.world_from_camera();
    AlignmentOptions part = eo.alignment, full = eo.alignment;
    part.mode = AlignmentMode::kPart;
    full.mode = AlignmentMode::kFull;
    auto t0 = Clock::now();
    const AlignmentResult rp = AlignMesh(ai, part);
    r.seconds_part = Since(t0);
    t0 = Clock::now();
    const AlignmentResult rf = AlignMesh(ai, full);
    r.seconds_full = Since(t0);
    AlignmentOptions guess_only = eo.alignment;
    guess_only.mode = AlignmentMode::kNone;
    const AlignmentResult rg = AlignMesh(ai, guess_only);
    r.mpvpe_guess_mm = MpvpeMm(rg.aligned_vertices, truth);
    r.part_fell_back = ex.part_vertices.empty();
    r.mpvpe_part_mm = MpvpeMm(rp.aligned_vertices, truth);
    r.mpvpe_full_mm = MpvpeMm(rf.aligned_vertices, truth);
    r.preset = ts.sim->human().pose_name;
    // 2. No estimate: the plan path's step 1 fits the body model instead.
    Capture without_estimate = ob.capture;
    without_estimate.human.reset();
    try {
      const TargetExtraction fitted =
          ExtractFromCapture(without_estimate, ts.sim->body_model(), eo);
      r.mpvpe_template_mm = MpvpeMm(fitted.extraction.aligned_in_world, truth);
      if (fitted.template_fit && !fitted.template_fit->fit.hypotheses.empty()) {
        const TemplateHypothesis& best = fitted.template_fit->fit.hypotheses.front();
        r.mpvpe_template_fit_mm = MpvpeMm(best.vertices_in_world, truth);
        r.template_preset = best.preset;
        r.seconds_template = fitted.template_fit->fit.seconds;
        for (const TemplateHypothesis& h : fitted.template_fit->fit.hypotheses) {
          const double mm = MpvpeMm(h.vertices_in_world, truth);
          if (mm >= 0 &&
              (std::isnan(r.mpvpe_template_kept_min_mm) || mm < r.mpvpe_template_kept_min_mm))
            r.mpvpe_template_kept_min_mm = mm;
        }
      }
    } catch (const InputError&) {
      // No one found or no points there: the row keeps NaN template columns.
    }
    rows.push_back(r);
  }
  return rows;
}

namespace {
constexpr int kAlignColumnsV1 = 13;  // before the preset and template columns
constexpr int kAlignColumns = 19;
const char* kAlignHeaderV1 =
    "trial,env,seed,keypoint_visibility,n_parts,n_target_points,mpvpe_unaligned_mm,"
    "mpvpe_guess_mm,mpvpe_full_mm,mpvpe_part_mm,seconds_full,seconds_part,part_fell_back";
const char* kAlignHeaderTemplate =
    ",preset,mpvpe_template_mm,mpvpe_template_fit_mm,template_preset,seconds_template,"
    "mpvpe_template_kept_min_mm";

// NaN is written as an empty field and read back as NaN.
std::string NumOrEmpty(double v, int digits = 6) { return std::isnan(v) ? "" : Num(v, digits); }
double NumOrNan(const std::string& field) {
  return field.empty() ? std::numeric_limits<double>::quiet_NaN() : std::stod(field);
}
}  // namespace

std::string AlignmentAblationCsv(const std::vector<AlignmentAblationRow>& rows) {
  std::ostringstream s;
  s << kAlignHeaderV1 << kAlignHeaderTemplate << "\n";
  for (const auto& r : rows)
    s << r.trial << ',' << r.env << ',' << r.seed << ',' << Num(r.keypoint_visibility) << ','
      << r.n_parts << ',' << r.n_target_points << ',' << Num(r.mpvpe_unaligned_mm) << ','
      << Num(r.mpvpe_guess_mm) << ',' << Num(r.mpvpe_full_mm) << ',' << Num(r.mpvpe_part_mm) << ','
      << Num(r.seconds_full, 4) << ',' << Num(r.seconds_part, 4) << ','
      << (r.part_fell_back ? 1 : 0) << ',' << r.preset << ',' << NumOrEmpty(r.mpvpe_template_mm)
      << ',' << NumOrEmpty(r.mpvpe_template_fit_mm) << ',' << r.template_preset << ','
      << NumOrEmpty(r.seconds_template, 4) << ',' << NumOrEmpty(r.mpvpe_template_kept_min_mm)
      << "\n";
  return s.str();
}

nlohmann::json AlignmentAblationOptionsJson(const AlignmentAblationOptions& o) {
  return {{"trials", o.trials},
          {"seed", o.seed},
          {"family", ToString(o.family)},
          {"visible_band", {o.min_visible, o.max_visible}},
          {"width", o.width},
          {"height", o.height},
          {"extraction", ExtractionOptionsToJson(o.extraction)}};
}

std::vector<AlignmentAblationRow> ReadAlignmentAblationCsv(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw InputError(path, "", "cannot be read");
  std::string line;
  std::getline(f, line);
  if (!line.empty() && line.back() == '\r') line.pop_back();
  const std::string current = std::string(kAlignHeaderV1) + kAlignHeaderTemplate;
  int columns = 0;
  if (line == current)
    columns = kAlignColumns;
  else if (line == kAlignHeaderV1)
    columns = kAlignColumnsV1;
  else
    throw InputError(path, "header", "is not an alignment ablation CSV (alignment.csv)");
  std::vector<AlignmentAblationRow> rows;
  for (int n = 2; std::getline(f, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::vector<std::string> c = SplitCsv(line);
    if (static_cast<int>(c.size()) != columns)
      throw InputError(path, "line " + std::to_string(n),
                       "must have " + std::to_string(columns) + " columns");
    try {
      AlignmentAblationRow r;
      r.trial = std::stoi(c[0]);
      r.env = std::stoi(c[1]);
      r.seed = static_cast<std::uint32_t>(std::stoul(c[2]));
      r.keypoint_visibility = std::stod(c[3]);
      r.n_parts = std::stoi(c[4]);
      r.n_target_points = std::stoi(c[5]);
      r.mpvpe_unaligned_mm = std::stod(c[6]);
      r.mpvpe_guess_mm = std::stod(c[7]);
      r.mpvpe_full_mm = std::stod(c[8]);
      r.mpvpe_part_mm = std::stod(c[9]);
      r.seconds_full = std::stod(c[10]);
      r.seconds_part = std::stod(c[11]);
      r.part_fell_back = c[12] == "1";
      if (columns == kAlignColumns) {
        r.preset = c[13];
        r.mpvpe_template_mm = NumOrNan(c[14]);
        r.mpvpe_template_fit_mm = NumOrNan(c[15]);
        r.template_preset = c[16];
        r.seconds_template = NumOrNan(c[17]);
        r.mpvpe_template_kept_min_mm = NumOrNan(c[18]);
      }
      rows.push_back(r);
    } catch (const std::exception&) {
      throw InputError(path, "line " + std::to_string(n), "has a value that is not a number");
    }
  }
  return rows;
}

std::string VisibleShareBand(double keypoint_visibility) {
  // 1e-9: a share of exactly k/10 belongs to the band it opens.
  const int lo = static_cast<int>(std::floor(keypoint_visibility * 10 + 1e-9));
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << lo / 10.0 << '-' << (lo + 1) / 10.0;
  return s.str();
}

namespace {

// The pose a preset name stands for: "random(sitting)" is "sitting".
std::string BasePreset(const std::string& name) {
  const size_t open = name.find('(');
  if (open == std::string::npos || name.back() != ')') return name;
  return name.substr(open + 1, name.size() - open - 2);
}

// Means of one group of ablation rows, with the template fit paired against
// part-aware ICP on the captures where the fit ran.
void GroupLine(std::ostringstream& s, const std::string& name,
               const std::vector<const AlignmentAblationRow*>& group) {
  std::vector<double> un, part, tmpl, fit, diff;
  int same_preset = 0, fitted = 0;
  for (const AlignmentAblationRow* r : group) {
    un.push_back(r->mpvpe_unaligned_mm);
    part.push_back(r->mpvpe_part_mm);
    if (r->template_failed()) continue;
    ++fitted;
    tmpl.push_back(r->mpvpe_template_mm);
    if (!std::isnan(r->mpvpe_template_fit_mm)) fit.push_back(r->mpvpe_template_fit_mm);
    diff.push_back(r->mpvpe_template_mm - r->mpvpe_part_mm);
    same_preset += r->template_preset == BasePreset(r->preset);
  }
  const double inf = std::numeric_limits<double>::infinity();
  const MetricStat d = MeanCi(diff, -inf, inf);
  s << "| " << name << " | " << group.size() << " | " << Describe(un).mean << " | "
    << Describe(part).mean << " | " << fitted << " | ";
  if (fitted == 0) {
    s << "- | - | - | - |\n";
    return;
  }
  s << Describe(tmpl).mean << " | ";
  if (fit.empty())
    s << "-";
  else
    s << Describe(fit).mean;
  s << " | " << std::showpos << d.mean << " [" << d.lo << ", " << d.hi << "]" << std::noshowpos
    << " | " << same_preset << "/" << fitted << " |\n";
}

}  // namespace

std::string AlignmentAblationMarkdown(const std::vector<AlignmentAblationRow>& rows) {
  std::vector<double> un, guess, full, part, tf, tp, tmpl, fit, kept, tt;
  int part_better_full = 0, part_better_un = 0, failed = 0, template_better_part = 0;
  for (const auto& r : rows) {
    un.push_back(r.mpvpe_unaligned_mm);
    guess.push_back(r.mpvpe_guess_mm);
    full.push_back(r.mpvpe_full_mm);
    part.push_back(r.mpvpe_part_mm);
    tf.push_back(1000 * r.seconds_full);
    tp.push_back(1000 * r.seconds_part);
    part_better_full += r.mpvpe_part_mm < r.mpvpe_full_mm;
    part_better_un += r.mpvpe_part_mm < r.mpvpe_unaligned_mm;
    if (r.template_failed()) {
      ++failed;
      continue;
    }
    tmpl.push_back(r.mpvpe_template_mm);
    if (!std::isnan(r.mpvpe_template_fit_mm)) fit.push_back(r.mpvpe_template_fit_mm);
    if (!std::isnan(r.mpvpe_template_kept_min_mm)) kept.push_back(r.mpvpe_template_kept_min_mm);
    if (!std::isnan(r.seconds_template)) tt.push_back(1000 * r.seconds_template);
    template_better_part += r.mpvpe_template_mm < r.mpvpe_part_mm;
  }
  std::ostringstream s;
  s << std::fixed << std::setprecision(1);
  s << "| estimate | n | mean | q25 | median | q75 | min | max "
       "|\n|---|---|---|---|---|---|---|---|\n";
  auto line = [&](const char* name, const std::vector<double>& v) {
    const Distribution d = Describe(v);
    s << "| " << name << " | " << d.n << " | " << d.mean << " | " << d.q25 << " | " << d.median
      << " | " << d.q75 << " | " << d.min << " | " << d.max << " |\n";
  };
  line("unaligned estimate (MPVPE mm)", un);
  line("initial guess only, no ICP (MPVPE mm)", guess);
  line("full-mesh ICP (MPVPE mm)", full);
  line("part-mesh ICP (MPVPE mm)", part);
  line("no estimate: template fit, before ICP (MPVPE mm)", fit);
  line("no estimate: template fit + ICP, the plan path (MPVPE mm)", tmpl);
  line("no estimate: best kept hypothesis, oracle, before ICP (MPVPE mm)", kept);
  line("AlignMesh full (ms)", tf);
  line("AlignMesh part (ms)", tp);
  line("template fit (ms)", tt);
  s << "\npart < full in " << part_better_full << "/" << rows.size()
    << " captures; part < unaligned in " << part_better_un << "/" << rows.size() << ".\n";
  s << "\nWithout the estimate, the plan path found no one or no points in " << failed << "/"
    << rows.size() << " captures (no template row); template fit + ICP < part-mesh ICP in "
    << template_better_part << "/" << (rows.size() - failed) << ".\n";

  // By true pose preset and by visible share, in name order.
  std::map<std::string, std::vector<const AlignmentAblationRow*>> by_preset, by_band;
  std::vector<const AlignmentAblationRow*> all;
  for (const auto& r : rows) {
    by_preset[r.preset.empty() ? "(unknown)" : r.preset].push_back(&r);
    by_band[VisibleShareBand(r.keypoint_visibility)].push_back(&r);
    all.push_back(&r);
  }
  const char* columns =
      " | n | unaligned | part-mesh ICP | n fitted | template + ICP | template before ICP | "
      "template + ICP − part, 95 % CI | fit's preset = truth |\n"
      "|---|---|---|---|---|---|---|---|---|\n";
  s << "\nMean MPVPE (mm) by true pose preset; the difference is paired per capture where the "
       "fit ran.\n\n| preset"
    << columns;
  for (const auto& [name, group] : by_preset) GroupLine(s, name, group);
  GroupLine(s, "all", all);
  s << "\nMean MPVPE (mm) by visible share (oracle-visible COCO keypoints / 17).\n\n| visible"
    << columns;
  for (const auto& [name, group] : by_band) GroupLine(s, name, group);
  GroupLine(s, "all", all);
  return s.str();
}

}  // namespace oanbv
