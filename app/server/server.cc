#include "app/server/server.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstring>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>

#include "app/pipeline/app_util.h"
#include "app/pipeline/operator.h"
#include "app/server/assets.h"
#include "app/server/auth.h"
#include "app/server/connections.h"
#include "app/server/decisions.h"
#include "app/server/events.h"
#include "app/server/http_util.h"
#include "app/server/jobs.h"
#include "app/server/plan_cache.h"
#include "app/server/ranking.h"
#include "app/server/routes.h"
#include "app/server/uploads.h"
#include "core/geometry/error.h"
#include "sessions/session_store.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Removes "br" from Accept-Encoding when the client also accepts gzip
// (see the pre-routing handler).
void PreferGzip(httplib::Request& req) {
  auto it = req.headers.find("Accept-Encoding");
  if (it == req.headers.end()) return;
  std::string& v = it->second;
  if (v.find("gzip") == std::string::npos || v.find("br") == std::string::npos) return;
  std::string kept;
  size_t start = 0;
  while (start <= v.size()) {
    size_t comma = v.find(',', start);
    if (comma == std::string::npos) comma = v.size();
    std::string token = v.substr(start, comma - start);
    const size_t b = token.find_first_not_of(' ');
    const std::string name =
        b == std::string::npos ? "" : token.substr(b, token.find_first_of(" ;", b) - b);
    if (!name.empty() && name != "br") kept += (kept.empty() ? "" : ", ") + token.substr(b);
    start = comma + 1;
  }
  v = kept;
}

// The security headers ride on the connections' own answers (408, 431) too.
ConnectionOptions ConnectionOptionsOf(const ServerOptions& o) {
  ConnectionOptions c;
  c.threads = o.threads;
  c.max_connections = o.max_connections;
  c.request_timeout = o.request_timeout_seconds;
  c.min_body_rate = o.min_body_rate;
  c.extra_headers = "X-Content-Type-Options: nosniff\r\nReferrer-Policy: no-referrer\r\n";
  return c;
}

}  // namespace

bool ServerOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (host.empty()) return fail("--host must not be empty");
  if (port < 0 || port > 65535) return fail("--port must be 0..65535 (0 = any free port)");
  const std::string binding = BindingError(host, token, no_token);
  if (!binding.empty()) return fail(binding);
  if (db_path.empty()) return fail("--db must not be empty");
  if (max_upload_bytes < 1024 || max_json_bytes < 1024) return fail("body limits must be >= 1 KiB");
  if (!(max_wait_seconds > 0 && max_wait_seconds <= 3600))
    return fail("max_wait_seconds must be in (0, 3600]");
  if (preview_width < 32 || preview_width > 1920) return fail("preview width must be 32..1920 px");
  std::string net_error;
  if (!ConnectionOptionsOf(*this).IsValid(&net_error)) return fail(net_error);
  if (max_waits < 1 || max_waits > threads / 2)
    return fail("--max-waits must be 1.." + std::to_string(threads / 2) +
                " (half of --threads: a waiting request holds a worker thread)");
  if (!(job_budget_seconds >= 0.1 && job_budget_seconds <= 86400))
    return fail("--job-budget must be in [0.1, 86400] s");
  if (max_candidates < 1 || max_candidates > 1000000)
    return fail("--max-candidates must be 1..1000000");
  if (CandidateCount(pipeline.plan.generator) > max_candidates)
    return fail("the default --positions x --pitches (" +
                std::to_string(CandidateCount(pipeline.plan.generator)) +
                " candidates) exceeds --max-candidates (" + std::to_string(max_candidates) + ")");
  if (cached_plans < 1) return fail("cached_plans must be >= 1");
  for (const auto& dir : allowed_dirs) {
    std::error_code ec;
    if (dir.empty()) return fail("--allow-dir must not be empty");
    if (!fs::is_directory(dir, ec)) return fail("--allow-dir " + dir + " is not a directory");
    if (fs::canonical(dir, ec) == "/")
      return fail("--allow-dir " + dir + " would let a request read any directory on the machine");
  }
  std::string read_error;
  if (!capture_read.IsValid(&read_error)) return fail(read_error);
  if (capture_read.allow_outside_links)
    return fail("the server never follows links out of a capture (allow_outside_links)");
  std::string e;
  if (!pipeline.IsValid(&e)) return fail(e);
  return true;
}

