#include "core/planning/traversability.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

using test::FlatMap;
using test::RaiseBox;

TraversabilityOptions Opts(double footprint = 0.35) {
  TraversabilityOptions o;
  o.footprint_radius = footprint;
  return o;
}

TEST(Traversability, FlatMapReachableExceptFootprintBorder) {
  const ElevationMap map = FlatMap(40, 30, 0.06, Eigen::Vector2d(1.0, 2.0));
  const auto r = ComputeTraversability(map, Eigen::Vector2d(1.0, 2.0), Opts());
  ASSERT_TRUE(r.has_start);
  EXPECT_FALSE(r.start_moved);
  // The footprint (0.35 m = 5.83 cells) must fit inside the map: a 5-cell border is lost.
  const int border = 5;
  EXPECT_EQ(r.n_traversable, static_cast<size_t>((40 - 2 * border) * (30 - 2 * border)));
  EXPECT_EQ(r.n_reachable, r.n_traversable);
  EXPECT_EQ(r.At(4, 15), CellState::kFootprint);
  EXPECT_EQ(r.At(5, 15), CellState::kReachable);
  EXPECT_EQ(r.At(34, 15), CellState::kReachable);
  EXPECT_EQ(r.At(35, 15), CellState::kFootprint);
}

TEST(Traversability, StepThreshold) {
  // A ramp rising 0.10 m per cell along x is traversable, one rising 0.20 m is not.
  for (double slope : {0.10, 0.20}) {
    ElevationMap map = FlatMap(20, 20, 0.06, Eigen::Vector2d::Zero());
    for (int iy = 0; iy < 20; ++iy)
      for (int ix = 0; ix < 20; ++ix) map.At(ix, iy) = slope * ix;
    const auto r = ComputeTraversability(map, Eigen::Vector2d::Zero(), Opts(0.0));
    EXPECT_EQ(r.n_step_ok, slope < 0.15 ? 400u : 0u) << slope;
    EXPECT_EQ(r.At(10, 10), slope < 0.15 ? CellState::kReachable : CellState::kStepTooHigh);
  }
}

TEST(Traversability, WallDisconnectsFarSide) {
  // A 1 m wall across the whole map at x in [1.0, 1.2]: the far side is traversable but not
  // connected (the paper would sample it; we do not).
  ElevationMap map = FlatMap(128, 128, 0.06, Eigen::Vector2d::Zero());
  RaiseBox(&map, 1.0, 1.2, -10, 10, 1.0);
  const auto r = ComputeTraversability(map, Eigen::Vector2d::Zero(), Opts());
  const auto near = map.CellOf(Eigen::Vector2d(0.3, 0.0)).value();
  // The wall's face (its middle cells are flat on top: step-ok, but no footprint fits).
  const auto wall = map.CellOf(Eigen::Vector2d(1.05, 0.0)).value();
  const auto top = map.CellOf(Eigen::Vector2d(1.11, 0.0)).value();
  const auto edge = map.CellOf(Eigen::Vector2d(0.8, 0.0)).value();
  const auto far = map.CellOf(Eigen::Vector2d(2.5, 0.0)).value();
  EXPECT_EQ(r.At(near.x(), near.y()), CellState::kReachable);
  EXPECT_EQ(r.At(wall.x(), wall.y()), CellState::kStepTooHigh);
  EXPECT_EQ(r.At(top.x(), top.y()), CellState::kFootprint);
  EXPECT_EQ(r.At(edge.x(), edge.y()), CellState::kFootprint);
  EXPECT_EQ(r.At(far.x(), far.y()), CellState::kDisconnected);
  EXPECT_LT(r.n_reachable, r.n_traversable);
}

TEST(Traversability, GapInWallConnects) {
  // Same wall with a 1.2 m wide door: the far side becomes reachable (the
  // 0.7 m footprint passes through).
  ElevationMap map = FlatMap(128, 128, 0.06, Eigen::Vector2d::Zero());
  RaiseBox(&map, 1.0, 1.2, -10, -0.6, 1.0);
  RaiseBox(&map, 1.0, 1.2, 0.6, 10, 1.0);
  const auto r = ComputeTraversability(map, Eigen::Vector2d::Zero(), Opts());
  const auto far = map.CellOf(Eigen::Vector2d(2.5, 0.0)).value();
  EXPECT_EQ(r.At(far.x(), far.y()), CellState::kReachable);
  EXPECT_EQ(r.n_reachable, r.n_traversable);
}

