#include "app/server.h"

#include "app/app_util.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <ctime>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <iostream>
#include <list>
#include <map>
#include <mutex>
#include <random>
#include <regex>
#include <thread>

#include <nlohmann/json.hpp>

#include "app/operator.h"
#include "app/web_assets.h"
#include "core/error.h"
#include "sessions/session_store.h"

// After Eigen (via the project headers): <resolv.h>, pulled in by httplib,
// defines a macro `_res` that collides with Eigen parameter names.
#include <httplib.h>

namespace oanbv::app {

namespace fs = std::filesystem;
using nlohmann::json;

// ------------------------------------------------------------------ options --

bool IsLoopbackHost(const std::string& host) {
  return host == "localhost" || host == "::1" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

bool ServerOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (host.empty()) return fail("--host must not be empty");
  if (port < 0 || port > 65535) return fail("--port must be 0..65535 (0 = any free port)");
  if (!IsLoopbackHost(host) && token.empty())
    return fail(
        "binding " + host +
        " (not loopback) requires --token (or $OANBV_TOKEN): every request must then carry it");
  if (!token.empty()) {
    if (token.size() < 8 || token.size() > 200) return fail("--token must be 8..200 characters");
    for (char c : token)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '~' ||
            c == '-'))
        return fail("--token may only hold letters, digits and . _ ~ -");
  }
  if (db_path.empty()) return fail("--db must not be empty");
  if (max_upload_bytes < 1024 || max_json_bytes < 1024) return fail("body limits must be >= 1 KiB");
  if (!(max_wait_seconds > 0 && max_wait_seconds <= 3600))
    return fail("max_wait_seconds must be in (0, 3600]");
  if (preview_width < 32 || preview_width > 1920) return fail("preview width must be 32..1920 px");
  if (threads < 2 || threads > 256) return fail("--threads must be 2..256");
  if (cached_plans < 1) return fail("cached_plans must be >= 1");
  std::string e;
  if (!pipeline.IsValid(&e)) return fail(e);
  return true;
}

namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}


// An HTTP error with its status; what() is the message sent as {"error"}.
class HttpError : public std::runtime_error {
 public:
  HttpError(int status, const std::string& message)
      : std::runtime_error(message), status_(status) {}
  int status() const { return status_; }

 private:
  int status_;
};

void SendJson(httplib::Response& res, int status, const json& body) {
  res.status = status;
  res.set_content(body.dump(), "application/json");
}

void SendError(httplib::Response& res, int status, const std::string& message) {
  SendJson(res, status, json{{"error", message}, {"status", status}});
}

// Compares without an early exit, so the time taken does not reveal the prefix.
bool ConstantTimeEquals(const std::string& got, const std::string& expected) {
  if (got.size() != expected.size() || expected.empty()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < got.size(); ++i) diff |= static_cast<unsigned char>(got[i] ^ expected[i]);
  return diff == 0;
}

std::string StatusText(int status) {
  switch (status) {
    case 400:
      return "bad request";
    case 401:
      return "unauthorized";
    case 403:
      return "forbidden";
    case 404:
      return "not found";
    case 405:
      return "method not allowed";
    case 408:
      return "request timeout";
    case 409:
      return "conflict";
    case 413:
      return "request body too large";
    case 414:
      return "request URI too long";
    case 415:
      return "unsupported media type";
    case 416:
      return "range not satisfiable";
    default:
      return "HTTP error " + std::to_string(status);
  }
}

int64_t ParseId(const std::string& s, const char* what) {
  try {
    size_t used = 0;
    const long long v = std::stoll(s, &used);
    if (used != s.size() || v <= 0) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw HttpError(400, std::string(what) + " must be a positive integer (got '" + s + "')");
  }
}

double ParamNumber(const httplib::Request& req, const char* name, double fallback) {
  if (!req.has_param(name)) return fallback;
  const std::string s = req.get_param_value(name);
  try {
    size_t used = 0;
    const double v = std::stod(s, &used);
    if (used != s.size() || !std::isfinite(v)) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw HttpError(
        400, std::string("query parameter '") + name + "' must be a number (got '" + s + "')");
  }
}

bool ParamBool(const httplib::Request& req, const char* name, bool fallback) {
  if (!req.has_param(name)) return fallback;
  const std::string s = req.get_param_value(name);
  if (s == "1" || s == "true" || s == "yes") return true;
  if (s == "0" || s == "false" || s == "no") return false;
  throw HttpError(400, std::string("query parameter '") + name + "' must be true or false");
}

// A relative path inside an asset or capture directory: segments of
// [A-Za-z0-9._-], none empty, "." or ".."; no absolute paths.
bool IsSafeRelativePath(const std::string& path, size_t max_depth) {
  if (path.empty() || path.size() > 512 || path.front() == '/') return false;
  size_t depth = 0, start = 0;
  while (start <= path.size()) {
    const size_t end = std::min(path.find('/', start), path.size());
    const std::string seg = path.substr(start, end - start);
    if (seg.empty() || seg == "." || seg == "..") return false;
    for (char c : seg)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-'))
        return false;
    if (++depth > max_depth) return false;
    start = end + 1;
  }
  return true;
}

std::string MimeOf(const std::string& name) {
  auto ends = [&](const char* s) {
    const std::string e(s);
    return name.size() >= e.size() && name.compare(name.size() - e.size(), e.size(), e) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".js") || ends(".mjs")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".png")) return "image/png";
  if (ends(".svg")) return "image/svg+xml";
  return "application/octet-stream";
}

std::string ReadFileBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Where three.js comes from: the first node_modules with three/build/three.module.js.
std::string FindVendorDir(const std::string& explicit_dir) {
  std::vector<fs::path> candidates;
  if (!explicit_dir.empty()) candidates.push_back(explicit_dir);
  if (const char* env = std::getenv("OANBV_NODE_MODULES")) candidates.push_back(env);
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path() / "../node_modules");
    candidates.push_back(exe.parent_path() / "../../node_modules");
    candidates.push_back(exe.parent_path() / "../share/oanbv/node_modules");
  }
#ifdef OANBV_SOURCE_DIR
  candidates.push_back(fs::path(OANBV_SOURCE_DIR) / "node_modules");
