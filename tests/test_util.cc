#include "tests/test_util.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace oanbv::test {
namespace fs = std::filesystem;

std::string ArtifactDir() {
  const char* env = std::getenv("OANBV_TEST_OUTPUT");
  const std::string dir = env && *env ? env : std::string(OANBV_BINARY_DIR) + "/test-output";
  fs::create_directories(dir);
  return dir;
}

std::string SourceDir() { return OANBV_SOURCE_DIR; }

std::string TempDir(const std::string& tag) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  // Outside a test (a suite's SetUpTestSuite) the directory is this
  // process's: ctest runs each test in its own process, two at a time, and
  // two suites' setups must not empty each other's fixtures.
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name()
                          : "suite-setup-" + std::to_string(static_cast<long>(getpid()));
  for (char& c : name)
    if (c == '/') c = '_';
  if (!tag.empty()) name += "." + tag;
  const fs::path dir = fs::path(ArtifactDir()) / "tmp" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

CliResult RunCli(const std::string& args) {
  CliResult r;
  const std::string base = TempDir("cli");
  const std::string out = base + "/stdout", err = base + "/stderr";
  const std::string cmd = std::string(OANBV_CLI) + " " + args + " >" + out + " 2>" + err;
  const int status = std::system(cmd.c_str());
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = ReadText(out);
  r.err = ReadText(err);
  return r;
}

void WriteText(const std::string& path, const std::string& text) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream f(path, std::ios::binary);
  f << text;
}

std::string ReadText(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace oanbv::test
