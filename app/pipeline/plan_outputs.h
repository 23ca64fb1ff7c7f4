// Writing a planning step's outputs: plan.json, the overlay of the aligned
// estimate, the top-K preview contact sheet and a self-contained HTML report.
// Shared by `oanbv plan`, `oanbv demo` and the operator server.
#pragma once

#include <string>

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
  std::string report_html;
  double seconds_render = 0;
};

// Renders the images and the report for a run (no files written).
PlanOutputs RenderPlanOutputs(const Capture& capture, const PlanRun& run,
                              const PlanOutputOptions& options);

// Writes plan.json, overlay.png, contact_sheet.png (when rendered),
// report.html and extraction.txt into `dir` atomically (all or nothing).
void WritePlanOutputs(const std::string& dir, const PlanRun& run, const PlanOutputs& outputs);

// The ranked list as a terminal table (top `rows`).
std::string PlanTable(const Plan& plan, int rows);

}  // namespace oanbv::app