#endif
  for (const auto& c : candidates)
    if (fs::is_regular_file(c / "three/build/three.module.js", ec))
      return fs::weakly_canonical(c, ec).string();
  return "";
}

struct Job {
  int64_t id = 0;
  std::string kind = "plan";     // "plan" | "replan"
  std::string state = "queued";  // queued | running | done | failed
  std::string error;
  int error_status = 0;
  int64_t session = 0;
  int64_t plan = 0;  // store row when done
  std::string capture_dir;
  bool remove_dir_on_failure = false;
  PipelineOptions options;
  double created = 0, finished = 0;
  json ToJson() const {
    json j = {{"job", id},
              {"kind", kind},
              {"state", state},
              {"session", session},
              {"capture_dir", capture_dir},
              {"created", created}};
    j["plan"] = plan > 0 ? json(plan) : json(nullptr);
    j["error"] = error.empty() ? json(nullptr) : json(error);
    if (plan > 0) j["url"] = "/api/plans/" + std::to_string(plan);
    return j;
  }
};

// Pipeline options from a request's "options" object, on top of the server's.
PipelineOptions OptionsFromJson(const json& j, PipelineOptions o) {
  const std::string where = "options";
  if (j.is_null()) return o;
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "weights") {
      const Weights w = WeightsFromJson(value, where);
      o.plan.evaluator.w_v = w.w_v, o.plan.evaluator.w_a = w.w_a, o.plan.evaluator.w_o = w.w_o;
    } else if (key == "seed") {
      if (!value.is_number_unsigned())
        throw InputError(where, key, "must be a non-negative integer");
      o.plan.generator.seed = value.get<uint32_t>();
    } else if (key == "positions" || key == "pitches" || key == "top_k") {
      if (!value.is_number_integer()) throw InputError(where, key, "must be an integer");
      const int v = static_cast<int>(std::clamp<int64_t>(value.get<int64_t>(), -1, 1000000));
      if (key == "positions") o.plan.generator.elevation.num_positions = v;
      if (key == "pitches") o.plan.generator.elevation.num_pitches = v;
      if (key == "top_k") o.plan.top_k = v;
    } else if (key == "max_unmapped") {
      if (!value.is_number()) throw InputError(where, key, "must be a number in [0, 1]");
      o.plan.max_unmapped = value.get<double>();
    } else if (key == "min_in_frame") {
      if (!value.is_number()) throw InputError(where, key, "must be a number in [0, 1]");
      o.plan.evaluator.min_in_frame = value.get<double>();
    } else if (key == "map_occluders") {
      if (!value.is_boolean()) throw InputError(where, key, "must be true or false");
      o.plan.map_occluders = value.get<bool>();
    } else if (key == "generator") {
      if (!value.is_string() || !FromString(value.get<std::string>(), &o.plan.generator.kind))
        throw InputError(where, key, "must be \"elevation\" or \"shell\"");
    } else {
      throw InputError(
          where, key,
          "unknown option (known: weights, seed, positions, pitches, top_k, generator, map_occluders, "
          "min_in_frame, max_unmapped)");
    }
  }
  std::string err;
  if (!o.IsValid(&err)) throw InputError(where, "", err);
  return o;
}

}  // namespace

// ------------------------------------------------------------------- server --

struct OperatorServer::Impl {
  ServerOptions options;
  std::unique_ptr<SessionStore> store;
  SessionRecord active_session;
  MissionRecord active_mission;
  std::string vendor_dir;
  std::string captures_dir;
  BodyModel model;
  httplib::Server http;
  int port = 0;
  std::thread http_thread, worker_thread;
  std::atomic<bool> stopping{false};

  // Jobs (planning runs on the worker thread, one at a time).
  std::mutex jobs_mu;
  std::condition_variable jobs_cv;
  std::deque<int64_t> queue;
  std::map<int64_t, Job> jobs;
  int64_t next_job = 1;

  // Events: every stored decision or plan bumps the version (long-polls wait on it).
  std::mutex events_mu;
  std::condition_variable events_cv;
  uint64_t version = 0;

  // Plan contexts, loaded once per plan (deduplicated with a shared future).
  using ContextFuture = std::shared_future<std::shared_ptr<PlanContext>>;
  std::mutex contexts_mu;
  std::map<int64_t, ContextFuture> contexts;
  std::list<int64_t> lru;  // most recent first

  std::mutex stop_mu;
  std::condition_variable stop_cv;
  bool stopped = false;

  explicit Impl(const ServerOptions& o) : options(o), model(SelectBodyModel(o.body_model)) {
    std::string err;
    if (!options.IsValid(&err)) throw InputError("serve", "", err);
    if (options.session.empty()) options.session = TodayUtc();
    captures_dir =
        options.captures_dir.empty() ? options.db_path + ".captures" : options.captures_dir;
    std::error_code ec;
    fs::create_directories(captures_dir, ec);
    if (ec)
      throw InputError("--captures", "", "cannot create " + captures_dir + ": " + ec.message());
    store = OpenSqliteSessionStore(options.db_path);
    active_session = OpenOperatorSession(*store, options.mission, options.session);
    for (const auto& m : store->Missions())
      if (m.id == active_session.mission_id) active_mission = m;
    vendor_dir = FindVendorDir(options.vendor_dir);
    if (!options.vendor_dir.empty() && vendor_dir.empty())
      throw InputError("--vendor-dir", "",
                       options.vendor_dir + " holds no three/build/three.module.js");
  }

  void Bump() {
    {
      std::lock_guard<std::mutex> lock(events_mu);
      ++version;
    }
    events_cv.notify_all();
  }

  // ---------------------------------------------------------- contexts --
  std::shared_ptr<PlanContext> Context(int64_t row) {
    std::promise<std::shared_ptr<PlanContext>> promise;
    ContextFuture future;
    bool load = false;
    {
      std::lock_guard<std::mutex> lock(contexts_mu);
      auto it = contexts.find(row);
      if (it != contexts.end()) {
        future = it->second;
      } else {
        future = promise.get_future().share();
        contexts[row] = future;
        load = true;
      }
      Touch(row);
    }
    if (load) {
      try {
        const auto rec = store->GetPlan(row);
        if (!rec) throw HttpError(404, "unknown plan " + std::to_string(row));
        promise.set_value(LoadPlanContext(*rec, model, options.pipeline.extraction));
      } catch (...) {
        promise.set_exception(std::current_exception());
        std::lock_guard<std::mutex> lock(contexts_mu);
        contexts.erase(row);
      }
    }
    return future.get();
  }

