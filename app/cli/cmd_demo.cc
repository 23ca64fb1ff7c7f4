// `oanbv demo` — the README's main command: the whole loop on the built-in
// demo scene. 1) simulate an occluded person (procedural outdoor scene,
// fixed seed); 2) plan the next best view (extraction, candidates, OA-NBV);
// 3) move the simulated robot to the recommended view and re-observe;
// 4) report how much more of the person the new view shows (ground-truth
// oracle). With --headless it writes the reports and exits; otherwise it
// then serves the operator page on the same capture (127.0.0.1:8080, with
// a new token in the URL it prints, as `oanbv serve` does).
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/plan_outputs.h"
#include "app/pipeline/plan_path.h"
#include "app/server/server.h"
#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/bag_import.h"
#include "datasets/capture.h"
#include "datasets/simulator.h"

namespace oanbv::app {
namespace {
namespace fs = std::filesystem;

struct DemoArgs {
  std::string out = "oanbv-demo";
  bool headless = false;
  std::string family = "outdoor";
  std::string env = "3";
  uint32_t seed = 7;
  std::string body_model;
  int port = 8080;
  bool no_estimate = false;  // the mesh estimator misses: plan on a fit of the body model
  ReaderFlags readers;       // reader limits for the captures read and served
};

int RunDemo(const DemoArgs& a) {
  const CaptureReadOptions read_options = CaptureReadOptionsFrom(a.readers);
  const NpzReadOptions model_options = BodyModelReadOptionsFrom(a.readers);
  fs::create_directories(a.out);
  const std::string capture_dir = (fs::path(a.out) / "capture").string();
  const std::string plan_dir = (fs::path(a.out) / "plan").string();
  const std::string after_dir = (fs::path(a.out) / "after").string();

  // 1. Simulate.
  SimulatorOptions sim;
  if (!SceneFamilyFromString(a.family, &sim.scene.family))
    throw InputError("--family", "", "must be indoor or outdoor (got '" + a.family + "')");
  if (!SubEnvironmentFromString(sim.scene.family, a.env, &sim.scene.env))
    throw InputError("--env", "", "must be 0-14 or a sub-environment name (got '" + a.env + "')");
  sim.scene.seed = a.seed;
  sim.body_model_path = a.body_model;
  std::cout << "[1/4] simulating " << a.family << " scene " << a.env << ", seed " << a.seed << "\n";
  const SimulateResult s = SimulateCapture(sim);
  if (!s.ok) {
    std::cerr << "error: " << s.message << "\n";
    return kExitRuntime;
  }
  Capture simulated = s.observation.capture;
  if (a.no_estimate) {
    // As on a robot whose estimator saw no one: the capture keeps its
    // person mask, and the plan fits the body model to the points there.
    simulated.human.reset();
    std::cout << "      --no-estimate: the capture is written without the mesh estimate\n";
  }
  WriteCapture(simulated, capture_dir, WriteOptions{true});
  std::cout << "      " << ObservationSummary(s.observation) << "\n";
  // The same capture as a robot records it (a ROS 2 bag), and back.
  const std::string bag_path = (fs::path(a.out) / "capture.mcap").string();
  const std::string from_bag_dir = (fs::path(a.out) / "capture-from-bag").string();
  bag::WriteCaptureBag(simulated, bag_path);
  {
    auto reader = bag::OpenBag(bag_path);
    const bag::ImportedFrame frame =
        bag::ImportFrames(*reader, bag::ImportTopics(), bag::ImportSelection()).front();
    WriteCapture(frame.capture, from_bag_dir, WriteOptions{true});
    const Capture& c = simulated;
    const bool same_images = cv::norm(c.rgb, frame.capture.rgb, cv::NORM_INF) == 0 &&
                             cv::norm(c.depth, frame.capture.depth, cv::NORM_INF) == 0;
    const double frames_error = std::max(
        (c.world_from_base.matrix() - frame.capture.world_from_base.matrix()).cwiseAbs().maxCoeff(),
        (c.base_from_camera.matrix() - frame.capture.base_from_camera.matrix())
            .cwiseAbs()
            .maxCoeff());
    std::printf(
        "      ROS 2 bag %s (%.1f MB, %zu topics) imported to %s: colour and depth %s, frames "
        "within %.0e\n",
        bag_path.c_str(), static_cast<double>(reader->Summary().bytes) / 1e6,
        reader->Summary().topics.size(), from_bag_dir.c_str(),
        same_images ? "identical" : "DIFFERENT", frames_error);
  }

  // 2. Plan.
  std::cout << "[2/4] planning the next best view\n";
  const Capture capture = ReadCapture(capture_dir, read_options);
  const BodyModel model = SelectBodyModel(a.body_model, model_options);
  const PlanRun run =
      PlanCapture(capture, CaptureHash(capture_dir, read_options), model, PipelineOptions());
  PlanOutputOptions po;
  po.title =
      "OA-NBV demo plan (" + a.family + " " + a.env + ", seed " + std::to_string(a.seed) + ")";
  const PlanOutputs outputs = RenderPlanOutputs(capture, run, po);
  WritePlanOutputs(plan_dir, run, outputs);
  std::cout << run.extraction.Summary();
  // Ground truth for the demo's own report only (the planner never reads truth/).
  if (const auto mpvpe = MpvpeAgainstTruth(capture_dir, capture, run.extraction))
    std::printf(
        "MPVPE           %.0f mm unaligned -> %.0f mm aligned (ground truth, %s guess, %s ICP)\n",
        1000 * mpvpe->unaligned_m, 1000 * mpvpe->aligned_m,
        ToString(run.extraction.alignment.initial_guess), ToString(run.extraction.alignment.mode));
  for (const auto& p : run.plan.providers) std::cout << "provider        " << p << "\n";
  std::cout << "\n" << PlanTable(run.plan, 5) << "\n";

  // 3. Move and re-observe.
  const RankedCandidate* best = run.plan.Recommended();
  if (!best) {
    std::cout << "[3/4] no recommendation (" << (run.plan.notes.empty() ? "" : run.plan.notes[0])
              << "); the robot stays\n";
    std::cout << "[4/4] report: " << plan_dir << "/report.html\n";
    return kExitOk;
  }
  std::cout << "[3/4] moving to candidate " << best->candidate.id << " (x " << best->candidate.x
            << ", y " << best->candidate.y << ", yaw " << best->candidate.yaw << ", pitch "
            << best->candidate.pitch << ") and re-observing\n";
  if (best->body)
    std::cout << "      the plan predicts this view shows: " << best->body->Describe() << "\n";
  ReobserveOptions ro;
  ro.pose =
      RobotPose{best->candidate.x, best->candidate.y, best->candidate.yaw, best->candidate.pitch};
  const SimObservation after = Reobserve(capture_dir, ro);
  WriteCapture(after.capture, after_dir, WriteOptions{true});
  std::cout << "      " << ObservationSummary(after) << "\n";

  // 4. Before / after.
  const auto share = [](const KeypointVisibility& k) { return k.fraction(); };
  std::printf(
      "[4/4] keypoint visibility (ground-truth oracle) %.0f%% -> %.0f%%, normalized target area "
      "A %.4f -> %.4f\n",
      100 * share(s.observation.keypoints), 100 * share(after.keypoints),
      s.observation.normalized_area, after.normalized_area);
  if (best->body)
    std::printf("      keypoints predicted visible %d of 17, seen after the move %d of 17\n",
                best->body->num_keypoints(), after.keypoints.n_visible);
  std::cout << "      report: " << plan_dir << "/report.html   captures: " << capture_dir << ", "
            << after_dir << "\n";
  if (a.headless) return kExitOk;
  // 5. The operator page on the same capture (Ctrl-C to stop).
  ServerOptions so;
  so.port = a.port;
  so.db_path = (fs::path(a.out) / "sessions.db").string();
  so.captures_dir = (fs::path(a.out) / "uploads").string();
  so.mission = "demo";
  so.plan_at_start = {capture_dir};
  // The operator may submit the demo's other captures (e.g. after/) too.
  so.allowed_dirs = {a.out};
  so.capture_read = read_options;
  so.body_model = a.body_model;
  so.body_model_read = model_options;
  std::cout << "[5/5] serving the operator page: open the URL below (approve, override or "
               "reject the plan; Ctrl-C stops)\n";
  return RunServerUntilSignal(so);
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "demo",
      "Run the main job on the built-in demo scene: simulate, plan, move, re-observe, report");
  auto args = std::make_shared<DemoArgs>();
  cmd->add_option("--out", args->out, "Output directory")->capture_default_str();
  cmd->add_option("--family", args->family, "Scene family: indoor | outdoor")
      ->capture_default_str();
  cmd->add_option("--env", args->env, "Sub-environment: 0-14 or its name")->capture_default_str();
  cmd->add_option("--seed", args->seed, "Scene seed")->capture_default_str();
  cmd->add_option("--body-model", args->body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  cmd->add_flag("--headless", args->headless,
                "Write the reports only; do not start the operator page");
  cmd->add_option("--port", args->port, "Operator page port (127.0.0.1)")->capture_default_str();
  cmd->add_flag("--no-estimate", args->no_estimate,
                "The mesh estimator misses: the capture has no human estimate, and the plan fits "
                "the body model to the person's points (docs/EXTRACTION.md)");
  AddCaptureLimitFlags(cmd, &args->readers);
  AddBodyModelLimitFlag(cmd, &args->readers);
  cmd->callback([args, action] { *action = [args] { return RunDemo(*args); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(demo, Setup);
}  // namespace oanbv::app
