// `oanbv body export|info` — pose the body model and write it as a mesh, or
// describe the model (vertices, faces, joints, parts, keypoints).
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "core/body/body_model.h"
#include "core/body/body_presets.h"
#include "core/body/body_template.h"
#include "core/geometry/error.h"
#include "datasets/mesh_io.h"

namespace oanbv::app {
namespace {

struct BodyArgs {
  std::string body_model;  // --body-model; empty = $OANBV_BODY_MODEL or the open model
  std::string pose = "standing";
  std::vector<double> betas;
  uint32_t seed = 0;
  std::string out;
  std::string frame = "smpl";
  std::string color = "none";
  bool no_ground = false;
  bool json = false;
  ReaderFlags readers;  // --max-body-model-bytes
};

std::string PoseNames() {
  std::string s = "rest";
  for (const BodyPreset p : AllBodyPresets()) s += std::string(", ") + ToString(p);
  return s + ", random";
}

// A distinct colour per part: hues spread by the golden angle.
Eigen::Vector3f PartColor(int part) {
  const double h = std::fmod(part * 0.618033988749895, 1.0) * 6.0;
  const double s = part % 2 ? 0.55 : 0.75, v = part % 3 ? 0.9 : 0.75;
  const int i = static_cast<int>(h);
  const double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  double r = v, g = t, b = p;
  switch (i % 6) {
    case 1:
      r = q;
      g = v;
      b = p;
      break;
    case 2:
      r = p;
      g = v;
      b = t;
      break;
    case 3:
      r = p;
      g = q;
      b = v;
      break;
    case 4:
      r = t;
      g = p;
      b = v;
      break;
    case 5:
      r = v;
      g = p;
      b = q;
      break;
    default:
      break;
  }
  return Eigen::Vector3f(static_cast<float>(r), static_cast<float>(g), static_cast<float>(b));
}

BodyParams ParamsFor(const BodyArgs& a) {
  BodyParams params;
  BodyPreset preset;
  if (a.pose == "rest") {
    // T-pose, all rotations zero.
  } else if (a.pose == "random") {
    params = RandomPose(a.seed);
  } else if (BodyPresetFromString(a.pose, &preset)) {
    params = PresetPose(preset);
  } else {
    throw InputError("--pose", "",
                     "unknown pose '" + a.pose + "' (expected one of: " + PoseNames() + ")");
  }
  if (a.betas.size() > 10) throw InputError("--betas", "", "at most 10 shape coefficients");
  for (const double b : a.betas)
    if (!std::isfinite(b) || std::abs(b) > 5.0)
      throw InputError("--betas", "",
                       "coefficients must be finite and within [-5, 5] (standard deviations)");
  params.betas = a.betas;
  return params;
}

int RunExport(const BodyArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "an output path is required");
  if (!IsSupportedMeshExtension(a.out))
    throw InputError("--out", "", "'" + a.out + "' must end in .obj, .ply, .gltf or .glb");
  if (a.frame != "smpl" && a.frame != "world")
    throw InputError("--frame", "", "'" + a.frame + "' is not one of smpl, world");
  if (a.color != "none" && a.color != "parts")
    throw InputError("--color", "", "'" + a.color + "' is not one of none, parts");
  const BodyModel model = SelectBodyModel(a.body_model, BodyModelReadOptionsFrom(a.readers));
  BodyParams params = ParamsFor(a);
  const PosedBody posed = a.no_ground ? PoseBody(model, params) : PlaceOnGround(model, &params);

  MeshData mesh;
  mesh.vertices = posed.vertices;
  mesh.faces = model.faces;
  if (a.frame == "world") {
    const Eigen::Matrix3d R = WorldFromSmpl().linear();
    mesh.vertices = (posed.vertices * R.transpose()).eval();
  }
  if (a.color == "parts") {
    mesh.colors.resize(model.num_vertices(), 3);
    for (int i = 0; i < model.num_vertices(); ++i)
      mesh.colors.row(i) = PartColor(model.part_of_vertex[i]).transpose();
  }
  SaveMesh(a.out, mesh);

