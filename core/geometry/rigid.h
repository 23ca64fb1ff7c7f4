// Rigid transforms named by the frames they connect (DESIGN.md conventions).
//
// A transform `b_from_a` maps a point expressed in frame a into frame b:
//   x_in_b = b_from_a * x_in_a,   c_from_a = c_from_b * b_from_a.
// Files store them as 16 numbers, a 4x4 matrix in row-major order.
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <string>

namespace oanbv {

using Rigid3d = Eigen::Isometry3d;

// Tolerance on |R^T R - I| (max abs entry) and |det R - 1| for a rotation to
// count as orthonormal. Files written with 17 significant digits pass easily.
inline constexpr double kOrthonormalTolerance = 1e-6;

// Row-major 4x4 <-> transform. ToRowMajor(FromRowMajor(m)) == m exactly.
std::array<double, 16> ToRowMajor(const Rigid3d& b_from_a);

// Builds a transform from 16 row-major numbers. Returns false and fills
// `error` (when given) if any entry is non-finite, the last row is not
// [0 0 0 1] or the rotation block is not orthonormal with det +1.
bool FromRowMajor(const std::array<double, 16>& m, Rigid3d* b_from_a, std::string* error);

// Same check on an existing matrix.
bool IsValidRigid(const Eigen::Matrix4d& m, std::string* error);

// Rotation about the local y axis by `angle` rad (the pitch T_y(alpha) of Eq. 1).
Rigid3d RotationY(double angle);
Rigid3d RotationZ(double angle);

// A camera (OpenCV optical frame: x right, y down, z forward) at `eye` in
// world, looking at `target`, with world z up. Returns world_from_camera.
// Precondition: target != eye and the view direction not parallel to z.
Rigid3d LookAt(const Eigen::Vector3d& eye_in_world, const Eigen::Vector3d& target_in_world);

// Base frame (x forward, y left, z up; REP-103) at (x, y, z) with yaw about z.
Rigid3d BasePose(double x, double y, double z, double yaw);

// The fixed rotation that takes a point in the OpenCV optical frame into a
// REP-103 body frame that looks along +x: optical z -> body x, optical x ->
// body -y, optical y -> body -z.
Rigid3d BodyFromOptical();

}  // namespace oanbv
