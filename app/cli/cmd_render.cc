// `oanbv render CAPTURE --out DIR` — snapshot images of a capture's scene
// (its cloud, the estimate's mesh, truth meshes when present) from the
// capture's own camera or any other pose. Files (docs/RENDERING.md):
//   rgb.png       8-bit colour render
//   depth.png     uint16 mm, 0 = nothing (DESIGN.md depth convention)
//   depth_m.tiff  float32 metres along the optical axis, 0 = nothing
//   ids.png       uint16 instance ids (render.json lists what each id is)
//   overlay.png   the estimate's mesh, translucent with outline, over the
//                 capture's RGB (own camera) or over the render (other pose)
//   render.json   camera, pose, instances, sources, GL renderer, warnings
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/plan_path.h"
#include "core/body/body_model.h"
#include "core/geometry/error.h"
#include "datasets/capture.h"
#include "render/overlay.h"
#include "render/preview.h"
#include "render/renderer.h"

#if __has_include("datasets/mesh_io.h")
#include "datasets/mesh_io.h"
#define OANBV_RENDER_HAVE_MESH_IO 1
#endif

namespace oanbv::app {
namespace {
namespace fs = std::filesystem;

struct RenderArgs {
  std::string capture;
  std::string camera_pose;  // file with world_from_camera (16 row-major numbers)
  std::string base_pose;    // "x,y,yaw"
  std::optional<double> pitch;
  std::string size;  // "WxH"
  std::string out;
  std::string body_model;
  std::optional<double> point_radius;  // m
  bool no_truth = false;
  ReaderFlags readers;
};

// 16 numbers, either a bare JSON array or {"world_from_camera": [...]}.
Rigid3d ReadPoseFile(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw InputError(path, "", "cannot open the --camera-pose file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(f);
  } catch (const std::exception& e) {
    throw InputError(path, "", std::string("not valid JSON: ") + e.what());
  }
  if (j.is_object() && j.contains("world_from_camera")) j = j["world_from_camera"];
  if (!j.is_array() || j.size() != 16)
    throw InputError(path, "world_from_camera",
                     "expected 16 numbers (4x4 row-major world_from_camera), as an array or under "
                     "\"world_from_camera\"");
  std::array<double, 16> m{};
  for (size_t i = 0; i < 16; ++i) {
    if (!j[i].is_number())
      throw InputError(path, "world_from_camera",
                       "entry " + std::to_string(i) + " is not a number");
    m[i] = j[i].get<double>();
  }
  Rigid3d world_from_camera;
  std::string error;
  if (!FromRowMajor(m, &world_from_camera, &error))
    throw InputError(path, "world_from_camera", error);
  return world_from_camera;
}

cv::Size ParseSize(const std::string& text) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
      w < 1 || h < 1 || w > 8192 || h > 8192)
    throw InputError("--size", "",
                     "expected WxH with 1..8192 pixels each, e.g. 640x480 (got '" + text + "')");
  return {w, h};
}

render::TriangleMesh CameraToWorld(render::TriangleMesh mesh, const Rigid3d& world_from_camera) {
  const Eigen::Matrix4f m = world_from_camera.matrix().cast<float>();
  for (auto& v : mesh.vertices) v = (m * v.homogeneous()).head<3>();
  return mesh;
}

nlohmann::json RowMajorJson(const Rigid3d& t) {
  const auto m = ToRowMajor(t);
  return nlohmann::json(std::vector<double>(m.begin(), m.end()));
}

