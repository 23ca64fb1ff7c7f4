// Occluders from the elevation map (core/planning/map_occluders.h): which faces are
// sampled, where the samples lie, the keep-out around the person, bad input,
// and that the faces close the height field for line-of-sight tests.
#include "core/planning/map_occluders.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/geometry/error.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

using test::FlatMap;
using test::RaiseBox;

TEST(MapOccluders, FlatTerrainAndRoughnessBelowTheThresholdGiveNothing) {
  ElevationMap m = FlatMap(40, 40, 0.06, Eigen::Vector2d(0, 0));
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> noise(-0.024, 0.024);  // steps of at most 4.8 cm < 5 cm
  for (double& h : m.data) h = noise(rng);
  const MapOccluders mo = MapOccluderPoints(m, {}, MapOccluderOptions());
  EXPECT_EQ(mo.n_faces, 0u);
  EXPECT_TRUE(mo.points.empty());
}

TEST(MapOccluders, OneRaisedCellGivesFourSampledFacesOnItsEdges) {
  ElevationMap m = FlatMap(11, 11, 0.06, Eigen::Vector2d(0, 0));
  m.At(5, 5) = 0.5;  // the centre cell, centred on (0, 0)
  MapOccluderOptions o;
  const MapOccluders mo = MapOccluderPoints(m, {}, o);
  EXPECT_EQ(mo.n_faces, 4u);
  EXPECT_EQ(mo.n_tops, 1u);
  // 0.06 / 0.02 = 3 steps along the edge, 0.5 / 0.02 = 25 in height, ends
  // included; the top is a 4 x 4 grid.
  EXPECT_EQ(mo.points.size(), 4u * 4u * 26u + 16u);
  float zmin = 1e9f, zmax = -1e9f;
  for (const auto& p : mo.points) {
    // Inside the cell's square [-0.03, 0.03]^2; below the top, on its boundary.
    const float ax = std::abs(p.x()), ay = std::abs(p.y());
    EXPECT_LE(std::max(ax, ay), 0.03f + 1e-6f);
    if (p.z() < 0.5f) {
      EXPECT_NEAR(std::max(ax, ay), 0.03f, 1e-6f);
    }
    zmin = std::min(zmin, p.z());
    zmax = std::max(zmax, p.z());
  }
  EXPECT_FLOAT_EQ(zmin, 0.0f);
  EXPECT_FLOAT_EQ(zmax, 0.5f);
  // The flat neighbours (no face of their own) get no top.
  size_t top = 0;
  for (const auto& p : mo.points) top += p.z() == 0.5f ? 1 : 0;
  EXPECT_EQ(top, 16u + 4u * 4u);  // the top grid and the upper row of each face
  // A step of exactly the threshold is not a face; just over it is.
  ElevationMap step = FlatMap(5, 5, 0.06, Eigen::Vector2d(0, 0));
  step.At(2, 2) = 0.05;
  EXPECT_EQ(MapOccluderPoints(step, {}, o).n_faces, 0u);
  step.At(2, 2) = 0.051;
  EXPECT_EQ(MapOccluderPoints(step, {}, o).n_faces, 4u);
}

TEST(MapOccluders, NoFaceTowardsUnknownCellsOrOutsideTheMap) {
  ElevationMap m = FlatMap(5, 5, 0.06, Eigen::Vector2d(0, 0));
  m.At(2, 2) = 1.0;
  m.At(3, 2) = std::nan("");  // the +x neighbour has no data
  EXPECT_EQ(MapOccluderPoints(m, {}, MapOccluderOptions()).n_faces, 3u);
  // A raised border cell: its outward side is outside the map.
  ElevationMap b = FlatMap(5, 5, 0.06, Eigen::Vector2d(0, 0));
  b.At(0, 2) = 1.0;
  EXPECT_EQ(MapOccluderPoints(b, {}, MapOccluderOptions()).n_faces, 3u);
}

