// The open body template: a human surface built by our own code at run time
// (nothing downloaded), rigged to SMPL's 24 joints (DESIGN.md "The body
// model").
//
// Construction (BuildOpenBodyModel), in order:
//   1. SMPL-like rest skeleton in the SMPL body frame (x left, y up,
//      z forward, pelvis joint at the origin, T-pose, ~1.72 m tall).
//   2. An implicit surface: smooth union (polynomial soft-min) of tapered,
//      elliptical-section capsules and ellipsoids along the skeleton.
//   3. Polygonisation on a regular grid by a marching-cubes variant whose
//      per-cell polygons are traced from the cube faces (ambiguous faces
//      resolved by the bilinear saddle value, so neighbouring cells always
//      agree): the result is closed, manifold and consistently oriented.
//   4. Largest connected component only; tangential relaxation with
//      re-projection onto the implicit surface for even triangles.
//   5. Skinning weights: inverse normalised distance (power 6) to the bone
//      segments of the nearest part and its kinematic neighbours, smoothed
//      over the mesh graph, pruned to at most 4 joints per vertex.
//   6. Shape directions: beta_0 = size/height (+5 % per unit, uniform about
//      the pelvis), beta_1 = girth (+8 % cross-section per unit).
//   7. A sparse joint regressor that reproduces the rest joints exactly from
//      rings of vertices around each joint (joints follow the shape).
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "core/body/body_model.h"

namespace oanbv {

struct OpenBodyOptions {
  double voxel_size = 0.019;             // m, polygonisation grid spacing (~7k vertices)
  int relax_iterations = 5;              // tangential relaxation passes (0 = raw marching cubes)
  int weight_smoothing_iterations = 30;  // Laplacian passes over the skinning weights
  double height_step = 0.05;             // size change per unit beta_0 (fraction)
  double girth_step = 0.08;              // cross-section change per unit beta_1 (fraction)

  bool IsValid(std::string* error) const;
};

// Numbers an operator or a test may want to see about a build.
struct OpenBodyReport {
  std::array<int, 3> grid_size{};  // grid points along x, y, z
  int raw_vertices = 0;            // before component filtering
  int dropped_vertices = 0;        // in smaller components
  double seconds = 0;              // wall time of the build
};

// Builds the open model. Throws InputError for invalid options.
BodyModel BuildOpenBodyModel(const OpenBodyOptions& options = {}, OpenBodyReport* report = nullptr);

// The open model with default options, built once per process (thread-safe).
const BodyModel& OpenBodyModel();
// The report of that cached build.
const OpenBodyReport& OpenBodyModelReport();

// The rest joints of the open template (m, SMPL body frame, SMPL order).
const std::array<Eigen::Vector3d, kNumBodyJoints>& OpenRestJoints();

// A bone segment in the rest pose: the core of part `part` (= the joint that
// moves it), from `a` to `b` with a typical flesh radius (m). Used for the
// skinning weights, the girth direction, and by tests as collision capsules.
struct BodySegment {
  int part = 0;
  Eigen::Vector3d a, b;
  double radius = 0;
};
const std::vector<BodySegment>& OpenBodySegments();

// The implicit surface of step 2 (m, negative inside), for tests and tools.
double OpenBodyField(const Eigen::Vector3d& x_in_body);

}  // namespace oanbv