int RunRender(const RenderArgs& a) {
  if (!a.camera_pose.empty() && !a.base_pose.empty())
    throw InputError("--camera-pose", "", "give either --camera-pose or --base-pose, not both");
  if (a.pitch && a.base_pose.empty())
    throw InputError("--pitch", "", "--pitch needs --base-pose x,y,yaw");
  const CaptureReadOptions read_options = CaptureReadOptionsFrom(a.readers);
  const Capture c = ReadCapture(a.capture, read_options);
  std::vector<std::string> warnings = c.warnings;

  // 1. Camera and pose.
  PinholeCamera camera = c.camera;
  if (!a.size.empty()) {
    const cv::Size s = ParseSize(a.size);
    camera = c.camera.Scaled(s.width, s.height);
  }
  Rigid3d world_from_camera = c.world_from_camera();
  std::string pose_source = "capture";
  if (!a.camera_pose.empty()) {
    world_from_camera = ReadPoseFile(a.camera_pose);
    pose_source = "file:" + a.camera_pose;
  } else if (!a.base_pose.empty()) {
    const std::vector<double> p = ParseNumberList(a.base_pose, "--base-pose", 3);
    const double pitch = a.pitch.value_or(0.0);
    if (!std::isfinite(pitch) || std::abs(pitch) > M_PI / 2)
      throw InputError("--pitch", "", "expected a finite angle in [-pi/2, pi/2] rad");
    // world_from_camera = world_from_base(x, y, z_capture, yaw) * T_y(pitch) * base_from_camera
    const double z = c.world_from_base.translation().z();
    world_from_camera = BasePose(p[0], p[1], z, p[2]) * RotationY(pitch) * c.base_from_camera;
    pose_source = "base-pose";
  }
  const Rigid3d cam_from_world = world_from_camera.inverse();
  const bool own_view = pose_source == "capture";

  // 2. Scene: cloud, estimated mesh, truth meshes.
  render::RenderScene scene;
  nlohmann::json instances = nlohmann::json::array();
  std::string cloud_source;
  const Cloud::Ptr cloud = SceneCloud(c, &cloud_source);
  render::CloudStyle cloud_style;
  cloud_style.point_radius = a.point_radius.value_or(0.008);
  if (a.point_radius && !(*a.point_radius > 0 && *a.point_radius < 1))
    throw InputError("--point-radius", "", "expected a radius in (0, 1) m");
  // From the capture's own camera at its own size, each point of a depth-
  // lifted cloud owns exactly one pixel: 1-px points reproduce the depth
  // image instead of letting nearer neighbours' splats cover it.
  if (own_view && a.size.empty() && !a.point_radius)
    cloud_style.min_point_px = cloud_style.max_point_px = 1.0;
  const int cloud_object = scene.AddCloud(*cloud, cloud_style);
  instances.push_back({{"id", scene.instance_id(cloud_object)},
                       {"what", "scene cloud"},
                       {"source", cloud_source},
                       {"points", cloud->size()}});

  std::optional<render::TriangleMesh> estimate_in_world;
  if (c.human) {
    try {
      const BodyModel model = SelectBodyModel(a.body_model, BodyModelReadOptionsFrom(a.readers));
      const EstimatedMesh est = EstimateFromCapture(c, model);
      estimate_in_world =
          CameraToWorld(ToRenderMesh(est.vertices_in_camera, est.faces), c.world_from_camera());
      render::MeshStyle style;
      style.color = {90, 200, 255};
      const int id = scene.AddMesh(*estimate_in_world, style);
      instances.push_back({{"id", scene.instance_id(id)},
                           {"what", "human estimate"},
                           {"source", est.source},
                           {"provider", c.human->provider},
                           {"vertices", estimate_in_world->vertices.size()}});
    } catch (const InputError& e) {
      if (!c.human->smpl)
        warnings.push_back(std::string("human mesh not rendered: ") + e.what());
      else
        throw;
    }
  } else {
    warnings.push_back("capture has no human estimate; rendering the scene only");
  }

  if (c.truth && !a.no_truth) {
    const fs::path truth_dir = fs::path(c.directory) / *c.truth;
    std::vector<fs::path> files;
    std::error_code ec;
    for (const auto& e : fs::recursive_directory_iterator(truth_dir, ec)) {
      if (!e.is_regular_file()) continue;
#ifdef OANBV_RENDER_HAVE_MESH_IO
      if (IsSupportedMeshExtension(e.path().string())) files.push_back(e.path());
#else
      std::string ext = e.path().extension().string();
      for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      if (ext == ".obj" || ext == ".ply" || ext == ".gltf" || ext == ".glb")
        files.push_back(e.path());
#endif
    }
    std::sort(files.begin(), files.end());
#ifdef OANBV_RENDER_HAVE_MESH_IO
    for (const auto& path : files) {
      CheckCaptureLink(c.directory, path.lexically_relative(c.directory).string(), "truth",
                       read_options);
      const MeshData mesh = LoadMesh(path.string(), "truth", read_options.mesh);
      render::TriangleMesh render_mesh = ToRenderMesh(mesh.vertices, mesh.faces);
      if (mesh.colors.rows() == mesh.vertices.rows())
        for (Eigen::Index i = 0; i < mesh.colors.rows(); ++i) {
          const Eigen::Vector3f c =
              (255.f * mesh.colors.row(i).cwiseMax(0.f).cwiseMin(1.f)).transpose();
          render_mesh.vertex_colors.push_back({static_cast<uint8_t>(std::lround(c.x())),
                                               static_cast<uint8_t>(std::lround(c.y())),
                                               static_cast<uint8_t>(std::lround(c.z()))});
        }
      render::MeshStyle style;
      style.color = {120, 230, 120};
      const int id = scene.AddMesh(render_mesh, style);
      instances.push_back({{"id", scene.instance_id(id)},
                           {"what", "truth mesh"},
                           {"source", fs::relative(path, c.directory).string()}});
    }
#else
    if (!files.empty())
      warnings.push_back(std::to_string(files.size()) +
                         " truth mesh file(s) not rendered: this build has no mesh loader "
                         "(datasets/mesh_io.h)");
#endif
  }

  // 3. Render everything.
  render::Renderer renderer;
  const render::RenderResult r = renderer.Render(scene, camera, cam_from_world);
  cv::Mat depth_mm(r.depth_m.size(), CV_16UC1);
  for (int y = 0; y < r.depth_m.rows; ++y)
    for (int x = 0; x < r.depth_m.cols; ++x) {
      const double mm = std::round(1000.0 * r.depth_m.at<float>(y, x));
      depth_mm.at<uint16_t>(y, x) = mm > 0 && mm <= 65535 ? static_cast<uint16_t>(mm) : 0;
    }

  // 4. Overlay: on the capture's image from its own view, else on the render
  // of the scene without the mesh.
  cv::Mat base;
  if (own_view) {
    if (c.rgb.size() == cv::Size(camera.width, camera.height))
      base = c.rgb;
    else
      cv::resize(c.rgb, base, {camera.width, camera.height}, 0, 0, cv::INTER_AREA);
  } else {
    for (int i = 0; i < scene.num_objects(); ++i) scene.SetVisible(i, i == cloud_object);
    render::RenderOptions rgb_only;
    rgb_only.want_depth = rgb_only.want_ids = false;
    base = renderer.Render(scene, camera, cam_from_world, rgb_only).rgb;
  }
  render::OverlayInputs overlay_inputs;
  if (estimate_in_world) overlay_inputs.mesh = &*estimate_in_world;
  const cv::Mat overlay = render::DrawOverlay(base, camera, cam_from_world, overlay_inputs);

  // 5. Write all-or-nothing.
  StagedDir out(a.out);
  WritePng(out.Path("rgb.png"), r.rgb);
  WritePng(out.Path("depth.png"), depth_mm);
  if (!cv::imwrite(out.Path("depth_m.tiff"), r.depth_m))
    throw RuntimeError(a.out + "/depth_m.tiff: could not write float TIFF");
  WritePng(out.Path("ids.png"), r.ids);
  WritePng(out.Path("overlay.png"), overlay);
  const render::GlInfo& gl = renderer.gl_info();
  nlohmann::ordered_json meta;
  meta["capture"] = fs::absolute(a.capture).lexically_normal().string();
  meta["camera"] = {{"width", camera.width}, {"height", camera.height}, {"K", camera.K()}};
  meta["pose_source"] = pose_source;
  meta["world_from_camera"] = RowMajorJson(world_from_camera);
  meta["instances"] = instances;
  meta["files"] = {{"rgb", "rgb.png"},
                   {"depth_mm", "depth.png"},
                   {"depth_m", "depth_m.tiff"},
                   {"ids", "ids.png"},
                   {"overlay", "overlay.png"}};
  meta["gl"] = {{"backend", render::ToString(gl.backend)},
                {"renderer", gl.renderer},
                {"version", gl.version}};
  meta["warnings"] = warnings;
  {
    std::ofstream f(out.Path("render.json"));
    f << meta.dump(2) << "\n";
    if (!f) throw RuntimeError(a.out + "/render.json: write failed");
  }
  out.Commit();
  for (const auto& w : warnings) std::cerr << "warning: " << w << "\n";
  std::cout << "wrote " << a.out << " (rgb, depth, depth_m, ids, overlay; " << scene.num_objects()
            << " objects, " << camera.width << "x" << camera.height << ", pose " << pose_source
            << ")\n";
  return kExitOk;
}

