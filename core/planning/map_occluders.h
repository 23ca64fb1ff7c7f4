// Occluders from the elevation map: what the robot's LiDAR saw and its depth
// camera did not.
//
// The paper's occlusion test (Eq. 3) uses the camera's point cloud only, so a
// wall the camera never saw (beside or behind it, or seen edge-on) hides
// nothing, and a candidate behind it can score S_o = 1 while the robot would
// see a wall. The elevation map is built from a 360-degree LiDAR. We sample
// its obstacles, as a 2.5D height field, into points and add them to P_bg;
// the occlusion test itself (docs/EVALUATOR.md) is unchanged.
//
// Rules (docs/EVALUATOR.md, "Occluders from the elevation map"):
//  * A face lies on the shared edge of a cell c and a 4-neighbour n, both
//    with data, when h_c - h_n > min_face_height; it spans heights
//    [h_n, h_c]. Faces towards cells without data are not sampled (unknown,
//    not empty: nothing is assumed there).
//  * A cell with at least one face also gets its top (at h_c) sampled.
//  * Samples on a regular grid of each face and top, ends included, at most
//    `spacing` apart.
//  * Cells whose centre lies within keep_out_radius (xy) of a keep-out point
//    (the aligned mesh and P_tgt) give nothing: the LiDAR sees the person
//    too, and the person must not hide itself through the map.
//  * Heights are the highest return per cell, so an overhang (a table, a
//    branch) becomes a solid column: the map over-occludes there.
//
// What this catches: a straight segment between two points above the map
// that passes below it is descending or ascending, so it enters the solid
// through a top or a face and leaves through a face or a top. Where every
// step between neighbours is either 0 or over min_face_height (walls,
// boxes, vehicles on flat ground), it crosses a sampled face and comes
// within half a sample diagonal of a sample (tested). Terrain whose steps
// are all under min_face_height (a smooth hill, a ramp) gives no samples: a
// ridge the camera did not see does not occlude.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

#include "core/geometry/cancel.h"
#include "core/perception/target_state.h"
#include "core/planning/elevation_map.h"

namespace oanbv {

struct MapOccluderOptions {
  // Faces lower than this are terrain roughness and map noise, not
  // obstacles, m (> 0). 5 cm = the occlusion test's tau_abs.
  double min_face_height = 0.05;
  // Sample spacing on a face, m: at most the evaluator's point radius s
  // (0.02 m), so neighbouring footprint discs overlap and a face seen from
  // 1.5 m or more has no holes. In (0.001, resolution].
  double spacing = 0.02;
  // Cells this close (xy) to the person give no faces, m, >= 0.
  double keep_out_radius = 0.15;
  // Refuse maps that would give more samples than this (the evaluator's
  // time grows with the scene; 128 x 128 Go2 maps give tens of thousands).
  size_t max_points = 2'000'000;
  bool IsValid(std::string* error) const;
};

struct MapOccluders {
  std::vector<Eigen::Vector3f> points;  // world frame, m
  size_t n_faces = 0;
  size_t n_tops = 0;            // cells with a face, whose top was sampled too
  size_t n_cells_kept_out = 0;  // cells with data left out near the person
  // One line for plans and reports, e.g. "elevation map: 476 faces and 302
  // tops, 41184 points (faces over 0.05 m, spacing 0.02 m; 61 cells within
  // 0.15 m of the person left out)".
  std::string Describe(const MapOccluderOptions& options) const;
};

// Throws InputError for invalid options or an invalid map, and when the map
// would give more than options.max_points samples.
MapOccluders MapOccluderPoints(const ElevationMap& map,
                               const std::vector<Eigen::Vector3f>& keep_out,
                               const MapOccluderOptions& options);

// MapOccluderPoints with the state's mesh and P_tgt as the keep-out, the
// samples appended to state->background_points_in_world. Returns them too.
MapOccluders AddMapOccluders(const ElevationMap& map, const MapOccluderOptions& options,
                             TargetState* state);

// How much of a view rests on ground the LiDAR never saw: the share of
// `points` (e.g. a subsample of the mesh) whose line of sight from `eye`
// crosses, in its xy projection, at least `min_length` m of cells without
// data inside the map. Those cells lie behind obstacles (LiDAR shadows);
// anything may stand there, and the occlusion test cannot know. Outside
// the map does not count (the map is a window around the robot; the person
// is often beyond it). Samples every resolution / 2 along the segment. 0 for
// no points. Throws InputError for a non-finite eye or point or a bad map.
inline constexpr double kMinUnmappedLength = 0.3;  // m
double UnmappedLineOfSightShare(const ElevationMap& map, const Eigen::Vector3d& eye,
                                const std::vector<Eigen::Vector3f>& points,
                                double min_length = kMinUnmappedLength);

// From this unmapped share on, plans, the plan table and the operator page
// warn that a view looks across unmapped ground.
inline constexpr double kUnmappedWarnShare = 0.25;

// UnmappedLineOfSightShare of every candidate's camera centre over
// `n_samples` mesh vertices spread over the body (every size / n_samples-th).
// Polls `cancel` every 64 eyes (core/geometry/cancel.h).
inline constexpr size_t kUnmappedSamples = 64;
std::vector<double> UnmappedShares(const ElevationMap& map,
                                   const std::vector<Eigen::Vector3d>& eyes,
                                   const std::vector<Eigen::Vector3f>& mesh,
                                   size_t n_samples = kUnmappedSamples,
                                   const CancelToken* cancel = nullptr);

}  // namespace oanbv
