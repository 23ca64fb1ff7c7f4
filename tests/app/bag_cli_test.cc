// `oanbv bag info`, `oanbv import` and `oanbv simulate --bag` as a user
// runs them. Bags come from tests/bag/write_import_fixture.mjs (@mcap/core
// and Foxglove's CDR serializer) and from the simulator; damaged copies are
// made here. Every bad input exits 2 with a message naming what was wrong,
// and writes nothing.
#include <gtest/gtest.h>

#include <map>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

std::string g_fixtures, g_error;

class BagCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!g_fixtures.empty() || !g_error.empty()) return;
    const std::string node = OANBV_NODE;
    if (node.empty() || node.find("NOTFOUND") != std::string::npos) {
      g_error = "node was not found at configure time";
      return;
    }
    const std::string dir = test::TempDir("bag_cli_fixtures");
    const std::string cmd = "cd '" + test::SourceDir() + "' && '" + node +
                            "' tests/bag/write_import_fixture.mjs '" + dir + "' > '" + dir +
                            "/writer.log' 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      g_error = "the fixture writer failed: " + test::ReadText(dir + "/writer.log");
      return;
    }
    g_fixtures = dir;
  }
  void SetUp() override {
    if (g_fixtures.empty()) {
      const char* ci = std::getenv("CI");
      if (ci && std::string(ci) == "true") FAIL() << "cannot write the bag fixtures: " << g_error;
      GTEST_SKIP() << "cannot write the bag fixtures: " << g_error;
    }
    out_ = test::TempDir("bag_cli") + "/out";
  }
  std::string Bag(const std::string& name) const { return g_fixtures + "/" + name; }
  // A copy of fixture `name` with `edit` applied to its bytes.
  std::string Damaged(const std::string& name, const std::function<void(std::string&)>& edit) {
    std::string bytes = test::ReadText(Bag(name));
    edit(bytes);
    const std::string path = test::TempDir("damaged") + "/" + name;
    test::WriteText(path, bytes);
    return path;
  }
  // The import must fail with exit 2, say `needle`, and write nothing.
  void ExpectRefused(const std::string& args, const std::string& needle) {
    const auto r = test::RunCli("import " + args + " --out " + out_ + " --quiet");
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.out << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << args << ": " << r.err;
    EXPECT_FALSE(fs::exists(out_)) << args << " left " << out_;
    for (const auto& e : fs::directory_iterator(fs::path(out_).parent_path()))
      ADD_FAILURE() << args << " left " << e.path();
  }
  std::string out_;
};

