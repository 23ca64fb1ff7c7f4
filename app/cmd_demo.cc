// `oanbv demo` — the README's main command: runs the main job on the
// built-in demo scene. It grows as capabilities land.
#include <filesystem>
#include <iostream>
#include <memory>

#include "app/command.h"
#include "core/error.h"
#include "datasets/capture.h"
#include "datasets/fixture_scene.h"

namespace oanbv::app {
namespace {

struct DemoArgs {
  std::string out = "oanbv-demo";
  bool headless = false;
  uint32_t seed = 1;
};

int RunDemo(const DemoArgs& a) {
  namespace fs = std::filesystem;
  const std::string capture_dir = (fs::path(a.out) / "capture").string();
  std::cout << "demo: writing the built-in demo scene (analytic fixture, seed " << a.seed
            << ") to " << capture_dir << "\n";
  FixtureOptions opt;
  opt.seed = a.seed;
  opt.width = 640;
  opt.height = 480;
  opt.depth_noise = 0.0015;
  WriteCapture(MakeFixtureCapture(opt), capture_dir, WriteOptions{/*overwrite=*/true});
  const ValidationReport r = ValidateCapture(capture_dir);
  if (!r.ok) {
    std::cerr << "error: demo capture failed validation: " << r.error << "\n";
    return kExitRuntime;
  }
  std::cout << "demo: capture validates (oanbv-capture v1)\n\n" << CaptureInfoText(ReadCapture(capture_dir));
  std::cout << "\nproviders: human estimate = fixture (analytic scene, not a neural model); "
               "mask = fixture ground truth\n";
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand("demo", "Run the main job on the built-in demo scene");
  auto args = std::make_shared<DemoArgs>();
  cmd->add_option("--out", args->out, "Output directory")->capture_default_str();
  cmd->add_option("--seed", args->seed, "Scene seed")->capture_default_str();
  cmd->add_flag("--headless", args->headless, "Write results only; do not open the operator page");
  cmd->callback([args, action] { *action = [args] { return RunDemo(*args); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(demo, Setup);
}  // namespace oanbv::app
