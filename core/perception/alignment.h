// Part-aware mesh-to-cloud alignment (Alg. 1, lines 14-20).
//
// The estimator's mesh m* is appearance-based and poorly localized in depth
// (the simulated estimator's pelvis distance is off by ~13 % 1-sigma, its
// size with it, and occluded limbs and the root's tilt are guessed), but
// well placed in the image. We move m* onto the target points P_tgt and
// apply the same rigid transform to the whole mesh:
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
//  2. source (Alg. 1 lines 14-17, m_part if Pi* != {} else m*): the
//     vertices that face the camera, with area-weighted vertex normals and
//     a part weight per vertex. kPart: vertices of the visible parts Pi*
//     weigh 1, the others `unlisted_part_weight` (0, the default, drops
//     them: the source is exactly m_part); kFull or an empty Pi*: every
//     vertex weighs 1.
//  3. point-to-plane ICP (Alg. 1 line 19), our own Gauss-Newton / IRLS
//     solver, P_tgt moving onto the fixed mesh source: every observed point
//     must lie on the body, but most of the body was not observed
//     (occluded, out of frame), so correspondences go from each P_tgt point
//     to its nearest source vertex and the residual is along that vertex's
//     normal, r = n . (T p - v). Per iteration:
//     a. correspondences within the stage's distance
//        (`correspondence_schedule`, coarse to fine);
//     b. trimming: keep the `trim_ratio` share nearest (1 = keep all);
//     c. weights w = part weight (step 2) * robust weight of r
//        (`robust_loss` at `robust_scale`: Huber, Cauchy or Tukey IRLS
//        weights; kNone = least squares);
//     d. one Gauss-Newton step on sum w r^2 linearised about the current
//        pose, J = [p x n, n]; `dof` = kRigid solves rotation + translation,
//        kTranslation the translation only. kRigid adds a prior on the
//        rotation angle theta accumulated over the run, lambda |theta|^2 with
//        lambda = (sum of w) * robust_scale^2 / rotation_prior^2: a rotation
//        of `rotation_prior` rad costs as much as a residual of
//        robust_scale on every correspondence (the estimate's root rotation
//        error is a few tenths of a radian; the few points of one or two
//        parts do not pin a rotation of the whole body). Directions the
//        normals do not constrain (eigenvalues below 1e-6 of the largest)
//        get no motion;
//     e. stop the stage when the step moves less than 1 mm and 1 mrad.
//     The solver works in a frame centred on P_tgt, so the rotation pivots
//     about the observed points (about the world origin, metres away, a
//     small rotation becomes a large slide).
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

// IRLS weight of a residual r at scale c (step 3c): kHuber 1 for |r| <= c,
// else c / |r|; kCauchy 1 / (1 + (r/c)^2); kTukey (1 - (r/c)^2)^2 for
// |r| < c, else 0; kNone 1 (least squares).
enum class RobustLoss { kNone, kHuber, kCauchy, kTukey };
const char* ToString(RobustLoss l);  // "none", "huber", "cauchy", "tukey"
bool RobustLossFromString(const std::string& s, RobustLoss* l);
double RobustWeight(RobustLoss loss, double residual, double scale);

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
  IcpDof dof = IcpDof::kRigid;  // step 3d
  int max_iterations = 30;      // total ICP iterations over the schedule (split evenly)
  std::vector<double> correspondence_schedule = {0.15, 0.08};  // step 3a, m, coarse to fine
  double inlier_distance = 0.05;  // step 4: a target point this near the mesh is an inlier, m
  // Steps 3b-3d: chosen on dev seeds (docs/EXTRACTION.md, "Why these
  // choices"); the redescending Tukey loss replaces most of the trimming.
  double trim_ratio = 1.0;                      // step 3b: share of correspondences kept
  RobustLoss robust_loss = RobustLoss::kTukey;  // step 3c
  double robust_scale = 0.05;                   // step 3c, m
  double rotation_prior = 0.2;                  // step 3d, kRigid, rad; 0 = no prior
  double unlisted_part_weight = 0.0;  // step 2, kPart: weight of vertices outside Pi*, [0, 1]
  size_t max_icp_points = 2000;       // P_tgt is subsampled (every k-th point) to this for ICP
  bool front_facing_only = true;      // drop source vertices facing away from the camera
  size_t min_target_points = 30;      // fewer P_tgt points: alignment is not attempted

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
  bool converged = false;                     // every stage ended on a step below 1 mm and 1 mrad
  int iterations = 0;                         // ICP iterations run
  double fitness = 0;                  // mean squared correspondence distance, last iteration, m^2
  double icp_rotation = 0;             // angle of the ICP rotation (0 for kTranslation), rad
  double inlier_rmse = 0;              // RMSE of P_tgt points within inlier_distance of the mesh, m
  double inlier_fraction = 0;          // share of P_tgt within inlier_distance, [0, 1]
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
