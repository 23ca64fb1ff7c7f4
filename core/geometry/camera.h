// Pinhole camera in the OpenCV optical frame (x right, y down, z forward).
//
// Pixel convention (OpenCV / ROS): the centre of pixel (col, row) is at image
// coordinates (u, v) = (col, row); pixel (col, row) covers
// [col - 0.5, col + 0.5) x [row - 0.5, row + 0.5). So a point projects into
// pixel (round(u), round(v)) and is inside the image iff
// -0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5.
#pragma once

#include <Eigen/Core>
#include <array>
#include <optional>
#include <string>

namespace oanbv {

struct PinholeCamera {
  int width = 0;          // pixels
  int height = 0;         // pixels
  double fx = 0, fy = 0;  // focal lengths, pixels
  double cx = 0, cy = 0;  // principal point, pixels (OpenCV convention)

  // From a row-major 3x3 K (skew must be 0, last row [0 0 1]).
  static PinholeCamera FromK(int width, int height, const std::array<double, 9>& K);
  std::array<double, 9> K() const { return {fx, 0, cx, 0, fy, cy, 0, 0, 1}; }
  Eigen::Matrix3d KMatrix() const;

  // Checks intrinsics: size in (0, 16384], fx, fy > 0 and finite, principal
  // point inside [0, width] x [0, height]. Fills `error` on failure.
  bool IsValid(std::string* error) const;

  // (u, v) = (fx x/z + cx, fy y/z + cy). No value for z <= 0 (behind or on
  // the camera plane); the result may lie outside the image.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& x_in_cam) const;
  // The point at depth z (metres along the optical axis) seen at (u, v).
  Eigen::Vector3d Unproject(const Eigen::Vector2d& uv, double z) const;
  bool InImage(const Eigen::Vector2d& uv) const {
    return uv.x() >= -0.5 && uv.y() >= -0.5 && uv.x() < width - 0.5 && uv.y() < height - 0.5;
  }
  // Pixel index containing (u, v); meaningful only when InImage(uv).
  static Eigen::Vector2i PixelOf(const Eigen::Vector2d& uv);

  // Horizontal field of view (rad).
  double HorizontalFov() const;
  // A camera of the given size whose horizontal FOV is `hfov` (rad), square
  // pixels, principal point at the image centre ((w-1)/2, (h-1)/2).
  static PinholeCamera FromFov(int width, int height, double hfov);
  // Same camera at another resolution (intrinsics scaled with the
  // pixel-centre convention preserved).
  PinholeCamera Scaled(int new_width, int new_height) const;
};

}  // namespace oanbv