  void PutContext(int64_t row, std::shared_ptr<PlanContext> ctx) {
    std::promise<std::shared_ptr<PlanContext>> p;
    p.set_value(std::move(ctx));
    std::lock_guard<std::mutex> lock(contexts_mu);
    contexts[row] = p.get_future().share();
    Touch(row);
  }

  void Touch(int64_t row) {  // contexts_mu held
    lru.remove(row);
    lru.push_front(row);
    while (lru.size() > options.cached_plans) {
      contexts.erase(lru.back());
      lru.pop_back();
    }
  }

  // -------------------------------------------------------------- jobs --
  int64_t Enqueue(Job job) {
    int64_t id;
    {
      std::lock_guard<std::mutex> lock(jobs_mu);
      id = next_job++;
      job.id = id;
      job.created = Now();
      jobs[id] = std::move(job);
      queue.push_back(id);
      // Keep the job table bounded: forget the oldest finished jobs.
      while (jobs.size() > 500) {
        auto it = std::find_if(jobs.begin(), jobs.end(), [](const auto& kv) {
          return kv.second.state == "done" || kv.second.state == "failed";
        });
        if (it == jobs.end()) break;
        jobs.erase(it);
      }
    }
    jobs_cv.notify_all();
    return id;
  }

  void WorkerLoop() {
    for (;;) {
      int64_t id;
      Job job;
      {
        std::unique_lock<std::mutex> lock(jobs_mu);
        jobs_cv.wait(lock, [&] { return stopping || !queue.empty(); });
        if (stopping) return;
        id = queue.front();
        queue.pop_front();
        jobs[id].state = "running";
        job = jobs[id];
      }
      jobs_cv.notify_all();
      Bump();
      std::string error;
      int status = 0;
      int64_t plan_row = 0;
      try {
        Capture capture = ReadCapture(job.capture_dir);
        PlanRun run = PlanCapture(capture, CaptureHash(job.capture_dir), model, job.options);
        const PlanRecord rec = store->AddPlan(job.session, PlanRecordFor(run.plan));
        plan_row = rec.id;
        PutContext(rec.id, std::make_shared<PlanContext>(std::move(capture), std::move(run)));
        std::cerr << "serve: plan " << rec.id << " (" << rec.plan_id << ") for " << job.capture_dir
                  << " in session " << job.session << "\n";
      } catch (const InputError& e) {
        error = std::string("cannot plan this capture: ") + e.what();
        status = 422;
      } catch (const std::exception& e) {
        error = std::string("planning failed: ") + e.what();
        status = 500;
      }
      if (!error.empty()) {
        std::cerr << "serve: job " << id << ": " << error << "\n";
        if (job.remove_dir_on_failure) {
          std::error_code ec;
          fs::remove_all(job.capture_dir, ec);
        }
      }
      {
        std::lock_guard<std::mutex> lock(jobs_mu);
        Job& j = jobs[id];
        j.state = error.empty() ? "done" : "failed";
        j.error = error;
        j.error_status = status;
        j.plan = plan_row;
        j.finished = Now();
      }
      jobs_cv.notify_all();
      Bump();
    }
  }

  Job WaitJob(int64_t id, double seconds) {
    std::unique_lock<std::mutex> lock(jobs_mu);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    jobs_cv.wait_until(lock, deadline, [&] {
      const auto it = jobs.find(id);
      return stopping || it == jobs.end() || it->second.state == "done" ||
             it->second.state == "failed";
    });
    const auto it = jobs.find(id);
    if (it == jobs.end()) throw HttpError(404, "unknown job " + std::to_string(id));
    return it->second;
  }

  // ---------------------------------------------------------- requests --
  json JsonBody(const httplib::Request& req) {
    if (req.body.size() > options.max_json_bytes)
      throw HttpError(413, "JSON body of " + std::to_string(req.body.size()) +
                               " bytes exceeds the limit of " +
                               std::to_string(options.max_json_bytes) + " bytes");
    if (req.body.empty()) throw HttpError(400, "the request needs a JSON body");
    try {
      return json::parse(req.body);
    } catch (const json::parse_error& e) {
      throw HttpError(400, std::string("malformed JSON: ") + e.what());
    }
  }

  PlanRecord PlanOr404(int64_t row) {
    auto rec = store->GetPlan(row);
    if (!rec) throw HttpError(404, "unknown plan " + std::to_string(row));
    return *rec;
  }

  int64_t SessionParam(const httplib::Request& req, const json* body) {
    int64_t id = active_session.id;
    if (body && body->contains("session") && !(*body)["session"].is_null()) {
      if (!(*body)["session"].is_number_integer())
        throw HttpError(400, "field 'session' must be a session id");
      id = (*body)["session"].get<int64_t>();
    } else if (req.has_param("session")) {
      id = ParseId(req.get_param_value("session"), "session");
    }
    if (!store->Session(id)) throw HttpError(404, "unknown session " + std::to_string(id));
    return id;
  }

  json PlanSummary(const PlanRecord& p, const std::vector<DecisionRecord>& decisions,
                   int64_t current_row) {
    json j = {{"plan", p.id},
              {"plan_id", p.plan_id},
              {"session", p.session_id},
              {"created", p.created},
              {"capture_hash", p.capture_hash},
              {"capture_dir", p.capture_dir},
              {"superseded", p.superseded},
              {"superseded_reason", p.superseded_reason},
              {"current", p.id == current_row},
              {"state", PlanState(p, decisions)},
              {"decisions", decisions.size()}};
    j["weights"] = json::parse(p.weights, nullptr, false);
    j["robot_pose"] = json::parse(p.robot_pose, nullptr, false);
    const json plan = json::parse(p.plan_json, nullptr, false);
    if (plan.is_object()) {
      j["recommended_id"] = plan.value("recommended_id", -1);
      j["capture_stamp"] = plan.value("capture_stamp", 0.0);
      j["n_candidates"] = plan.contains("candidates") ? plan["candidates"].size() : 0;
    }
    const std::string base = "/api/plans/" + std::to_string(p.id);
    j["urls"] = {{"self", base},
                 {"overlay", base + "/overlay.png"},
                 {"camera", base + "/camera.png"},
                 {"scene", base + "/scene"},
                 {"preview", base + "/previews/{candidate_id}.png"},
                 {"decision", base + "/decision"},
                 {"goal", base + "/goal"}};
    return j;
  }

