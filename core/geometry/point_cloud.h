// Point clouds (PCL types) and their relation to depth images.
//
// Depth images follow DESIGN.md: uint16 millimetres (CV_16UC1), 0 = no data,
// registered to the rgb image, z along the optical axis (not ray length).
// Clouds are in the world frame unless the name says otherwise.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/rigid.h"

namespace oanbv {

using PointT = pcl::PointXYZRGB;
using Cloud = pcl::PointCloud<PointT>;

// Largest depth a uint16 mm image can hold (m).
inline constexpr double kMaxDepthImageMetres = 65.535;

// Lifts every valid depth pixel to a world point: x_in_world =
// world_from_camera * Unproject((col, row), d / 1000). Colour from `rgb`
// (CV_8UC3, BGR as OpenCV loads it) when given and of the same size, else
// mid grey. Precondition: depth is CV_16UC1 of camera size.
Cloud::Ptr DepthToCloud(const cv::Mat& depth_mm, const PinholeCamera& camera,
                        const Rigid3d& world_from_camera, const cv::Mat& rgb = cv::Mat());

// Projects a world cloud into a depth image of the camera's size, keeping the
// nearest point per pixel (a 1-pixel z-buffer); depth rounded to mm; points
// behind the camera, outside the image or beyond 65.535 m are dropped.
cv::Mat CloudToDepth(const Cloud& cloud_in_world, const PinholeCamera& camera,
                     const Rigid3d& camera_from_world);

// Number of points whose coordinates are all finite.
size_t CountFinite(const Cloud& cloud);
// Removes points with a NaN or Inf coordinate; returns how many were removed.
size_t RemoveNonFinite(Cloud* cloud);

}  // namespace oanbv
