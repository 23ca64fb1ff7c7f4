// Writing a planning step's outputs: plan.json, the overlay of the aligned
// estimate, the top-K preview contact sheet and a self-contained HTML report.
// Shared by `oanbv plan`, `oanbv demo` and the operator server.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/plan_path.h"
#include "datasets/capture.h"

namespace oanbv::app {

struct PlanOutputOptions {
  bool previews = true;     // render the contact sheet
  int preview_width = 320;  // px per preview tile (camera scaled to it)
  std::string title = "OA-NBV plan";
};

struct PlanOutputs {
  std::string overlay_png, contact_sheet_png;  // encoded PNG bytes
  // One per template-fit hypothesis (PlanRun::template_fit), best first.
  std::vector<std::string> hypothesis_overlay_png;
  std::string report_html;
  double seconds_render = 0;
};

// Renders the images and the report for a run (no files written).
PlanOutputs RenderPlanOutputs(const Capture& capture, const PlanRun& run,
                              const PlanOutputOptions& options);

// The capture's rgb with template-fit hypothesis `k` (as fitted, before
// alignment) drawn over it and the target points in red (PNG). Throws
// InputError when the run has no template fit or no hypothesis k.
std::string HypothesisOverlayPng(const Capture& capture, const PlanRun& run, int k);

// "Hypothesis 1: sitting, yaw 0.45 rad, 1.70 m tall, cost 0.041 m; the
// recommendation scores S_total ... under it, which would recommend ..."
// from a plan's template_fit block (k must be one of its hypotheses).
std::string HypothesisCaption(const nlohmann::json& template_fit, size_t k);

// Writes plan.json, overlay.png, contact_sheet.png (when rendered),
// hypothesis_K.png (one per template-fit hypothesis), report.html and
// extraction.txt into `dir` atomically (all or nothing).
void WritePlanOutputs(const std::string& dir, const PlanRun& run, const PlanOutputs& outputs);

// The ranked list as a terminal table (top `rows`), then how stable the
// choice is in words (core/planning/stability.h).
std::string PlanTable(const Plan& plan, int rows);

}  // namespace oanbv::app
