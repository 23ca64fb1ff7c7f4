#include "app/experiments/sweep.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/pipeline/plan_path.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"

namespace oanbv {
namespace {

bool Fail(std::string* error, const std::string& m) {
  if (error) *error = m;
  return false;
}

}  // namespace

bool SweepOptions::IsValid(std::string* error) const {
  if (families.empty()) return Fail(error, "families must not be empty");
  if (trials < 2 || trials > 100000) return Fail(error, "trials must be in [2, 100000]");
  if (width < 32 || height < 24) return Fail(error, "image too small");
  if (!(0 <= min_visible && min_visible <= max_visible && max_visible <= 1))
    return Fail(error, "need 0 <= min_visible <= max_visible <= 1");
  if (!(0 <= max_visible_surface && max_visible_surface <= 1))
    return Fail(error, "need 0 <= max_visible_surface <= 1");
  if (min_keypoints < 0 || min_keypoints > kNumCocoKeypoints)
    return Fail(error, "min_keypoints must be in [0, 17]");
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count)
    return Fail(error, "shard must be i/n with 0 <= i < n");
  return elevation.IsValid(error) && evaluator.IsValid(error) && extraction.IsValid(error);
}

nlohmann::json SweepOptionsJson(const SweepOptions& o) {
  nlohmann::json families = nlohmann::json::array();
  for (SceneFamily f : o.families) families.push_back(ToString(f));
  const EvaluatorOptions& e = o.evaluator;
  return {{"families", families},
          {"trials", o.trials},
          {"seed", o.seed},
          {"width", o.width},
          {"height", o.height},
          {"visible_band", {o.min_visible, o.max_visible}},
          {"max_visible_surface", o.max_visible_surface},
          {"elevation",
           {{"positions", o.elevation.num_positions},
            {"pitches", o.elevation.num_pitches},
            {"min_target_distance", o.elevation.min_target_distance},
            {"start_search_radius", o.elevation.start_search_radius}}},
          {"evaluator",
           {{"point_radius", e.point_radius},
            {"footprint_px", {e.min_footprint_px, e.max_footprint_px}},
            {"tau", {e.tau_abs, e.tau_rel}},
            {"eye", ToString(e.eye)},
            {"occluders", ToString(e.occluders)}}},
          {"extraction", ExtractionOptionsToJson(o.extraction)},
          {"min_keypoints", o.min_keypoints}};
}

std::vector<SweepCandidate> RunSweepTrials(
    const SweepOptions& o, const std::function<void(const BenchProgress&)>& progress) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("sweep options", "", error);
  std::vector<SweepCandidate> out;
  BenchProgress p;
  const int all = static_cast<int>(o.families.size()) * o.trials;
  p.total = static_cast<size_t>((all - o.shard_index + o.shard_count - 1) / o.shard_count);
  int global = 0;
  for (SceneFamily family : o.families) {
    for (int t = 0; t < o.trials; ++t, ++global) {
      if (global % o.shard_count != o.shard_index) continue;
      ++p.done;
      p.label = std::string(ToString(family)) + " trial " + std::to_string(t);
      // The benchmark loop's first scene seed of this trial.
      const uint32_t seed0 = TrialSeed(o.seed, family, t, 0);
      SimulatorOptions so;
      so.scene.family = family;
      so.scene.env = t % kNumSubEnvironments;
      so.scene.seed = seed0;
      so.sensor.camera.width = o.width;
      so.sensor.camera.height = o.height;
      so.initial_view.min_visible = o.min_visible;
      so.initial_view.max_visible = o.max_visible;
      so.initial_view.max_visible_surface = o.max_visible_surface;
      so.write_scene_meshes = false;
      Simulator sim(so);
      const InitialView iv = sim.SampleInitialView(seed0);
      if (progress) progress(p);
      if (!iv.found) continue;
      const SimObservation ob = sim.Observe(iv.pose, 0, SubSeed(seed0, 7000));
      if (!ob.capture.human || !ob.capture.elevation) continue;
      const ExtractionResult ex =
          ExtractFromCapture(ob.capture, sim.body_model(), o.extraction).extraction;
      GeneratorInput gi;
      gi.target_centroid_in_world = ex.state.target_centroid_in_world;
      gi.world_from_base = ob.capture.world_from_base;
      gi.robot = RobotFromCapture(ob.capture);
      gi.elevation = &*ob.capture.elevation;
      const CandidateSet cs = GenerateElevationCandidates(gi, o.elevation, SubSeed(seed0, 101));
      const EvaluationResult ev =
          ScoreCandidates(ex.state, cs.candidates, ob.capture.camera, o.evaluator);
      VisibilityOptions vo;
      vo.min_range = sim.options().sensor.camera.min_range;
      vo.max_range = sim.options().sensor.camera.max_range;
      for (size_t i = 0; i < cs.candidates.size(); ++i) {
        const auto& c = cs.candidates[i];
        const auto& s = ev.scores[i];
        if (!c.reachable || s.n_in == 0) continue;
        const KeypointVisibility kv =
            sim.oracle().Keypoints(ob.capture.camera, c.world_from_camera, vo);
        SweepCandidate sc;
        sc.trial = global;
        sc.family = ToString(family);
        sc.candidate = static_cast<int>(i);
        sc.S_v = s.S_v;
        sc.S_a = s.S_a;
        sc.S_o = s.S_o;
        sc.r_vis = kv.n_visible >= o.min_keypoints ? kv.fraction() : 0.0;
        out.push_back(sc);
      }
    }
  }
  return out;
}

