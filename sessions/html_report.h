// Self-contained HTML reports: every image is embedded (base64 data URIs),
// no external scripts or styles, so a report opens on a laptop with no
// network and can be mailed as one file.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "core/planning/plan.h"

namespace oanbv {

std::string Base64(const std::string& bytes);
std::string HtmlEscape(const std::string& text);

struct ReportImage {
  std::string title;
  std::string png_bytes;  // encoded PNG
};

struct PlanReportInput {
  const Plan* plan = nullptr;
  std::string title = "OA-NBV plan";
  std::vector<std::pair<std::string, std::string>> facts;  // label, value rows
  std::string extraction_summary;                          // preformatted text
  std::vector<ReportImage> images;                         // overlay, contact sheet, ...
  int table_rows = 20;                                     // ranked candidates shown
};

// The plan report: facts (capture, providers, timing), images, the ranked
// table with S_v / S_a / S_o, notes and fallbacks.
std::string PlanReportHtml(const PlanReportInput& input);

// Writes text to `path` atomically (temp file + rename). Throws RuntimeError.
void WriteTextAtomic(const std::string& path, const std::string& text);

}  // namespace oanbv