TEST(MapOccluders, CellsNearThePersonGiveNoFaces) {
  ElevationMap m = FlatMap(41, 41, 0.06, Eigen::Vector2d(0, 0));
  RaiseBox(&m, -0.2, 0.2, -0.2, 0.2, 0.4);  // the person's own LiDAR returns
  RaiseBox(&m, 0.6, 0.7, -0.5, 0.5, 1.0);   // a wall 0.6 m away
  const MapOccluders all = MapOccluderPoints(m, {}, MapOccluderOptions());
  std::vector<Eigen::Vector3f> person;  // points over the person's block, 5 cm apart
  for (float x = -0.2f; x <= 0.2001f; x += 0.05f)
    for (float y = -0.2f; y <= 0.2001f; y += 0.05f) person.emplace_back(x, y, 0.3f);
  const MapOccluders kept = MapOccluderPoints(m, person, MapOccluderOptions());
  EXPECT_LT(kept.n_faces, all.n_faces);
  EXPECT_GT(kept.n_cells_kept_out, 0u);
  // No sample within the person's block; the wall is all there.
  size_t wall = 0;
  for (const auto& p : kept.points) {
    EXPECT_FALSE(std::abs(p.x()) < 0.3f && std::abs(p.y()) < 0.3f) << p.transpose();
    wall += p.x() > 0.5f ? 1 : 0;
  }
  size_t wall_all = 0;
  for (const auto& p : all.points) wall_all += p.x() > 0.5f ? 1 : 0;
  EXPECT_EQ(wall, wall_all);
  EXPECT_GT(wall, 0u);
  // keep_out_radius 0 keeps out only cells whose centre is a keep-out point.
  MapOccluderOptions none;
  none.keep_out_radius = 0;
  EXPECT_EQ(MapOccluderPoints(m, {{5.0f, 5.0f, 0.0f}}, none).n_faces, all.n_faces);
}

TEST(MapOccluders, BadInputGetsClearErrors) {
  const ElevationMap m = FlatMap(5, 5, 0.06, Eigen::Vector2d(0, 0));
  MapOccluderOptions o;
  o.spacing = 0;
  EXPECT_THROW(MapOccluderPoints(m, {}, o), InputError);
  o = MapOccluderOptions();
  o.spacing = 0.1;  // coarser than the map's cells
  EXPECT_THROW(MapOccluderPoints(m, {}, o), InputError);
  o = MapOccluderOptions();
  o.min_face_height = std::nan("");
  EXPECT_THROW(MapOccluderPoints(m, {}, o), InputError);
  o = MapOccluderOptions();
  o.keep_out_radius = -1;
  EXPECT_THROW(MapOccluderPoints(m, {}, o), InputError);
  EXPECT_THROW(MapOccluderPoints(m, {{0, std::nanf(""), 0}}, MapOccluderOptions()), InputError);
  ElevationMap bad = m;
  bad.data.pop_back();
  EXPECT_THROW(MapOccluderPoints(bad, {}, MapOccluderOptions()), InputError);
  // Too many samples: refused with the count, nothing half-built.
  ElevationMap tall = FlatMap(20, 20, 0.06, Eigen::Vector2d(0, 0));
  for (int i = 0; i < 20; i += 2)
    for (int j = 0; j < 20; ++j) tall.At(i, j) = 5.0;
  o = MapOccluderOptions();
  o.max_points = 1000;
  try {
    MapOccluderPoints(tall, {}, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("more than 1000"), std::string::npos) << e.what();
  }
}