TEST_F(BagCli, InfoListsTopicsFramesAndInputs) {
  auto r = test::RunCli("bag info " + Bag("go2.mcap"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("/camera/camera/color/image_raw"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("camera_link <- base_link"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("importable: yes"), std::string::npos) << r.out;
  r = test::RunCli("bag info --json " + Bag("go2_lz4_nosummary.mcap"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["indexed"], false);
  EXPECT_EQ(j["messages"], 42);
  EXPECT_EQ(j["inputs"]["depth"]["topic"], "/camera/camera/aligned_depth_to_color/image_raw");
  EXPECT_EQ(j["tf_frames"]["base_link"], "odom");
  // A bag that cannot be imported says why, and still exits 0 (it is information).
  const std::string topics = test::TempDir("topics") + "/t.json";
  test::WriteText(topics, R"({"rgb": "/front/image"})");
  r = test::RunCli("bag info --json --topics " + topics + " " + Bag("go2.mcap"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out)["importable"], false);
}

TEST_F(BagCli, ImportWritesCapturesThatValidate) {
  auto r = test::RunCli("import " + Bag("go2.mcap") + " --out " + out_ + " --index 1");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::RunCli("capture validate " + out_);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const json info = json::parse(test::RunCli("capture info --json " + out_).out);
  EXPECT_EQ(info["source"], "import");
  EXPECT_EQ(info["provenance"]["bag"], "go2.mcap");
  EXPECT_EQ(info["provenance"]["inputs"]["human"]["provider"], "sat-hmr");
  // An existing --out is kept unless --overwrite.
  r = test::RunCli("import " + Bag("go2.mcap") + " --out " + out_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("already exists"), std::string::npos) << r.err;
  const std::string many = out_ + "_every";
  r = test::RunCli("import " + Bag("go2.mcap") + " --out " + many + " --every 0.5 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"frame_0000", "frame_0001", "frame_0002"})
    EXPECT_EQ(test::RunCli("capture validate " + many + "/" + f).exit_code, 0) << f;
  EXPECT_FALSE(fs::exists(many + "/frame_0003"));
}

TEST_F(BagCli, BadBagsAreRefusedAndNothingIsWritten) {
  // The container.
  ExpectRefused(Damaged("go2.mcap", [](std::string& b) { b.resize(b.size() / 2); }), "truncated");
  ExpectRefused(Damaged("go2.mcap", [](std::string& b) { b[1] = 'X'; }), "magic");
  ExpectRefused(Damaged("go2_plain.mcap",
                        [](std::string& b) {
                          // A byte of the first colour image's pixels (rgb8 rows start with
                          // R = 4u, G = 5v, B = u+v): change the data, keep the records.
                          const size_t at = b.find("rgb8");
                          ASSERT_NE(at, std::string::npos);
                          b[at + 40] = static_cast<char>(b[at + 40] ^ 0x5a);
                        }),
                "CRC");
  ExpectRefused(Damaged("go2.mcap",
                        [](std::string& b) {
                          const size_t at = b.find("zstd");  // the first chunk's compression
                          ASSERT_NE(at, std::string::npos);
                          b.replace(at, 4, "zzzz");
                        }),
                "unknown compression 'zzzz'");
  ExpectRefused(test::TempDir("nothing") + "/no.mcap", "no such file");
  // The content.
  ExpectRefused(Bag("no_tf_static.mcap"),
                "no TF path from 'camera_color_optical_frame' to 'base_link'");
  ExpectRefused(Bag("bad_step.mcap") + " --index 2", "step");
  ExpectRefused(Bag("distorted.mcap"), "distortion");
  ExpectRefused(Bag("go2.mcap") + " --at 99", "outside the bag");
  ExpectRefused(Bag("go2.mcap") + " --at soon", "is not a time");
  const std::string topics = test::TempDir("topics_missing") + "/t.json";
  test::WriteText(topics, R"({"rgb": ["/front/image"]})");
  ExpectRefused(Bag("go2.mcap") + " --topics " + topics, "no rgb topic: looked for /front/image");
  test::WriteText(topics, R"({"rgbb": "/x"})");
  ExpectRefused(Bag("go2.mcap") + " --topics " + topics, "unknown key");
  // --every fails on the third image: the first two are not written either.
  ExpectRefused(Bag("bad_step.mcap") + " --every 0.1", "step");
}

// The loop on ground truth: a simulated capture written as a bag imports
// back to a capture that plans like the capture written directly. The
// bag carries the height map as float32 (as the Go2's HeightMap does), so
// a few lines of sight that graze a map face may differ.
TEST_F(BagCli, ASimulatedBagPlansLikeItsCapture) {
  const std::string dir = test::TempDir("sim_bag");
  auto r = test::RunCli("simulate --family outdoor --env 3 --seed 7 --out " + dir +
                        "/direct --bag " + dir + "/sim.mcap --no-scene-meshes");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::RunCli("import " + dir + "/sim.mcap --out " + dir + "/imported --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto plan = [&](const std::string& capture) {
    const auto p = test::RunCli("plan " + dir + "/" + capture + " --json --no-previews");
    EXPECT_EQ(p.exit_code, 0) << p.err;
    return json::parse(p.out);
  };
  const json a = plan("direct"), b = plan("imported");
  const json& ca = a["candidates"];
  const json& cb = b["candidates"];
  ASSERT_EQ(ca.size(), cb.size());
  EXPECT_EQ(a["recommended_id"], b["recommended_id"]);
  size_t n_occ_differs = 0;
  double max_total = 0;
  // Matched by id: near-ties below the top may swap ranks.
  std::map<int, const json*> by_id;
  for (const json& c : cb) by_id[c["id"].get<int>()] = &c;
  for (size_t i = 0; i < ca.size(); ++i) {
    ASSERT_EQ(by_id.count(ca[i]["id"].get<int>()), 1u) << ca[i]["id"];
    const json& cbi = *by_id[ca[i]["id"].get<int>()];
    EXPECT_EQ(ca[i]["n_in"], cbi["n_in"]) << ca[i]["id"];
    EXPECT_EQ(ca[i]["reachable"], cbi["reachable"]) << ca[i]["id"];
    n_occ_differs += ca[i]["n_occ"] != cbi["n_occ"];
    max_total = std::max(max_total,
                         std::abs(ca[i]["S_total"].get<double>() - cbi["S_total"].get<double>()));
  }
  std::cout << "[ measure ] direct vs imported plan: " << n_occ_differs << " of " << ca.size()
            << " candidates differ in n_occ; max |dS_total| = " << max_total << "\n";
  EXPECT_LE(n_occ_differs, ca.size() / 100);
  EXPECT_LT(max_total, 1e-3);
}

}  // namespace
}  // namespace oanbv