  const Eigen::Vector3d lo = mesh.vertices.colwise().minCoeff(),
                        hi = mesh.vertices.colwise().maxCoeff();
  if (a.json) {
    nlohmann::json j{{"out", a.out},
                     {"model", model.name},
                     {"pose", a.pose},
                     {"betas", params.betas},
                     {"frame", a.frame},
                     {"vertices", model.num_vertices()},
                     {"faces", model.num_faces()},
                     {"bbox_min", {lo.x(), lo.y(), lo.z()}},
                     {"bbox_max", {hi.x(), hi.y(), hi.z()}},
                     {"transl", {params.transl.x(), params.transl.y(), params.transl.z()}}};
    if (a.pose == "random") j["seed"] = a.seed;
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << "wrote " << a.out << ": " << model.name << ", pose " << a.pose << ", "
              << model.num_vertices() << " vertices, " << model.num_faces() << " faces, frame "
              << a.frame << ", extent " << (hi - lo).x() << " x " << (hi - lo).y() << " x "
              << (hi - lo).z() << " m\n";
  }
  return kExitOk;
}

nlohmann::json InfoJson(const BodyModel& model) {
  nlohmann::json j;
  j["model"] = model.name;
  j["source"] = model.source;
  j["vertices"] = model.num_vertices();
  j["faces"] = model.num_faces();
  j["betas"] = model.num_betas();
  j["pose_correctives"] = model.has_pose_blend();
  const double height = model.v_template.col(1).maxCoeff() - model.v_template.col(1).minCoeff();
  j["rest_height_m"] = height;
  if (model.source == "procedural") j["build_seconds"] = OpenBodyModelReport().seconds;
  const PosedBody rest = PoseBody(model, BodyParams());
  nlohmann::json joints = nlohmann::json::array();
  for (int k = 0; k < kNumBodyJoints; ++k)
    joints.push_back({{"index", k},
                      {"name", BodyJointNames()[k]},
                      {"parent", model.parents[k]},
                      {"rest", {rest.joints[k].x(), rest.joints[k].y(), rest.joints[k].z()}}});
  j["joints"] = joints;
  std::vector<int> count(kNumBodyParts, 0);
  for (const int p : model.part_of_vertex) ++count[p];
  nlohmann::json parts = nlohmann::json::array();
  for (int p = 0; p < kNumBodyParts; ++p)
    parts.push_back({{"index", p},
                     {"name", BodyPartNames()[p]},
                     {"group", ToString(GroupOfPart(p))},
                     {"vertices", count[p]}});
  j["parts"] = parts;
  nlohmann::json groups = nlohmann::json::object();
  for (const CoarsePart g : AllCoarseParts()) {
    nlohmann::json names = nlohmann::json::array();
    for (const int p : PartsOfGroup(g)) names.push_back(BodyPartNames()[p]);
    groups[ToString(g)] = names;
  }
  j["groups"] = groups;
  nlohmann::json keypoints = nlohmann::json::array();
  for (int k = 0; k < kNumCocoKeypoints; ++k) {
    const KeypointSource& s = model.keypoints[k];
    keypoints.push_back({{"name", CocoKeypointNames()[k]},
                         {"source", s.kind == KeypointSource::Kind::kVertex ? "vertex" : "joint"},
                         {"index", s.index}});
  }
  j["keypoints"] = keypoints;
  nlohmann::json presets = nlohmann::json::array();
  for (const BodyPreset p : AllBodyPresets()) presets.push_back(ToString(p));
  j["presets"] = presets;
  return j;
}

int RunInfo(const BodyArgs& a) {
  const BodyModel model = SelectBodyModel(a.body_model, BodyModelReadOptionsFrom(a.readers));
  const nlohmann::json j = InfoJson(model);
  if (a.json) {
    std::cout << j.dump(2) << "\n";
    return kExitOk;
  }
  std::ostringstream s;
  s << "model     " << model.name << " (" << model.source << ")\n";
  s << "vertices  " << model.num_vertices() << "\nfaces     " << model.num_faces() << "\n";
  s << "betas     " << model.num_betas()
    << (model.has_pose_blend() ? ", pose correctives" : ", no pose correctives") << "\nheight    "
    << j["rest_height_m"].get<double>() << " m (rest pose)\n";
  s << "joints (SMPL order, parent):\n";
  for (int k = 0; k < kNumBodyJoints; ++k)
    s << "  " << k << " " << BodyJointNames()[k] << " <- "
      << (model.parents[k] < 0 ? std::string("root") : BodyJointNames()[model.parents[k]]) << "\n";
  s << "parts (vertices, group):\n";
  for (const auto& p : j["parts"])
    s << "  " << p["index"].get<int>() << " " << p["name"].get<std::string>() << ": "
      << p["vertices"].get<int>() << ", " << p["group"].get<std::string>() << "\n";
  s << "keypoints (COCO-17):\n";
  for (const auto& k : j["keypoints"])
    s << "  " << k["name"].get<std::string>() << ": " << k["source"].get<std::string>() << " "
      << k["index"].get<int>() << "\n";
  s << "presets: " << PoseNames() << "\n";
  std::cout << s.str();
  return kExitOk;
}

void SetupBody(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "body",
      "The SMPL-compatible body model: export a posed mesh or describe the model.\n"
      "The model is --body-model PATH, else $OANBV_BODY_MODEL, else the open procedural model.");
  cmd->require_subcommand(1);
  auto args = std::make_shared<BodyArgs>();

  auto* exp = cmd->add_subcommand("export",
                                  "Pose the body and write it as a mesh (.obj, .ply, .gltf, .glb)");
  exp->add_option("--pose", args->pose, "Pose: " + PoseNames())->capture_default_str();
  exp->add_option("--betas", args->betas,
                  "Shape coefficients b0,b1,... (open model: b0 size, b1 girth)")
      ->delimiter(',');
  exp->add_option("--seed", args->seed, "Seed of --pose random")->capture_default_str();
  exp->add_option("--out", args->out, "Output mesh file; format by extension")->required();
  exp->add_option("--frame", args->frame, "smpl (y up, as glTF) or world (REP-103, z up)")
      ->capture_default_str();
  exp->add_option("--color", args->color, "Per-vertex colour: none or parts")
      ->capture_default_str();
  exp->add_flag("--no-ground", args->no_ground,
                "Keep the pelvis at the origin instead of standing on y = 0");
  exp->add_option("--body-model", args->body_model,
                  "SMPL .npz (keys v_template, shapedirs, posedirs, "
                  "J_regressor, weights, kintree_table, f)");
  exp->add_flag("--json", args->json, "Print a JSON summary");
  AddBodyModelLimitFlag(exp, &args->readers);
  exp->callback([args, action] { *action = [args] { return RunExport(*args); }; });

  auto* info =
      cmd->add_subcommand("info", "Vertex/face counts, joints, parts, keypoints of the model");
  info->add_option("--body-model", args->body_model, "SMPL .npz instead of the open model");
  info->add_flag("--json", args->json, "Print as JSON");
  AddBodyModelLimitFlag(info, &args->readers);
  info->callback([args, action] { *action = [args] { return RunInfo(*args); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(body, SetupBody);
}  // namespace oanbv::app
