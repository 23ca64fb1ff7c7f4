// Subcommand registry for the `oanbv` CLI (STYLE.md 7: app/ is thin).
//
// Each app/cmd_*.cc defines a function that adds one subcommand to the CLI11
// parent and registers it with OANBV_REGISTER_COMMAND. The subcommand's
// callback stores the action to run in `*action`; main() runs it and maps
// exceptions to exit codes: InputError -> 2 (bad input or usage),
// anything else -> 1 (runtime failure), normal return -> its value.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace oanbv::app {

using Action = std::function<int()>;
using CommandSetup = std::function<void(CLI::App& parent, Action* action)>;

struct CommandEntry {
  std::string name;
  CommandSetup setup;
};

std::vector<CommandEntry>& CommandRegistry();
int RegisterCommand(const std::string& name, CommandSetup setup);

// Global flags every command can read (set by main before the action runs).
struct GlobalFlags {
  bool verbose = false;
};
GlobalFlags& Globals();

}  // namespace oanbv::app

#define OANBV_REGISTER_COMMAND(name, fn) \
  static const int oanbv_command_registered_##name = ::oanbv::app::RegisterCommand(#name, fn)
