#include "render/preview.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"

namespace oanbv::render {

PreviewRenderer::PreviewRenderer(const Cloud& scene_points,
                                 const std::optional<TriangleMesh>& human_mesh,
                                 const PreviewOptions& options)
    : options_(options) {
  options_.render.want_depth = false;
  options_.render.want_ids = false;
  cloud_object_ = scene_.AddCloud(scene_points, options_.cloud);
  if (human_mesh) {
    MeshStyle style;
    style.color = options_.mesh_color;
    style.flag_color = options_.occluded_color;
    mesh_object_ = scene_.AddMesh(*human_mesh, style);
  }
  for (const auto& lines : options_.extra_lines) scene_.AddLines(lines);
}

uint16_t PreviewRenderer::mesh_instance_id() const {
  return mesh_object_ >= 0 ? scene_.instance_id(mesh_object_) : 0;
}
uint16_t PreviewRenderer::cloud_instance_id() const { return scene_.instance_id(cloud_object_); }

cv::Mat PreviewRenderer::Render(const PinholeCamera& camera, const Rigid3d& cam_from_world,
                                const std::vector<uint8_t>& occluded) {
  if (mesh_object_ >= 0) scene_.SetVertexFlags(mesh_object_, occluded);
  RenderResult r;
  renderer_.Render(scene_, camera, cam_from_world, options_.render, &r);
  return r.rgb;
}

RenderResult PreviewRenderer::RenderAll(const PinholeCamera& camera, const Rigid3d& cam_from_world,
                                        const std::vector<uint8_t>& occluded) {
  if (mesh_object_ >= 0) scene_.SetVertexFlags(mesh_object_, occluded);
  RenderOptions all = options_.render;
  all.want_depth = all.want_ids = true;
  return renderer_.Render(scene_, camera, cam_from_world, all);
}

std::string CaptionText(const PreviewCaption& c) {
  std::ostringstream s;
  s << std::fixed << "#" << c.rank << "  " << std::setprecision(3) << c.total << "  Sv "
    << std::setprecision(2) << c.S_v << " Sa " << c.S_a << " So " << c.S_o;
  if (!c.label.empty()) s << "  " << c.label;
  return s.str();
}

bool ContactSheetOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (columns < 1 || columns > 64)
    s << "columns must be in 1..64 (got " << columns << ")";
  else if (tile_width < 8 || tile_height < 8 || tile_width > 4096 || tile_height > 4096)
    s << "tile size must be in 8..4096 px (got " << tile_width << "x" << tile_height << ")";
  else if (caption_height < 0 || caption_height > 200 || margin < 0 || margin > 200)
    s << "caption_height and margin must be in 0..200 px";
  else if (!(font_scale > 0 && font_scale < 10))
    s << "font_scale must be in (0, 10)";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

cv::Mat ComposeContactSheet(const std::vector<cv::Mat>& tiles,
                            const std::vector<PreviewCaption>& captions,
                            const ContactSheetOptions& o) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("contact sheet options", "", error);
  if (tiles.size() != captions.size())
    throw InputError("contact sheet", "captions",
                     std::to_string(tiles.size()) + " tiles but " +
                         std::to_string(captions.size()) + " captions");
  if (tiles.empty()) throw InputError("contact sheet", "tiles", "no previews to lay out");
  const int n = static_cast<int>(tiles.size());
  const int cols = std::min(o.columns, n);
  const int rows = (n + cols - 1) / cols;
  const int cell_w = o.tile_width + o.margin, cell_h = o.tile_height + o.caption_height + o.margin;
  cv::Mat sheet(rows * cell_h + o.margin, cols * cell_w + o.margin, CV_8UC3,
                cv::Scalar(o.background.b, o.background.g, o.background.r));
  for (int i = 0; i < n; ++i) {
    if (tiles[i].type() != CV_8UC3 || tiles[i].empty())
      throw InputError("contact sheet", "tiles", "tile " + std::to_string(i) + " is not 8-bit BGR");
    const int x = o.margin + (i % cols) * cell_w, y = o.margin + (i / cols) * cell_h;
    cv::Mat dst = sheet(cv::Rect(x, y, o.tile_width, o.tile_height));
    if (tiles[i].cols == o.tile_width && tiles[i].rows == o.tile_height)
      tiles[i].copyTo(dst);
    else
      cv::resize(tiles[i], dst, dst.size(), 0, 0, cv::INTER_AREA);
    if (o.caption_height > 0) {
      // Shrink the font until the caption fits the tile width.
      const std::string text = CaptionText(captions[i]);
      double scale = o.font_scale;
      int baseline = 0;
      cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
      const int avail = o.tile_width - 6;
      if (size.width > avail) {
        scale *= static_cast<double>(avail) / size.width;
        size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
      }
      const int ty = y + o.tile_height + (o.caption_height + size.height) / 2;
      cv::Mat strip = sheet(cv::Rect(x, y + o.tile_height, o.tile_width, o.caption_height));
      cv::putText(strip, text, {3, ty - (y + o.tile_height)}, cv::FONT_HERSHEY_SIMPLEX, scale,
                  cv::Scalar(o.text_color.b, o.text_color.g, o.text_color.r), 1, cv::LINE_AA);
    }
  }
  return sheet;
}

cv::Mat RenderContactSheet(PreviewRenderer& previews, const PinholeCamera& camera,
                           const std::vector<PreviewRequest>& requests,
                           const ContactSheetOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("contact sheet options", "", error);
  if (!camera.IsValid(&error)) throw InputError("camera", "K", error);
  const PinholeCamera tile_camera = camera.Scaled(options.tile_width, options.tile_height);
  std::vector<cv::Mat> tiles;
  std::vector<PreviewCaption> captions;
  for (const auto& r : requests) {
    tiles.push_back(previews.Render(tile_camera, r.cam_from_world, r.occluded));
    captions.push_back(r.caption);
  }
  return ComposeContactSheet(tiles, captions, options);
}

void WritePngAtomic(const std::string& path, const cv::Mat& image) {
  namespace fs = std::filesystem;
  std::vector<uchar> bytes;
  if (image.empty() || !cv::imencode(".png", image, bytes))
    throw RuntimeError(path + ": could not encode PNG");
  const fs::path target(path);
  const fs::path tmp = target.parent_path() /
                       (".tmp-" + target.filename().string() + "-" + std::to_string(getpid()));
  {
    FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) throw RuntimeError(path + ": cannot open for writing");
    const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
    if (std::fclose(f) != 0 || !ok) {
      std::remove(tmp.c_str());
      throw RuntimeError(path + ": write failed");
    }
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw RuntimeError(path + ": rename failed: " + ec.message());
  }
}

}  // namespace oanbv::render
