// Part-aware mesh-to-cloud alignment (Alg. 1, lines 14-20).
//
// The estimator's mesh m* is appearance-based and poorly localized in depth
// (SAT-HMR's pelvis depth is off by ~15% in our simulated estimator, 0.5 m at
// 3.7 m), but well placed in the image. We move m* onto the target points
// P_tgt and apply the same transform to the whole mesh:
// M_aligned = T_icp * T_init * m*.
//
// Steps:
//  1. initial guess T_init (`initial_guess`):
//     - kRayDepth (default, needs the camera): slide m* along the viewing ray
//       of its centroid by the median of (observed depth - estimated depth)
//       over the pixels where both exist. The estimated depth is m*'s
//       front-most surface (a z-buffer of its vertices in cells of
//       `ray_cell_px` pixels, so self-occlusion is handled); the slide is
//       repeated (re-rendering the z-buffer) until it changes by < 5 mm, at
//       most `ray_iterations` times, because the slide also rescales m*'s
//       silhouette. Without a camera, or when fewer than 10 pixels match,
//       it falls back to kCentroid and says so.
//     - kCentroid: translate the source's centroid onto P_tgt's.
//  2. source = vertices of m_part (the visible parts Pi*; the whole mesh in
//     kFull or when Pi* is empty) that face the camera, with area-weighted
//     vertex normals.
//  3. point-to-plane ICP (PCL) with P_tgt as PCL's source and the mesh
//     source as its target: every observed point must lie on the body but
//     most of the body was not observed (occluded, out of frame), so
//     correspondences go from P_tgt to the mesh and the residual is along
//     the mesh normal. Coarse-to-fine correspondence distances, trimmed
//     rejection of the worst (1 - trim_ratio) correspondences (background
//     that bled into P_tgt, mislabelled parts). `dof` = kTranslation
//     (default) solves for a translation only; kRigid for a full rotation
//     and translation (measured on 110 simulated outdoor captures: rotation
//     made the result worse, see docs/EXTRACTION.md).
//  4. if the ICP result explains P_tgt worse than the initial guess (lower
//     share of P_tgt within the inlier distance of the source), keep the
//     initial guess and say so. The inlier distance is inlier_distance,
//     widened to 2.5 robust sigmas of step 1's depth residuals (depth noise
//     grows with range: 57 mm RMS at 3.7 m for a D435i).
#pragma once

#include <optional>

#include "core/geometry/camera.h"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "core/geometry/cancel.h"
#include "core/geometry/rigid.h"

namespace oanbv {

using MeshVertices = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using MeshFaces = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

enum class AlignmentMode { kPart, kFull, kNone };
const char* ToString(AlignmentMode m);  // "part", "full", "none"
bool AlignmentModeFromString(const std::string& s, AlignmentMode* m);

enum class InitialGuess { kNone, kCentroid, kRayDepth };
const char* ToString(InitialGuess g);  // "none", "centroid", "ray-depth"
bool InitialGuessFromString(const std::string& s, InitialGuess* g);

enum class IcpDof { kTranslation, kRigid };
const char* ToString(IcpDof d);  // "translation", "rigid"
bool IcpDofFromString(const std::string& s, IcpDof* d);

struct AlignmentOptions {
  // kPart uses the visible parts when given (falls back to kFull without
  // them, and says so); kFull always the whole mesh; kNone skips ICP and
  // only applies the initial guess (the "unaligned estimate" baseline is
  // the estimate itself, measured separately).
  AlignmentMode mode = AlignmentMode::kPart;
  InitialGuess initial_guess = InitialGuess::kRayDepth;  // step 1
  int ray_iterations = 4;                                // step 1, kRayDepth: z-buffer re-renders
  double ray_cell_px =
      8;  // step 1, kRayDepth: z-buffer cell at 640 px wide (scaled with the width)
  IcpDof dof = IcpDof::kTranslation;  // step 3
  int max_iterations = 30;            // total ICP iterations over the schedule
  std::vector<double> correspondence_schedule = {0.15, 0.08};  // m, coarse to fine
  double inlier_distance = 0.05;  // a target point within this of the mesh is an inlier, m
  double trim_ratio = 0.5;        // share of correspondences kept each iteration
  size_t max_icp_points = 2000;   // P_tgt is subsampled (every k-th point) to this for ICP
  bool front_facing_only = true;  // drop source vertices facing away from the camera
  size_t min_target_points = 30;  // fewer P_tgt points: alignment is not attempted

  bool IsValid(std::string* error) const;
};

struct AlignmentInput {
  MeshVertices vertices_in_world;                // m*, the whole estimated mesh (N x 3)
  MeshFaces faces;                               // its faces (for normals)
  std::vector<int> part_vertices;                // indices of m_part in m*; empty = no parts given
  std::vector<Eigen::Vector3f> target_in_world;  // P_tgt
  // The camera centre, for the front-facing test (taken from
  // world_from_camera when `camera` is set).
  Eigen::Vector3d camera_in_world = Eigen::Vector3d::Zero();
  // The capture's camera; needed by InitialGuess::kRayDepth.
  std::optional<PinholeCamera> camera;
  Rigid3d world_from_camera = Rigid3d::Identity();
};

struct AlignmentResult {
  bool ran = false;                           // ICP was attempted (enough target points)
  AlignmentMode mode = AlignmentMode::kNone;  // what actually ran
  bool converged = false;                     // PCL's convergence criterion met
  int iterations = 0;                         // ICP iterations run
  double fitness = 0;          // PCL fitness score (mean squared correspondence distance, m^2)
  double inlier_rmse = 0;      // RMSE of P_tgt points within inlier_distance of the mesh, m
  double inlier_fraction = 0;  // share of P_tgt within inlier_distance, [0, 1]
  double initial_inlier_fraction = 0;  // same for the initial guess
  double initial_inlier_rmse = 0;
  InitialGuess initial_guess = InitialGuess::kNone;  // the guess that ran (after fallbacks)
  int ray_matched_pixels = 0;     // kRayDepth: target points with an estimated depth (last pass)
  double depth_residual_mad = 0;  // kRayDepth: MAD of the depth residuals (last pass), m
  double inlier_distance = 0;     // the distance the inlier figures used, m (see step 4)
  double ray_shift = 0;           // kRayDepth: total slide along the viewing ray, m (+ = away)
  Rigid3d world_from_initial = Rigid3d::Identity();  // T_init
  bool kept_initial = false;  // ICP ended worse than it started; initial guess kept
  size_t source_points = 0;   // vertices used as the ICP source
  Rigid3d world_from_estimate = Rigid3d::Identity();  // T_icp * T_init: M_aligned = T * m*
  MeshVertices aligned_vertices;                      // M_aligned (N x 3, world)
  std::string message;
};

// Throws InputError on invalid options, empty mesh, non-finite vertices or
// part indices out of range. Too few target points is data (ran = false,
// aligned = the estimate unchanged).
// Polls `cancel` between ICP stages and ray-depth passes, and throws
// Cancelled (core/geometry/cancel.h).
AlignmentResult AlignMesh(const AlignmentInput& input, const AlignmentOptions& options,
                          const CancelToken* cancel = nullptr);

// Mean per-vertex position error: mean_i |a_i - b_i| (m). Throws InputError
// on different vertex counts or empty meshes.
double Mpvpe(const MeshVertices& a, const MeshVertices& b);

// Area-weighted vertex normals (unit; zero for isolated vertices).
MeshVertices VertexNormals(const MeshVertices& vertices, const MeshFaces& faces);

}  // namespace oanbv
