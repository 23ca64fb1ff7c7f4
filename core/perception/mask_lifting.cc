#include "core/perception/mask_lifting.h"

#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"

namespace oanbv {

bool LiftOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (erode_px < 0 || erode_px > 50)
    s << "erode_px must be in 0..50";
  else if (!(depth_tolerance > 0 && depth_tolerance < 10))
    s << "depth_tolerance must be in (0, 10) m";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

LiftResult LiftMask(const Cloud& cloud, const PinholeCamera& camera,
                    const Rigid3d& camera_from_world, const cv::Mat& mask, const LiftOptions& opt) {
  std::string err;
  if (!opt.IsValid(&err)) throw InputError("lift options", "", err);
  if (mask.type() != CV_8UC1 || mask.cols != camera.width || mask.rows != camera.height)
    throw InputError("mask lifting", "mask", "must be CV_8UC1 of the camera's size");
  cv::Mat eroded = mask > 0;
  if (opt.erode_px > 0) {
    const cv::Mat k = cv::getStructuringElement(
        cv::MORPH_ELLIPSE, cv::Size(2 * opt.erode_px + 1, 2 * opt.erode_px + 1));
    cv::erode(eroded, eroded, k);
  }
  // Pass 1: project, remember the pixel, build the z-buffer.
  const size_t n = cloud.size();
  std::vector<int> pixel(n, -1);
  std::vector<float> z(n, 0.f);
  std::vector<float> zbuf(static_cast<size_t>(camera.width) * camera.height,
                          std::numeric_limits<float>::infinity());
  const Eigen::Matrix3f R = camera_from_world.linear().cast<float>();
  const Eigen::Vector3f t = camera_from_world.translation().cast<float>();
  for (size_t i = 0; i < n; ++i) {
    const PointT& p = cloud[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const Eigen::Vector3f x = R * Eigen::Vector3f(p.x, p.y, p.z) + t;
    const auto uv = camera.Project(x.cast<double>());
    if (!uv || !camera.InImage(*uv)) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*uv);
    const int idx = px.y() * camera.width + px.x();
    pixel[i] = idx;
    z[i] = x.z();
    zbuf[idx] = std::min(zbuf[idx], x.z());
  }
  // Pass 2: classify.
  LiftResult r;
  r.target_in_world.reserve(n / 10);
  r.background_in_world.reserve(n);
  const uint8_t* m = mask.ptr<uint8_t>(0);
  const uint8_t* e = eroded.ptr<uint8_t>(0);
  for (size_t i = 0; i < n; ++i) {
    const PointT& p = cloud[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const Eigen::Vector3f w(p.x, p.y, p.z);
    const int idx = pixel[i];
    if (idx < 0 || !m[idx]) {
      r.background_in_world.push_back(w);
      continue;
    }
    ++r.in_mask;
    if (!e[idx]) {
      ++r.rejected_edge;
      r.background_in_world.push_back(w);
    } else if (z[i] > zbuf[idx] + opt.depth_tolerance) {
      ++r.rejected_depth;
      r.background_in_world.push_back(w);
    } else {
      r.target_in_world.push_back(w);
    }
  }
  std::ostringstream s;
  s << r.target_in_world.size() << " target points, " << r.background_in_world.size()
    << " background points (" << r.in_mask << " in the mask; " << r.rejected_edge
    << " on the eroded outline and " << r.rejected_depth
    << " behind nearer surfaces moved to background)";
  if (r.empty()) s << "; nothing lifted: the mask covers no cloud point";
  r.message = s.str();
  return r;
}

}  // namespace oanbv
