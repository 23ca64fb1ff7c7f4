// Part-aware mesh-to-cloud alignment (Alg. 1, lines 14-20).
//
// The estimator's mesh m* is appearance-based and poorly localized in depth.
// We register the submesh of the visible parts Pi* (m_part, the whole mesh
// when Pi* is empty) onto the target points P_tgt with point-to-plane ICP
// (PCL), then apply the transform to the whole mesh: M_aligned = T_icp * m*.
//
// Steps:
//  1. source = vertices of m_part that face the camera (P_tgt only samples
//     the surface the camera saw; back-facing vertices would pull the fit
//     towards the body's interior), with area-weighted vertex normals;
//  2. initial guess: translate the source so its centroid meets P_tgt's;
//  3. point-to-plane ICP on target normals (k-NN PCA, oriented to the
//     camera), coarse-to-fine correspondence distances, trimmed rejection of
//     the worst 15% correspondences (outliers: background that bled into
//     P_tgt, parts mislabelled by the classifier);
//  4. if the ICP result explains P_tgt worse than the initial guess (lower
//     inlier fraction), keep the initial guess and say so.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "core/rigid.h"

namespace oanbv {

using MeshVertices = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using MeshFaces = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

enum class AlignmentMode { kPart, kFull, kNone };
const char* ToString(AlignmentMode m);  // "part", "full", "none"
bool AlignmentModeFromString(const std::string& s, AlignmentMode* m);

struct AlignmentOptions {
  // kPart uses the visible parts when given (falls back to kFull without
  // them, and says so); kFull always the whole mesh; kNone skips ICP and
  // only applies the initial guess (the "unaligned estimate" baseline is
  // the estimate itself, measured separately).
  AlignmentMode mode = AlignmentMode::kPart;
  int max_iterations = 60;  // total ICP iterations over the schedule
  std::vector<double> correspondence_schedule = {0.30, 0.12, 0.05};  // m, coarse to fine
  double inlier_distance = 0.05;  // a target point within this of the mesh is an inlier, m
  double trim_ratio = 0.85;       // share of correspondences kept each iteration
  int normal_neighbours = 12;     // k for target normal estimation
  bool front_facing_only = true;  // drop source vertices facing away from the camera
  size_t min_target_points = 30;  // fewer P_tgt points: alignment is not attempted
  bool initial_guess = true;      // step 2 (centroid translation)

  bool IsValid(std::string* error) const;
};

struct AlignmentInput {
  MeshVertices vertices_in_world;   // m*, the whole estimated mesh (N x 3)
  MeshFaces faces;                  // its faces (for normals)
  std::vector<int> part_vertices;   // indices of m_part in m*; empty = no parts given
  std::vector<Eigen::Vector3f> target_in_world;  // P_tgt
  Eigen::Vector3d camera_in_world = Eigen::Vector3d::Zero();
};

struct AlignmentResult {
  bool ran = false;         // ICP was attempted (enough target points)
  AlignmentMode mode = AlignmentMode::kNone;  // what actually ran
  bool converged = false;   // PCL's convergence criterion met
  int iterations = 0;       // ICP iterations run
  double fitness = 0;       // PCL fitness score (mean squared correspondence distance, m^2)
  double inlier_rmse = 0;   // RMSE of P_tgt points within inlier_distance of the mesh, m
  double inlier_fraction = 0;      // share of P_tgt within inlier_distance, [0, 1]
  double initial_inlier_fraction = 0;  // same for the initial guess
  double initial_inlier_rmse = 0;
  bool kept_initial = false;  // ICP ended worse than it started; initial guess kept
  size_t source_points = 0;   // vertices used as the ICP source
  Rigid3d world_from_estimate = Rigid3d::Identity();  // T_icp: M_aligned = T * m*
  MeshVertices aligned_vertices;  // M_aligned (N x 3, world)
  std::string message;
};

// Throws InputError on invalid options, empty mesh, non-finite vertices or
// part indices out of range. Too few target points is data (ran = false,
// aligned = the estimate unchanged).
AlignmentResult AlignMesh(const AlignmentInput& input, const AlignmentOptions& options);

// Mean per-vertex position error: mean_i |a_i - b_i| (m). Throws InputError
// on different vertex counts or empty meshes.
double Mpvpe(const MeshVertices& a, const MeshVertices& b);

// Area-weighted vertex normals (unit; zero for isolated vertices).
MeshVertices VertexNormals(const MeshVertices& vertices, const MeshFaces& faces);

}  // namespace oanbv
