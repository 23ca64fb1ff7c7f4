// `oanbv extract CAPTURE` — Algorithm 1 alone: segmentation, lifting,
// part-aware alignment; MPVPE against ground truth when the capture has it.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/plan_path.h"
#include "core/geometry/error.h"
#include "render/overlay.h"
#include "sessions/html_report.h"

#include "datasets/mesh_io.h"

namespace oanbv::app {
namespace {
namespace fs = std::filesystem;

struct ExtractArgs {
  std::string capture, out, segmentation = "auto", alignment = "part", body_model;
  std::string initial_guess = "ray-depth", icp_dof = "translation";
  bool json = false;
  ReaderFlags readers;
  PersonFlags person;
};

nlohmann::json ResultJson(const ExtractionResult& r) {
  const AlignmentResult& a = r.alignment;
  return {{"human_provider", r.human_provider},
          {"segmentation",
           {{"provider", ToString(r.segmentation.provider)},
            {"ok", r.segmentation.ok},
            {"pixels", r.segmentation.pixels},
            {"depth_rejected", r.segmentation.depth_rejected},
            {"message", r.segmentation.message}}},
          {"lifting",
           {{"target_points", r.state.target_points_in_world.size()},
            {"background_points", r.state.background_points_in_world.size()},
            {"in_mask", r.lift_summary.in_mask},
            {"rejected_edge", r.lift_summary.rejected_edge},
            {"rejected_depth", r.lift_summary.rejected_depth}}},
          {"alignment",
           {{"mode", ToString(a.mode)},
            {"ran", a.ran},
            {"converged", a.converged},
            {"iterations", a.iterations},
            {"fitness", a.fitness},
            {"inlier_rmse", a.inlier_rmse},
            {"inlier_fraction", a.inlier_fraction},
            {"initial_inlier_fraction", a.initial_inlier_fraction},
            {"kept_initial", a.kept_initial},
            {"initial_guess", ToString(a.initial_guess)},
            {"ray_shift", a.ray_shift},
            {"ray_matched_points", a.ray_matched_pixels},
            {"depth_residual_mad", a.depth_residual_mad},
            {"inlier_distance", a.inlier_distance},
            {"source_points", a.source_points},
            {"part_vertices", r.part_vertices.size()},
            {"world_from_estimate", ToRowMajor(a.world_from_estimate)},
            {"message", a.message}}},
          {"fallbacks", r.fallbacks}};
}

int RunExtract(const ExtractArgs& a) {
  PipelineOptions o;
  if (!SegmentationProviderFromString(a.segmentation, &o.extraction.segmentation.provider))
    throw InputError("--segmentation", "", "must be auto, capture, grabcut or silhouette");
  if (!AlignmentModeFromString(a.alignment, &o.extraction.alignment.mode))
    throw InputError("--alignment", "", "must be part, full or none");
  if (!InitialGuessFromString(a.initial_guess, &o.extraction.alignment.initial_guess))
    throw InputError("--initial-guess", "", "must be ray-depth, centroid or none");
  if (!IcpDofFromString(a.icp_dof, &o.extraction.alignment.dof))
    throw InputError("--icp-dof", "", "must be translation or rigid");
  const Capture c = ReadCapture(a.capture, CaptureReadOptionsFrom(a.readers));
  const BodyModel model = SelectBodyModel(a.body_model, BodyModelReadOptionsFrom(a.readers));
  TemplateFitReport fit;
  const ExtractionInput in = ExtractionInputFromCapture(
      c, model, nullptr, nullptr, PersonHintFrom(a.person), &fit, nullptr, a.person.hypothesis);
  const ExtractionResult r = ExtractTarget(in, o.extraction);
  nlohmann::json j = ResultJson(r);
  const bool fitted = !HasMeshEstimate(c);
  if (fitted) {
    // The plan's template_fit block, without the candidates' scores (no
    // plan here), plus what the person finder tried and the fit's time.
    j["template_fit"] =
        TemplateFitJson(fit, a.person.hypothesis, c.camera.width, c.camera.height, {}, {});
    j["template_fit"]["tried"] = fit.person.tried;
    j["template_fit"]["seconds"] = fit.fit.seconds;
  }

  // Ground truth (metrics only; the planner never reads truth/).
  const std::optional<TruthMpvpe> mpvpe = MpvpeAgainstTruth(a.capture, c, r);
  if (mpvpe) {
    j["mpvpe_m"] = mpvpe->aligned_m;
    j["mpvpe_unaligned_m"] = mpvpe->unaligned_m;
  }
  if (!a.out.empty()) {
    StagedDir staged(a.out);
    const render::TriangleMesh mesh = ToRenderMesh(r.aligned_in_world, r.faces);
    const Cloud tgt = ToCloud(r.state.target_points_in_world);
    render::OverlayInputs oi;
    oi.mesh = &mesh;
    oi.target_points = &tgt;
    WritePng(staged.Path("overlay.png"),
             render::DrawOverlay(c.rgb, c.camera, c.world_from_camera().inverse(), oi));
    WritePng(staged.Path("mask.png"), r.segmentation.mask);
    MeshData out_mesh;
    out_mesh.vertices = r.aligned_in_world;
    out_mesh.faces = r.faces;
    SaveMesh(staged.Path("aligned_mesh.ply"), out_mesh);
    WriteTextAtomic(staged.Path("extraction.json"), j.dump(2) + "\n");
    staged.Commit();
  }
  if (a.json) {
    std::cout << j.dump(2) << "\n";
  } else {
    if (fitted)
      std::cout << "person          " << fit.person.provider << ": " << fit.person.message << "\n"
                << fit.Describe() << "\n";
    std::cout << r.Summary();
    if (mpvpe)
      std::printf("MPVPE           %.1f mm aligned (%.1f mm unaligned estimate)\n",
                  mpvpe->aligned_m * 1000, mpvpe->unaligned_m * 1000);
    if (!a.out.empty())
      std::cout << "wrote " << a.out
                << "/{overlay.png, mask.png, aligned_mesh.ply, extraction.json}\n";
  }
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand("extract",
                                    "3D target extraction (Alg. 1): mask, lifting, part-aware ICP");
  auto a = std::make_shared<ExtractArgs>();
  cmd->add_option("capture", a->capture, "Capture directory")->required();
  cmd->add_option("--out", a->out,
                  "Output directory (overlay.png, mask.png, aligned_mesh.ply, extraction.json)");
  cmd->add_flag("--json", a->json, "Print the result as JSON");
  cmd->add_option("--segmentation", a->segmentation, "auto, capture, grabcut or silhouette")
      ->capture_default_str();
  cmd->add_option("--alignment", a->alignment, "part, full or none")->capture_default_str();
  cmd->add_option(
         "--initial-guess", a->initial_guess,
         "ray-depth (slide m* along the viewing ray to the observed depth), centroid or none")
      ->capture_default_str();
  cmd->add_option("--icp-dof", a->icp_dof, "translation or rigid (rotation too)")
      ->capture_default_str();
  cmd->add_option("--body-model", a->body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  AddCaptureLimitFlags(cmd, &a->readers);
  AddPersonFlags(cmd, &a->person);
  AddOutsideLinksFlag(cmd, &a->readers);
  AddBodyModelLimitFlag(cmd, &a->readers);
  cmd->callback([a, action] { *action = [a] { return RunExtract(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(extract, Setup);
}  // namespace oanbv::app