  int64_t CurrentRow(int64_t session) {
    const auto cur = store->CurrentPlan(session);
    return cur ? cur->id : 0;
  }

  json DecisionState(const PlanRecord& rec) {
    const auto decisions = store->Decisions(rec.id);
    json j = {{"plan", rec.id},
              {"plan_id", rec.plan_id},
              {"state", PlanState(rec, decisions)},
              {"current", !rec.superseded},
              {"superseded_reason", rec.superseded_reason}};
    j["decision"] = decisions.empty() ? json(nullptr) : DecisionJson(decisions.back());
    const auto goal = store->GoalDecision(rec.id);
    j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
    return j;
  }

  // ---------------------------------------------------- capture submit --
  void SubmitCapture(const httplib::Request& req, httplib::Response& res) {
    json body = json::object();
    std::string capture_dir;
    bool uploaded = false;
    if (req.is_multipart_form_data()) {
      if (req.has_file("options")) {
        const std::string text = req.get_file_value("options").content;
        if (text.size() > options.max_json_bytes) throw HttpError(413, "options field too large");
        try {
          body["options"] = json::parse(text);
        } catch (const json::parse_error& e) {
          throw HttpError(400, std::string("malformed JSON in the options field: ") + e.what());
        }
      }
      if (req.has_file("session")) {
        body["session"] = ParseId(req.get_file_value("session").content, "session");
      }
      capture_dir = StoreUpload(req, &uploaded);
    } else {
      body = JsonBody(req);
      if (!body.is_object()) throw HttpError(400, "the body must be a JSON object");
      if (!body.contains("capture_dir") || !body["capture_dir"].is_string())
        throw HttpError(400,
                        "field 'capture_dir' (a capture directory on this machine) is required, "
                        "or upload the capture's files as multipart/form-data");
      capture_dir = body["capture_dir"].get<std::string>();
      std::error_code ec;
      if (capture_dir.empty() || !fs::is_directory(capture_dir, ec))
        throw HttpError(400, "capture_dir " + capture_dir + " is not a directory on this machine");
      capture_dir = fs::weakly_canonical(capture_dir, ec).string();
      ReadCapture(capture_dir);  // validate now: a bad capture is a 400, nothing stored
    }
    try {
      const int64_t session = SessionParam(req, &body);
      Job job;
      job.session = session;
      job.capture_dir = capture_dir;
      job.remove_dir_on_failure = uploaded;
      job.options = OptionsFromJson(body.value("options", json()), options.pipeline);
      bool wait = ParamBool(req, "wait", true);
      if (body.contains("wait")) wait = body["wait"].is_boolean() && body["wait"].get<bool>();
      const double timeout =
          std::min(ParamNumber(req, "timeout", options.max_wait_seconds), options.max_wait_seconds);
      const int64_t id = Enqueue(job);
      RespondJob(res, id, wait ? timeout : 0.0);
    } catch (...) {
      if (uploaded) {
        std::error_code ec;
        fs::remove_all(capture_dir, ec);
      }
      throw;
    }
  }

  void RespondJob(httplib::Response& res, int64_t id, double wait_seconds) {
    const Job job = wait_seconds > 0 ? WaitJob(id, wait_seconds) : WaitJob(id, 0.0);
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
    const PlanRecord rec = PlanOr404(job.plan);
    json j = job.ToJson();
    j["plan"] = PlanSummary(rec, {}, CurrentRow(rec.session_id));
    const json plan = json::parse(rec.plan_json);
    j["recommended"] = nullptr;
    for (const auto& c : plan["candidates"])
      if (c["id"] == plan["recommended_id"]) j["recommended"] = c;
    SendJson(res, 201, j);
  }

  // Writes the multipart files into a new directory under captures_dir,
  // validates it as a capture and files it by content hash.
  std::string StoreUpload(const httplib::Request& req, bool* created) {
    std::vector<const httplib::MultipartFormData*> files;
    for (const auto& [name, part] : req.files) {
      if (name == "options" || name == "session") continue;
      if (part.filename.empty())
        throw HttpError(400, "multipart field '" + name +
                                 "' is not a file (only options and session may be fields)");
      if (!IsSafeRelativePath(name, 4))
        throw HttpError(400, "refusing upload path '" + name +
                                 "': use a relative path of [A-Za-z0-9._-] segments");
      files.push_back(&part);
    }
    if (files.empty())
      throw HttpError(400, "the upload holds no files (name each part by its path in the capture)");
    if (files.size() > 2000) throw HttpError(400, "too many files in one upload (limit 2000)");
    if (!req.has_file(kManifestName))
      throw HttpError(400, std::string("the upload has no ") + kManifestName);
    std::random_device rd;
    const fs::path staging =
        fs::path(captures_dir) / (".upload-" + std::to_string(rd()) + std::to_string(rd()));
    std::error_code ec;
    try {
      for (const auto* part : files) {
        const fs::path p = staging / part->name;
        fs::create_directories(p.parent_path());
        std::ofstream out(p, std::ios::binary);
        out.write(part->content.data(), static_cast<std::streamsize>(part->content.size()));
        if (!out) throw RuntimeError("cannot write " + p.string());
      }
      ReadCapture(staging.string());  // the contract: a bad capture is refused whole
      const std::string hash = CaptureHash(staging.string());
      const fs::path final_dir = fs::path(captures_dir) / ("capture-" + hash);
      if (fs::exists(final_dir)) {
        fs::remove_all(staging, ec);
        *created = false;
      } else {
        fs::rename(staging, final_dir);
        *created = true;
      }
      return fs::weakly_canonical(final_dir).string();
    } catch (...) {
      fs::remove_all(staging, ec);
      throw;
    }
  }

