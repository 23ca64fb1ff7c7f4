// Shared helpers for every test executable.
#pragma once

#include <string>

namespace oanbv::test {

// A fresh, empty directory unique to the running test (or, outside a test,
// to this process; under the build
// tree's test-output/, so artifacts stay for inspection after a failure).
std::string TempDir(const std::string& tag = "");

// Directory where tests write artifacts (actual/diff images, screenshots):
// $OANBV_TEST_OUTPUT or <build>/test-output.
std::string ArtifactDir();

// Source tree root (compiled in; tests never depend on the working dir).
std::string SourceDir();

struct CliResult {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};
// Runs the built `oanbv` binary with the given argument string (shell-quoted
// by the caller) and captures its output and exit code.
CliResult RunCli(const std::string& args);

// Writes bytes to a file (creating parent directories).
void WriteText(const std::string& path, const std::string& text);
std::string ReadText(const std::string& path);

}  // namespace oanbv::test
