// `oanbv plan CAPTURE` — one planning step: extraction (Alg. 1), candidates
// (Eq. 1), OA-NBV scores (Eq. 2-3), ranked plan, previews and report.
#include <chrono>
#include <iostream>
#include <memory>

#include "app/app_util.h"
#include "app/command.h"
#include "app/plan_outputs.h"
#include "core/body_template.h"
#include "core/error.h"
#include "datasets/pipeline.h"

namespace oanbv::app {
namespace {

struct PlanArgs {
  std::string capture;
  std::string out;
  bool json = false;
  bool no_previews = false;
  uint32_t seed = 0;
  std::string weights;  // "w_v,w_a,w_o"
  std::string generator = "elevation";
  int positions = 100;
  int pitches = 10;
  int top_k = 12;
  std::string segmentation = "auto";
  std::string alignment = "part";
  std::string body_model;
  int rows = 10;
};

PipelineOptions OptionsFrom(const PlanArgs& a) {
  PipelineOptions o;
  if (!FromString(a.generator, &o.plan.generator.kind))
    throw InputError("--generator", "", "must be 'elevation' or 'shell' (got '" + a.generator + "')");
  o.plan.generator.seed = a.seed;
  o.plan.generator.elevation.num_positions = a.positions;
  o.plan.generator.elevation.num_pitches = a.pitches;
  o.plan.top_k = a.top_k;
  if (!a.weights.empty()) {
    const auto w = ParseNumberList(a.weights, "--weights", 3);
    o.plan.evaluator.w_v = w[0];
    o.plan.evaluator.w_a = w[1];
    o.plan.evaluator.w_o = w[2];
  }
  if (!SegmentationProviderFromString(a.segmentation, &o.extraction.segmentation.provider))
    throw InputError("--segmentation", "", "must be auto, capture, grabcut or silhouette");
  if (!AlignmentModeFromString(a.alignment, &o.extraction.alignment.mode))
    throw InputError("--alignment", "", "must be part, full or none");
  std::string err;
  if (!o.plan.IsValid(&err)) throw InputError("options", "", err);
  if (!o.extraction.IsValid(&err)) throw InputError("options", "", err);
  return o;
}

int RunPlan(const PlanArgs& a) {
  const auto t0 = std::chrono::steady_clock::now();
  const PipelineOptions options = OptionsFrom(a);
  const Capture capture = ReadCapture(a.capture);
  for (const auto& w : capture.warnings) std::cerr << "warning: " << w << "\n";
  const BodyModel model = SelectBodyModel(a.body_model);
  const PlanRun run = PlanCapture(capture, CaptureHash(a.capture), model, options);
  PlanOutputs outputs;
  if (!a.out.empty()) {
    PlanOutputOptions po;
    po.previews = !a.no_previews;
    outputs = RenderPlanOutputs(capture, run, po);
    WritePlanOutputs(a.out, run, outputs);
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (a.json) {
    std::cout << run.plan.ToJson().dump(1) << "\n";
  } else {
    std::cout << run.extraction.Summary() << "\n";
    std::cout << "candidates      " << run.plan.generator_message << "\n";
    std::cout << "evaluator       " << run.plan.evaluator_message << "\n";
    for (const auto& p : run.plan.providers) std::cout << "provider        " << p << "\n";
    for (const auto& n : run.plan.notes) std::cout << "note            " << n << "\n";
    std::cout << "\n" << PlanTable(run.plan, a.rows);
    if (const RankedCandidate* best = run.plan.Recommended()) {
      std::printf("\nrecommended: candidate %d  base x %.3f y %.3f yaw %.3f rad, pitch %.3f rad  "
                  "(S_total %.4f = %.2f*S_v %.3f + %.2f*S_a %.4f + %.2f*S_o %.3f)\n",
                  best->candidate.id, best->candidate.x, best->candidate.y, best->candidate.yaw,
                  best->candidate.pitch, best->score.S_total, run.plan.options.evaluator.w_v,
                  best->score.S_v, run.plan.options.evaluator.w_a, best->score.S_a,
                  run.plan.options.evaluator.w_o, best->score.S_o);
    } else {
      std::cout << "\nno recommendation: no reachable candidate sees the target\n";
    }
    std::printf("plan %s in %.2f s (extract %.2f, generate %.3f, score %.3f, render %.2f)\n",
                run.plan.plan_id.c_str(), total, run.seconds_extract, run.plan.seconds_generate,
                run.plan.seconds_score, outputs.seconds_render);
    if (!a.out.empty()) std::cout << "wrote " << a.out << "/{plan.json, overlay.png, contact_sheet.png, report.html}\n";
  }
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "plan", "Plan the next best view for a capture (OA-NBV, Eq. 1-3) and write plan.json, previews, report");
  auto a = std::make_shared<PlanArgs>();
  cmd->add_option("capture", a->capture, "Capture directory")->required();
  cmd->add_option("--out", a->out, "Output directory (plan.json, overlay.png, contact_sheet.png, report.html)");
  cmd->add_flag("--json", a->json, "Print the plan as JSON (schema: docs/PLAN_SCHEMA.md)");
  cmd->add_flag("--no-previews", a->no_previews, "Skip the preview contact sheet");
  cmd->add_option("--seed", a->seed, "Candidate sampling seed (same seed, same plan)")->capture_default_str();
  cmd->add_option("--weights", a->weights, "w_v,w_a,w_o (Eq. 2; >= 0, sum 1; default 0.03,0.14,0.83)");
  cmd->add_option("--generator", a->generator, "elevation (Eq. 1) or shell")->capture_default_str();
  cmd->add_option("--positions", a->positions, "M base positions (elevation generator)")->capture_default_str();
  cmd->add_option("--pitches", a->pitches, "pitches per position")->capture_default_str();
  cmd->add_option("--top-k", a->top_k, "previews in the contact sheet")->capture_default_str();
  cmd->add_option("--segmentation", a->segmentation, "auto, capture, grabcut or silhouette")->capture_default_str();
  cmd->add_option("--alignment", a->alignment, "part, full or none")->capture_default_str();
  cmd->add_option("--body-model", a->body_model, "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  cmd->add_option("--rows", a->rows, "rows of the ranked table printed")->capture_default_str();
  cmd->callback([a, action] { *action = [a] { return RunPlan(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(plan, Setup);
}  // namespace oanbv::app
