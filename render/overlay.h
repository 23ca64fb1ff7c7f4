// Overlays on a captured image: the aligned human mesh (translucent fill and
// outline), target / background points, named keypoints. Everything is
// placed with the capture's own camera, so an overlay pixel is where the
// renderer (and core's PinholeCamera) puts the 3D point.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"
#include "render/renderer.h"

namespace oanbv::render {

struct NamedPoint {
  std::string name;
  Eigen::Vector3d position_in_world = Eigen::Vector3d::Zero();  // m
};

struct OverlayOptions {
  double fill_alpha = 0.45;        // opacity of the mesh fill, [0, 1]
  Color mesh_color{90, 200, 255};  // fill colour (shaded by the headlight)
  Color outline_color{255, 255, 255};
  int outline_px = 2;                    // silhouette outline width, px (0 = none)
  Color target_color{255, 60, 60};       // P_tgt points
  Color background_color{60, 160, 255};  // P_bg points
  int point_radius_px = 1;               // 0 = single pixel
  Color keypoint_color{255, 230, 0};
  int keypoint_radius_px = 3;
  double font_scale = 0.35;  // OpenCV Hershey simplex scale
  bool draw_names = true;
  // Checks ranges; fills `error`.
  bool IsValid(std::string* error) const;
};

// What to draw; null / empty members are skipped. All in the world frame.
struct OverlayInputs {
  const TriangleMesh* mesh = nullptr;
  const Cloud* target_points = nullptr;
  const Cloud* background_points = nullptr;
  std::vector<NamedPoint> keypoints;
};

// Draws `inputs` over `image_bgr` (CV_8UC3, camera size) seen by `camera` at
// cam_from_world and returns the composite (the input is not modified). The
// mesh is rendered with the GL renderer (its silhouette and shading); points
// and keypoints behind the camera or outside the image are skipped. Throws
// InputError for an image of the wrong type or size, invalid options or
// camera, or an invalid mesh.
cv::Mat DrawOverlay(const cv::Mat& image_bgr, const PinholeCamera& camera,
                    const Rigid3d& cam_from_world, const OverlayInputs& inputs,
                    const OverlayOptions& options = OverlayOptions());

// Lower-level pieces, shared with previews and the CLI.
// Blends `rendered_bgr` over `image_bgr` where mask > 0 with `alpha` and
// draws the mask's outline `outline_px` wide, in place.
void BlendMaskedWithOutline(const cv::Mat& rendered_bgr, const cv::Mat& mask, double alpha,
                            Color outline_color, int outline_px, cv::Mat* image_bgr);
// Draws each finite point in front of the camera as a disc, in place.
void DrawPoints(const Cloud& points_in_world, const PinholeCamera& camera,
                const Rigid3d& cam_from_world, Color color, int radius_px, cv::Mat* image_bgr);

}  // namespace oanbv::render