SweepResult SweepWeights(const std::vector<SweepCandidate>& candidates, double step) {
  if (!(step > 0 && step <= 0.5) || std::abs(1.0 / step - std::round(1.0 / step)) > 1e-6)
    throw InputError("--step", "", "must be in (0, 0.5] and divide 1 (e.g. 0.02, 0.01)");
  SweepResult r;
  r.step = step;
  std::map<int, std::vector<const SweepCandidate*>> by_trial;
  for (const auto& c : candidates) by_trial[c.trial].push_back(&c);
  r.trials = static_cast<int>(by_trial.size());
  const int n = static_cast<int>(std::lround(1.0 / step));
  double best_snr = -1;
  double paper_dist = 1e9;
  for (int io = 0; io <= n; ++io)
    for (int ia = 0; ia + io <= n; ++ia) {
      SweepCell cell;
      cell.w_o = io * step;
      cell.w_a = ia * step;
      cell.w_v = std::max(0.0, 1.0 - cell.w_o - cell.w_a);
      std::vector<double> v;
      for (const auto& [t, cs] : by_trial) {
        const SweepCandidate* best = nullptr;
        double bs = -1;
        for (const auto* c : cs) {
          const double s = cell.w_v * c->S_v + cell.w_a * c->S_a + cell.w_o * c->S_o;  // Eq. (2)
          if (s > bs) bs = s, best = c;
        }
        if (best) v.push_back(best->r_vis);
      }
      double sum = 0;
      for (double x : v) sum += x;
      cell.mean = v.empty() ? 0 : sum / v.size();
      double var = 0;
      for (double x : v) var += (x - cell.mean) * (x - cell.mean);
      cell.std = v.size() > 1 ? std::sqrt(var / (v.size() - 1)) : 0;
      // Equal R_vis in every trial (std at rounding level) is degenerate: SNR 0.
      cell.snr = cell.std > 1e-9 ? cell.mean / cell.std : 0;
      r.cells.push_back(cell);
      if (cell.snr > best_snr) best_snr = cell.snr, r.best = cell;
      const double d = std::hypot(cell.w_o - kDefaultWo, cell.w_a - kDefaultWa);
      if (d < paper_dist) paper_dist = d, r.paper = cell;
    }
  return r;
}

std::string SweepCandidatesCsv(const std::vector<SweepCandidate>& cs) {
  std::ostringstream s;
  s.precision(8);
  s << "trial,family,candidate,S_v,S_a,S_o,r_vis\n";
  for (const auto& c : cs)
    s << c.trial << ',' << c.family << ',' << c.candidate << ',' << c.S_v << ',' << c.S_a << ','
      << c.S_o << ',' << c.r_vis << "\n";
  return s.str();
}

std::vector<SweepCandidate> ReadSweepCandidatesCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "", "cannot open");
  std::string line;
  std::getline(in, line);
  if (line != "trial,family,candidate,S_v,S_a,S_o,r_vis")
    throw InputError(path, "header", "not a sweep CSV");
  std::vector<SweepCandidate> out;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string f[7];
    for (auto& x : f) std::getline(ss, x, ',');
    try {
      out.push_back({std::stoi(f[0]), f[1], std::stoi(f[2]), std::stod(f[3]), std::stod(f[4]),
                     std::stod(f[5]), std::stod(f[6])});
    } catch (const std::exception&) {
      throw InputError(path, "row", "malformed line \"" + line + "\"");
    }
  }
  return out;
}

