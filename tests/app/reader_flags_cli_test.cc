// The reader limits as flags (docs/CAPTURE_FORMAT.md, "Limits"), through
// the built binary: each flag reaches the reader and names itself in the
// refusal, absurd values are refused naming the flag, and links out of a
// capture are refused unless --allow-outside-links.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;

std::string Fixture(const std::string& tag = "fixture") {
  FixtureOptions o;  // 160 x 120: a cloud of several thousand points
  const std::string dir = test::TempDir(tag) + "/cap";
  WriteCapture(MakeFixtureCapture(o), dir);
  return dir;
}

bool Has(const std::string& text, const std::string& needle) {
  return text.find(needle) != std::string::npos;
}

TEST(ReaderFlagsCli, MaxPointsRefusesACloudThatDeclaresMoreNamingTheLimitAndTheFlag) {
  const std::string cap = Fixture();
  const auto info = test::RunCli("capture info --json " + cap);
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const int points = nlohmann::json::parse(info.out)["files"]["cloud"]["points"];
  ASSERT_GT(points, 1000);

  for (const std::string& cmd :
       std::vector<std::string>{"capture validate ", "capture info ", "plan "}) {
    const auto r = test::RunCli(cmd + cap + " --max-points 1000");
    EXPECT_EQ(r.exit_code, 2) << cmd << r.out << r.err;
    for (const char* needle : {"cloud.pcd", "files.cloud", "limit of 1000", "--max-points"})
      EXPECT_TRUE(Has(r.err, needle)) << cmd << ": '" << needle << "' not in: " << r.err;
  }
  EXPECT_EQ(test::RunCli("capture validate " + cap).exit_code, 0) << "the default accepts it";
  EXPECT_EQ(
      test::RunCli("capture validate " + cap + " --max-points " + std::to_string(points)).exit_code,
      0);
}

TEST(ReaderFlagsCli, EachCaptureLimitReachesTheReader) {
  const std::string cap = Fixture();
  struct Case {
    std::string flag, value, needle;
  };
  // Each limit below what the fixture holds (160 x 120 images, a ~2 KB
  // manifest, elevation.json of ~100 KB).
  const std::vector<Case> cases = {
      {"--max-pixels", "10000", "(max_pixels, --max-pixels)"},
      {"--max-manifest-bytes", "100", "(max_manifest_bytes, --max-manifest-bytes)"},
      {"--max-json-bytes", "1k", "(max_json_bytes, --max-json-bytes)"},
  };
  for (const auto& c : cases) {
    const auto r = test::RunCli("capture validate " + cap + " " + c.flag + " " + c.value);
    EXPECT_EQ(r.exit_code, 2) << c.flag;
    EXPECT_TRUE(Has(r.err, c.needle)) << c.flag << ": " << r.err;
  }
  // The mesh limits reach `render`'s truth meshes: a body mesh under truth/.
  const auto mesh_out =
      test::RunCli("body export --pose standing --out " + cap + "/truth/person.ply");
  ASSERT_EQ(mesh_out.exit_code, 0) << mesh_out.err;
  const std::vector<Case> mesh = {
      {"--max-mesh-vertices", "10", "(max_vertices, --max-mesh-vertices)"},
      {"--max-mesh-faces", "10", "(max_faces, --max-mesh-faces)"},
      {"--max-mesh-bytes", "1KiB", "(max_file_bytes, --max-mesh-bytes)"},
  };
  for (const auto& c : mesh) {
    const auto r = test::RunCli("render " + cap + " --out " + test::TempDir("render") + "/r " +
                                c.flag + " " + c.value);
    EXPECT_EQ(r.exit_code, 2) << c.flag << r.out;
    EXPECT_TRUE(Has(r.err, c.needle)) << c.flag << ": " << r.err;
    EXPECT_TRUE(Has(r.err, "person.ply")) << r.err;
  }
  // Suffixed defaults, spelled out, accept the capture.
  const auto ok = test::RunCli("capture validate " + cap +
                               " --max-points 20M --max-pixels 50M --max-manifest-bytes 1MiB "
                               "--max-json-bytes 64MiB --max-mesh-vertices 5M --max-mesh-faces "
                               "10M --max-mesh-bytes 512MiB");
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
}

