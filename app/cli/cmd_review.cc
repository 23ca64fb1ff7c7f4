// `oanbv review` — missions, sessions and a session's timeline from the
// session database; `oanbv report SESSION` — a self-contained HTML report of
// one session (every image embedded, and also written next to it).
#include <cstdio>
#include <ctime>
#include <functional>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>

#include <nlohmann/json.hpp>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/operator.h"
#include "app/pipeline/plan_outputs.h"
#include "app/pipeline/prediction_check.h"
#include "core/body/body_model.h"
#include "core/geometry/error.h"
#include "core/geometry/format.h"
#include "sessions/html_report.h"
#include "sessions/session_store.h"

namespace oanbv::app {
namespace {

using nlohmann::json;

std::string TimeText(double t) {
  const std::time_t s = static_cast<std::time_t>(t);
  std::tm tm{};
  gmtime_r(&s, &tm);
  char b[40];
  std::strftime(b, sizeof b, "%Y-%m-%d %H:%M:%S UTC", &tm);
  return b;
}

std::string DecisionText(const DecisionRecord& d) {
  std::ostringstream s;
  s << ToString(d.action) << " by " << d.operator_name << " at " << TimeText(d.time);
  if (d.candidate_id) s << ", candidate " << *d.candidate_id;
  if (!d.custom_pose.empty()) {
    const json c = json::parse(d.custom_pose, nullptr, false);
    if (c.is_object() && c.contains("cell"))
      s << ", custom viewpoint cell (" << c["cell"][0] << ", " << c["cell"][1] << "), pitch "
        << c["pitch"];
  }
  if (!d.reason.empty()) s << ": \"" << d.reason << "\"";
  s << " [via " << (d.credential.empty() ? "unknown" : d.credential);
  if (!d.remote_addr.empty()) s << " from " << d.remote_addr;
  s << "]";
  return s.str();
}

std::unique_ptr<SessionStore> OpenExisting(const std::string& db) {
  std::error_code ec;
  if (!std::filesystem::exists(db, ec))
    throw InputError(
        db, "",
        "no session database here (`oanbv serve --db` or `oanbv plan --ask --db` makes one)");
  return OpenSqliteSessionStore(db);
}

// Plans stored without their capture's view (before it was recorded) are
// measured on their context, re-made through the plan path with the body
// model `path` (built on first use).
Observations::Loader ReloadingLoader(const std::string& path, const NpzReadOptions& options) {
  auto model = std::make_shared<std::optional<BodyModel>>();
  return [model, path, options](const PlanRecord& r) {
    if (!*model) *model = SelectBodyModel(path, options);
    return LoadPlanContext(r, **model);
  };
}

// ------------------------------------------------------------------ review --

struct ReviewArgs {
  std::string db = "oanbv-sessions.db";
  int64_t session = 0;
  bool json = false;
  std::string body_model;
  ReaderFlags readers;  // --max-body-model-bytes
};

int RunReview(const ReviewArgs& a) {
  auto store = OpenExisting(a.db);
  Observations observations(ReloadingLoader(a.body_model, BodyModelReadOptionsFrom(a.readers)));
  if (a.session > 0) {
    const auto s = store->Session(a.session);
    if (!s) throw InputError("--session", "", "unknown session " + std::to_string(a.session));
    const auto plans = store->Plans(s->id);
    json out = json::array();
    if (!a.json)
      std::cout << "session " << s->id << " \"" << s->name << "\": " << plans.size() << " plans\n";
    PredictionTotals totals;
    for (size_t i = 0; i < plans.size(); ++i) {
      const PlanRecord& p = plans[i];
      const auto ds = store->Decisions(p.id);
      const auto check = CheckMove(*store, plans, i, observations);
      if (check) totals.Add(*check);
      if (a.json) {
        json dj = json::array();
        for (const auto& d : ds) dj.push_back(DecisionJson(d));
        out.push_back({{"plan", p.id},
                       {"plan_id", p.plan_id},
                       {"capture_dir", p.capture_dir},
                       {"capture_hash", p.capture_hash},
                       {"created", p.created},
                       {"state", PlanState(p, ds)},
                       {"superseded_reason", p.superseded_reason},
                       {"decisions", dj},
                       {"prediction_check", check ? check->ToJson() : json(nullptr)}});
        continue;
      }
      std::cout << "  plan " << p.id << "  " << TimeText(p.created) << "  " << PlanState(p, ds)
                << "  capture " << p.capture_hash << "  " << p.capture_dir << "\n";
      if (p.superseded) std::cout << "      superseded: " << p.superseded_reason << "\n";
      for (const auto& d : ds) std::cout << "      " << DecisionText(d) << "\n";
      if (check)
        std::cout << "      after the move (plan " << check->after_plan << "): " << check->summary
                  << "\n";
    }
    if (a.json) {
      std::cout << out.dump(1) << "\n";
    } else {
      std::cout << "  this session: " << totals.Text() << "\n";
      std::cout << "  mission " << s->mission_id << ": "
                << MissionPredictionTotals(*store, s->mission_id, observations).Text() << "\n";
    }
    return kExitOk;
  }
  json out = json::array();
  const auto missions = store->Missions();
  if (missions.empty() && !a.json) std::cout << "no missions in " << a.db << "\n";
  for (const auto& m : missions) {
    json sj = json::array();
    PredictionTotals mission_totals;
    if (!a.json)
      std::cout << "mission " << m.id << " \"" << m.name << "\"  (" << TimeText(m.created) << ")\n";
    for (const auto& s : store->Sessions(m.id)) {
      const auto plans = store->Plans(s.id);
      size_t n_dec = 0, n_goal = 0;
      for (const auto& p : plans) {
        n_dec += store->Decisions(p.id).size();
        n_goal += store->GoalDecision(p.id) ? 1 : 0;
      }
      PredictionTotals totals;
      for (const PredictionCheck& c : SessionPredictionChecks(*store, s.id, observations))
        totals.Add(c);
      mission_totals.Add(totals);
      if (a.json) {
        sj.push_back({{"id", s.id},
                      {"name", s.name},
                      {"created", s.created},
                      {"plans", plans.size()},
                      {"decisions", n_dec},
                      {"approved_or_overridden", n_goal},
                      {"predictions", totals.ToJson()}});
      } else {
        std::printf("  session %lld  %-24s %s  %zu plans, %zu decisions, %zu goals sent; %s\n",
                    static_cast<long long>(s.id), ("\"" + s.name + "\"").c_str(),
                    TimeText(s.created).c_str(), plans.size(), n_dec, n_goal,
                    totals.Text().c_str());
      }
    }
    if (a.json)
      out.push_back({{"id", m.id},
                     {"name", m.name},
                     {"created", m.created},
                     {"sessions", sj},
                     {"predictions", mission_totals.ToJson()}});
    else
      std::cout << "  mission: " << mission_totals.Text() << "\n";
  }
  if (a.json)
    std::cout << out.dump(1) << "\n";
  else if (!missions.empty())
    std::cout << "details: oanbv review --db " << a.db
              << " --session ID; report: oanbv report ID --db " << a.db << " --out DIR\n";
  return kExitOk;
}

// ------------------------------------------------------------------ report --

struct ReportArgs {
  int64_t session = 0;
  std::string db = "oanbv-sessions.db";
  std::string out;
  std::string body_model;
  ReaderFlags readers;  // --max-body-model-bytes
  int preview_width = 320;
};

std::string Img(const std::string& title, const std::string& png, const std::string& file) {
  return "<figure><img alt=\"" + HtmlEscape(title) + "\" src=\"data:image/png;base64," +
         Base64(png) + "\"><figcaption>" + HtmlEscape(title) + " <span class=m>(" +
         HtmlEscape(file) + ")</span></figcaption></figure>";
}

// A keypoint set as names ("nose, left_eye, ..."), or "none".
std::string KeypointNames(const BodyVisibility& b) {
  std::string out;
  for (int k = 0; k < kNumCocoKeypoints; ++k)
    if (b.keypoints & (1u << k)) out += (out.empty() ? "" : ", ") + CocoKeypointNames()[k];
  return out.empty() ? "none" : out;
}

// The move's prediction against its after capture: one column each for the
// view before the move, the prediction and the observation.
std::string PredictionHtml(const PredictionCheck& c) {
  std::ostringstream h;
  const char* verdict = !c.compared ? "nc" : c.held ? "held" : "failed";
  h << "<div class=\"pc " << verdict << "\"><b>Predicted vs actual</b> &middot; "
    << HtmlEscape(c.summary) << "<table class=pct><tr><td></td><th>seen before the move (plan "
    << c.plan << ")</th><th>predicted ("
    << (c.predicted && c.predicted->candidate_id >= 0
            ? "candidate " + std::to_string(c.predicted->candidate_id)
            : std::string("custom view"))
    << ")</th><th>seen after the move (plan " << c.after_plan << ")</th></tr>";
  const BodyVisibility* before = c.before && c.before->body ? &*c.before->body : nullptr;
  const BodyVisibility* predicted =
      c.predicted && c.predicted->body ? &*c.predicted->body : nullptr;
  const BodyVisibility* observed = c.observed && c.observed->body ? &*c.observed->body : nullptr;
  auto row = [&](const std::string& name,
                 const std::function<std::string(const BodyVisibility&)>& f) {
    h << "<tr><td>" << name << "</td>";
    for (const BodyVisibility* b : {before, predicted, observed})
      h << "<td>" << (b ? HtmlEscape(f(*b)) : "&ndash;") << "</td>";
    h << "</tr>";
  };
  row("keypoints", [](const BodyVisibility& b) {
    return std::to_string(b.num_keypoints()) + " of 17: " + KeypointNames(b);
  });
  row("face", [](const BodyVisibility& b) { return std::string(b.face ? "yes" : "no"); });
  for (int r = 0; r < kNumBodyRegions; ++r)
    row(ToString(static_cast<BodyRegion>(r)),
        [r](const BodyVisibility& b) { return Fixed(100 * b.region_share[r], 0) + " %"; });
  auto share = [](const std::optional<ObservedView>& v) {
    return v ? Fixed(v->visible_share, 3) : std::string("&ndash;");
  };
  h << "<tr><td>visible share of the mesh (predicted: (n<sub>in</sub> &minus; "
       "n<sub>occ</sub>) / n<sub>m</sub>; seen: on person pixels / n<sub>m</sub>)</td><td>"
    << share(c.before) << "</td><td>"
    << (c.predicted ? Fixed(c.predicted->visible_share, 3) : std::string("&ndash;")) << "</td><td>"
    << share(c.observed) << "</td></tr>";
  auto area = [](const std::optional<ObservedView>& v) {
    return v ? Fixed(100 * v->area, 2) + " % (" + std::to_string(v->mask_pixels) + " px)"
             : std::string("&ndash;");
  };
  h << "<tr><td>area A (mask / image)</td><td>" << area(c.before)
    << "</td><td>not predicted</td><td>" << area(c.observed) << "</td></tr>";
  if (c.position_error_m)
    h << "<tr><td>after capture vs goal</td><td colspan=3>" << Fixed(*c.position_error_m, 3)
      << " m, " << Fixed(*c.angle_error_rad, 3) << " rad from the goal's camera</td></tr>";
  h << "</table><span class=m>" << HtmlEscape(kPredictionRule)
    << "; observed = the new capture's aligned estimate seen from its own camera: in the image "
       "and on the person's pixels of its mask"
    << (c.observed && !c.observed->mask_provider.empty()
            ? "; mask: " + HtmlEscape(c.observed->mask_provider)
            : std::string())
    << "</span></div>";
  return h.str();
}

int RunReport(const ReportArgs& a) {
  const NpzReadOptions model_options = BodyModelReadOptionsFrom(a.readers);
  auto store = OpenExisting(a.db);
  const auto session = store->Session(a.session);
  if (!session)
    throw InputError("report", "SESSION", "unknown session " + std::to_string(a.session));
  std::string mission_name;
  for (const auto& m : store->Missions())
    if (m.id == session->mission_id) mission_name = m.name;
  const auto plans = store->Plans(session->id);
  const BodyModel model = SelectBodyModel(a.body_model, model_options);
  Observations observations([&model](const PlanRecord& r) { return LoadPlanContext(r, model); });
  PredictionTotals totals;
  std::vector<std::optional<PredictionCheck>> checks;
  for (size_t i = 0; i < plans.size(); ++i) {
    checks.push_back(CheckMove(*store, plans, i, observations));
    if (checks.back()) totals.Add(*checks.back());
  }
  StagedDir staged(a.out);
  std::filesystem::create_directories(staged.Path("images"));
  int n_images = 0;
  auto save = [&](const std::string& name, const std::string& png) {
    WriteTextAtomic(staged.Path("images/" + name), png);
    ++n_images;
    return "images/" + name;
  };

  std::ostringstream h;
  h << "<!doctype html><html><head><meta charset=utf-8><title>OA-NBV session " << session->id
    << "</title><style>"
       "body{font:14px "
       "system-ui,sans-serif;margin:20px;color:#111}h1{font-size:20px}h2{font-size:16px;margin-top:"
       "28px}"
       ".m{color:#666}figure{display:inline-block;margin:6px;vertical-align:top}img{max-width:"
       "420px;border:1px solid #ccc}"
       ".d{border-left:4px solid #3a3;padding-left:8px;margin:8px "
       "0}.d.reject,.d.replan{border-color:#c33}"
       "table{border-collapse:collapse}td{padding:2px 10px 2px "
       "0;vertical-align:top}"
       ".pc{border-left:4px solid #888;padding-left:8px;margin:8px 0}.pc.held{border-color:#3a3}"
       ".pc.failed{border-color:#c33}.pct th{text-align:left;padding-right:10px}"
       "</style></head><body>";
  h << "<h1>OA-NBV session " << session->id << " &ldquo;" << HtmlEscape(session->name)
    << "&rdquo;</h1>";
  h << "<p class=m>mission &ldquo;" << HtmlEscape(mission_name) << "&rdquo; &middot; started "
    << TimeText(session->created) << " &middot; " << plans.size() << " plans &middot; database "
    << HtmlEscape(a.db) << "</p>";
  h << "<p id=predictions><b>Predicted vs actual:</b> this session: " << HtmlEscape(totals.Text())
    << " &middot; mission &ldquo;" << HtmlEscape(mission_name) << "&rdquo;: "
    << HtmlEscape(MissionPredictionTotals(*store, session->mission_id, observations).Text())
    << "</p>";
  for (size_t i = 0; i < plans.size(); ++i) {
    const PlanRecord& p = plans[i];
    const auto ds = store->Decisions(p.id);
    h << "<h2>Plan " << p.id << " &middot; " << HtmlEscape(PlanState(p, ds)) << "</h2><table>"
      << "<tr><td>made</td><td>" << TimeText(p.created) << "</td></tr>"
      << "<tr><td>plan id</td><td>" << HtmlEscape(p.plan_id) << "</td></tr>"
      << "<tr><td>capture</td><td>" << HtmlEscape(p.capture_hash) << " &middot; "
      << HtmlEscape(p.capture_dir) << "</td></tr><tr><td>robot pose</td><td class=m>"
      << HtmlEscape(p.robot_pose) << "</td></tr>"
      << "<tr><td>weights</td><td>" << HtmlEscape(p.weights) << "</td></tr>";
    if (p.superseded)
      h << "<tr><td>superseded</td><td>" << HtmlEscape(p.superseded_reason) << "</td></tr>";
    const json plan = json::parse(p.plan_json, nullptr, false);
    if (plan.is_object())
      h << "<tr><td>candidates</td><td>" << plan["candidates"].size() << ", recommended "
        << plan.value("recommended_id", -1) << "</td></tr>";
    h << "</table>";
    std::shared_ptr<PlanContext> ctx;
    try {
      ctx = LoadPlanContext(p, model);
    } catch (const std::exception& e) {
      h << "<p class=m>images unavailable: " << HtmlEscape(e.what()) << "</p>";
    }
    const std::string tag = "plan" + std::to_string(p.id);
    if (ctx) {
      const std::string f = save(tag + "_overlay.png", ctx->OverlayPng());
      h << Img("capture with the aligned mesh", ctx->OverlayPng(), f);
      // Without a mesh estimate: each hypothesis of the body model's fit.
      const json& fit = ctx->plan().template_fit;
      if (fit.is_object())
        for (size_t k = 0; k < fit["hypotheses"].size(); ++k) {
          const std::string png = ctx->HypothesisOverlayPng(static_cast<int>(k));
          h << Img(HypothesisCaption(fit, k), png,
                   save(tag + "_hypothesis" + std::to_string(k) + ".png", png));
        }
    }
    if (ds.empty()) h << "<p class=m>no decision</p>";
    for (const auto& d : ds) {
      h << "<div class=\"d " << ToString(d.action) << "\"><b>" << HtmlEscape(DecisionText(d))
        << "</b>";
      const json goal = json::parse(d.goal.empty() ? "null" : d.goal, nullptr, false);
      if (goal.is_object() && goal.contains("base_pose_in_world")) {
        const auto& b = goal["base_pose_in_world"];
        char line[200];
        std::snprintf(line, sizeof line,
                      "goal: base (%.2f, %.2f, %.2f) m, yaw %.2f rad, pitch %.2f rad",
                      b["x"].get<double>(), b["y"].get<double>(), b["z"].get<double>(),
                      b["yaw"].get<double>(), goal["camera_pitch"].get<double>());
        h << "<br>" << line;
        if (goal.contains("score"))
          h << " &middot; S_total " << goal["score"]["S_total"] << " (S_v " << goal["score"]["S_v"]
            << ", S_a " << goal["score"]["S_a"] << ", S_o " << goal["score"]["S_o"] << ")";
      }
      if (ctx) {
        try {
          std::string png;
          if (d.candidate_id) {
            png = ctx->CandidatePreviewPng(*d.candidate_id, a.preview_width);
          } else if (!d.custom_pose.empty()) {
            const json c = json::parse(d.custom_pose);
            CustomViewpointRequest v{
                c["cell"][0].get<int>(), c["cell"][1].get<int>(), c["pitch"].get<double>(),
                c.contains("yaw") ? std::optional<double>(c["yaw"].get<double>()) : std::nullopt};
            const CustomViewpoint cv = ctx->EvaluateCustom(v, PlanWeights(ctx->plan()));
            png = ctx->PreviewPng(cv.candidate, a.preview_width, "custom" + std::to_string(d.id));
          }
          if (!png.empty())
            h << "<br>"
              << Img("what the robot would see", png,
                     save(tag + "_decision" + std::to_string(d.id) + ".png", png));
        } catch (const std::exception& e) {
          h << "<br><span class=m>preview unavailable: " << HtmlEscape(e.what()) << "</span>";
        }
      }
      h << "</div>";
    }
    if (store->GoalDecision(p.id) && i + 1 < plans.size()) {
      h << "<p>After the move: the capture of plan " << plans[i + 1].id << ".</p>";
      try {
        auto next = LoadPlanContext(plans[i + 1], model);
        const std::string png = next->CameraPng();
        h << Img("after-move capture", png, save(tag + "_after_move.png", png));
      } catch (const std::exception& e) {
        h << "<p class=m>after-move capture unavailable: " << HtmlEscape(e.what()) << "</p>";
      }
      if (checks[i]) h << PredictionHtml(*checks[i]);
    }
  }
  h << "</body></html>\n";
  WriteTextAtomic(staged.Path("report.html"), h.str());
  staged.Commit();
  std::cout << "wrote " << a.out << "/report.html (" << plans.size() << " plans, " << n_images
            << " images, also in " << a.out << "/images/)\n";
  return kExitOk;
}

void SetupReview(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "review", "List missions and sessions in a session database (or one session's timeline)");
  auto a = std::make_shared<ReviewArgs>();
  cmd->add_option("--db", a->db, "Session database")->capture_default_str();
  cmd->add_option("--session", a->session, "Show this session's plans and decisions");
  cmd->add_flag("--json", a->json, "Machine-readable output");
  cmd->add_option("--body-model", a->body_model,
                  "SMPL .npz for plans stored without their capture's view, which are re-made "
                  "(default: $OANBV_BODY_MODEL, else the open model)");
  AddBodyModelLimitFlag(cmd, &a->readers);
  cmd->callback([a, action] { *action = [a] { return RunReview(*a); }; });
}

void SetupReport(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "report", "Write a self-contained HTML report of one session (images embedded)");
  auto a = std::make_shared<ReportArgs>();
  cmd->add_option("session", a->session, "Session id (see `oanbv review`)")->required();
  cmd->add_option("--db", a->db, "Session database")->capture_default_str();
  cmd->add_option("--out", a->out, "Output directory (report.html, images/)")->required();
  cmd->add_option("--body-model", a->body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  cmd->add_option("--preview-width", a->preview_width, "Preview width, px")->capture_default_str();
  AddBodyModelLimitFlag(cmd, &a->readers);
  cmd->callback([a, action] { *action = [a] { return RunReport(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(review, SetupReview);
OANBV_REGISTER_COMMAND(report, SetupReport);
}  // namespace oanbv::app