void SetupRender(CLI::App& parent, Action* action) {
  auto args = std::make_shared<RenderArgs>();
  auto* cmd = parent.add_subcommand(
      "render",
      "Render a capture's scene (cloud, estimated human mesh, truth meshes) to rgb.png, "
      "depth.png (uint16 mm), depth_m.tiff (float32 m), ids.png (uint16) and overlay.png.\n"
      "Pose: the capture's camera by default; --camera-pose FILE gives world_from_camera "
      "(16 row-major numbers, JSON); --base-pose x,y,yaw [--pitch a] gives\n"
      "  world_from_camera = world_from_base(x, y, z of the capture's base, yaw) * RotationY(a) "
      "* base_from_camera");
  cmd->add_option("capture", args->capture, "Capture directory")->required();
  cmd->add_option(
      "--camera-pose", args->camera_pose,
      "JSON file: 16 numbers, 4x4 row-major world_from_camera (or {\"world_from_camera\": [...]})");
  cmd->add_option("--base-pose", args->base_pose, "Robot base x,y (m), yaw (rad) in world");
  cmd->add_option("--pitch", args->pitch,
                  "Camera pitch about the base y axis (rad), with --base-pose");
  cmd->add_option("--size", args->size,
                  "Output size WxH (intrinsics scaled); default the capture's");
  cmd->add_option("--out", args->out, "Output directory (written atomically; replaced if present)")
      ->required();
  cmd->add_option("--body-model", args->body_model,
                  "SMPL .npz for SMPL estimates (default $OANBV_BODY_MODEL, else the open model)");
  cmd->add_option("--point-radius", args->point_radius,
                  "Scene point radius (m) for splat size; default 0.008, or 1-px points from the "
                  "capture's own camera at its own size");
  cmd->add_flag("--no-truth", args->no_truth, "Do not render truth/ meshes");
  AddCaptureLimitFlags(cmd, &args->readers);
  AddOutsideLinksFlag(cmd, &args->readers);
  AddBodyModelLimitFlag(cmd, &args->readers);
  cmd->callback([args, action] { *action = [args] { return RunRender(*args); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(render, SetupRender);
}  // namespace oanbv::app
