#include "render/overlay.h"

#include <cmath>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"

namespace oanbv::render {
namespace {

cv::Scalar Bgr(Color c) { return cv::Scalar(c.b, c.g, c.r); }

}  // namespace

bool OverlayOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!(fill_alpha >= 0 && fill_alpha <= 1))
    s << "fill_alpha must be in [0, 1] (got " << fill_alpha << ")";
  else if (outline_px < 0 || outline_px > 50 || point_radius_px < 0 || point_radius_px > 50 ||
           keypoint_radius_px < 0 || keypoint_radius_px > 50)
    s << "outline_px, point_radius_px and keypoint_radius_px must be in [0, 50]";
  else if (!(font_scale > 0 && font_scale < 10))
    s << "font_scale must be in (0, 10) (got " << font_scale << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

void BlendMaskedWithOutline(const cv::Mat& rendered_bgr, const cv::Mat& mask, double alpha,
                            Color outline_color, int outline_px, cv::Mat* image_bgr) {
  CV_Assert(rendered_bgr.size() == image_bgr->size() && mask.size() == image_bgr->size());
  CV_Assert(rendered_bgr.type() == CV_8UC3 && image_bgr->type() == CV_8UC3 &&
            mask.type() == CV_8UC1);
  cv::Mat blended;
  cv::addWeighted(rendered_bgr, alpha, *image_bgr, 1.0 - alpha, 0.0, blended);
  blended.copyTo(*image_bgr, mask);
  if (outline_px <= 0) return;
  // Outline = silhouette minus its erosion: inside the mask, so the outline
  // hugs the mesh's own pixels rather than the background next to them.
  cv::Mat eroded;
  const int k = 2 * outline_px + 1;
  cv::erode(mask, eroded, cv::getStructuringElement(cv::MORPH_ELLIPSE, {k, k}), {-1, -1}, 1,
            cv::BORDER_CONSTANT, cv::Scalar(0));
  const cv::Mat edge = mask & ~eroded;
  image_bgr->setTo(Bgr(outline_color), edge);
}

void DrawPoints(const Cloud& points, const PinholeCamera& camera, const Rigid3d& cam_from_world,
                Color color, int radius_px, cv::Mat* image) {
  const cv::Scalar bgr = Bgr(color);
  const cv::Vec3b bgr_pixel(color.b, color.g, color.r);
  for (const auto& p : points.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const auto uv = camera.Project(cam_from_world * Eigen::Vector3d(p.x, p.y, p.z));
    if (!uv || !camera.InImage(*uv)) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*uv);
    if (radius_px == 0)
      image->at<cv::Vec3b>(px.y(), px.x()) = bgr_pixel;
    else
      cv::circle(*image, {px.x(), px.y()}, radius_px, bgr, cv::FILLED, cv::LINE_8);
  }
}

cv::Mat DrawOverlay(const cv::Mat& image_bgr, const PinholeCamera& camera,
                    const Rigid3d& cam_from_world, const OverlayInputs& inputs,
                    const OverlayOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("overlay options", "", error);
  if (!camera.IsValid(&error)) throw InputError("camera", "K", error);
  if (image_bgr.type() != CV_8UC3 || image_bgr.cols != camera.width ||
      image_bgr.rows != camera.height) {
    std::ostringstream s;
    s << "expected a " << camera.width << "x" << camera.height << " 8-bit BGR image, got "
      << image_bgr.cols << "x" << image_bgr.rows << " with " << image_bgr.channels()
      << " channel(s)";
    throw InputError("overlay", "image", s.str());
  }
  cv::Mat out = image_bgr.clone();

  // 1. Mesh: rendered from the same camera, blended where it covers, outlined.
  if (inputs.mesh) {
    RenderScene scene;
    MeshStyle style;
    style.color = options.mesh_color;
    scene.AddMesh(*inputs.mesh, style);
    Renderer renderer;
    RenderOptions render_options;
    render_options.want_depth = false;
    const RenderResult r = renderer.Render(scene, camera, cam_from_world, render_options);
    const cv::Mat mask = r.ids > 0;
    BlendMaskedWithOutline(r.rgb, mask, options.fill_alpha, options.outline_color,
                           options.outline_px, &out);
  }
  // 2. Background first, so target points stay on top.
  if (inputs.background_points)
    DrawPoints(*inputs.background_points, camera, cam_from_world, options.background_color,
               options.point_radius_px, &out);
  if (inputs.target_points)
    DrawPoints(*inputs.target_points, camera, cam_from_world, options.target_color,
               options.point_radius_px, &out);
  // 3. Keypoints with names (dark halo under the text for legibility).
  for (const auto& k : inputs.keypoints) {
    if (!k.position_in_world.allFinite()) continue;
    const auto uv = camera.Project(cam_from_world * k.position_in_world);
    if (!uv || !camera.InImage(*uv)) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*uv);
    const cv::Point at(px.x(), px.y());
    cv::circle(out, at, options.keypoint_radius_px + 1, cv::Scalar(0, 0, 0), cv::FILLED);
    cv::circle(out, at, options.keypoint_radius_px, Bgr(options.keypoint_color), cv::FILLED);
    if (options.draw_names && !k.name.empty()) {
      const cv::Point text_at(px.x() + options.keypoint_radius_px + 2, px.y() - 2);
      cv::putText(out, k.name, text_at, cv::FONT_HERSHEY_SIMPLEX, options.font_scale,
                  cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
      cv::putText(out, k.name, text_at, cv::FONT_HERSHEY_SIMPLEX, options.font_scale,
                  Bgr(options.keypoint_color), 1, cv::LINE_AA);
    }
  }
  return out;
}

}  // namespace oanbv::render