TEST(ReaderFlagsCli, AbsurdValuesAreRefusedNamingTheFlag) {
  const std::string cap = Fixture();
  const std::vector<std::string> flags = {
      "--max-points",     "--max-pixels",        "--max-manifest-bytes", "--max-json-bytes",
      "--max-mesh-faces", "--max-mesh-vertices", "--max-mesh-bytes"};
  const std::vector<std::string> values = {"0", "-5", "abc", "1.5", "2000000000000", "1e6", ""};
  for (const auto& flag : flags)
    for (const auto& value : values) {
      if (flag != "--max-points" && value != "0" && value != "abc") continue;  // fewer runs
      const auto r = test::RunCli("capture validate " + cap + " '" + flag + "=" + value + "'");
      EXPECT_EQ(r.exit_code, 2) << flag << "=" << value;
      // An empty value is CLI11's to refuse ("--max-points: 1 required TEXT missing").
      const std::string needle = value.empty() ? flag : flag + ": must be a whole number";
      EXPECT_TRUE(Has(r.err, needle)) << flag << "=" << value << ": " << r.err;
    }
  // Every command that reads captures takes the flags and checks them first.
  const std::string out = test::TempDir("out");
  for (const std::string& cmd : std::vector<std::string>{
           "capture info " + cap, "plan " + cap, "extract " + cap,
           "render " + cap + " --out " + out, "serve --port 0 --db " + out + "/s.db",
           "demo --headless --out " + out + "/demo"}) {
    const auto r = test::RunCli(cmd + " --max-points 0");
    EXPECT_EQ(r.exit_code, 2) << cmd << r.out;
    EXPECT_TRUE(Has(r.err, "--max-points: must be a whole number")) << cmd << ": " << r.err;
  }
  for (const std::string& cmd :
       std::vector<std::string>{"plan " + cap, "body info", "body export --out " + out + "/p.ply",
                                "report 1 --db " + out + "/none.db --out " + out + "/report",
                                "serve --port 0 --db " + out + "/s.db", "extract " + cap}) {
    const auto r = test::RunCli(cmd + " --max-body-model-bytes 0");
    EXPECT_EQ(r.exit_code, 2) << cmd << r.out;
    EXPECT_TRUE(Has(r.err, "--max-body-model-bytes: must be a whole number")) << cmd << r.err;
  }
  EXPECT_FALSE(fs::exists(out + "/demo")) << "demo checked its flags before simulating";
}

TEST(ReaderFlagsCli, TheBodyModelLimitReachesTheNpzLoader) {
  const std::string npz = test::TempDir() + "/model.npz";
  test::WriteText(npz, std::string(4096, 'x'));
  const auto limited =
      test::RunCli("body info --body-model " + npz + " --max-body-model-bytes 1KiB");
  EXPECT_EQ(limited.exit_code, 2);
  EXPECT_TRUE(Has(limited.err, "4096 bytes, more than the limit of 1024")) << limited.err;
  EXPECT_TRUE(Has(limited.err, "--body-model")) << limited.err;
  const auto unlimited = test::RunCli("body info --body-model " + npz);
  EXPECT_EQ(unlimited.exit_code, 2);
  EXPECT_FALSE(Has(unlimited.err, "more than the limit")) << unlimited.err;
}

TEST(ReaderFlagsCli, LinksOutOfTheCaptureAreRefusedUnlessAllowed) {
  const std::string cap = Fixture();
  const std::string elsewhere = Fixture("elsewhere");
  fs::remove(cap + "/rgb.png");
  fs::create_symlink(elsewhere + "/rgb.png", cap + "/rgb.png");
  for (const std::string& cmd : std::vector<std::string>{"capture validate ", "capture info "}) {
    const auto r = test::RunCli(cmd + cap);
    EXPECT_EQ(r.exit_code, 2) << cmd;
    EXPECT_TRUE(Has(r.err, "files.rgb")) << r.err;
    EXPECT_TRUE(Has(r.err, "symbolic link")) << r.err;
    EXPECT_TRUE(Has(r.err, "--allow-outside-links")) << r.err;
    EXPECT_FALSE(Has(r.err, elsewhere)) << "the message names the link's target: " << r.err;
    const auto followed = test::RunCli(cmd + cap + " --allow-outside-links");
    EXPECT_EQ(followed.exit_code, 0) << cmd << followed.err;
  }
}

}  // namespace
}  // namespace oanbv
