// Offscreen rendering of meshes, point clouds and line sets into RGB, metric
// depth and instance ids, from a pinhole camera (core/geometry/camera.h) and
// cam_from_world.
//
// Two layers (STYLE.md: simple layer over a composable one):
//   RenderScene  static geometry uploaded once into GPU buffers (a "scene
//                handle"); per-object visibility, colour and per-vertex flags
//                can change cheaply between renders.
//   Renderer     draws a RenderScene from any camera and pose into reusable
//                framebuffers and reads the images back.
//
// Camera model (DESIGN.md): OpenCV optical frame (x right, y down, z
// forward), pixel centres at integer (u, v). The projection is built from K
// exactly (see ClipFromCamera), so a point with PinholeCamera::Project(x) =
// (u, v) lights pixel PinholeCamera::PixelOf((u, v)). Image row 0 is the top.
//
// Outputs (RenderResult):
//   rgb      CV_8UC3, BGR (as OpenCV holds images), background colour where empty
//   depth_m  CV_32FC1, z of the visible surface along the optical axis in
//            metres (what a depth camera measures, not ray length, not window
//            depth), 0 where nothing was drawn
//   ids      CV_16UC1, instance id of the visible object, 0 where nothing
//
// All calls need the process GL context (render/gl_context.h); they take
// GlContext::Scope internally, so objects may be used from any one thread at a
// time. Not copyable; GPU resources are freed in the destructor.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"
#include "render/gl_context.h"

namespace oanbv::render {

// 8-bit colour in RGB order (images are BGR; geometry colours are not images).
struct Color {
  uint8_t r = 200, g = 200, b = 200;
};

// A triangle mesh; vertices in the world frame unless a name says otherwise.
struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;   // m
  std::vector<Eigen::Vector3i> triangles;  // indices into vertices; any winding (two-sided)
  std::vector<Color> vertex_colors;        // empty, or one per vertex
};

// Line segments (camera frusta, axes, paths), world frame.
struct LineSet {
  struct Segment {
    Eigen::Vector3f a, b;  // m
    Color color;
  };
  std::vector<Segment> segments;
};

// A camera frustum as lines: the four image-corner rays cut at `depth` (m)
// plus the far rectangle, drawn for `camera` at world_from_camera.
LineSet FrustumLines(const PinholeCamera& camera, const Rigid3d& world_from_camera, double depth,
                     Color color);
// x (red), y (green), z (blue) axes of `world_from_frame`, `length` m long.
LineSet AxesLines(const Rigid3d& world_from_frame, double length);

struct MeshStyle {
  Color color{200, 200, 200};     // used when the mesh has no vertex colours
  bool lighting = true;           // Lambert headlight (two-sided) + ambient
  Color flag_color{255, 0, 255};  // vertices flagged by SetVertexFlags
  uint16_t instance_id = 0;       // id written to the id buffer; 0 = auto (see Add*)
};

struct CloudStyle {
  bool use_point_colors = true;  // the cloud's rgb; else `color`
  Color color{180, 180, 180};
  // Screen size of a point = 2 * point_radius * fx / z + 1 pixels (so a
  // surface sampled every ~2 * point_radius metres closes up at any distance;
  // the extra pixel covers rasterisation rounding), clamped to
  // [min_point_px, max_point_px].
  double point_radius = 0.01;  // m
  double min_point_px = 1.0;   // px
  double max_point_px = 24.0;  // px
  uint16_t instance_id = 0;    // 0 = auto
};

struct LineStyle {
  float width_px = 1.0f;     // drivers may clamp; llvmpipe honours widths up to 255
  uint16_t instance_id = 0;  // 0 = auto
};

// GPU-resident static geometry. Each Add* uploads once and returns an object
// index (0, 1, 2, ... in call order). An object's instance id is its style's
// instance_id, or index + 1 when that is 0 (auto).
class RenderScene {
 public:
  explicit RenderScene(GlContext& context = GlContext::Instance());
  ~RenderScene();
  RenderScene(const RenderScene&) = delete;
  RenderScene& operator=(const RenderScene&) = delete;