namespace {

// The limit a request's body is held to (docs/API.md, "Limits"), known from
// its headers before any of it is read. Only POST /api/captures reads its
// body through a route that counts decompressed bytes, so only it may be
// compressed: httplib inflates a body into memory while it reads.
struct BodyRule {
  size_t limit;
  const char* what;
  bool compressed_ok;
};

BodyRule BodyRuleFor(const ServerOptions& o, const httplib::Request& req) {
  const bool submit = req.method == "POST" && req.path == "/api/captures";
  if (submit && req.is_multipart_form_data()) return {o.max_upload_bytes, "upload", true};
  return {o.max_json_bytes, "JSON body", submit};
}

std::string Lowercase(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// The refusal of a body by its headers ("" when it may be read), with
// `status`; else limits the read (LimitRequestBody).
std::string CheckBody(const ServerOptions& o, const httplib::Request& req, int* status) {
  const BodyRule rule = BodyRuleFor(o, req);
  const std::string encoding = Lowercase(req.get_header_value("Content-Encoding"));
  if (!encoding.empty() && encoding != "identity") {
    *status = 415;
    if (!rule.compressed_ok)
      return "Content-Encoding " + Clip(encoding) +
             " is accepted only by POST /api/captures; send this body uncompressed";
    if (encoding != "gzip" && encoding != "deflate" && encoding != "br")
      return "Content-Encoding " + Clip(encoding) + " is not supported (gzip, deflate or br)";
  }
  const std::string transfer = Lowercase(req.get_header_value("Transfer-Encoding"));
  const bool chunked = transfer == "chunked";
  if (!transfer.empty() && !chunked) {
    *status = 400;
    return "Transfer-Encoding " + Clip(transfer) + " is not supported (only chunked)";
  }
  if (!chunked) {
    if (!req.has_header("Content-Length")) {
      *status = 411;
      return "a request body needs Content-Length (or Transfer-Encoding: chunked)";
    }
    const uint64_t length = req.get_header_value<uint64_t>("Content-Length");
    if (length > rule.limit) {
      *status = 413;
      return std::string(rule.what) + " of " + std::to_string(length) +
             " bytes exceeds the limit of " + std::to_string(rule.limit) + " bytes";
    }
  }
  // Chunk framing and compression headers add a little to what is sent.
  LimitRequestBody(rule.limit + rule.limit / 8 + 4096, rule.limit, rule.what);
  return "";
}

// Written whole (temp file + rename) and readable by the owner only: the
// token lets its reader move the robot.
void WritePrivateFile(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  if (fd < 0) throw RuntimeError("cannot write " + tmp + ": " + std::strerror(errno));
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::close(fd);
  if (!ok) throw RuntimeError("cannot write " + tmp);
  fs::rename(tmp, path);
}

ServerOptions Validated(ServerOptions o) {
  std::string err;
  if (!o.IsValid(&err)) throw InputError("serve", "", err);
  if (o.session.empty()) o.session = TodayUtc();
  if (o.token.empty() && !o.no_token) o.token = NewToken();
  return o;
}

}  // namespace

// The parts in construction order (each may refer to those above it); the
// HTTP server and its connections last, so they are torn down first.
struct OperatorServer::Impl {
  ServerOptions options;
  BodyModel model;
  std::string captures_dir;
  std::unique_ptr<SessionStore> store;
  SessionRecord active_session;
  MissionRecord active_mission;
  std::unique_ptr<PageAssets> assets;
  Events events;
  std::unique_ptr<PlanCache> plans;
  std::unique_ptr<JobQueue> jobs;
  std::unique_ptr<PlanRankings> rankings;
  std::unique_ptr<Decisions> decisions;
  std::unique_ptr<AccessPolicy> access;  // made once the port is bound
  Connections net;
  httplib::Server& http;
  int port = 0;
  std::thread http_thread;
  bool stopping = false;  // guarded by stop_mu
  bool stopped = false;
  std::mutex stop_mu;
  std::condition_variable stop_cv;

