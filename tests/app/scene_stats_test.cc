// Scene densities (app/experiments/scene_stats.h) on a hand-built scene
// whose covered areas are known, and on the bench's own scenes.
#include <gtest/gtest.h>

#include <algorithm>

#include <filesystem>
#include <string>

#include "app/experiments/scene_stats.h"
#include "core/geometry/error.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

SimScene TenByTen() {
  SimScene s;
  s.bounds = Eigen::AlignedBox2d(Eigen::Vector2d(0, 0), Eigen::Vector2d(10, 10));
  s.terrain.origin = Eigen::Vector2d(0, 0);
  s.terrain.spacing = 10;
  s.terrain.nx = s.terrain.ny = 2;
  s.terrain.z.assign(4, 0.0);
  SceneObject ground;
  ground.kind = ObjectKind::kGround;
  s.objects.push_back(ground);
  // A 2 x 2 m block 1 m tall (low and tall) and a 1 x 4 m plank 0.2 m
  // tall (low only), 4 m from the block.
  SceneObject block;
  block.kind = ObjectKind::kLargeOccluder;
  SolidBox b;
  b.world_from_box.translation() = Eigen::Vector3d(5, 5, 0.5);
  b.half = Eigen::Vector3d(1, 1, 0.5);
  block.boxes.push_back(b);
  s.objects.push_back(block);
  SceneObject plank;
  plank.kind = ObjectKind::kDebris;
  SolidBox p;
  p.world_from_box.translation() = Eigen::Vector3d(9.5, 3, 0.1);
  p.half = Eigen::Vector3d(0.5, 2, 0.1);
  plank.boxes.push_back(p);
  s.objects.push_back(plank);
  return s;
}

TEST(SceneDensity, CoveredSharesOfAHandBuiltScene) {
  const SimScene s = TenByTen();
  const SceneDensity d = MeasureSceneDensity(s, Eigen::Vector2d(5, 5));
  EXPECT_NEAR(d.area_m2, 100.0, 1e-9);
  EXPECT_NEAR(d.covered_low, (4.0 + 4.0) / 100.0, 1e-9);
  EXPECT_NEAR(d.covered_tall, 4.0 / 100.0, 1e-9);
  EXPECT_EQ(d.objects.at("large_occluder"), 1);
  EXPECT_EQ(d.objects.at("debris"), 1);
  EXPECT_EQ(d.objects.count("ground"), 0u);
  // Within 3 m of the block's centre: the block, none of the plank.
  const double near_cells = d.near_tall;  // block area / disc area, up to the grid
  EXPECT_NEAR(near_cells, 4.0 / (3.14159265 * 9.0), 0.01);
  EXPECT_NEAR(d.near_low, d.near_tall, 1e-12);
  SceneDensityOptions bad;
  bad.cell = 0;
  EXPECT_THROW(MeasureSceneDensity(s, Eigen::Vector2d(5, 5), bad), InputError);
}

TEST(SceneDensity, TheBenchScenesHaveOccludersNearThePerson) {
  const auto rows = MeasureBenchScenes({SceneFamily::kIndoor, SceneFamily::kOutdoor}, 3, 0);
  ASSERT_GE(rows.size(), 4u);
  for (const auto& r : rows) {
    SCOPED_TRACE(r.env_name);
    EXPECT_GT(r.area_m2, 10.0);
    // Tables and vehicles cover more at camera height than at step
    // height, so neither share bounds the other.
    for (double share : {r.covered_low, r.covered_tall, r.near_low, r.near_tall}) {
      EXPECT_GE(share, 0.0);
      EXPECT_LT(share, 0.9);
    }
    EXPECT_GT(r.near_low + r.near_tall, 0.0);  // every site has occluders near it
  }
  const std::string md = SceneDensityMarkdown(rows, SceneDensityOptions());
  EXPECT_NE(md.find("### indoor"), std::string::npos);
  EXPECT_NE(md.find("### outdoor"), std::string::npos);
  const std::string csv = SceneDensityCsv(rows);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), static_cast<long>(rows.size() + 1));
}

}  // namespace
}  // namespace oanbv

namespace oanbv {
namespace {

TEST(InitialViewCli, BadRuleAndBoundsAreUsageErrorsAndWriteNothing) {
  const std::string out = test::TempDir("initial-view-cli") + "/run";
  const auto r = test::RunCli("bench --quiet --trials 1 --out " + out + " --initial-view paper");
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("--initial-view"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\"hard\" or \"moderate\""), std::string::npos) << r.err;
  const auto s =
      test::RunCli("bench --quiet --trials 1 --out " + out + " --max-visible-surface 1.5");
  EXPECT_EQ(s.exit_code, 2) << s.out << s.err;
  EXPECT_NE(s.err.find("max_visible_surface"), std::string::npos) << s.err;
  const auto w = test::RunCli("sweep --quiet --trials 2 --out " + out + " --initial-view easy");
  EXPECT_EQ(w.exit_code, 2) << w.out << w.err;
  EXPECT_NE(w.err.find("--initial-view"), std::string::npos) << w.err;
  EXPECT_FALSE(std::filesystem::exists(out)) << "a refused run wrote " << out;
}

TEST(InitialViewCli, BenchScenesWritesItsTables) {
  const std::string out = test::TempDir("bench-scenes") + "/scenes";
  const auto r = test::RunCli("bench scenes --trials 2 --families outdoor --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("### outdoor (2 scenes)"), std::string::npos) << r.out;
  EXPECT_TRUE(std::filesystem::exists(out + "/scenes.md"));
  EXPECT_TRUE(std::filesystem::exists(out + "/scenes.csv"));
  const auto bad = test::RunCli("bench scenes --trials 2 --families attic --out " + out + "2");
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("attic"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace oanbv
