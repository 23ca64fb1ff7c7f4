#include "core/planning/candidates.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

// Tolerances (named, STYLE 11).
constexpr double kHeadingTolerance = 1e-6;  // rad; mount has no lateral offset
constexpr double kHeightTolerance = 1e-9;   // m
constexpr double kLookAtTolerance = 1e-7;   // rad (acos near 1 resolves ~1.5e-8)

// The scene every generator sees: flat ground around the robot at the
// origin, a 1 m wall segment, the person 3 m ahead.
struct Scene {
  ElevationMap map;
  GeneratorInput input;
};

Scene MakeScene() {
  Scene s;
  s.map = test::FlatMap(128, 128, 0.06, Eigen::Vector2d::Zero(), 0.1);
  test::RaiseBox(&s.map, 1.4, 1.8, -0.2, 1.5, 1.1);  // wall
  test::RaiseBox(&s.map, 2.9, 3.1, -0.1, 0.1, 1.8);  // the person's cells
  s.input.target_centroid_in_world = Eigen::Vector3d(3.0, 0.0, 0.95);
  s.input.world_from_base = BasePose(0, 0, 0.4, 0.0);
  s.input.robot = test::Go2Robot();
  s.input.elevation = &s.map;
  return s;
}

GeneratorOptions Options(GeneratorKind kind, std::uint32_t seed = 7) {
  GeneratorOptions o;
  o.kind = kind;
  o.seed = seed;
  return o;
}

// Horizontal heading error between the camera's optical axis and the bearing
// from the camera to the target centroid.
double HeadingError(const Candidate& c, const Eigen::Vector3d& target) {
  const Eigen::Vector3d axis = c.world_from_camera.linear().col(2);
  const Eigen::Vector3d to = target - c.world_from_camera.translation();
  const double a = std::atan2(axis.y(), axis.x()) - std::atan2(to.y(), to.x());
  return std::abs(std::remainder(a, 2 * test::kFixturePi));
}

class GeneratorHarness : public ::testing::TestWithParam<GeneratorKind> {};

TEST_P(GeneratorHarness, Invariants) {
  const Scene s = MakeScene();
  const CandidateSet set = GenerateCandidates(s.input, Options(GetParam()));
  ASSERT_FALSE(set.candidates.empty()) << set.message;
  ASSERT_TRUE(set.has_traversability);
  const auto& trav = set.traversability;
  const Eigen::Vector3d& g = s.input.target_centroid_in_world;
  const Eigen::Vector3d t_mount = s.input.robot.base_from_camera.translation();
  int n_reachable = 0;
  for (size_t i = 0; i < set.candidates.size(); ++i) {
    const Candidate& c = set.candidates[i];
    SCOPED_TRACE("candidate " + std::to_string(i));
    EXPECT_EQ(c.id, static_cast<int>(i));
    EXPECT_EQ(c.generator, GetParam());
    std::string err;
    EXPECT_TRUE(IsValidRigid(c.world_from_camera.matrix(), &err)) << err;
    // Facing the target (horizontal heading; pitch is free for the elevation generator).
    EXPECT_LT(HeadingError(c, g), kHeadingTolerance);
    // Reachability matches the map cell under the base / camera.
    const auto cell = s.map.CellOf(Eigen::Vector2d(c.x, c.y));
    if (c.reachable) {
      ++n_reachable;
      ASSERT_TRUE(cell.has_value());
      EXPECT_TRUE(trav.Reachable(cell->x(), cell->y()));
    } else {
      EXPECT_FALSE(c.reason.empty());
      EXPECT_FALSE(cell && trav.Reachable(cell->x(), cell->y()));
    }
    if (GetParam() == GeneratorKind::kElevation) {
      EXPECT_TRUE(c.reachable);
      ASSERT_TRUE(cell.has_value());
      EXPECT_DOUBLE_EQ(c.terrain_z, s.map.At(cell->x(), cell->y()));
      // Camera height = terrain + standing height + the mount offset rotated by the pitch
      // about the base y axis: z(R_y(p) t) = -sin(p) t_x + cos(p) t_z.
      const double expected = c.terrain_z + s.input.robot.standing_height -
                              std::sin(c.pitch) * t_mount.x() + std::cos(c.pitch) * t_mount.z();
      EXPECT_NEAR(c.world_from_camera.translation().z(), expected, kHeightTolerance);
      EXPECT_NEAR(c.z, c.terrain_z + s.input.robot.standing_height, kHeightTolerance);
    } else {
      // The optical axis passes through the centroid, on a shell of the stated radii.
      const Eigen::Vector3d axis = c.world_from_camera.linear().col(2);
      const Eigen::Vector3d to = (g - c.world_from_camera.translation()).normalized();
      EXPECT_LT(std::acos(std::min(1.0, axis.dot(to))), kLookAtTolerance);
      const double r = (c.world_from_camera.translation() - g).norm();
      EXPECT_NEAR(std::remainder(r - 2.0, 0.5), 0.0, 1e-9);
      EXPECT_GE(r, 2.0 - 1e-9);
      EXPECT_LE(r, 5.0 + 1e-9);
    }
  }
  EXPECT_EQ(n_reachable, set.n_reachable);
}

