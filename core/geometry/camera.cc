#include "core/geometry/camera.h"

#include <cmath>
#include <sstream>

namespace oanbv {

PinholeCamera PinholeCamera::FromK(int width, int height, const std::array<double, 9>& K) {
  PinholeCamera c;
  c.width = width;
  c.height = height;
  c.fx = K[0];
  c.cx = K[2];
  c.fy = K[4];
  c.cy = K[5];
  return c;
}

Eigen::Matrix3d PinholeCamera::KMatrix() const {
  Eigen::Matrix3d K;
  K << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return K;
}

bool PinholeCamera::IsValid(std::string* error) const {
  std::ostringstream s;
  if (width <= 0 || height <= 0 || width > 16384 || height > 16384) {
    s << "image size must be in 1..16384 pixels (got " << width << "x" << height << ")";
  } else if (!std::isfinite(fx) || !std::isfinite(fy) || !std::isfinite(cx) || !std::isfinite(cy)) {
    s << "intrinsics hold NaN or Inf";
  } else if (fx <= 0 || fy <= 0) {
    s << "fx and fy must be > 0 (got fx=" << fx << ", fy=" << fy << ")";
  } else if (cx < 0 || cx > width || cy < 0 || cy > height) {
    s << "principal point (" << cx << ", " << cy << ") lies outside the " << width << "x" << height
      << " image";
  } else {
    return true;
  }
  if (error) *error = s.str();
  return false;
}

std::optional<Eigen::Vector2d> PinholeCamera::Project(const Eigen::Vector3d& x) const {
  if (!(x.z() > 0)) return std::nullopt;
  return Eigen::Vector2d(fx * x.x() / x.z() + cx, fy * x.y() / x.z() + cy);
}

Eigen::Vector3d PinholeCamera::Unproject(const Eigen::Vector2d& uv, double z) const {
  return Eigen::Vector3d((uv.x() - cx) / fx * z, (uv.y() - cy) / fy * z, z);
}

Eigen::Vector2i PinholeCamera::PixelOf(const Eigen::Vector2d& uv) {
  // floor(u + 0.5): half-open pixel squares centred on integers.
  return Eigen::Vector2i(static_cast<int>(std::floor(uv.x() + 0.5)),
                         static_cast<int>(std::floor(uv.y() + 0.5)));
}

double PinholeCamera::HorizontalFov() const { return 2.0 * std::atan2(0.5 * width, fx); }

PinholeCamera PinholeCamera::FromFov(int width, int height, double hfov) {
  PinholeCamera c;
  c.width = width;
  c.height = height;
  c.fx = c.fy = 0.5 * width / std::tan(0.5 * hfov);
  c.cx = 0.5 * (width - 1);
  c.cy = 0.5 * (height - 1);
  return c;
}

PinholeCamera PinholeCamera::Scaled(int new_width, int new_height) const {
  // Pixel edges scale, centres sit half a pixel in: u' = (u + 0.5) s - 0.5.
  const double sx = static_cast<double>(new_width) / width;
  const double sy = static_cast<double>(new_height) / height;
  PinholeCamera c = *this;
  c.width = new_width;
  c.height = new_height;
  c.fx = fx * sx;
  c.fy = fy * sy;
  c.cx = (cx + 0.5) * sx - 0.5;
  c.cy = (cy + 0.5) * sy - 0.5;
  return c;
}

}  // namespace oanbv