  // ----------------------------------------------------------- decisions --
  void Decide(int64_t row, const httplib::Request& req, httplib::Response& res) {
    const json body = JsonBody(req);
    const DecisionRequest request = DecisionRequestFromJson(body);
    const PlanRecord rec = PlanOr404(row);
    const bool moves =
        request.action == DecisionAction::kApprove || request.action == DecisionAction::kOverride;
    if (moves && rec.superseded)
      throw HttpError(409, "plan " + std::to_string(row) +
                               " is no longer current: " + rec.superseded_reason +
                               "; review the current plan before approving");
    DecisionRecord record;
    if (moves) {
      auto ctx = Context(row);
      record = BuildDecision(*ctx, rec, request);
    } else {
      // Reject / replan need no context (no goal).
      if (request.reason.empty())
        throw InputError("decision", "reason",
                         std::string(ToString(request.action)) + " needs a reason");
      record.plan = row;
      record.operator_name = request.operator_name;
      record.action = request.action;
      record.reason = request.reason;
    }
    const DecisionOutcome out = store->Decide(record);
    if (!out.stored) {
      const int status = out.refusal.find("no longer current") != std::string::npos ? 409
                         : out.refusal.rfind("unknown plan", 0) == 0                ? 404
                                                                                    : 400;
      throw HttpError(status, out.refusal);
    }
    std::cerr << "serve: plan " << row << ": " << ToString(out.record.action) << " by "
              << out.record.operator_name
              << (out.record.candidate_id
                      ? " (candidate " + std::to_string(*out.record.candidate_id) + ")"
                      : "")
              << (out.record.custom_pose.empty() ? "" : " (custom viewpoint)") << "\n";
    json j = {{"decision", DecisionJson(out.record)}};
    const PlanRecord now = PlanOr404(row);
    j["state"] = PlanState(now, store->Decisions(row));
    j["goal"] = moves ? GoalJson(now, out.record) : json(nullptr);
    if (request.action == DecisionAction::kReplan) {
      Job job;
      job.kind = "replan";
      job.session = rec.session_id;
      job.capture_dir = rec.capture_dir;
      PipelineOptions o = options.pipeline;
      try {
        const Plan old = Plan::FromJson(json::parse(rec.plan_json));
        o.plan = old.options;
        o.plan.generator.seed = old.options.generator.seed + 1;  // new candidate sample
      } catch (const std::exception&) {
      }
      if (request.weights) {
        o.plan.evaluator.w_v = request.weights->w_v;
        o.plan.evaluator.w_a = request.weights->w_a;
        o.plan.evaluator.w_o = request.weights->w_o;
      }
      job.options = o;
      const int64_t id = Enqueue(job);
      j["job"] = id;
      j["job_url"] = "/api/jobs/" + std::to_string(id);
    }
    Bump();
    SendJson(res, 201, j);
  }

  void WaitDecision(int64_t row, const httplib::Request& req, httplib::Response& res) {
    const double wait = std::clamp(ParamNumber(req, "wait", 0.0), 0.0, options.max_wait_seconds);
    const int64_t since =
        req.has_param("since") ? static_cast<int64_t>(ParamNumber(req, "since", 0)) : 0;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(wait);
    for (;;) {
      uint64_t seen;
      {
        std::lock_guard<std::mutex> lock(events_mu);
        seen = version;
      }
      const PlanRecord rec = PlanOr404(row);
      const auto decisions = store->Decisions(row);
      const bool news = !decisions.empty() && decisions.back().id > since;
      if (news || rec.superseded || std::chrono::steady_clock::now() >= deadline || stopping) {
        json j = DecisionState(rec);
        j["timed_out"] = !news && !rec.superseded;
        SendJson(res, 200, j);
        return;
      }
      std::unique_lock<std::mutex> lock(events_mu);
      events_cv.wait_until(lock, deadline, [&] { return version != seen || stopping; });
    }
  }

  // -------------------------------------------------------------- review --
  json Timeline(int64_t session_id) {
    const auto session = store->Session(session_id);
    if (!session) throw HttpError(404, "unknown session " + std::to_string(session_id));
    const auto plans = store->Plans(session_id);
    const int64_t current = plans.empty() ? 0 : plans.back().id;
    json entries = json::array();
    for (size_t i = 0; i < plans.size(); ++i) {
      const auto& p = plans[i];
      const auto decisions = store->Decisions(p.id);
      json e = PlanSummary(p, decisions, current);
      json ds = json::array();
      for (const auto& d : decisions) {
        json dj = DecisionJson(d);
        const std::string base = "/api/plans/" + std::to_string(p.id);
        if (d.candidate_id) {
          dj["preview_url"] = base + "/previews/" + std::to_string(*d.candidate_id) + ".png";
        } else if (dj["custom"].is_object() && dj["custom"].contains("cell")) {
          const auto& c = dj["custom"];
          dj["preview_url"] = base +
                              "/viewpoint.png?ix=" + std::to_string(c["cell"][0].get<int>()) +
                              "&iy=" + std::to_string(c["cell"][1].get<int>()) +
                              "&pitch=" + json(c["pitch"].get<double>()).dump();
        }
        ds.push_back(dj);
      }
      e["decision_list"] = ds;
      // The capture the robot took after moving to this plan's goal: the next plan's.
      if (store->GoalDecision(p.id) && i + 1 < plans.size()) {
        const auto& n = plans[i + 1];
        e["after_move"] = {{"plan", n.id},
                           {"capture_hash", n.capture_hash},
                           {"capture_dir", n.capture_dir},
                           {"overlay", "/api/plans/" + std::to_string(n.id) + "/overlay.png"},
                           {"camera", "/api/plans/" + std::to_string(n.id) + "/camera.png"}};
      } else {
        e["after_move"] = nullptr;
      }
      entries.push_back(e);
    }
    json j = {{"session",
               {{"id", session->id},
                {"name", session->name},
                {"mission", session->mission_id},
                {"created", session->created}}},
              {"entries", entries}};
    for (const auto& m : store->Missions())
      if (m.id == session->mission_id) j["mission"] = {{"id", m.id}, {"name", m.name}};
    return j;
  }