TEST_P(GeneratorHarness, SameSeedSameCandidates) {
  const Scene s = MakeScene();
  const CandidateSet a = GenerateCandidates(s.input, Options(GetParam(), 3));
  const CandidateSet b = GenerateCandidates(s.input, Options(GetParam(), 3));
  const CandidateSet c = GenerateCandidates(s.input, Options(GetParam(), 4));
  ASSERT_EQ(a.candidates.size(), b.candidates.size());
  bool differs = a.candidates.size() != c.candidates.size();
  for (size_t i = 0; i < a.candidates.size(); ++i) {
    EXPECT_TRUE(a.candidates[i].world_from_camera.matrix() ==
                b.candidates[i].world_from_camera.matrix());
    EXPECT_EQ(a.candidates[i].reachable, b.candidates[i].reachable);
    if (i < c.candidates.size() &&
        !(a.candidates[i].world_from_camera.matrix() == c.candidates[i].world_from_camera.matrix()))
      differs = true;
  }
  EXPECT_TRUE(differs) << "another seed should give other candidates";
}

INSTANTIATE_TEST_SUITE_P(AllGenerators, GeneratorHarness,
                         ::testing::Values(GeneratorKind::kElevation, GeneratorKind::kShell),
                         [](const auto& info) { return std::string(ToString(info.param)); });

TEST(ElevationGenerator, CountsPitchesAndDistinctCells) {
  const Scene s = MakeScene();
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kElevation));
  ASSERT_EQ(set.candidates.size(), 1000u);
  EXPECT_EQ(set.n_positions, 100);
  std::set<std::pair<double, double>> cells;
  for (int p = 0; p < 100; ++p) {
    const Candidate& first = set.candidates[p * 10];
    const Candidate& last = set.candidates[p * 10 + 9];
    EXPECT_DOUBLE_EQ(first.pitch, -0.75);  // both endpoints of pitch_range included
    EXPECT_DOUBLE_EQ(last.pitch, 0.75);
    for (int k = 0; k < 10; ++k) {
      const Candidate& c = set.candidates[p * 10 + k];
      EXPECT_EQ(c.position_index, p);
      EXPECT_NEAR(c.pitch, -0.75 + k * 1.5 / 9, 1e-12);
      EXPECT_TRUE(c.position_eye_in_world.isApprox(
          (BasePose(c.x, c.y, c.z, c.yaw) * s.input.robot.base_from_camera).translation()));
    }
    cells.insert({first.x, first.y});
  }
  EXPECT_EQ(cells.size(), 100u) << "positions are sampled without replacement";
}

TEST(ElevationGenerator, PositivePitchLooksDown) {
  // REP-103: T_y(+p) turns the nose (+x) down. With a level mount the optical
  // axis points at elevation -p.
  Scene s = MakeScene();
  s.input.robot.base_from_camera = BodyFromOptical();
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kElevation));
  for (const Candidate& c : set.candidates) {
    const Eigen::Vector3d axis = c.world_from_camera.linear().col(2);
    EXPECT_NEAR(axis.z(), -std::sin(c.pitch), 1e-12);
  }
  const Rigid3d down = CameraPoseFromBase(BasePose(0, 0, 0, 0), 0.5, BodyFromOptical());
  EXPECT_LT(down.linear().col(2).z(), 0.0);
}

TEST(ElevationGenerator, NoCandidateBehindTheWall) {
  // Cells behind the wall (x > 1.8 within its y span, seen from the robot) are reachable only
  // around the wall ends; candidates never sit on the wall or inside the footprint margin.
  const Scene s = MakeScene();
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kElevation));
  for (const Candidate& c : set.candidates) {
    const bool on_wall =
        c.x > 1.4 - 0.35 && c.x < 1.8 + 0.35 && c.y > -0.2 - 0.35 && c.y < 1.5 + 0.35;
    EXPECT_FALSE(on_wall) << c.x << ", " << c.y;
  }
}

