// Candidate previews: what a camera at a candidate pose would see (scene
// points and the human mesh), with the mesh vertices the evaluator counts as
// occluded highlighted; and a contact sheet of the top-K previews captioned
// with rank, total score and S_v / S_a / S_o.
//
// The scene is uploaded once (PreviewRenderer keeps it in GPU buffers), so a
// preview costs one render from a new pose plus a per-vertex flag upload.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"
#include "render/renderer.h"

namespace oanbv::render {

struct PreviewOptions {
  Color mesh_color{235, 190, 150};
  Color occluded_color{255, 0, 200};  // vertices flagged as occluded
  CloudStyle cloud;                   // scene point style (colours from the cloud)
  RenderOptions render;               // background, clip planes (only rgb is read back)
  std::vector<LineSet> extra_lines;   // e.g. frusta of other candidates
};

class PreviewRenderer {
 public:
  // Uploads the scene: `scene_points_in_world` may be empty; `human_mesh`
  // may be absent (scene-only previews). Throws InputError for an invalid
  // mesh (render/renderer.h, RenderScene::AddMesh).
  PreviewRenderer(const Cloud& scene_points_in_world,
                  const std::optional<TriangleMesh>& human_mesh_in_world,
                  const PreviewOptions& options = PreviewOptions());

  // The view from `cam_from_world`; `occluded` is empty or one flag per
  // mesh vertex (nonzero = occluded). Returns CV_8UC3 BGR of camera size.
  cv::Mat Render(const PinholeCamera& camera, const Rigid3d& cam_from_world,
                 const std::vector<uint8_t>& occluded = {});
  // Same, with all three images (depth and ids too).
  RenderResult RenderAll(const PinholeCamera& camera, const Rigid3d& cam_from_world,
                         const std::vector<uint8_t>& occluded = {});

  bool has_mesh() const { return mesh_object_ >= 0; }
  uint16_t mesh_instance_id() const;  // 0 when there is no mesh
  uint16_t cloud_instance_id() const;

 private:
  PreviewOptions options_;
  RenderScene scene_;
  Renderer renderer_;
  int mesh_object_ = -1;
  int cloud_object_ = -1;
};

// The caption of one tile. The scores are the paper's: total = the weighted
// objective (Eq. of the OA-NBV score), S_v visibility, S_a alignment, S_o
// occlusion terms, as the scorer reports them.
struct PreviewCaption {
  int rank = 0;  // 1 = best
  double total = 0;
  double S_v = 0, S_a = 0, S_o = 0;
  std::string label;  // optional extra text (candidate id), may be empty
};
// "#1  0.812  Sv 0.50 Sa 0.20 So 0.11" (+ "  label").
std::string CaptionText(const PreviewCaption& caption);

struct ContactSheetOptions {
  int columns = 4;          // tiles per row
  int tile_width = 320;     // px; tiles are resized to this when different
  int tile_height = 240;    // px
  int caption_height = 20;  // px strip under each tile
  int margin = 4;           // px around tiles
  Color background{24, 24, 24};
  Color text_color{240, 240, 240};
  double font_scale = 0.42;
  bool IsValid(std::string* error) const;
};

// Lays out tiles (CV_8UC3, any size) with their captions, in order. Throws
// InputError when counts differ, a tile is not CV_8UC3 or options are bad.
cv::Mat ComposeContactSheet(const std::vector<cv::Mat>& tiles,
                            const std::vector<PreviewCaption>& captions,
                            const ContactSheetOptions& options = ContactSheetOptions());

// One candidate of a contact sheet.
struct PreviewRequest {
  Rigid3d cam_from_world = Rigid3d::Identity();
  std::vector<uint8_t> occluded;  // per mesh vertex, may be empty
  PreviewCaption caption;
};
// Renders each request at tile size (the camera scaled to tile_width x
// tile_height with the pixel-centre convention kept) and composes the sheet.
cv::Mat RenderContactSheet(PreviewRenderer& previews, const PinholeCamera& camera,
                           const std::vector<PreviewRequest>& requests,
                           const ContactSheetOptions& options = ContactSheetOptions());

// Writes a PNG atomically (temp file in the same directory, then rename).
// Throws RuntimeError when encoding or writing fails.
void WritePngAtomic(const std::string& path, const cv::Mat& image);

}  // namespace oanbv::render
