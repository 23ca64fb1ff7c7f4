#include "core/geometry/point_cloud.h"

#include <cmath>
#include <limits>

namespace oanbv {

Cloud::Ptr DepthToCloud(const cv::Mat& depth_mm, const PinholeCamera& camera,
                        const Rigid3d& world_from_camera, const cv::Mat& rgb) {
  auto cloud = std::make_shared<Cloud>();
  if (depth_mm.empty()) return cloud;
  CV_Assert(depth_mm.type() == CV_16UC1 && depth_mm.cols == camera.width &&
            depth_mm.rows == camera.height);
  const bool has_rgb = !rgb.empty() && rgb.type() == CV_8UC3 && rgb.size() == depth_mm.size();
  cloud->reserve(static_cast<size_t>(cv::countNonZero(depth_mm)));
  for (int row = 0; row < depth_mm.rows; ++row) {
    const uint16_t* d = depth_mm.ptr<uint16_t>(row);
    for (int col = 0; col < depth_mm.cols; ++col) {
      if (d[col] == 0) continue;
      const Eigen::Vector3d x_in_cam = camera.Unproject(Eigen::Vector2d(col, row), d[col] * 1e-3);
      const Eigen::Vector3d x_in_world = world_from_camera * x_in_cam;
      PointT p;
      p.x = static_cast<float>(x_in_world.x());
      p.y = static_cast<float>(x_in_world.y());
      p.z = static_cast<float>(x_in_world.z());
      if (has_rgb) {
        const cv::Vec3b bgr = rgb.at<cv::Vec3b>(row, col);
        p.r = bgr[2];
        p.g = bgr[1];
        p.b = bgr[0];
      } else {
        p.r = p.g = p.b = 128;
      }
      cloud->push_back(p);
    }
  }
  return cloud;
}

cv::Mat CloudToDepth(const Cloud& cloud, const PinholeCamera& camera,
                     const Rigid3d& camera_from_world) {
  cv::Mat depth(camera.height, camera.width, CV_16UC1, cv::Scalar(0));
  for (const PointT& p : cloud) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const Eigen::Vector3d x_in_cam = camera_from_world * Eigen::Vector3d(p.x, p.y, p.z);
    const auto uv = camera.Project(x_in_cam);
    if (!uv || !camera.InImage(*uv)) continue;
    const long mm = std::lround(x_in_cam.z() * 1000.0);
    if (mm <= 0 || mm > std::numeric_limits<uint16_t>::max()) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*uv);
    uint16_t& cell = depth.at<uint16_t>(px.y(), px.x());
    if (cell == 0 || mm < cell) cell = static_cast<uint16_t>(mm);
  }
  return depth;
}

size_t CountFinite(const Cloud& cloud) {
  size_t n = 0;
  for (const PointT& p : cloud)
    if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) ++n;
  return n;
}

size_t RemoveNonFinite(Cloud* cloud) {
  const size_t before = cloud->size();
  Cloud kept;
  kept.reserve(before);
  for (const PointT& p : *cloud)
    if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) kept.push_back(p);
  kept.header = cloud->header;
  *cloud = std::move(kept);
  return before - cloud->size();
}

}  // namespace oanbv