  // Throws InputError (where "mesh") for no vertices or no triangles, a
  // non-finite vertex, an index out of range, or vertex_colors of the wrong
  // size. Normals for lighting are computed here (area-weighted).
  int AddMesh(const TriangleMesh& mesh_in_world, const MeshStyle& style = MeshStyle());
  // Non-finite points are skipped (organised clouds carry NaNs) and counted
  // in dropped_points(); an empty cloud is allowed and draws nothing.
  int AddCloud(const Cloud& cloud_in_world, const CloudStyle& style = CloudStyle());
  // Throws InputError for a non-finite endpoint; empty sets are allowed.
  int AddLines(const LineSet& lines_in_world, const LineStyle& style = LineStyle());

  // Per-vertex flags of a mesh object (e.g. "occluded"), drawn in its
  // style's flag_color; `flags` is empty (clear) or one per vertex. Cheap:
  // re-uploads one byte per vertex.
  void SetVertexFlags(int object, const std::vector<uint8_t>& flags);
  void SetVisible(int object, bool visible);
  // Replaces the per-object colour of a mesh or a single-colour cloud.
  void SetColor(int object, Color color);

  int num_objects() const;
  uint16_t instance_id(int object) const;
  size_t dropped_points() const { return dropped_points_; }

  struct Object;  // implementation detail (renderer.cc)

 private:
  friend class Renderer;
  const Object& object(int index) const;
  Object& object(int index);

  GlContext& context_;
  std::vector<std::unique_ptr<Object>> objects_;
  size_t dropped_points_ = 0;
};

struct RenderOptions {
  // Clip planes (m). Defaults keep everything between 0.05 and 500 m, so
  // nothing in the 0.1-50 m sensor range is ever clipped.
  double near_m = 0.05;
  double far_m = 500.0;
  Color background{0, 0, 0};
  double ambient = 0.3;  // share of lit colour independent of the light, [0, 1]
  // Which images to read back (skipping saves time; the others stay empty).
  bool want_rgb = true;
  bool want_depth = true;
  bool want_ids = true;
  // Checks ranges (0 < near < far, finite, ambient in [0,1]); fills `error`.
  bool IsValid(std::string* error) const;
};

struct RenderResult {
  cv::Mat rgb;      // CV_8UC3 BGR
  cv::Mat depth_m;  // CV_32FC1 metres along the optical axis, 0 = nothing
  cv::Mat ids;      // CV_16UC1 instance ids, 0 = nothing
};

// The 4x4 clip_from_camera matrix used by the renderer, exposed for tests and
// documentation. Maps the optical frame so that image column u = fx x/z + cx
// lands at window x = u + 0.5 and image row v at window y = v + 0.5 (GL's
// bottom-up row order then equals the image's top-down order in memory, so
// the read-back needs no flip), depth mapped [near, far] -> [-1, 1].
Eigen::Matrix4d ClipFromCamera(const PinholeCamera& camera, double near_m, double far_m);

class Renderer {
 public:
  explicit Renderer(GlContext& context = GlContext::Instance());
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Draws every visible object of `scene`. Throws InputError (where
  // "camera") for invalid intrinsics or a size above the driver's limit,
  // (where "cam_from_world") for a non-rigid or non-finite pose, (where
  // "render options") for invalid options; RuntimeError on a GL failure.
  RenderResult Render(const RenderScene& scene, const PinholeCamera& camera,
                      const Rigid3d& cam_from_world,
                      const RenderOptions& options = RenderOptions());
  // Same, reusing `out`'s buffers when their size matches (no allocation in
  // a loop of same-size renders).
  void Render(const RenderScene& scene, const PinholeCamera& camera, const Rigid3d& cam_from_world,
              const RenderOptions& options, RenderResult* out);

  const GlInfo& gl_info() const { return context_.info(); }

 private:
  struct Impl;
  GlContext& context_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace oanbv::render