  explicit Impl(const ServerOptions& o)
      : options(Validated(o)),
        model(SelectBodyModel(options.body_model, options.body_model_read)),
        events(options.max_waits),
        net(ConnectionOptionsOf(options)),
        http(net.http()) {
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
    const std::string vendor_dir = FindVendorDir(options.vendor_dir);
    if (!options.vendor_dir.empty() && vendor_dir.empty())
      throw InputError("--vendor-dir", "",
                       options.vendor_dir + " holds no three/build/three.module.js");
    assets = std::make_unique<PageAssets>(vendor_dir);
    CaptureReadOptions read = options.capture_read;
    read.allow_outside_links = false;
    plans = std::make_unique<PlanCache>(*store, model, options.cached_plans, read, captures_dir);
    JobQueueOptions queue;
    queue.budget_seconds = options.job_budget_seconds;
    queue.normal_candidates = CandidateCount(options.pipeline.plan.generator);
    // Next to the database, as the captures are: ids stay unique across
    // restarts of a server on this database.
    queue.id_file = options.db_path + ".jobs";
    queue.read = options.capture_read;
    queue.read.allow_outside_links = false;
    queue.captures_root = captures_dir;
    jobs = std::make_unique<JobQueue>(*store, model, *plans, events, queue);
    rankings = std::make_unique<PlanRankings>(*store, options.cached_plans);
    decisions = std::make_unique<Decisions>(*store, *plans, *jobs, events, options.pipeline);
  }

