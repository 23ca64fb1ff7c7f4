// `oanbv simulate`: the simulator behind the CLI (a new scene, a batch with
// progress, a re-observation from another pose, and named bad flags). The
// simulator itself is tested in tests/datasets/sim_capture_test.cc.
#include <gtest/gtest.h>

#include <string>

#include <nlohmann/json.hpp>

#include "datasets/capture.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

using json = nlohmann::json;

TEST(SimCli, SimulateAndReobserve) {
  const std::string root = test::TempDir("sim_cli");
  auto r = test::RunCli(
      "simulate --family outdoor --env 2 --seed 3 --width 160 --height 120 --out " + root + "/a");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("keypoints visible"), std::string::npos) << r.out;
  EXPECT_TRUE(ValidateCapture(root + "/a").ok);
  const json desc = json::parse(test::ReadText(root + "/a/truth/scene.json"));
  const double x = desc["view"]["x"], y = desc["view"]["y"], yaw = desc["view"]["yaw"];
  r = test::RunCli("simulate --from-capture " + root + "/a --base-pose " + std::to_string(x) + "," +
                   std::to_string(y) + "," + std::to_string(yaw + 0.2) + " --pitch 0.1 --out " +
                   root + "/b --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out)["view_index"], 1);
  EXPECT_TRUE(ValidateCapture(root + "/b").ok);
  r = test::RunCli(
      "simulate --family indoor --env office --seed 1 --count 2 --width 160 --height 120 "
      "--no-scene-meshes --out " +
      root + "/batch");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("2/2"), std::string::npos) << r.err;  // the progress bar
  EXPECT_TRUE(ValidateCapture(root + "/batch/indoor-00-s000001").ok);
  EXPECT_TRUE(ValidateCapture(root + "/batch/indoor-00-s000002").ok);
  r = test::RunCli("simulate --family cave --out " + root + "/x");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--family"), std::string::npos) << r.err;
  r = test::RunCli("simulate --from-capture " + root + "/a --base-pose 1,2 --out " + root + "/y");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--base-pose"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace oanbv
