#include "sessions/html_report.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/geometry/error.h"
#include "core/geometry/format.h"
#include "core/planning/body_visibility.h"
#include "core/planning/evaluator.h"

namespace oanbv {

std::string Base64(const std::string& in) {
  static const char* kTable = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8) | uint8_t(in[i + 2]);
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += kTable[(v >> 6) & 63];
    out += kTable[v & 63];
  }
  if (i + 1 == in.size()) {
    const uint32_t v = uint8_t(in[i]) << 16;
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == in.size()) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8);
    out += kTable[(v >> 18) & 63];
    out += kTable[(v >> 12) & 63];
    out += kTable[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

std::string HtmlEscape(const std::string& t) {
  std::string o;
  o.reserve(t.size());
  for (char c : t) {
    switch (c) {
      case '&':
        o += "&amp;";
        break;
      case '<':
        o += "&lt;";
        break;
      case '>':
        o += "&gt;";
        break;
      case '"':
        o += "&quot;";
        break;
      case '\'':
        o += "&#39;";
        break;
      default:
        o += c;
    }
  }
  return o;
}

namespace {

// The face, the keypoints and the six regions' predicted visible shares,
// each region's cell shaded by its share.
std::string BodyCells(const std::optional<BodyVisibility>& body) {
  std::string h;
  if (!body) {
    for (int i = 0; i < 2 + kNumBodyRegions; ++i) h += "<td>-</td>";
    return h;
  }
  h += std::string("<td>") + (body->face ? "yes" : "no") + "</td><td>" +
       std::to_string(body->num_keypoints()) + "/17</td>";
  for (const double share : body->region_share) {
    const long pct = std::lround(100 * share);
    // Shaded in quarters (classes v0..v4 of the style sheet).
    h += "<td class=\"v" + std::to_string(std::lround(4 * share)) + "\">" + std::to_string(pct) +
         "%</td>";
  }
  return h;
}

}  // namespace

std::string PlanReportHtml(const PlanReportInput& in) {
  const Plan& p = *in.plan;
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n<title>"
    << HtmlEscape(in.title) << "</title>\n<style>\n"
    << "body{font-family:system-ui,sans-serif;margin:24px;background:#fafafa;color:#222}"
    << "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;"
       "text-align:right;font-variant-numeric:tabular-nums}th{background:#eee}"
    << "td.v0{background:#f6dede}td.v1{background:#f3ead8}td.v2{background:#eef0d6}"
       "td.v3{background:#dff0d6}td.v4{background:#cdeccd}"
    << "td.l,th.l{text-align:left}tr.best{background:#d8f0d8}tr.unreach{color:#999}"
    << "img{max-width:100%;border:1px solid #ccc}pre{background:#fff;border:1px solid "
       "#ddd;padding:8px;"
       "overflow-x:auto}.note{color:#a40}\n</style></head><body>\n";
  h << "<h1>" << HtmlEscape(in.title) << "</h1>\n";
  const RankedCandidate* best = p.Recommended();
  if (best) {
    const Candidate& c = best->candidate;
    h << "<p><b>Recommendation:</b> candidate " << c.id << " — base (x " << Fixed(c.x) << ", y "
      << Fixed(c.y) << ", yaw " << Fixed(c.yaw) << " rad), pitch " << Fixed(c.pitch)
      << " rad; S_total " << Fixed(best->score.S_total, 4) << " (S_v " << Fixed(best->score.S_v)
      << ", S_a " << Fixed(best->score.S_a, 4) << ", S_o " << Fixed(best->score.S_o) << ")</p>\n";
    if (best->body)
      h << "<p><b>It would show</b> (predicted from the aligned mesh, occlusion by the scene): "
        << HtmlEscape(best->body->Describe()) << " (predicted R_vis " << Fixed(best->body->r_vis())
        << ")</p>\n";
  } else {
    h << "<p class=\"note\"><b>No recommendation:</b> no reachable candidate sees the "
         "target.</p>\n";
  }
  h << "<table>\n";
  auto row = [&](const std::string& k, const std::string& v) {
    h << "<tr><th class=\"l\">" << HtmlEscape(k) << "</th><td class=\"l\">" << HtmlEscape(v)
      << "</td></tr>\n";
  };
  row("plan id", p.plan_id);
  row("capture", p.capture_dir + " (hash " + p.capture_hash + ")");
  row("weights (w_v, w_a, w_o)", Fixed(p.options.evaluator.w_v, 2) + ", " +
                                     Fixed(p.options.evaluator.w_a, 2) + ", " +
                                     Fixed(p.options.evaluator.w_o, 2));
  row("generator", std::string(ToString(p.options.generator.kind)) + ", seed " +
                       std::to_string(p.options.generator.seed) + " — " + p.generator_message);
  row("occlusion test", DescribeOcclusionTest(p.options.evaluator));
  row("evaluator", p.evaluator_message);
  for (const auto& pr : p.providers) row("provider", pr);
  for (const auto& [k, v] : in.facts) row(k, v);
  h << "</table>\n";
  for (const auto& n : p.notes) h << "<p class=\"note\">" << HtmlEscape(n) << "</p>\n";
  for (const auto& img : in.images) {
    h << "<h2>" << HtmlEscape(img.title) << "</h2>\n<img alt=\"" << HtmlEscape(img.title)
      << "\" src=\"data:image/png;base64," << Base64(img.png_bytes) << "\">\n";
  }
  if (!in.extraction_summary.empty())
    h << "<h2>Target extraction</h2>\n<pre>" << HtmlEscape(in.extraction_summary) << "</pre>\n";
  h << "<h2>Ranked candidates</h2>\n<table><tr><th>rank</th><th>id</th><th>x</th><th>y</th>"
       "<th>yaw</th><th>pitch</th><th>S_total</th><th>S_v</th><th>S_a</th><th>S_o</th>"
       "<th>n_in</th><th>n_occ</th><th>walk m</th><th>face</th><th>keypoints</th><th>head</th>"
       "<th>torso</th><th>l. arm</th><th>r. arm</th><th>l. leg</th><th>r. leg</th>"
       "<th class=\"l\">note</th></tr>\n";
  int shown = 0;
  for (const auto& r : p.ranked) {
    if (shown++ >= in.table_rows) break;
    const bool is_best = best && r.candidate.id == best->candidate.id;
    h << "<tr class=\"" << (is_best ? "best" : (r.candidate.reachable ? "" : "unreach"))
      << "\"><td>" << r.rank << "</td><td>" << r.candidate.id << "</td><td>" << Fixed(r.candidate.x)
      << "</td><td>" << Fixed(r.candidate.y) << "</td><td>" << Fixed(r.candidate.yaw) << "</td><td>"
      << Fixed(r.candidate.pitch) << "</td><td>" << Fixed(r.score.S_total, 4) << "</td><td>"
      << Fixed(r.score.S_v) << "</td><td>" << Fixed(r.score.S_a, 4) << "</td><td>"
      << Fixed(r.score.S_o) << "</td><td>" << r.score.n_in << "</td><td>" << r.score.n_occ
      << "</td><td>" << (r.walk_m >= 0 ? Fixed(r.walk_m, 1) : std::string("-")) << "</td>"
      << BodyCells(r.body) << "<td class=\"l\">"
      << HtmlEscape(r.score.reason.empty() ? r.candidate.reason : r.score.reason) << "</td></tr>\n";
  }
  h << "</table>\n<p>" << p.ranked.size() << " candidates in all; plan.json holds every one.</p>\n";
  h << "</body></html>\n";
  return h.str();
}

void WriteTextAtomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary);
    f << text;
    f.close();
    if (!f) throw RuntimeError(path + ": write failed");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw RuntimeError(path + ": rename failed: " + ec.message());
}

}  // namespace oanbv