std::string SweepGridCsv(const SweepResult& r) {
  std::ostringstream s;
  s.precision(6);
  s << "w_v,w_a,w_o,mean_r_vis,std_r_vis,snr\n";
  for (const auto& c : r.cells)
    s << c.w_v << ',' << c.w_a << ',' << c.w_o << ',' << c.mean << ',' << c.std << ',' << c.snr
      << "\n";
  return s.str();
}

void WriteSweepHeatmap(const SweepResult& r, const std::string& png_path) {
  const int n = static_cast<int>(std::lround(1.0 / r.step));
  const int cell = std::max(4, 500 / (n + 1));
  const int ml = 60, mb = 50, mt = 30, mr = 90;
  const int W = ml + (n + 1) * cell + mr, H = mt + (n + 1) * cell + mb;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double lo = 1e9, hi = -1e9;
  for (const auto& c : r.cells) lo = std::min(lo, c.snr), hi = std::max(hi, c.snr);
  if (hi <= lo) hi = lo + 1;
  cv::Mat ramp(1, 256, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = static_cast<uint8_t>(i);
  cv::Mat colors;
  cv::applyColorMap(ramp, colors, cv::COLORMAP_VIRIDIS);
  auto px = [&](double w_o, double w_a) {
    return cv::Point(ml + static_cast<int>(std::lround(w_o / r.step)) * cell,
                     mt + (n - static_cast<int>(std::lround(w_a / r.step))) * cell);
  };
  for (const auto& c : r.cells) {
    const int k = std::clamp(static_cast<int>(255 * (c.snr - lo) / (hi - lo)), 0, 255);
    const cv::Vec3b col = colors.at<cv::Vec3b>(0, k);
    const cv::Point p = px(c.w_o, c.w_a);
    cv::rectangle(img, cv::Rect(p.x, p.y, cell, cell), cv::Scalar(col[0], col[1], col[2]),
                  cv::FILLED);
  }
  const cv::Point b = px(r.best.w_o, r.best.w_a) + cv::Point(cell / 2, cell / 2);
  cv::drawMarker(img, b, cv::Scalar(0, 0, 255), cv::MARKER_STAR, 3 * cell, 2);
  const cv::Point q = px(kDefaultWo, kDefaultWa) + cv::Point(cell / 2, cell / 2);
  cv::circle(img, q, 2 * cell, cv::Scalar(255, 255, 255), 2);
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  for (int k = 0; k <= 10; k += 2) {
    const double w = k / 10.0;
    cv::putText(img, cv::format("%.1f", w), cv::Point(px(w, 0).x, H - mb + 20), font, 0.4,
                cv::Scalar(0, 0, 0));
    cv::putText(img, cv::format("%.1f", w), cv::Point(10, px(0, w).y + cell), font, 0.4,
                cv::Scalar(0, 0, 0));
  }
  cv::putText(img, "w_o", cv::Point(W / 2 - 20, H - 10), font, 0.5, cv::Scalar(0, 0, 0));
  cv::putText(img, "w_a", cv::Point(5, mt - 10), font, 0.5, cv::Scalar(0, 0, 0));
  cv::putText(img,
              cv::format("SNR best %.2f at (w_v,w_a,w_o)=(%.2f,%.2f,%.2f) [star]; paper "
                         "(%.2f,%.2f,%.2f) [circle] %.2f",
                         r.best.snr, r.best.w_v, r.best.w_a, r.best.w_o, kDefaultWv, kDefaultWa,
                         kDefaultWo, r.paper.snr),
              cv::Point(ml, 18), font, 0.38, cv::Scalar(0, 0, 0));
  for (int i = 0; i < 256; ++i) {
    const cv::Vec3b col = colors.at<cv::Vec3b>(0, i);
    const int y = mt + (n + 1) * cell - (i * (n + 1) * cell) / 256;
    cv::line(img, cv::Point(W - mr + 20, y), cv::Point(W - mr + 40, y),
             cv::Scalar(col[0], col[1], col[2]));
  }
  cv::putText(img, cv::format("%.2f", hi), cv::Point(W - mr + 42, mt + 10), font, 0.4,
              cv::Scalar(0, 0, 0));
  cv::putText(img, cv::format("%.2f", lo), cv::Point(W - mr + 42, mt + (n + 1) * cell), font, 0.4,
              cv::Scalar(0, 0, 0));
  if (!cv::imwrite(png_path, img)) throw RuntimeError("cannot write " + png_path);
}

}  // namespace oanbv
