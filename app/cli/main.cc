// oanbv — OA-NBV Operator command line. Each subcommand lives in app/cmd_*.cc.
#include <algorithm>
#include <iostream>

#include "app/cli/command.h"
#include "app/pipeline/version.h"
#include "core/geometry/error.h"

namespace oanbv::app {

std::vector<CommandEntry>& CommandRegistry() {
  static std::vector<CommandEntry> registry;
  return registry;
}

int RegisterCommand(const std::string& name, CommandSetup setup) {
  CommandRegistry().push_back({name, std::move(setup)});
  return static_cast<int>(CommandRegistry().size());
}

GlobalFlags& Globals() {
  static GlobalFlags flags;
  return flags;
}

}  // namespace oanbv::app

int main(int argc, char** argv) {
  using namespace oanbv;
  CLI::App app{
      "oanbv — OA-NBV Operator: occlusion-aware next-best-view planning for finding people.\n"
      "Exit codes: 0 ok, 1 runtime failure, 2 bad input or usage."};
  app.require_subcommand(0, 1);
  bool show_version = false;
  app.add_flag("--version", show_version,
               "Print the version and exit (with --verbose: libraries, GL)");
  app.add_flag("-v,--verbose", app::Globals().verbose, "More detail (with --version: build info)");

  app::Action action;
  auto& registry = app::CommandRegistry();
  std::sort(registry.begin(), registry.end(),
            [](const app::CommandEntry& a, const app::CommandEntry& b) { return a.name < b.name; });
  for (const auto& entry : registry) entry.setup(app, &action);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kExitBadInput;
  }
  if (show_version) {
    std::cout << app::VersionText(app::Globals().verbose);
    return kExitOk;
  }
  if (!action) {
    std::cout << app.help();
    return argc > 1 ? kExitBadInput : kExitOk;
  }
  try {
    return action();
  } catch (const InputError& e) {
    std::cerr << "error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const CLI::ParseError& e) {
    std::cerr << "error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return kExitRuntime;
  }
}