  void Configure() {
    // Timeouts, keep-alive and the worker threads are the connections'
    // (app/server/connections.h). CheckBody refuses a declared length over
    // the limit before httplib would skip through it.
    http.set_payload_max_length(options.max_upload_bytes);
    // Answers go out at once: with Nagle's algorithm a response written in
    // two parts waits for the client's delayed ACK (40 ms on Linux) on a
    // kept-alive connection, longer than a frame of the page.
    http.set_tcp_nodelay(true);
    http.set_default_headers(
        {{"X-Content-Type-Options", "nosniff"}, {"Referrer-Policy", "no-referrer"}});
    http.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      using R = httplib::Server::HandlerResponse;
      // httplib answers a client that accepts "br" with Brotli at its
      // slowest quality (82 ms of CPU for app.js and seconds for a large
      // plan, against 4 ms with gzip), and picks it over gzip whenever
      // both are accepted: the answer is gzip. httplib hands its own
      // non-const Request here, and only this header changes.
      PreferGzip(const_cast<httplib::Request&>(req));
      // What httplib reads as the body (it skips a DELETE's without a
      // length), and whether the request sends one at all.
      const bool read = req.method == "POST" || req.method == "PUT" || req.method == "PATCH" ||
                        (req.method == "DELETE" && req.has_header("Content-Length"));
      const bool sends = req.has_header("Transfer-Encoding") ||
                         req.get_header_value<uint64_t>("Content-Length") > 0;
      // A body that is not read must not stay on a kept-alive connection:
      // it would be parsed as the next request, so a refused text/plain
      // POST could smuggle an admitted one. The connection closes after
      // the answer instead (connections.h), and the body is never read.
      if (!access->Admit(req, res)) {
        if (read || sends) CloseAfterAnswer(res);
        return R::Handled;
      }
      if (!read) {
        if (sends) CloseAfterAnswer(res);
        return R::Unhandled;
      }
      int status = 0;
      const std::string refusal = CheckBody(options, req, &status);
      if (refusal.empty()) return R::Unhandled;
      SendError(res, status, refusal);
      CloseAfterAnswer(res);
      return R::Handled;
    });
    http.set_error_handler([](const httplib::Request& req, httplib::Response& res) {
      // A body over its limit or past its deadline (connections.h): httplib
      // only saw a failed read.
      if (RequestBodyFailure() != BodyReadFailure::kNone) {
        SendError(res, RequestBodyFailure() == BodyReadFailure::kTooLarge ? 413 : 408,
                  RequestBodyFailureMessage());
        CloseAfterAnswer(res);
        return;
      }
      if (!res.body.empty()) {
        // A refused request whose body httplib could then not read (e.g. a
        // malformed multipart body) keeps the status of its refusal.
        const json j = json::parse(res.body, nullptr, false);
        if (j.is_object() && j.contains("status") && j["status"].is_number_integer())
          res.status = j["status"].get<int>();
        return;
      }
      std::string msg = StatusText(res.status);
      if (res.status == 404) msg = "no such endpoint: " + req.method + " " + req.path;
      if (res.status == 400 && req.is_multipart_form_data()) msg = UploadParseError(req);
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
    AddRoutes(http, ServerParts{options, *store, active_session, active_mission, captures_dir,
                                *assets, events, *plans, *jobs, *rankings, *decisions, access});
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
  m.net.RaiseBacklog();
  // The Host rule needs the bound port; no request is read before listen.
  m.access = std::make_unique<AccessPolicy>(m.options.host, m.port, m.options.token,
                                            m.options.allowed_hosts);
  if (!m.options.token_file.empty()) WritePrivateFile(m.options.token_file, m.options.token + "\n");
  m.jobs->Start();
  m.http_thread = std::thread([&m] { m.http.listen_after_bind(); });
  // httplib's stop() does nothing until the accept loop runs, so a stop
  // signal that arrived right after the port file was written would leave
  // the server listening forever: return only once it is accepting.
  for (int i = 0; i < 10000 && !m.http.is_running(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  if (!m.http.is_running()) throw RuntimeError("the HTTP server did not start listening");
  if (!m.options.port_file.empty()) {
    const std::string tmp = m.options.port_file + ".tmp";
    {
      std::ofstream out(tmp);
      out << m.port << "\n";
    }
    fs::rename(tmp, m.options.port_file);
  }
  for (const auto& dir : m.options.plan_at_start) EnqueueCaptureDir(dir);
  return m.port;
}

int64_t OperatorServer::EnqueueCaptureDir(const std::string& capture_dir) {
  ReadCapture(capture_dir, impl_->options.capture_read);  // refuse a bad capture now
  Job job;
  job.session = impl_->active_session.id;
  std::error_code ec;
  job.capture_dir = fs::weakly_canonical(capture_dir, ec).string();
  job.options = impl_->options.pipeline;
  return impl_->jobs->Enqueue(job);
}

void OperatorServer::Wait() {
  std::unique_lock<std::mutex> lock(impl_->stop_mu);
  impl_->stop_cv.wait(lock, [&] { return impl_->stopped; });
}

void OperatorServer::Stop() {
  Impl& m = *impl_;
  {
    std::lock_guard<std::mutex> lock(m.stop_mu);
    if (m.stopping) return;
    m.stopping = true;
  }
  // Wake the long-polls first: the HTTP server's stop waits for its handlers.
  m.jobs->RequestStop();
  m.plans->Stop();
  m.events.Stop();
  m.http.stop();
  if (m.http_thread.joinable()) m.http_thread.join();
  m.net.Close();
  m.jobs->Join();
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

const std::string& OperatorServer::Token() const { return impl_->options.token; }

const std::string& OperatorServer::VendorDir() const { return impl_->assets->vendor_dir(); }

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
  if (options.no_token)
    std::cerr << "oanbv serve: warning: --no-token: any program on this machine can approve "
                 "robot motions through the API\n";
  std::cout << "oanbv serve: operator page at " << server.Url() << "\n"
            << "  open this URL (it holds the token, new at every start); session store "
            << options.db_path << "; Ctrl-C stops\n";
  if (server.VendorDir().empty())
    std::cout << "  3D view off: no node_modules/three found (npm install in the source tree, "
                 "or --vendor-dir)\n";
  else
    std::cout << "  3D view: three.js from " << server.VendorDir() << "\n";
  std::cout << std::flush;
  int sig = 0;
  sigwait(&set, &sig);
  std::cout << "oanbv serve: stopping (signal " << sig << ")\n" << std::flush;
  server.Stop();
  return kExitOk;
}

}  // namespace oanbv::app