  json MissionsJson() {
    json out = json::array();
    for (const auto& m : store->Missions()) {
      json ss = json::array();
      for (const auto& s : store->Sessions(m.id)) {
        const auto plans = store->Plans(s.id);
        size_t n_dec = 0;
        for (const auto& p : plans) n_dec += store->Decisions(p.id).size();
        ss.push_back({{"id", s.id},
                      {"name", s.name},
                      {"created", s.created},
                      {"plans", plans.size()},
                      {"decisions", n_dec},
                      {"active", s.id == active_session.id}});
      }
      out.push_back({{"id", m.id}, {"name", m.name}, {"created", m.created}, {"sessions", ss}});
    }
    return out;
  }

  // ------------------------------------------------------------- assets --
  std::string IndexHtml(const httplib::Request& req) {
    const WebAsset* a = FindWebAsset("index.html");
    if (!a) throw HttpError(500, "index.html is not embedded in this build");
    std::string html(reinterpret_cast<const char*>(a->data), a->size);
    std::string q;
    if (!options.token.empty()) q = "?token=" + options.token;  // only reached with a valid token
    (void)req;
    const std::string mark = "__OANBV_Q__";
    for (size_t p = html.find(mark); p != std::string::npos; p = html.find(mark, p + q.size()))
      html.replace(p, mark.size(), q);
    const std::string three_mark = "__OANBV_THREE__";
    const std::string three = vendor_dir.empty() ? "false" : "true";
    for (size_t p = html.find(three_mark); p != std::string::npos;
         p = html.find(three_mark, p + three.size()))
      html.replace(p, three_mark.size(), three);
    return html;
  }

  void ServeVendor(const std::string& rel, httplib::Response& res) {
    if (!IsSafeRelativePath(rel, 8))
      throw HttpError(400, "refusing asset path '" + rel + "' (path traversal)");
    if (vendor_dir.empty())
      throw HttpError(
          404,
          "three.js is not installed: run `npm install` in the source tree (or pass --vendor-dir)");
    const std::string ext = fs::path(rel).extension().string();
    if (ext != ".js" && ext != ".mjs")
      throw HttpError(404, "only JavaScript modules are served from /vendor");
    const fs::path root = fs::path(vendor_dir) / "three";
    std::error_code ec;
    const fs::path p = fs::weakly_canonical(root / rel, ec);
    const std::string root_s = fs::weakly_canonical(root, ec).string() + "/";
    if (ec || p.string().rfind(root_s, 0) != 0)
      throw HttpError(400, "refusing asset path '" + rel + "' (outside three/)");
    if (!fs::is_regular_file(p, ec)) throw HttpError(404, "no such asset: three/" + rel);
    res.set_header("Cache-Control", "max-age=3600");
    res.set_content(ReadFileBytes(p), MimeOf(p.string()).c_str());
  }

  // ------------------------------------------------------------- routes --
  using Handler = std::function<void(const httplib::Request&, httplib::Response&)>;