// Every segment between two points above a random height field whose steps
// are all over the face threshold (blocks on flat ground, heights in 0.1 m
// steps) and that passes below it comes within half a sample diagonal of a
// sample: the faces close the 2.5D map.
TEST(MapOccluders, FacesCloseTheHeightFieldForEverySegmentThatDipsBelowIt) {
  const double res = 0.06;
  ElevationMap m = FlatMap(50, 50, res, Eigen::Vector2d(0, 0));
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0, 1);
  // Blocks of random size and height on flat ground.
  for (int k = 0; k < 25; ++k) {
    const double x0 = -1.4 + 2.6 * u(rng), y0 = -1.4 + 2.6 * u(rng);
    RaiseBox(&m, x0, x0 + 0.05 + 0.4 * u(rng), y0, y0 + 0.05 + 0.4 * u(rng),
             0.1 * std::floor(1 + 12 * u(rng)));
  }
  MapOccluderOptions o;
  const MapOccluders mo = MapOccluderPoints(m, {}, o);
  ASSERT_GT(mo.points.size(), 1000u);
  auto height = [&](double x, double y) {
    const auto c = m.CellOf(Eigen::Vector2d(x, y));
    return c ? m.At(c->x(), c->y()) : 0.0;
  };
  const double reach = 0.5 * std::sqrt(2.0) * o.spacing + 1e-6;
  int dipping = 0;
  for (int trial = 0; trial < 400; ++trial) {
    // Ends above their own cell, inside the map.
    Eigen::Vector3d a(-1.4 + 2.8 * u(rng), -1.4 + 2.8 * u(rng), 0),
        b(-1.4 + 2.8 * u(rng), -1.4 + 2.8 * u(rng), 0);
    a.z() = height(a.x(), a.y()) + 0.02 + 0.6 * u(rng);
    b.z() = height(b.x(), b.y()) + 0.02 + 0.6 * u(rng);
    // Deepest dip below the map along the segment (fine steps).
    double dip = 0;
    const int steps = 4000;
    for (int s = 0; s <= steps; ++s) {
      const Eigen::Vector3d p = a + (b - a) * (static_cast<double>(s) / steps);
      dip = std::max(dip, height(p.x(), p.y()) - p.z());
    }
    if (dip <= 1e-3) continue;
    ++dipping;
    double best = 1e9;
    const Eigen::Vector3d d = b - a;
    for (const auto& q : mo.points) {
      const Eigen::Vector3d w = q.cast<double>() - a;
      const double t = std::clamp(w.dot(d) / d.squaredNorm(), 0.0, 1.0);
      best = std::min(best, (w - t * d).norm());
    }
    EXPECT_LE(best, reach) << "segment " << a.transpose() << " -> " << b.transpose() << " dips "
                           << dip;
  }
  EXPECT_GT(dipping, 50);
}

TEST(UnmappedLineOfSight, CountsLinesThatCrossEnoughUnknownCellsInsideTheMap) {
  ElevationMap m = FlatMap(100, 100, 0.06, Eigen::Vector2d(0, 0));  // x, y in [-2.97, 2.97]
  // A LiDAR shadow: x in [0.5, 1.0], y in [-1, 0.4].
  for (int iy = 0; iy < m.height; ++iy)
    for (int ix = 0; ix < m.width; ++ix) {
      const Eigen::Vector2d c = m.CellCentre(ix, iy);
      if (c.x() >= 0.5 && c.x() <= 1.0 && c.y() >= -1.0 && c.y() <= 0.4)
        m.At(ix, iy) = std::nan("");
    }
  const Eigen::Vector3d eye(0, 0, 0.5);
  const std::vector<Eigen::Vector3f> behind{{2, 0, 0.2f},
                                            {2, -0.2f, 0.2f}};  // through 0.5 m of shadow
  const std::vector<Eigen::Vector3f> beside{{2, 1.5f, 0.2f}};   // passes above it (y > 0.4)
  EXPECT_DOUBLE_EQ(UnmappedLineOfSightShare(m, eye, behind), 1.0);
  EXPECT_DOUBLE_EQ(UnmappedLineOfSightShare(m, eye, beside), 0.0);
  std::vector<Eigen::Vector3f> both = behind;
  both.insert(both.end(), beside.begin(), beside.end());
  EXPECT_NEAR(UnmappedLineOfSightShare(m, eye, both), 2.0 / 3.0, 1e-12);
  // 0.5 m of shadow is not 0.6 m.
  EXPECT_DOUBLE_EQ(UnmappedLineOfSightShare(m, eye, behind, 0.6), 0.0);
  // Outside the map is not unmapped ground: a line from far outside.
  const std::vector<Eigen::Vector3f> outside{{-10, 0, 0.2f}};
  EXPECT_DOUBLE_EQ(UnmappedLineOfSightShare(m, Eigen::Vector3d(-20, 0, 0.5), outside), 0.0);
  EXPECT_DOUBLE_EQ(UnmappedLineOfSightShare(m, eye, {}), 0.0);
  EXPECT_THROW(UnmappedLineOfSightShare(m, Eigen::Vector3d(0, std::nan(""), 0), behind),
               InputError);
  EXPECT_THROW(UnmappedLineOfSightShare(m, eye, {{std::nanf(""), 0, 0}}), InputError);
  EXPECT_THROW(UnmappedLineOfSightShare(m, eye, behind, -1), InputError);
}

}  // namespace
}  // namespace oanbv
