// The walk to a candidate (core/planning/walk.h) on a known grid: a wall
// with a gap, where the shortest 8-connected path over reachable cells is
// worked out by hand.
#include "core/planning/walk.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

// 12 x 7 cells of 0.1 m, origin at cell (0, 0)'s centre = (0, 0). A wall
// (1 m high) at ix = 5 for iy = 0..4; the step test then also rules out
// ix = 4..6 for iy = 0..5 (cells next to the wall), leaving the corridor
// iy = 6, ix = 4..6. Footprint radius 0: a cell alone must be step-ok.
struct WallScene {
  ElevationMap map;
  TraversabilityResult trav;
  Eigen::Vector2d robot{0.1, 0.1};  // cell (1, 1)
};

WallScene MakeWallScene() {
  WallScene w;
  w.map = test::FlatMap(12, 7, 0.1, Eigen::Vector2d(0.55, 0.3));
  for (int iy = 0; iy <= 4; ++iy) w.map.At(5, iy) = 1.0;
  TraversabilityOptions o;
  o.footprint_radius = 0;
  w.trav = ComputeTraversability(w.map, w.robot, o);
  return w;
}

TEST(Walk, TheShortestPathGoesThroughTheGap) {
  const WallScene w = MakeWallScene();
  ASSERT_EQ(w.map.CellOf(w.robot)->x(), 1);
  ASSERT_TRUE(w.trav.Reachable(9, 1));
  ASSERT_FALSE(w.trav.Reachable(5, 5));
  ASSERT_TRUE(w.trav.Reachable(5, 6));
  const WalkField f = ComputeWalks(w.map, w.trav, w.robot);
  const Walk walk = WalkTo(f, w.map.CellCentre(9, 1));
  ASSERT_TRUE(walk.found);
  // (1,1) -> (4,6): 3 diagonal + 2 straight; (4,6) -> (6,6): 2 straight;
  // (6,6) -> (9,1): 3 diagonal + 2 straight. In cells, times 0.1 m.
  const double cells = 2 * (3 * std::sqrt(2.0) + 2) + 2;
  EXPECT_NEAR(walk.length_m, 0.1 * cells, 1e-9);
  // The path: robot, cell centres from the start to the base's cell, base;
  // each step to a neighbouring reachable cell, through the corridor.
  ASSERT_GE(walk.xy.size(), 4u);
  EXPECT_TRUE(walk.xy.front().isApprox(w.robot));
  EXPECT_TRUE(walk.xy.back().isApprox(w.map.CellCentre(9, 1)));
  bool through_corridor = false;
  for (size_t i = 1; i + 1 < walk.xy.size(); ++i) {
    const auto c = w.map.CellOf(walk.xy[i]);
    ASSERT_TRUE(c.has_value());
    EXPECT_TRUE(w.trav.Reachable(c->x(), c->y())) << c->transpose();
    through_corridor |= c->x() == 5 && c->y() == 6;
    if (i + 2 < walk.xy.size()) {
      const Eigen::Vector2d step = (walk.xy[i + 1] - walk.xy[i]) / 0.1;
      EXPECT_LE(std::abs(step.x()), 1 + 1e-9);
      EXPECT_LE(std::abs(step.y()), 1 + 1e-9);
    }
  }
  EXPECT_TRUE(through_corridor);
  // A base off the robot's cell centre adds its straight legs.
  const Walk off = WalkTo(f, w.map.CellCentre(9, 1) + Eigen::Vector2d(0.03, 0.04));
  EXPECT_NEAR(off.length_m, walk.length_m + 0.05, 1e-9);
}

TEST(Walk, NoWalkToUnreachableCellsOrOffTheMap) {
  const WallScene w = MakeWallScene();
  const WalkField f = ComputeWalks(w.map, w.trav, w.robot);
  EXPECT_FALSE(WalkTo(f, w.map.CellCentre(5, 2)).found);     // the wall
  EXPECT_FALSE(WalkTo(f, w.map.CellCentre(4, 0)).found);     // next to it
  EXPECT_FALSE(WalkTo(f, Eigen::Vector2d(5.0, 5.0)).found);  // off the map
  EXPECT_EQ(WalkTo(f, w.map.CellCentre(4, 0)).length_m, -1);
  // The start cell itself: the straight leg only.
  EXPECT_NEAR(WalkTo(f, w.robot).length_m, 0, 1e-12);
  // A robot standing nowhere reachable: no walks at all.
  TraversabilityOptions o;
  o.footprint_radius = 0;
  o.start_search_radius = 0.01;
  const Eigen::Vector2d in_wall = w.map.CellCentre(5, 2);
  const TraversabilityResult stuck = ComputeTraversability(w.map, in_wall, o);
  const WalkField none = ComputeWalks(w.map, stuck, in_wall);
  EXPECT_FALSE(none.has_start);
  EXPECT_FALSE(WalkTo(none, w.map.CellCentre(9, 1)).found);
  // A traversability of another grid is refused.
  TraversabilityResult other = w.trav;
  other.width = 3;
  EXPECT_THROW(ComputeWalks(w.map, other, w.robot), InputError);
}

}  // namespace
}  // namespace oanbv