  httplib::Server::Handler Wrap(Handler fn) {
    return [this, fn](const httplib::Request& req, httplib::Response& res) {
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

  static int64_t Row(const httplib::Request& req) { return ParseId(req.matches[1], "plan"); }

  void SendPng(httplib::Response& res, const std::string& png) {
    res.set_header("Cache-Control", "private, max-age=3600");
    res.set_content(png, "image/png");
  }

  int PreviewWidth(const httplib::Request& req) {
    const double w = ParamNumber(req, "width", options.preview_width);
    if (w < 32 || w > 1920) throw HttpError(400, "width must be 32..1920 px");
    return static_cast<int>(w);
  }

  void Routes() {
    auto& s = http;
    s.Get("/", Wrap([this](const auto& req, auto& res) {
            res.set_header("Cache-Control", "no-cache");
            res.set_content(IndexHtml(req), "text/html; charset=utf-8");
          }));
    s.Get("/index.html", Wrap([this](const auto& req, auto& res) {
            res.set_content(IndexHtml(req), "text/html; charset=utf-8");
          }));
    s.Get(R"(/assets/(.+))", Wrap([](const auto& req, auto& res) {
            const std::string name = req.matches[1];
            if (!IsSafeRelativePath(name, 1))
              throw HttpError(400, "refusing asset path '" + name + "' (path traversal)");
            const WebAsset* a = FindWebAsset(name);
            if (!a || name == "index.html") throw HttpError(404, "no such asset: " + name);
            res.set_header("Cache-Control", "no-cache");
            res.set_content(std::string(reinterpret_cast<const char*>(a->data), a->size),
                            MimeOf(name).c_str());
          }));
    s.Get(R"(/vendor/three/(.+))",
          Wrap([this](const auto& req, auto& res) { ServeVendor(req.matches[1], res); }));

    s.Get("/api/health", Wrap([this](const auto&, auto& res) {
            SendJson(res, 200,
                     {{"ok", true},
                      {"version", OANBV_VERSION},
                      {"three", !vendor_dir.empty()},
                      {"session", active_session.id},
                      {"mission", active_mission.name}});
          }));
    s.Get("/api/state", Wrap([this](const auto& req, auto& res) {
            const int64_t session = SessionParam(req, nullptr);
            json j = {{"session", session},
                      {"active_session", active_session.id},
                      {"mission", {{"id", active_mission.id}, {"name", active_mission.name}}}};
            {
              std::lock_guard<std::mutex> lock(events_mu);
              j["version"] = version;
            }
            const int64_t cur = CurrentRow(session);
            j["current_plan"] = cur ? json(cur) : json(nullptr);
            json busy = json::array();
            {
              std::lock_guard<std::mutex> lock(jobs_mu);
              for (const auto& [id, job] : jobs)
                if (job.state == "queued" || job.state == "running") busy.push_back(job.ToJson());
            }
            j["jobs"] = busy;
            SendJson(res, 200, j);
          }));

    s.Post("/api/captures", Wrap([this](const auto& req, auto& res) { SubmitCapture(req, res); }));
    s.Get(R"(/api/jobs/(\d+))", Wrap([this](const auto& req, auto& res) {
            const int64_t id = ParseId(req.matches[1], "job");
            const double wait =
                std::clamp(ParamNumber(req, "wait", 0.0), 0.0, options.max_wait_seconds);
            const Job job = WaitJob(id, wait);
            SendJson(res, 200, job.ToJson());
          }));

    s.Get("/api/plans", Wrap([this](const auto& req, auto& res) {
            const int64_t session = SessionParam(req, nullptr);
            const auto plans = store->Plans(session);
            const int64_t cur = plans.empty() ? 0 : plans.back().id;
            json list = json::array();
            for (const auto& p : plans) list.push_back(PlanSummary(p, store->Decisions(p.id), cur));
            SendJson(res, 200, {{"session", session}, {"plans", list}});
          }));
    auto full_plan = [this](const PlanRecord& rec, httplib::Response& res) {
      const auto decisions = store->Decisions(rec.id);
      json j = PlanSummary(rec, decisions, CurrentRow(rec.session_id));
      j["plan_json"] = json::parse(rec.plan_json);
      json ds = json::array();
      for (const auto& d : decisions) ds.push_back(DecisionJson(d));
      j["decision_list"] = ds;
      const auto goal = store->GoalDecision(rec.id);
      j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
      SendJson(res, 200, j);
    };
    s.Get("/api/plans/current", Wrap([this, full_plan](const auto& req, auto& res) {
            const int64_t session = SessionParam(req, nullptr);
            const auto cur = store->CurrentPlan(session);
            if (!cur)
              throw HttpError(404, "session " + std::to_string(session) + " has no plan yet");
            full_plan(*cur, res);
          }));
    s.Get(R"(/api/plans/(\d+))", Wrap([this, full_plan](const auto& req, auto& res) {
            full_plan(PlanOr404(Row(req)), res);
          }));
    s.Get(R"(/api/plans/(\d+)/overlay\.png)", Wrap([this](const auto& req, auto& res) {
            PlanOr404(Row(req));
            SendPng(res, Context(Row(req))->OverlayPng());
          }));
    s.Get(R"(/api/plans/(\d+)/camera\.png)", Wrap([this](const auto& req, auto& res) {
            PlanOr404(Row(req));
            SendPng(res, Context(Row(req))->CameraPng());
          }));
    s.Get(R"(/api/plans/(\d+)/previews/(-?\d+)\.png)", Wrap([this](const auto& req, auto& res) {
            PlanOr404(Row(req));
            const int id = std::stoi(req.matches[2].str());
            auto ctx = Context(Row(req));
            if (!ctx->plan().FindCandidate(id))
              throw HttpError(404, "plan has no candidate " + std::to_string(id));
            SendPng(res, ctx->CandidatePreviewPng(id, PreviewWidth(req)));
          }));
    s.Get(R"(/api/plans/(\d+)/scene)", Wrap([this](const auto& req, auto& res) {
            PlanOr404(Row(req));
            SendJson(res, 200, Context(Row(req))->SceneJson(options.scene_max_points));
          }));
    s.Post(R"(/api/plans/(\d+)/viewpoint)", Wrap([this](const auto& req, auto& res) {
             const json body = JsonBody(req);
             const PlanRecord rec = PlanOr404(Row(req));
             const CustomViewpointRequest v = CustomViewpointFromJson(body, "viewpoint");
             auto ctx = Context(rec.id);
             const Weights w = body.contains("weights") && !body["weights"].is_null()
                                   ? WeightsFromJson(body["weights"], "viewpoint")
                                   : PlanWeights(ctx->plan());
             json j = ctx->EvaluateCustom(v, w).ToJson();
             j["preview_url"] = "/api/plans/" + std::to_string(rec.id) +
                                "/viewpoint.png?ix=" + std::to_string(v.ix) +
                                "&iy=" + std::to_string(v.iy) + "&pitch=" + json(v.pitch).dump();
             SendJson(res, 200, j);
           }));
    s.Get(R"(/api/plans/(\d+)/viewpoint\.png)", Wrap([this](const auto& req, auto& res) {
            const PlanRecord rec = PlanOr404(Row(req));
            for (const char* k : {"ix", "iy", "pitch"})
              if (!req.has_param(k))
                throw HttpError(400, std::string("query parameter '") + k + "' is required");
            CustomViewpointRequest v;
            v.ix = static_cast<int>(ParamNumber(req, "ix", 0));
            v.iy = static_cast<int>(ParamNumber(req, "iy", 0));
            v.pitch = ParamNumber(req, "pitch", 0);
            auto ctx = Context(rec.id);
            const CustomViewpoint cv = ctx->EvaluateCustom(v, PlanWeights(ctx->plan()));
            const std::string key = "v" + std::to_string(v.ix) + "_" + std::to_string(v.iy) + "_" +
                                    json(v.pitch).dump();
            SendPng(res, ctx->PreviewPng(cv.candidate, PreviewWidth(req), key));
          }));
    s.Post(R"(/api/plans/(\d+)/decisions)",
           Wrap([this](const auto& req, auto& res) { Decide(Row(req), req, res); }));
    s.Get(R"(/api/plans/(\d+)/decision)",
          Wrap([this](const auto& req, auto& res) { WaitDecision(Row(req), req, res); }));
    s.Get(R"(/api/plans/(\d+)/goal)", Wrap([this](const auto& req, auto& res) {
            const PlanRecord rec = PlanOr404(Row(req));
            const auto goal = store->GoalDecision(rec.id);
            if (!goal)
              throw HttpError(404, "plan " + std::to_string(rec.id) +
                                       " has no approved goal yet (state: " +
                                       PlanState(rec, store->Decisions(rec.id)) + ")");
            SendJson(res, 200, GoalJson(rec, *goal));
          }));

    s.Get(
        "/api/missions", Wrap([this](const auto&, auto& res) {
          SendJson(res, 200, {{"missions", MissionsJson()}, {"active_session", active_session.id}});
        }));
    s.Post("/api/sessions", Wrap([this](const auto& req, auto& res) {
             const json body = JsonBody(req);
             if (!body.is_object() || !body.contains("name") || !body["name"].is_string() ||
                 body["name"].get<std::string>().empty() ||
                 body["name"].get<std::string>().size() > 200)
               throw HttpError(400, "field 'name' (1..200 characters) is required");
             std::string mission = active_mission.name;
             if (body.contains("mission")) {
               if (!body["mission"].is_string() || body["mission"].get<std::string>().empty())
                 throw HttpError(400, "field 'mission' must be a mission name");
               mission = body["mission"].get<std::string>();
             }
             const SessionRecord s =
                 OpenOperatorSession(*store, mission, body["name"].get<std::string>());
             SendJson(res, 201, {{"id", s.id}, {"name", s.name}, {"mission", s.mission_id}});
           }));
    s.Get(R"(/api/sessions/(\d+)/timeline)", Wrap([this](const auto& req, auto& res) {
            SendJson(res, 200, Timeline(ParseId(req.matches[1], "session")));
          }));
    s.Get("/api/audit", Wrap([this](const auto& req, auto& res) {
            const double limit = std::clamp(ParamNumber(req, "limit", 100), 1.0, 10000.0);
            SendJson(res, 200, {{"events", store->Audit(static_cast<int64_t>(limit))}});
          }));
  }

  void Configure() {
    const int threads = options.threads;
    http.new_task_queue = [threads] {
      return new httplib::ThreadPool(static_cast<size_t>(threads));
    };
    http.set_payload_max_length(options.max_upload_bytes);
    http.set_read_timeout(30, 0);
    http.set_write_timeout(30, 0);
    http.set_keep_alive_timeout(10);
    http.set_default_headers(
        {{"X-Content-Type-Options", "nosniff"}, {"Referrer-Policy", "no-referrer"}});
    http.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      if (options.token.empty()) return httplib::Server::HandlerResponse::Unhandled;
      std::string got;
      const std::string auth = req.get_header_value("Authorization");
      if (auth.rfind("Bearer ", 0) == 0)
        got = auth.substr(7);
      else if (req.has_param("token"))
        got = req.get_param_value("token");
      if (ConstantTimeEquals(got, options.token))
        return httplib::Server::HandlerResponse::Unhandled;
      res.set_header("WWW-Authenticate", "Bearer");
      SendError(
          res, 401,
          got.empty()
              ? "this server requires a token: send 'Authorization: Bearer TOKEN' or ?token=TOKEN"
              : "wrong token");
      return httplib::Server::HandlerResponse::Handled;
    });
    http.set_error_handler([](const httplib::Request& req, httplib::Response& res) {
      if (!res.body.empty()) return;
      std::string msg = StatusText(res.status);
      if (res.status == 404) msg = "no such endpoint: " + req.method + " " + req.path;
      SendError(res, res.status, msg);
    });
    http.set_exception_handler(
        [](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
          std::string msg = "internal error";
          try {
            if (ep) std::rethrow_exception(ep);
          } catch (const std::exception& e) {
            msg += std::string(": ") + e.what();
          } catch (...) {
          }
          SendError(res, 500, msg);
        });
    if (options.verbose)
      http.set_logger([](const httplib::Request& req, const httplib::Response& res) {
        std::cerr << "serve: " << req.method << " " << req.path << " -> " << res.status << "\n";
      });
    Routes();
  }
};

