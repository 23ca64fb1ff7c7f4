#include "app/pipeline/plan_outputs.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "app/pipeline/app_util.h"
#include "core/geometry/error.h"
#include "core/geometry/format.h"
#include "core/planning/map_occluders.h"
#include "core/planning/stability.h"
#include "render/overlay.h"
#include "render/preview.h"
#include "sessions/html_report.h"

namespace oanbv::app {

std::string HypothesisCaption(const nlohmann::json& fit, size_t k) {
  const nlohmann::json& h = fit["hypotheses"][k];
  char s[320];
  std::snprintf(s, sizeof s, "Hypothesis %zu%s: %s, yaw %.2f rad, %.2f m tall, cost %.3f m", k,
                fit.value("chosen", 0) == static_cast<int>(k) ? " (the plan's target)" : "",
                h.value("preset", std::string("?")).c_str(), h.value("yaw", 0.0),
                h.value("height", 0.0), h.value("cost", 0.0));
  std::string out = s;
  if (h.contains("recommendation_S_total") && h["recommendation_S_total"].is_number()) {
    std::snprintf(s, sizeof s, "; the recommendation scores S_total %.3f under it",
                  h["recommendation_S_total"].get<double>());
    out += s;
    if (h.contains("best_candidate") && h["best_candidate"].is_number()) {
      std::snprintf(s, sizeof s, ", which would recommend candidate %d (%.3f)",
                    h["best_candidate"].get<int>(), h.value("best_S_total", 0.0));
      out += s;
    }
  }
  if (h.contains("top_candidates") && h["top_candidates"].is_array() &&
      !h["top_candidates"].empty()) {
    out += "; the plan's top candidates under it:";
    for (const auto& t : h["top_candidates"]) {
      std::snprintf(s, sizeof s, " %d %.3f", t[0].get<int>(), t[1].get<double>());
      out += s;
    }
  }
  return out + " (fit before alignment; target points red)";
}

std::string HypothesisOverlayPng(const Capture& c, const PlanRun& run, int k) {
  if (!run.template_fit)
    throw InputError("plan " + run.plan.plan_id, "hypothesis",
                     "the plan was made on the capture's mesh estimate, not on a template fit");
  const auto& hyps = run.template_fit->fit.hypotheses;
  if (k < 0 || k >= static_cast<int>(hyps.size()))
    throw InputError("plan " + run.plan.plan_id, "hypothesis",
                     "the template fit kept " + std::to_string(hyps.size()) +
                         " hypotheses; there is no hypothesis " + std::to_string(k));
  const render::TriangleMesh mesh = ToRenderMesh(hyps[k].vertices_in_world, hyps[k].faces);
  const Cloud tgt = ToCloud(run.extraction.state.target_points_in_world);
  render::OverlayInputs oi;
  oi.mesh = &mesh;
  oi.target_points = &tgt;
  render::OverlayOptions oo;
  oo.point_radius_px = 0;
  return EncodePng(render::DrawOverlay(c.rgb, c.camera, c.world_from_camera().inverse(), oi, oo));
}

PlanOutputs RenderPlanOutputs(const Capture& c, const PlanRun& run, const PlanOutputOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  PlanOutputs out;
  const ExtractionResult& ex = run.extraction;
  const render::TriangleMesh mesh = ToRenderMesh(ex.aligned_in_world, ex.faces);
  const Cloud tgt = ToCloud(ex.state.target_points_in_world);
  render::OverlayInputs oi;
  oi.mesh = &mesh;
  oi.target_points = &tgt;
  render::OverlayOptions oo;
  oo.point_radius_px = 0;
  const cv::Mat overlay =
      render::DrawOverlay(c.rgb, c.camera, c.world_from_camera().inverse(), oi, oo);
  out.overlay_png = EncodePng(overlay);

  std::vector<ReportImage> images{
      {"Aligned estimate over the camera image (target points red)", out.overlay_png}};
  if (run.template_fit && run.plan.template_fit.is_object()) {
    for (size_t k = 0; k < run.template_fit->fit.hypotheses.size(); ++k) {
      out.hypothesis_overlay_png.push_back(HypothesisOverlayPng(c, run, static_cast<int>(k)));
      images.push_back(
          {HypothesisCaption(run.plan.template_fit, k), out.hypothesis_overlay_png.back()});
    }
  }
  if (opt.previews && !run.plan.ranked.empty()) {
    std::string source;
    const Cloud::ConstPtr scene = run.scene_cloud ? run.scene_cloud : SceneCloud(c, &source);
    render::PreviewRenderer previews(*scene, mesh);
    const int w = opt.preview_width;
    const int h =
        static_cast<int>(std::lround(static_cast<double>(w) * c.camera.height / c.camera.width));
    const PinholeCamera small = c.camera.Scaled(w, h);
    std::vector<render::PreviewRequest> reqs;
    for (const auto& r : run.plan.ranked) {
      if (static_cast<int>(reqs.size()) >= run.plan.options.top_k) break;
      if (!r.candidate.reachable || r.score.n_in == 0) break;
      render::PreviewRequest q;
      q.cam_from_world = r.candidate.world_from_camera.inverse();
      q.occluded = OccludedVertexFlags(ex.state, r.candidate, c.camera, run.plan.options.evaluator);
      q.caption.rank = r.rank;
      q.caption.total = r.score.S_total;
      q.caption.S_v = r.score.S_v;
      q.caption.S_a = r.score.S_a;
      q.caption.S_o = r.score.S_o;
      q.caption.label = "#" + std::to_string(r.candidate.id);
      reqs.push_back(std::move(q));
    }
    if (!reqs.empty()) {
      render::ContactSheetOptions so;
      so.tile_width = w;
      so.tile_height = h;
      const cv::Mat sheet = render::RenderContactSheet(previews, small, reqs, so);
      out.contact_sheet_png = EncodePng(sheet);
      images.push_back({"Top " + std::to_string(reqs.size()) +
                            " previews (what the robot would see; magenta = vertices the evaluator "
                            "counts as occluded)",
                        out.contact_sheet_png});
    }
  }
  out.seconds_render = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  PlanReportInput ri;
  ri.plan = &run.plan;
  ri.title = opt.title;
  ri.images = images;
  ri.extraction_summary = ex.Summary();
  ri.facts = {{"candidates", std::to_string(run.plan.ranked.size())},
              {"choice", AnalyzeChoice(run.plan).Summary()},
              {"timing", "extract " + Fixed(run.seconds_extract) + " s, generate " +
                             Fixed(run.plan.seconds_generate) + " s, score " +
                             Fixed(run.plan.seconds_score) + " s, render " +
                             Fixed(out.seconds_render) + " s"}};
  out.report_html = PlanReportHtml(ri);
  return out;
}

void WritePlanOutputs(const std::string& dir, const PlanRun& run, const PlanOutputs& o) {
  StagedDir staged(dir);
  WriteTextAtomic(staged.Path("plan.json"), run.plan.ToJson().dump(1) + "\n");
  auto write_bytes = [&](const std::string& name, const std::string& bytes) {
    if (!bytes.empty()) WriteTextAtomic(staged.Path(name), bytes);
  };
  write_bytes("overlay.png", o.overlay_png);
  write_bytes("contact_sheet.png", o.contact_sheet_png);
  for (size_t k = 0; k < o.hypothesis_overlay_png.size(); ++k)
    write_bytes("hypothesis_" + std::to_string(k) + ".png", o.hypothesis_overlay_png[k]);
  write_bytes("report.html", o.report_html);
  write_bytes("extraction.txt", run.extraction.Summary());
  staged.Commit();
}

std::string PlanTable(const Plan& plan, int rows) {
  std::ostringstream s;
  s << "rank    id      x       y     yaw   pitch   S_total   S_v    S_a     S_o   walk  face  "
       "kp  note\n";
  int n = 0;
  for (const auto& r : plan.ranked) {
    if (n++ >= rows) break;
    char unmapped[64] = "";
    if (r.unmapped_share >= kUnmappedWarnShare)
      std::snprintf(unmapped, sizeof unmapped, "%sunmapped %.0f%%",
                    r.score.reason.empty() ? "" : "; ", 100 * r.unmapped_share);
    char walk[16] = "    -", face[8] = "   -", kp[8] = " -";
    if (r.walk_m >= 0) std::snprintf(walk, sizeof walk, "%5.1f", r.walk_m);
    std::string hidden;  // regions the view would show less than half of
    if (r.body) {
      std::snprintf(face, sizeof face, "%4s", r.body->face ? "yes" : "no");
      std::snprintf(kp, sizeof kp, "%2d", r.body->num_keypoints());
      for (int k = 0; k < kNumBodyRegions; ++k)
        if (r.body->region_share[k] < 0.5) {
          std::string name = ToString(static_cast<BodyRegion>(k));
          std::replace(name.begin(), name.end(), '_', ' ');
          hidden += (hidden.empty() ? "hides " : ", ") + name;
        }
    }
    std::string note = r.candidate.id == plan.recommended_id ? "<- recommended " : "";
    note += r.score.reason.empty() ? r.candidate.reason : r.score.reason;
    note += unmapped;
    if (!hidden.empty()) note += (note.empty() ? "" : "; ") + hidden;
    char line[512];
    std::snprintf(line, sizeof line,
                  "%4d %5d %7.2f %7.2f %6.2f %6.2f   %7.4f %6.3f %6.4f %6.3f %s %s  %s  %s\n",
                  r.rank, r.candidate.id, r.candidate.x, r.candidate.y, r.candidate.yaw,
                  r.candidate.pitch, r.score.S_total, r.score.S_v, r.score.S_a, r.score.S_o, walk,
                  face, kp, note.c_str());
    s << line;
  }
  s << AnalyzeChoice(plan).Summary() << "\n";
  return s.str();
}

}  // namespace oanbv::app