TEST(Traversability, FootprintErosionIsTheDisc) {
  // One step obstacle (a spike; it and its 8 neighbours fail the step test):
  // every cell whose centre is within 0.35 m of that 3x3 block fails the
  // footprint; the next ring is reachable. With min_known_fraction = 1 a
  // single hole erodes the same disc.
  ElevationMap map = FlatMap(60, 60, 0.06, Eigen::Vector2d::Zero());
  map.At(30, 30) = std::numeric_limits<double>::quiet_NaN();
  TraversabilityOptions strict = Opts();
  strict.min_known_fraction = 1.0;
  const auto r = ComputeTraversability(map, Eigen::Vector2d(-1.0, -1.0), strict);
  EXPECT_EQ(r.At(30, 30), CellState::kNoData);
  EXPECT_EQ(r.At(35, 30), CellState::kFootprint);  // 0.30 m away
  EXPECT_EQ(r.At(36, 30), CellState::kReachable);  // 0.36 m away
  EXPECT_EQ(r.At(34, 33), CellState::kFootprint);  // 0.30 m away (4, 3)
  EXPECT_EQ(r.At(35, 34), CellState::kReachable);  // 0.384 m away (5, 4)
}

TEST(Traversability, HolesAreUnknownGroundNotObstacles) {
  // A LiDAR map speckled with unseen cells (every 3rd cell of every 2nd row,
  // 1/6 of the map): with the default min_known_fraction (0.6) the open
  // ground stays traversable; the holes themselves are not (no data).
  ElevationMap map = FlatMap(60, 60, 0.06, Eigen::Vector2d::Zero());
  for (int iy = 0; iy < 60; iy += 2)
    for (int ix = 0; ix < 60; ix += 3) map.At(ix, iy) = std::numeric_limits<double>::quiet_NaN();
  const Eigen::Vector2d robot = map.CellCentre(30, 30);
  const auto r = ComputeTraversability(map, robot, Opts());
  EXPECT_EQ(r.At(30, 30), CellState::kNoData);
  EXPECT_EQ(r.At(31, 30), CellState::kReachable);
  EXPECT_GT(r.n_reachable, 1500u) << r.message;
  // A real obstacle under the disc still forbids it.
  map.At(31, 31) = 0.5;
  const auto r2 = ComputeTraversability(map, robot, Opts());
  EXPECT_EQ(r2.At(34, 31), CellState::kFootprint);
  // Too few known cells under the disc: not traversable.
  TraversabilityOptions picky = Opts();
  picky.min_known_fraction = 0.9;
  EXPECT_EQ(ComputeTraversability(map, robot, picky).n_reachable, 0u);
}

TEST(Traversability, NoisyRobotCellStartsFromNearestTraversable) {
  ElevationMap map = FlatMap(64, 64, 0.06, Eigen::Vector2d::Zero());
  const auto robot = map.CellOf(Eigen::Vector2d::Zero()).value();
  map.At(robot.x(), robot.y()) = 0.5;  // a spike under the robot (its own leg, noise)
  const auto r = ComputeTraversability(map, Eigen::Vector2d::Zero(), Opts());
  ASSERT_TRUE(r.has_start);
  EXPECT_TRUE(r.start_moved);
  EXPECT_NE(r.start_cell, robot);
  // The spike fails the step test with its 8 neighbours; the nearest cell whose 0.35 m
  // footprint clears that 3x3 block is 7 cells (0.42 m) away, within 2 x 0.35 m.
  EXPECT_NEAR((r.start_cell - robot).cast<double>().norm(), 7.0, 1e-9);
  EXPECT_NE(r.message.find("nearest traversable"), std::string::npos) << r.message;
  EXPECT_GT(r.n_reachable, 0u);
}

TEST(Traversability, NoStartIsAnOutcomeNotAnError) {
  ElevationMap map = FlatMap(64, 64, 0.06, Eigen::Vector2d::Zero());
  RaiseBox(&map, -0.3, 0.3, -0.3, 0.3, 1.0);  // robot on a block too small to stand on
  TraversabilityOptions o = Opts();
  o.start_search_radius = 0.35;  // the nearest traversable ground is 0.69 m away
  const auto r = ComputeTraversability(map, Eigen::Vector2d::Zero(), o);
  EXPECT_FALSE(r.has_start);
  EXPECT_EQ(r.n_reachable, 0u);
  EXPECT_NE(r.message.find("nothing is reachable"), std::string::npos) << r.message;

  const auto out = ComputeTraversability(map, Eigen::Vector2d(50.0, 0.0), Opts());
  EXPECT_FALSE(out.robot_in_map);
  EXPECT_EQ(out.n_reachable, 0u);
  EXPECT_NE(out.message.find("outside the elevation map"), std::string::npos);
}

TEST(Traversability, BadInputThrows) {
  ElevationMap map = FlatMap(10, 10, 0.06, Eigen::Vector2d::Zero());
  TraversabilityOptions o;
  o.step_height = -1;
  EXPECT_THROW(ComputeTraversability(map, Eigen::Vector2d::Zero(), o), InputError);
  ElevationMap bad = map;
  bad.data.pop_back();
  EXPECT_THROW(ComputeTraversability(bad, Eigen::Vector2d::Zero(), Opts()), InputError);
  EXPECT_THROW(ComputeTraversability(map, Eigen::Vector2d(NAN, 0), Opts()), InputError);
}

}  // namespace
}  // namespace oanbv
