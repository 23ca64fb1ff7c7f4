#include "core/geometry/rigid.h"

#include <cmath>
#include <sstream>

namespace oanbv {

std::array<double, 16> ToRowMajor(const Rigid3d& b_from_a) {
  std::array<double, 16> m{};
  const Eigen::Matrix4d& M = b_from_a.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m[r * 4 + c] = M(r, c);
  return m;
}

bool IsValidRigid(const Eigen::Matrix4d& M, std::string* error) {
  auto fail = [&](const std::string& msg) {
    if (error) *error = msg;
    return false;
  };
  for (int i = 0; i < 16; ++i)
    if (!std::isfinite(M.data()[i])) return fail("holds a NaN or Inf entry");
  if (M(3, 0) != 0.0 || M(3, 1) != 0.0 || M(3, 2) != 0.0 || M(3, 3) != 1.0)
    return fail("last row must be [0, 0, 0, 1]");
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  const double ortho = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  const double det = R.determinant();
  if (ortho > kOrthonormalTolerance || std::abs(det - 1.0) > kOrthonormalTolerance) {
    std::ostringstream s;
    s << "rotation is not orthonormal with det +1 (|R^T R - I| = " << ortho << ", det = " << det
      << ")";
    return fail(s.str());
  }
  return true;
}

bool FromRowMajor(const std::array<double, 16>& m, Rigid3d* b_from_a, std::string* error) {
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = m[r * 4 + c];
  if (!IsValidRigid(M, error)) return false;
  if (b_from_a) b_from_a->matrix() = M;
  return true;
}

Rigid3d RotationY(double angle) {
  Rigid3d t = Rigid3d::Identity();
  t.linear() = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return t;
}

Rigid3d RotationZ(double angle) {
  Rigid3d t = Rigid3d::Identity();
  t.linear() = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return t;
}

Rigid3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();               // optical forward
  Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();  // right = fwd x up
  const Eigen::Vector3d y = z.cross(x);                                // down
  Rigid3d world_from_camera = Rigid3d::Identity();
  world_from_camera.linear().col(0) = x;
  world_from_camera.linear().col(1) = y;
  world_from_camera.linear().col(2) = z;
  world_from_camera.translation() = eye;
  return world_from_camera;
}

Rigid3d BasePose(double x, double y, double z, double yaw) {
  Rigid3d world_from_base = RotationZ(yaw);
  world_from_base.translation() = Eigen::Vector3d(x, y, z);
  return world_from_base;
}

Rigid3d BodyFromOptical() {
  Rigid3d body_from_optical = Rigid3d::Identity();
  body_from_optical.linear() << 0, 0, 1,  //
      -1, 0, 0,                           //
      0, -1, 0;
  return body_from_optical;
}

}  // namespace oanbv
