// Mask lifting (Alg. 1, lines 6-13): split the scene cloud into target
// points P_tgt (those projecting into the person mask) and background P_bg.
//
// Two guards keep the background from bleeding into the target at depth
// edges, where a mask pixel on the person's outline also sees the wall
// behind (mixed pixels, mask boundary noise, a cloud from another sensor):
//  1. the mask is eroded by `erode_px` before the test, so points on the
//     one- or two-pixel outline go to P_bg;
//  2. a depth-consistency test: a point counts as target only if it lies
//     within `depth_tolerance` of the nearest cloud point seen through the
//     same pixel (a 1-pixel z-buffer of the whole cloud), so points behind
//     the person — visible through the mask only because the cloud was taken
//     from elsewhere or is noisy — go to P_bg.
// Erosion alone fails when the cloud is not from the rgb camera; the z-buffer
// alone fails on mixed pixels at the outline. Together they are cheap (one
// pass over the cloud) and leave the interior intact.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"

namespace oanbv {

struct LiftOptions {
  int erode_px = 2;               // mask erosion radius, px (0 = off)
  double depth_tolerance = 0.08;  // max depth behind the pixel's nearest point, m
  bool IsValid(std::string* error) const;
};

struct LiftResult {
  std::vector<Eigen::Vector3f> target_in_world;      // P_tgt
  std::vector<Eigen::Vector3f> background_in_world;  // P_bg
  size_t in_mask = 0;         // points that projected into the (unmodified) mask
  size_t rejected_edge = 0;   // in the mask but on the eroded outline
  size_t rejected_depth = 0;  // in the eroded mask but behind the pixel's nearest point
  std::string message;        // summary, or why nothing was lifted
  bool empty() const { return target_in_world.empty(); }
};

// Preconditions checked (InputError): mask CV_8UC1 of camera size, options valid.
LiftResult LiftMask(const Cloud& cloud_in_world, const PinholeCamera& camera,
                    const Rigid3d& camera_from_world, const cv::Mat& mask,
                    const LiftOptions& options = LiftOptions());

}  // namespace oanbv
