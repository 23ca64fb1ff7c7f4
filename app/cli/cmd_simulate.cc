// `oanbv simulate` — procedural occluded-person captures.
//
//   oanbv simulate --family indoor --env 3 --seed 7 --out DIR
//   oanbv simulate --family outdoor --env rubble_field --seed 0 --count 20 --out DIR
//   oanbv simulate --from-capture DIR --base-pose x,y,yaw --pitch a --out DIR2
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "core/geometry/error.h"
#include "datasets/bag/bag_import.h"
#include "datasets/capture.h"
#include "datasets/simulator.h"

namespace oanbv::app {
namespace {

struct SimulateArgs {
  std::string family = "indoor";
  std::string env = "0";
  uint32_t seed = 0;
  int count = 1;
  std::string out;
  int width = 640, height = 480;
  double min_visible = 0.10, max_visible = 0.60;
  std::string pose_source = "preset";
  std::string preset;
  std::string body_model;
  bool no_scene_meshes = false;
  bool overwrite = false;
  bool json = false;
  bool quiet = false;
  // Re-observation.
  std::string bag;  // also write the capture as a ROS 2 bag (MCAP)
  std::string from_capture;
  std::string base_pose;  // "x,y,yaw"
  double pitch = 0.0;
};

SimulatorOptions ToOptions(const SimulateArgs& a) {
  SimulatorOptions o;
  if (!SceneFamilyFromString(a.family, &o.scene.family))
    throw InputError("--family", "",
                     "must be \"indoor\" or \"outdoor\" (got \"" + a.family + "\")");
  if (!SubEnvironmentFromString(o.scene.family, a.env, &o.scene.env)) {
    std::string names;
    for (const auto& n : SubEnvironmentNames(o.scene.family))
      names += (names.empty() ? "" : ", ") + n;
    throw InputError("--env", "", "must be 0-14 or one of: " + names + " (got \"" + a.env + "\")");
  }
  o.scene.seed = a.seed;
  o.sensor.camera.width = a.width;
  o.sensor.camera.height = a.height;
  o.initial_view.min_visible = a.min_visible;
  o.initial_view.max_visible = a.max_visible;
  if (!PoseSourceFromString(a.pose_source, &o.human.pose_source))
    throw InputError("--pose-source", "", "must be \"preset\" or \"random\"");
  o.human.preset = a.preset;
  o.body_model_path = a.body_model;
  o.write_scene_meshes = !a.no_scene_meshes;
  std::string error;
  if (!o.IsValid(&error)) throw InputError("simulate", "", error);
  return o;
}

nlohmann::ordered_json ObservationJson(const SimObservation& ob, const std::string& dir) {
  return {{"capture", dir},
          {"view_index", ob.view_index},
          {"pose",
           {{"x", ob.pose.x}, {"y", ob.pose.y}, {"yaw", ob.pose.yaw}, {"pitch", ob.pose.pitch}}},
          {"keypoints_visible", ob.keypoints.n_visible},
          {"keypoint_visibility", ob.keypoints.fraction()},
          {"normalized_area", ob.normalized_area},
          {"visible_vertex_fraction", ob.visible_vertex_fraction},
          {"oracle_mask_agreement", ob.agreement.visible_rate()},
          {"person_detected", ob.person_detected},
          {"pose_in_collision", ob.pose_in_collision},
          {"seconds", ob.seconds}};
}

void Progress(int done, int total, const std::string& label, double seconds) {
  const int width = 30;
  const int filled = total > 0 ? done * width / total : width;
  std::cerr << "\r[" << std::string(filled, '#') << std::string(width - filled, '.') << "] " << done
            << "/" << total << " " << label << " (" << std::fixed << std::setprecision(1) << seconds
            << " s)"
            << "\x1b[K" << std::flush;
  if (done == total) std::cerr << "\n";
}

// The capture as a ROS 2 bag with the importer's default topics
// (datasets/bag/bag_import.h), so `oanbv import` gives it back.
void CheckBagTarget(const SimulateArgs& a) {
  if (!a.bag.empty() && std::filesystem::exists(a.bag) && !a.overwrite)
    throw InputError("--bag", "", a.bag + " already exists (pass --overwrite to replace it)");
}

void WriteBag(const Capture& capture, const SimulateArgs& a) {
  bag::WriteCaptureBag(capture, a.bag);
  if (!a.json)
    std::cout << "wrote " << a.bag << " (ROS 2 bag, MCAP; `oanbv import " << a.bag
              << " --out DIR` gives the capture back)\n";
}

int RunGenerate(const SimulateArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  if (a.count < 1 || a.count > 100000) throw InputError("--count", "", "must be in [1, 100000]");
  if (!a.bag.empty() && a.count != 1)
    throw InputError("--bag", "", "writes one capture's bag: use it without --count");
  CheckBagTarget(a);
  SimulatorOptions base = ToOptions(a);
  const WriteOptions wo{a.overwrite};
  nlohmann::ordered_json results = nlohmann::ordered_json::array();
  int failures = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < a.count; ++i) {
    SimulatorOptions o = base;
    o.scene.seed = a.seed + static_cast<uint32_t>(i);
    std::ostringstream name;
    name << ToString(o.scene.family) << "-" << std::setw(2) << std::setfill('0') << o.scene.env
         << "-s" << std::setw(6) << o.scene.seed;
    const std::string dir = a.count == 1 ? a.out : a.out + "/" + name.str();
    const SimulateResult r = SimulateCapture(o);
    if (!r.ok) {
      ++failures;
      if (a.count == 1 || !a.quiet)
        std::cerr << (a.count > 1 ? "\n" : "") << name.str() << ": " << r.message << "\n";
      results.push_back({{"capture", nullptr}, {"seed", o.scene.seed}, {"error", r.message}});
    } else {
      WriteCapture(r.observation.capture, dir, wo);
      if (!a.bag.empty()) WriteBag(r.observation.capture, a);
      results.push_back(ObservationJson(r.observation, dir));
      if (a.count == 1 && !a.json) {
        std::cout << "wrote " << dir << "\n  " << r.message << "\n  "
                  << ObservationSummary(r.observation) << "\n";
      }
    }
    if (a.count > 1 && !a.quiet)
      Progress(i + 1, a.count, name.str(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  if (a.json)
    std::cout << (a.count == 1 ? results[0] : results).dump(2) << "\n";
  else if (a.count > 1)
    std::cout << "wrote " << (a.count - failures) << "/" << a.count << " captures under " << a.out
              << (failures
                      ? " (" + std::to_string(failures) + " without an initial view in the band)"
                      : "")
              << "\n";
  return failures == 0 ? kExitOk : kExitRuntime;
}

int RunReobserve(const SimulateArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  if (a.base_pose.empty())
    throw InputError("--base-pose", "", "is required with --from-capture (x,y,yaw)");
  std::vector<double> v;
  std::stringstream ss(a.base_pose);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      v.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw InputError("--base-pose", "",
                       "must be three numbers x,y,yaw (m, m, rad); got \"" + a.base_pose + "\"");
    }
  }
  if (v.size() != 3)
    throw InputError("--base-pose", "", "must be three numbers x,y,yaw (m, m, rad)");
  CheckBagTarget(a);
  ReobserveOptions ro;
  ro.pose = {v[0], v[1], v[2], a.pitch};
  const SimObservation ob = Reobserve(a.from_capture, ro);
  WriteCapture(ob.capture, a.out, WriteOptions{a.overwrite});
  if (!a.bag.empty()) WriteBag(ob.capture, a);
  if (a.json)
    std::cout << ObservationJson(ob, a.out).dump(2) << "\n";
  else
    std::cout << "wrote " << a.out << "\n  " << ObservationSummary(ob) << "\n";
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "simulate",
      "Generate simulated occluded-person captures, or re-observe one from a new robot pose");
  auto a = std::make_shared<SimulateArgs>();
  cmd->add_option("--family", a->family, "Scene family: indoor | outdoor")->capture_default_str();
  cmd->add_option("--env", a->env, "Sub-environment: 0-14 or its name")->capture_default_str();
  cmd->add_option("--seed", a->seed, "Scene seed (batch: first seed)")->capture_default_str();
  cmd->add_option("--count", a->count, "Number of captures (seeds seed..seed+N-1) under --out")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "Output capture directory (batch: parent directory)");
  cmd->add_option("--width", a->width, "Image width, px (fx scales with it)")
      ->capture_default_str();
  cmd->add_option("--height", a->height, "Image height, px")->capture_default_str();
  cmd->add_option("--min-visible", a->min_visible,
                  "Initial view: lowest share of COCO keypoints visible")
      ->capture_default_str();
  cmd->add_option("--max-visible", a->max_visible,
                  "Initial view: highest share of COCO keypoints visible")
      ->capture_default_str();
  cmd->add_option("--pose-source", a->pose_source, "Person pose: preset | random")
      ->capture_default_str();
  cmd->add_option("--preset", a->preset, "Force a body preset (e.g. lying_side)");
  cmd->add_option("--body-model", a->body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL or the open model)");
  cmd->add_flag("--no-scene-meshes", a->no_scene_meshes, "Do not write truth/scene.glb");
  cmd->add_flag("--overwrite", a->overwrite, "Replace existing capture directories");
  cmd->add_option("--bag", a->bag,
                  "Also write the capture as a ROS 2 bag (MCAP, zstd) with the default topics of "
                  "`oanbv import` (docs/BAGS.md)");
  cmd->add_flag("--json", a->json, "Print the result as JSON");
  cmd->add_flag("--quiet", a->quiet, "No progress bar");
  cmd->add_option("--from-capture", a->from_capture,
                  "Re-observe the scene of this simulated capture");
  cmd->add_option("--base-pose", a->base_pose, "Re-observation robot pose x,y,yaw (m, m, rad)");
  cmd->add_option("--pitch", a->pitch, "Re-observation body pitch, rad (positive = nose down)")
      ->capture_default_str();
  cmd->callback([a, action] {
    *action = [a] { return a->from_capture.empty() ? RunGenerate(*a) : RunReobserve(*a); };
  });
}

}  // namespace
OANBV_REGISTER_COMMAND(simulate, Setup);
}  // namespace oanbv::app
