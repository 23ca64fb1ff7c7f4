#include "app/server/routes.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <functional>
#include <iostream>
#include <optional>

#include <nlohmann/json.hpp>

#include "app/pipeline/operator.h"
#include "app/server/connections.h"
#include "app/server/http_util.h"
#include "app/server/review.h"
#include "app/server/uploads.h"
#include "core/geometry/error.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

using nlohmann::json;

namespace {

using Handler = std::function<void(const httplib::Request&, httplib::Response&)>;

// Maps what a handler throws to the answer: HttpError its status,
// InputError and a bad JSON value 400, anything else 500 (logged). A
// request the access rules refused (auth.h) reaches a handler with its
// answer set, only so that its body is read: the handler does not run.
httplib::Server::Handler Wrap(Handler fn) {
  return [fn = std::move(fn)](const httplib::Request& req, httplib::Response& res) {
    if (res.status != -1) return;
    try {
      fn(req, res);
    } catch (const HttpError& e) {
      SendError(res, e.status(), e.what());
    } catch (const InputError& e) {
      SendError(res, 400, e.what());
    } catch (const json::exception& e) {
      SendError(res, 400, std::string("bad JSON value: ") + e.what());
    } catch (const std::exception& e) {
      std::cerr << "serve: " << req.method << " " << req.path << ": internal error: " << e.what()
                << "\n";
      SendError(res, 500, std::string("internal error: ") + e.what());
    } catch (...) {
      SendError(res, 500, "internal error");
    }
  };
}

int64_t Row(const httplib::Request& req) { return ParseId(req.matches[1], "plan"); }

// The session a request names (body field or query parameter "session"),
// else the active one; 404 if it does not exist.
int64_t SessionParam(const ServerParts& p, const httplib::Request& req, const json* body) {
  int64_t id = p.active_session.id;
  if (body && body->contains("session") && !(*body)["session"].is_null()) {
    if (!(*body)["session"].is_number_integer())
      throw HttpError(400, "field 'session' must be a session id");
    id = (*body)["session"].get<int64_t>();
  } else if (req.has_param("session")) {
    id = ParseId(req.get_param_value("session"), "session");
  }
  if (!p.store.Session(id)) throw HttpError(404, "unknown session " + std::to_string(id));
  return id;
}

int PreviewWidth(const ServerParts& p, const httplib::Request& req) {
  const double w = ParamNumber(req, "width", p.options.preview_width);
  if (w < 32 || w > 1920) throw HttpError(400, "width must be 32..1920 px");
  return static_cast<int>(w);
}

// 201 with the plan and its recommended candidate once the job is done
// (within `wait_seconds`), 202 while it is not, the job's error status if
// it failed.
void RespondJob(const ServerParts& p, httplib::Response& res, int64_t id, double wait_seconds) {
  const Job job = p.jobs.Wait(id, wait_seconds > 0 ? wait_seconds : 0.0);
  if (job.state == "failed") {
    json j = job.ToJson();
    j["status"] = job.error_status;
    j["error"] = job.error;
    SendJson(res, job.error_status ? job.error_status : 500, j);
    return;
  }
  if (job.state != "done") {
    json j = job.ToJson();
    j["url"] = "/api/jobs/" + std::to_string(id);
    SendJson(res, 202, j);
    return;
  }
  const PlanRecord rec = PlanOr404(p.store, job.plan);
  json j = job.ToJson();
  j["plan"] = PlanSummary(rec, {}, CurrentRow(p.store, rec.session_id));
  const json plan = json::parse(rec.plan_json);
  j["recommended"] = nullptr;
  for (const auto& c : plan["candidates"])
    if (c["id"] == plan["recommended_id"]) j["recommended"] = c;
  SendJson(res, 201, j);
}

void SubmitCapture(const ServerParts& p, const httplib::Request& req, httplib::Response& res) {
  SubmissionPolicy policy;
  policy.captures_dir = p.captures_dir;
  policy.allowed_dirs = p.options.allowed_dirs;
  policy.allowed_captures = p.options.plan_at_start;
  policy.read = p.options.capture_read;
  policy.max_json_bytes = p.options.max_json_bytes;
  const CaptureSubmission s = ReadSubmission(req, policy);
  try {
    Job job;
    job.session = SessionParam(p, req, &s.body);
    job.capture_dir = s.capture_dir;
    job.remove_dir_on_failure = s.uploaded;
    job.options = OptionsFromJson(s.body.value("options", json()), p.options.pipeline,
                                  p.options.max_candidates);
    bool wait = ParamBool(req, "wait", true);
    if (s.body.contains("wait")) wait = s.body["wait"].is_boolean() && s.body["wait"].get<bool>();
    const double timeout = std::min(ParamNumber(req, "timeout", p.options.max_wait_seconds),
                                    p.options.max_wait_seconds);
    const int64_t id = p.jobs.Enqueue(job);
    const Events::Waiter waiter = p.events.Admit(wait ? timeout : 0.0);
    RespondJob(p, res, id, waiter.seconds());
  } catch (...) {
    DiscardUpload(s);
    throw;
  }
}

// POST /api/captures reads its own body and counts the bytes as httplib
// decodes them (chunked, gzip, deflate, br), so an upload stops at
// max_upload_bytes and a JSON body at max_json_bytes however it is sent:
// the limit holds while the body streams, not after it was read into
// memory. Fills `out` (a copy of the request) with the body, or answers the
// request and closes its connection.
bool ReadSubmissionBody(const ServerParts& p, const httplib::Request& req,
                        const httplib::ContentReader& reader, httplib::Request* out,
                        httplib::Response& res) {
  const bool upload = req.is_multipart_form_data();
  const size_t limit = upload ? p.options.max_upload_bytes : p.options.max_json_bytes;
  size_t total = 0;
  bool over = false;
  auto count = [&](size_t n) {
    total += n;
    over = total > limit;
    return !over;
  };
  bool ok = false;
  if (upload) {
    httplib::MultipartFormDataMap::iterator part;
    ok = reader(
        [&](const httplib::MultipartFormData& head) {
          if (out->files.size() >= kMaxUploadParts) return false;  // UploadParseError says so
          part = out->files.emplace(head.name, head);
          return true;
        },
        [&](const char* data, size_t n) {
          if (!count(n)) return false;
          part->second.content.append(data, n);
          return true;
        });
  } else {
    ok = reader([&](const char* data, size_t n) {
      if (!count(n)) return false;
      out->body.append(data, n);
      return true;
    });
  }
  if (ok) return true;
  const char* what = upload ? "upload" : "JSON body";
  if (RequestBodyFailure() != BodyReadFailure::kNone)
    SendError(res, RequestBodyFailure() == BodyReadFailure::kTooLarge ? 413 : 408,
              RequestBodyFailureMessage());
  else if (over)
    SendError(res, 413,
              std::string(what) + " exceeds the limit of " + std::to_string(limit) + " bytes");
  else
    SendError(res, 400,
              upload ? UploadParseError(*out)
                     : "the request body could not be read (malformed chunked framing or "
                       "compressed data)");
  CloseAfterAnswer(res);
  return false;
}

void AddPageRoutes(httplib::Server& s, const ServerParts& p) {
  s.Get("/", Wrap([p](const auto&, auto& res) { p.assets.ServePage(res); }));
  s.Get("/index.html", Wrap([p](const auto&, auto& res) { p.assets.ServePage(res); }));
  s.Get(R"(/assets/(.+))",
        Wrap([p](const auto& req, auto& res) { p.assets.ServeEmbedded(req.matches[1], res); }));
  s.Get(R"(/vendor/three/(.+))",
        Wrap([p](const auto& req, auto& res) { p.assets.ServeVendor(req.matches[1], res); }));
}

void AddStateRoutes(httplib::Server& s, const ServerParts& p) {
  // Needs no token (a robot's liveness probe), so without one it says only
  // that the server is up.
  s.Get("/api/health", Wrap([p](const auto& req, auto& res) {
          if (!p.access->Authorized(req)) {
            SendJson(res, 200, {{"ok", true}});
            return;
          }
          SendJson(res, 200,
                   {{"ok", true},
                    {"version", OANBV_VERSION},
                    {"three", p.assets.has_three()},
                    {"session", p.active_session.id},
                    {"mission", p.active_mission.name},
                    {"credential", p.access->credential()}});
        }));
  s.Get("/api/state", Wrap([p](const auto& req, auto& res) {
          const int64_t session = SessionParam(p, req, nullptr);
          json j = {{"session", session},
                    {"active_session", p.active_session.id},
                    {"mission", {{"id", p.active_mission.id}, {"name", p.active_mission.name}}}};
          j["version"] = p.events.Version();
          const int64_t cur = CurrentRow(p.store, session);
          j["current_plan"] = cur ? json(cur) : json(nullptr);
          json busy = json::array();
          for (const Job& job : p.jobs.Active()) busy.push_back(job.ToJson());
          j["jobs"] = busy;
          SendJson(res, 200, j);
        }));
}

void AddPlanningRoutes(httplib::Server& s, const ServerParts& p) {
  const Handler submit = Wrap([p](const auto& req, auto& res) { SubmitCapture(p, req, res); });
  s.Post("/api/captures", [p, submit](const httplib::Request& req, httplib::Response& res,
                                      const httplib::ContentReader& reader) {
    httplib::Request read = req;
    if (ReadSubmissionBody(p, req, reader, &read, res)) submit(read, res);
  });
  s.Get(R"(/api/jobs/(\d+))", Wrap([p](const auto& req, auto& res) {
          const int64_t id = ParseId(req.matches[1], "job");
          const Events::Waiter waiter = p.events.Admit(
              std::clamp(ParamNumber(req, "wait", 0.0), 0.0, p.options.max_wait_seconds));
          SendJson(res, 200, p.jobs.Wait(id, waiter.seconds()).ToJson());
        }));
}

void AddPlanRoutes(httplib::Server& s, const ServerParts& p) {
  s.Get("/api/plans", Wrap([p](const auto& req, auto& res) {
          const int64_t session = SessionParam(p, req, nullptr);
          const auto plans = p.store.Plans(session);
          const int64_t cur = plans.empty() ? 0 : plans.back().id;
          json list = json::array();
          for (const auto& r : plans) list.push_back(PlanSummary(r, p.store.Decisions(r.id), cur));
          SendJson(res, 200, {{"session", session}, {"plans", list}});
        }));
  s.Get("/api/plans/current", Wrap([p](const auto& req, auto& res) {
          const int64_t session = SessionParam(p, req, nullptr);
          const auto cur = p.store.CurrentPlan(session);
          if (!cur) throw HttpError(404, "session " + std::to_string(session) + " has no plan yet");
          SendJson(res, 200, FullPlan(p.store, *cur));
        }));
  s.Get(R"(/api/plans/(\d+))", Wrap([p](const auto& req, auto& res) {
          SendJson(res, 200, FullPlan(p.store, PlanOr404(p.store, Row(req))));
        }));
  s.Get(R"(/api/plans/(\d+)/ranking)", Wrap([p](const auto& req, auto& res) {
          const int64_t row = Row(req);
          const Weights w = WeightsFromQuery(req);
          SendJson(res, 200, p.rankings.Ranking(row, w));
        }));
  s.Get(R"(/api/plans/(\d+)/overlay\.png)", Wrap([p](const auto& req, auto& res) {
          PlanOr404(p.store, Row(req));
          SendPng(res, p.plans.Get(Row(req))->OverlayPng());
        }));
  s.Get(R"(/api/plans/(\d+)/hypotheses/(\d+)/overlay\.png)", Wrap([p](const auto& req, auto& res) {
          const PlanRecord rec = PlanOr404(p.store, Row(req));
          const std::optional<int> k = ParseInt(req.matches[2].str());
          auto ctx = p.plans.Get(rec.id);
          const json& fit = ctx->plan().template_fit;
          if (!fit.is_object())
            throw HttpError(404, "plan " + std::to_string(rec.id) +
                                     " was made on a mesh estimate: it has no hypotheses");
          if (!k || *k < 0 || static_cast<size_t>(*k) >= fit["hypotheses"].size())
            throw HttpError(404, "plan " + std::to_string(rec.id) + " has no hypothesis " +
                                     Clip(req.matches[2].str(), 24));
          SendPng(res, ctx->HypothesisOverlayPng(*k));
        }));
  s.Get(R"(/api/plans/(\d+)/camera\.png)", Wrap([p](const auto& req, auto& res) {
          PlanOr404(p.store, Row(req));
          SendPng(res, p.plans.Get(Row(req))->CameraPng());
        }));
  s.Get(R"(/api/plans/(\d+)/previews/(-?\d+)\.png)", Wrap([p](const auto& req, auto& res) {
          PlanOr404(p.store, Row(req));
          // An id beyond int's range names no candidate.
          const std::optional<int> id = ParseInt(req.matches[2].str());
          auto ctx = p.plans.Get(Row(req));
          if (!id || !ctx->plan().FindCandidate(*id))
            throw HttpError(404, "plan has no candidate " + Clip(req.matches[2].str(), 24));
          SendPng(res, ctx->CandidatePreviewPng(*id, PreviewWidth(p, req)));
        }));
  s.Get(R"(/api/plans/(\d+)/scene)", Wrap([p](const auto& req, auto& res) {
          PlanOr404(p.store, Row(req));
          SendJson(res, 200, p.plans.Get(Row(req))->SceneJson(p.options.scene_max_points));
        }));
  s.Post(R"(/api/plans/(\d+)/viewpoint)", Wrap([p](const auto& req, auto& res) {
           const json body = JsonBody(req, p.options.max_json_bytes);
           const PlanRecord rec = PlanOr404(p.store, Row(req));
           const CustomViewpointRequest v = CustomViewpointFromJson(body, "viewpoint");
           auto ctx = p.plans.Get(rec.id);
           const Weights w = body.contains("weights") && !body["weights"].is_null()
                                 ? WeightsFromJson(body["weights"], "viewpoint")
                                 : PlanWeights(ctx->plan());
           json j = ctx->EvaluateCustom(v, w).ToJson();
           j["preview_url"] = "/api/plans/" + std::to_string(rec.id) +
                              "/viewpoint.png?ix=" + std::to_string(v.ix) +
                              "&iy=" + std::to_string(v.iy) + "&pitch=" + json(v.pitch).dump();
           SendJson(res, 200, j);
         }));
  s.Get(R"(/api/plans/(\d+)/viewpoint\.png)", Wrap([p](const auto& req, auto& res) {
          const PlanRecord rec = PlanOr404(p.store, Row(req));
          for (const char* k : {"ix", "iy", "pitch"})
            if (!req.has_param(k))
              throw HttpError(400, std::string("query parameter '") + k + "' is required");
          CustomViewpointRequest v;
          v.ix = static_cast<int>(ParamInteger(req, "ix", 0, INT_MIN, INT_MAX));
          v.iy = static_cast<int>(ParamInteger(req, "iy", 0, INT_MIN, INT_MAX));
          v.pitch = ParamNumber(req, "pitch", 0);
          auto ctx = p.plans.Get(rec.id);
          const CustomViewpoint cv = ctx->EvaluateCustom(v, PlanWeights(ctx->plan()));
          const std::string key =
              "v" + std::to_string(v.ix) + "_" + std::to_string(v.iy) + "_" + json(v.pitch).dump();
          SendPng(res, ctx->PreviewPng(cv.candidate, PreviewWidth(p, req), key));
        }));
}

// The compact plan (docs/API.md, "Compact plan"): what the page needs for
// its first screen, the ranked list first and each candidate as one row of
// numbers; the details of a candidate come from /candidates/C when it is
// selected. The plan's part is made once per plan (PlanRankings); the
// summary, decisions and goal are read for each answer.
void SendCompactPlan(const ServerParts& p, const PlanRecord& rec, httplib::Response& res) {
  const auto decisions = p.store.Decisions(rec.id);
  const PlanFacts facts = p.rankings.Facts(rec.id);
  json j = PlanSummary(rec, decisions, CurrentRow(p.store, rec.session_id), &facts);
  json ds = json::array();
  for (const auto& d : decisions) ds.push_back(DecisionJson(d));
  j["decision_list"] = ds;
  const auto goal = GoalOf(decisions);
  j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
  const std::shared_ptr<const std::string> fixed = p.rankings.CompactMembers(rec.id);
  std::string body = j.dump(-1, ' ', false, json::error_handler_t::replace);
  body.pop_back();  // the closing brace: the plan's members follow
  body += ',';
  body += *fixed;
  body += '}';
  res.status = 200;
  res.set_content(body, "application/json");
}

void AddCompactPlanRoutes(httplib::Server& s, const ServerParts& p) {
  s.Get("/api/plans/current/compact", Wrap([p](const auto& req, auto& res) {
          const int64_t session = SessionParam(p, req, nullptr);
          const auto cur = p.store.CurrentPlan(session);
          if (!cur) throw HttpError(404, "session " + std::to_string(session) + " has no plan yet");
          SendCompactPlan(p, *cur, res);
        }));
  s.Get(R"(/api/plans/(\d+)/compact)", Wrap([p](const auto& req, auto& res) {
          SendCompactPlan(p, PlanOr404(p.store, Row(req)), res);
        }));
  // The candidates' camera poses, for the 3D view's frusta only: asked for
  // when the 3D view is first shown, not with the list.
  s.Get(R"(/api/plans/(\d+)/frusta)", Wrap([p](const auto& req, auto& res) {
          const PlanRecord rec = PlanOr404(p.store, Row(req));
          const json plan = json::parse(rec.plan_json);
          json rows = json::array();
          for (const json& c : plan["candidates"]) {
            json m = json::array();
            const json& wfc = c["world_from_camera"];
            for (size_t i = 0; i < 12 && i < wfc.size(); ++i)
              m.push_back(Cut(wfc[i].get<double>(), 1e4));
            rows.push_back({c["id"], m});
          }
          SendJson(res, 200, {{"columns", {"id", "world_from_camera"}}, {"rows", rows}});
        }));
  s.Get(
      R"(/api/plans/(\d+)/candidates/(-?\d+))", Wrap([p](const auto& req, auto& res) {
        const PlanRecord rec = PlanOr404(p.store, Row(req));
        const std::optional<int> id = ParseInt(req.matches[2].str());
        const json plan = json::parse(rec.plan_json);
        if (id)
          for (const json& c : plan["candidates"])
            if (c["id"] == *id) {
              // The walk there, for the map (core/planning/walk.h).
              json out = c;
              out["walk"] = nullptr;
              if (c.value("reachable", false) && c.contains("walk_m") && c["walk_m"].is_number()) {
                const Walk w = p.plans.Get(rec.id)->WalkToBase(c["base"]["x"].get<double>(),
                                                               c["base"]["y"].get<double>());
                if (w.found) {
                  json xy = json::array();
                  for (const auto& q : w.xy) xy.push_back({Cut(q.x(), 1e3), Cut(q.y(), 1e3)});
                  out["walk"] = {{"length_m", w.length_m}, {"xy", xy}};
                }
              }
              return SendJson(res, 200, out);
            }
        throw HttpError(404, "plan has no candidate " + Clip(req.matches[2].str(), 24));
      }));
  // The plan's state as the page shows it, in one answer: state, whether
  // it is current and which plan is (the banner names it), its decisions
  // and its goal.
  s.Get(R"(/api/plans/(\d+)/decisions)", Wrap([p](const auto& req, auto& res) {
          const PlanRecord rec = PlanOr404(p.store, Row(req));
          json j = p.decisions.State(rec);
          const int64_t cur = CurrentRow(p.store, rec.session_id);
          j["current_plan"] = cur ? json(cur) : json(nullptr);
          json ds = json::array();
          for (const auto& d : p.store.Decisions(rec.id)) ds.push_back(DecisionJson(d));
          j["decision_list"] = ds;
          SendJson(res, 200, j);
        }));
}

void AddDecisionRoutes(httplib::Server& s, const ServerParts& p) {
  s.Post(R"(/api/plans/(\d+)/decisions)", Wrap([p](const auto& req, auto& res) {
           const int64_t row = Row(req);
           const Requester who{p.access->credential(), req.remote_addr};
           const DecisionAnswer a =
               p.decisions.Decide(row, JsonBody(req, p.options.max_json_bytes), who);
           SendJson(res, a.status, a.body);
         }));
  s.Get(R"(/api/plans/(\d+)/decision)", Wrap([p](const auto& req, auto& res) {
          const int64_t row = Row(req);
          const double wait =
              std::clamp(ParamNumber(req, "wait", 0.0), 0.0, p.options.max_wait_seconds);
          const std::string since_text =
              req.has_param("since") ? req.get_param_value("since") : "0";
          const int64_t since = since_text == "0" ? 0 : ParseId(since_text, "since");
          const Events::Waiter waiter = p.events.Admit(wait);  // beyond max_waits: at once
          SendJson(res, 200, p.decisions.Wait(row, waiter.seconds(), since));
        }));
  s.Get(R"(/api/plans/(\d+)/goal)", Wrap([p](const auto& req, auto& res) {
          const DecisionAnswer a = p.decisions.Goal(Row(req));
          SendJson(res, a.status, a.body);
        }));
}

void AddReviewRoutes(httplib::Server& s, const ServerParts& p) {
  s.Get("/api/missions", Wrap([p](const auto&, auto& res) {
          SendJson(res, 200,
                   {{"missions", MissionsJson(p.store, p.active_session.id)},
                    {"active_session", p.active_session.id}});
        }));
  s.Post("/api/sessions", Wrap([p](const auto& req, auto& res) {
           const json body = JsonBody(req, p.options.max_json_bytes);
           if (!body.is_object()) throw HttpError(400, "the body must be a JSON object");
           const auto field = [&](const char* key) {
             return NameFromJson(body.contains(key) ? body[key] : json(), "session", key, 200);
           };
           const std::string name = field("name");
           const std::string mission =
               body.contains("mission") ? field("mission") : p.active_mission.name;
           const SessionRecord s = OpenOperatorSession(p.store, mission, name);
           SendJson(res, 201, {{"id", s.id}, {"name", s.name}, {"mission", s.mission_id}});
         }));
  s.Get(R"(/api/sessions/(\d+)/timeline)", Wrap([p](const auto& req, auto& res) {
          // A plan stored without its capture's view is measured on its
          // context (re-made once, then cached like any other).
          SendJson(res, 200,
                   Timeline(p.store, ParseId(req.matches[1], "session"),
                            [&plans = p.plans](const PlanRecord& r) { return plans.Get(r.id); }));
        }));
  s.Get("/api/audit", Wrap([p](const auto& req, auto& res) {
          const double limit = std::clamp(ParamNumber(req, "limit", 100), 1.0, 10000.0);
          SendJson(res, 200, {{"events", p.store.Audit(static_cast<int64_t>(limit))}});
        }));
}

}  // namespace

void AddRoutes(httplib::Server& http, const ServerParts& parts) {
  AddPageRoutes(http, parts);
  AddStateRoutes(http, parts);
  AddPlanningRoutes(http, parts);
  AddPlanRoutes(http, parts);
  AddCompactPlanRoutes(http, parts);
  AddDecisionRoutes(http, parts);
  AddReviewRoutes(http, parts);
}

}  // namespace oanbv::app