OperatorServer::OperatorServer(const ServerOptions& options)
    : impl_(std::make_unique<Impl>(options)) {
  impl_->Configure();
}

OperatorServer::~OperatorServer() { Stop(); }

int OperatorServer::Start() {
  Impl& m = *impl_;
  const std::string host = m.options.host == "[::1]" ? "::1" : m.options.host;
  if (m.options.port == 0) {
    m.port = m.http.bind_to_any_port(host);
    if (m.port <= 0) throw RuntimeError("cannot bind " + host + " on any port");
  } else {
    if (!m.http.bind_to_port(host, m.options.port))
      throw RuntimeError("cannot bind " + host + ":" + std::to_string(m.options.port) +
                         " (in use? another `oanbv serve` running?)");
    m.port = m.options.port;
  }
  m.worker_thread = std::thread([&m] { m.WorkerLoop(); });
  m.http_thread = std::thread([&m] { m.http.listen_after_bind(); });
  if (!m.options.port_file.empty()) {
    const std::string tmp = m.options.port_file + ".tmp";
    {
      std::ofstream out(tmp);
      out << m.port << "\n";
    }
    std::filesystem::rename(tmp, m.options.port_file);
  }
  for (const auto& dir : m.options.plan_at_start) EnqueueCaptureDir(dir);
  return m.port;
}

int64_t OperatorServer::EnqueueCaptureDir(const std::string& capture_dir) {
  ReadCapture(capture_dir);  // refuse a bad capture now, with its message
  Job job;
  job.session = impl_->active_session.id;
  std::error_code ec;
  job.capture_dir = std::filesystem::weakly_canonical(capture_dir, ec).string();
  job.options = impl_->options.pipeline;
  return impl_->Enqueue(job);
}

void OperatorServer::Wait() {
  std::unique_lock<std::mutex> lock(impl_->stop_mu);
  impl_->stop_cv.wait(lock, [&] { return impl_->stopped; });
}

void OperatorServer::Stop() {
  Impl& m = *impl_;
  if (m.stopping.exchange(true)) return;
  m.jobs_cv.notify_all();
  m.events_cv.notify_all();
  m.http.stop();
  if (m.http_thread.joinable()) m.http_thread.join();
  if (m.worker_thread.joinable()) m.worker_thread.join();
  {
    std::lock_guard<std::mutex> lock(m.stop_mu);
    m.stopped = true;
  }
  m.stop_cv.notify_all();
}

std::string OperatorServer::Url() const {
  const std::string& h = impl_->options.host;
  const std::string host = h.find(':') != std::string::npos && h.front() != '[' ? "[" + h + "]" : h;
  std::string url = "http://" + host + ":" + std::to_string(impl_->port) + "/";
  if (!impl_->options.token.empty()) url += "?token=" + impl_->options.token;
  return url;
}

int RunServerUntilSignal(const ServerOptions& options) {
  // Block the stop signals in every thread; this thread waits for them.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  signal(SIGPIPE, SIG_IGN);
  OperatorServer server(options);
  server.Start();
  std::cout << "oanbv serve: operator page at " << server.Url() << "\n"
            << "  session store " << options.db_path << "; Ctrl-C stops\n"
            << std::flush;
  int sig = 0;
  sigwait(&set, &sig);
  std::cout << "oanbv serve: stopping (signal " << sig << ")\n" << std::flush;
  server.Stop();
  return kExitOk;
}

}  // namespace oanbv::app
