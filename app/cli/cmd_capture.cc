// `oanbv capture validate|info DIR` — check and summarise capture directories.
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "core/geometry/error.h"
#include "datasets/capture.h"

namespace oanbv::app {
namespace {

struct CaptureArgs {
  std::string dir;
  bool json = false;
  ReaderFlags readers;
};

int RunValidate(const CaptureArgs& a) {
  const ValidationReport r = ValidateCapture(a.dir, CaptureReadOptionsFrom(a.readers));
  if (a.json) {
    nlohmann::json j{{"capture", a.dir}, {"ok", r.ok}, {"warnings", r.warnings}};
    if (!r.ok) j["error"] = r.error;
    std::cout << j.dump(2) << "\n";
  } else {
    for (const auto& w : r.warnings) std::cerr << "warning: " << w << "\n";
    if (r.ok)
      std::cout << "ok: " << a.dir << " is a valid oanbv-capture v1\n";
    else
      std::cerr << "error: " << r.error << "\n";
  }
  return r.ok ? kExitOk : kExitBadInput;
}

int RunInfo(const CaptureArgs& a) {
  const Capture c = ReadCapture(a.dir, CaptureReadOptionsFrom(a.readers));
  if (a.json)
    std::cout << CaptureInfoJson(c).dump(2) << "\n";
  else
    std::cout << CaptureInfoText(c);
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd =
      parent.add_subcommand("capture", "Validate or summarise a capture directory (format v1)");
  cmd->require_subcommand(1);
  auto args = std::make_shared<CaptureArgs>();
  auto* validate = cmd->add_subcommand(
      "validate",
      "Check every field of a capture against the v1 contract (exit 0 valid, 2 invalid)");
  validate->add_option("dir", args->dir, "Capture directory")->required();
  validate->add_flag("--json", args->json, "Print the result as JSON");
  AddCaptureLimitFlags(validate, &args->readers);
  AddOutsideLinksFlag(validate, &args->readers);
  validate->callback([args, action] { *action = [args] { return RunValidate(*args); }; });
  auto* info =
      cmd->add_subcommand("info", "Print a human summary of a capture (--json for machines)");
  info->add_option("dir", args->dir, "Capture directory")->required();
  info->add_flag("--json", args->json, "Print the summary as JSON");
  AddCaptureLimitFlags(info, &args->readers);
  AddOutsideLinksFlag(info, &args->readers);
  info->callback([args, action] { *action = [args] { return RunInfo(*args); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(capture, Setup);
}  // namespace oanbv::app