TEST(ElevationGenerator, FewerReachableCellsThanM) {
  Scene s = MakeScene();
  s.map = test::FlatMap(14, 14, 0.06, Eigen::Vector2d::Zero(), 0.0);  // 0.84 m square
  s.input.elevation = &s.map;
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kElevation));
  // Only the cells whose 0.35 m footprint fits: 14 - 2 * 5 = 4 per side.
  EXPECT_EQ(set.n_positions, 16);
  EXPECT_EQ(set.candidates.size(), 160u);
  EXPECT_NE(set.message.find("fewer than M"), std::string::npos) << set.message;
}

TEST(ElevationGenerator, NoReachableCellIsAnOutcome) {
  Scene s = MakeScene();
  s.input.world_from_base = BasePose(50, 50, 0.4, 0);  // outside the map
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kElevation));
  EXPECT_TRUE(set.candidates.empty());
  EXPECT_NE(set.message.find("outside the elevation map"), std::string::npos) << set.message;
}

TEST(ShellGenerator, ShellsHemisphereAndReachability) {
  const Scene s = MakeScene();
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kShell));
  ASSERT_EQ(set.candidates.size(), 700u);  // radii 2, 2.5, ..., 5 m x 100
  int below = 0, unreachable = 0, outside = 0;
  for (const Candidate& c : set.candidates) {
    below += c.z < s.input.target_centroid_in_world.z() ? 1 : 0;
    unreachable += c.reachable ? 0 : 1;
    outside += c.reason == "outside the elevation map" ? 1 : 0;
  }
  EXPECT_EQ(below, 0);
  EXPECT_GT(unreachable, 0);  // the ablation counts these
  EXPECT_GT(outside, 0);      // 5 m shells leave the 7.7 m map

  GeneratorOptions full = Options(GeneratorKind::kShell);
  full.shell.upper_hemisphere_only = false;
  int below_full = 0;
  for (const Candidate& c : GenerateCandidates(s.input, full).candidates)
    below_full += c.z < s.input.target_centroid_in_world.z() ? 1 : 0;
  EXPECT_EQ(below_full, 350);
}

TEST(ShellGenerator, WithoutMapNothingIsChecked) {
  Scene s = MakeScene();
  s.input.elevation = nullptr;
  const CandidateSet set = GenerateCandidates(s.input, Options(GeneratorKind::kShell));
  EXPECT_EQ(set.n_reachable, 700);
  EXPECT_FALSE(set.has_traversability);
  EXPECT_EQ(set.candidates[0].reason, "not checked (no elevation map)");
}

TEST(Generators, BadInputThrows) {
  Scene s = MakeScene();
  GeneratorOptions o = Options(GeneratorKind::kElevation);
  o.elevation.num_positions = 0;
  EXPECT_THROW(GenerateCandidates(s.input, o), InputError);
  o.elevation.num_positions = 1000000;
  EXPECT_THROW(GenerateCandidates(s.input, o), InputError);
  o = Options(GeneratorKind::kElevation);
  o.elevation.num_pitches = 0;
  EXPECT_THROW(GenerateCandidates(s.input, o), InputError);
  o.elevation.num_pitches = 100000;
  EXPECT_THROW(GenerateCandidates(s.input, o), InputError);

  GeneratorOptions shell = Options(GeneratorKind::kShell);
  shell.shell.radius_step = 0;
  EXPECT_THROW(GenerateCandidates(s.input, shell), InputError);
  shell = Options(GeneratorKind::kShell);
  shell.shell.radius_min = 6;  // > radius_max
  EXPECT_THROW(GenerateCandidates(s.input, shell), InputError);

  Scene no_map = MakeScene();
  no_map.input.elevation = nullptr;
  try {
    GenerateCandidates(no_map.input, Options(GeneratorKind::kElevation));
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("shell"), std::string::npos) << e.what();
  }
  Scene bad_robot = MakeScene();
  bad_robot.input.robot.pitch_range = {0.5, -0.5};
  EXPECT_THROW(GenerateCandidates(bad_robot.input, Options(GeneratorKind::kElevation)), InputError);
  Scene bad_target = MakeScene();
  bad_target.input.target_centroid_in_world.x() = NAN;
  EXPECT_THROW(GenerateCandidates(bad_target.input, Options(GeneratorKind::kShell)), InputError);
}

TEST(Generators, NamesRoundTrip) {
  for (GeneratorKind k : {GeneratorKind::kElevation, GeneratorKind::kShell}) {
    GeneratorKind back;
    ASSERT_TRUE(FromString(ToString(k), &back));
    EXPECT_EQ(back, k);
  }
  GeneratorKind k;
  EXPECT_FALSE(FromString("sphere", &k));
}

}  // namespace
}  // namespace oanbv
