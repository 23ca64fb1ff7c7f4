// The operator web server behind `oanbv serve` (docs/API.md is the
// contract, docs/OPERATOR.md the page). cpp-httplib, JSON over HTTP:
//
//   * the operator page (assets embedded in the binary; three.js served
//     from the project's node_modules, so the page needs no internet);
//   * the robot API: submit a capture, read its plan, wait for the
//     decision, read the goal;
//   * a stored plan re-ranked for the operator's weights by the plan's own
//     rule (the page asks rather than ranking by itself);
//   * decisions stored in the SessionStore with the plan they were made on;
//     approving a plan that is no longer current is refused (409);
//   * review: missions, sessions, the timeline of a session.
//
// Planning runs on a worker thread; requests are served by a thread pool, so
// a long plan never blocks the page. Every handler maps bad input to a 4xx
// with {"error": message} and changes nothing stored; an unexpected failure
// is a 500 with a message, never a crash.
//
// One file per concern: http_util (errors, parameters, MIME, safe paths),
// auth (token, Host, Origin and content-type rules), connections (which
// thread reads which connection when, and the request deadlines), assets
// (the page's files), events (the change counter long-polls wait on, and
// their cap), jobs (the planning queue and its worker), plan_cache (plan
// contexts), ranking (re-ranking for other weights), uploads (capture
// submissions), decisions, review (plan and session views), routes (the
// route table); this file and server.cc hold the options, the body rules
// and the server's lifecycle.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "app/pipeline/plan_path.h"

namespace oanbv::app {

struct ServerOptions {
  std::string host = "127.0.0.1";  // address to bind (0.0.0.0 / :: = every interface)
  int port = 8080;                 // 0 = pick a free port (printed, and written to port_file)
  // Shared secret every API request must carry ("Authorization: Bearer
  // TOKEN" or "?token=TOKEN"), 8..200 characters of [A-Za-z0-9._~-]; ""
  // = a new random one at every start (NewToken), unless no_token.
  std::string token;
  bool no_token = false;  // serve the API without a token: loopback only (a warning is printed)
  // Host header names accepted besides the bound address (as NAME and
  // NAME:port), e.g. the robot's DNS name or a reverse proxy's.
  std::vector<std::string> allowed_hosts;
  std::string db_path = "oanbv-sessions.db";  // SQLite session store (WAL)
  std::string captures_dir;                // uploaded captures land here; "" = <db_path>.captures
  std::string mission = "default";         // active mission name (found or created)
  std::string session;                     // active session name; "" = today's date (UTC)
  std::vector<std::string> plan_at_start;  // capture directories planned when the server starts
  // Directories whose captures POST /api/captures may name by capture_dir,
  // besides captures_dir and the plan_at_start directories themselves
  // (docs/API.md, "Which directories"); each must exist, "/" is refused.
  std::vector<std::string> allowed_dirs;
  // Reader limits for every capture the server reads (docs/CAPTURE_FORMAT.md,
  // "Limits"); links out of a capture are never followed, so
  // allow_outside_links must stay false.
  CaptureReadOptions capture_read;
  NpzReadOptions body_model_read;  // limits of the body_model .npz
  std::string port_file;           // when set, the bound port is written here (tests, scripts)
  std::string token_file;    // when set, the token is written here (mode 0600) before port_file
  std::string vendor_dir;    // node_modules holding three/; "" = search (see docs/API.md)
  std::string body_model;    // SMPL .npz; "" = $OANBV_BODY_MODEL, else the open model
  PipelineOptions pipeline;  // defaults for submitted captures (seed, M, P, weights, ...)
  // Limits (docs/API.md, "Limits"). Bodies are limited while they stream
  // (chunked and compressed ones too), not after they were read.
  size_t max_upload_bytes = size_t{256} << 20;  // multipart capture uploads
  size_t max_json_bytes = size_t{1} << 20;      // every JSON request body
  double max_wait_seconds = 60;                 // longest long-poll / synchronous-submit wait, s
  // Requests that wait at once (long-polls, synchronous submits, job
  // waits; each holds a worker thread): 1..threads / 2. Beyond, a wait
  // answers at once with what it has (as a timed-out one would).
  int max_waits = 8;
  // A request's headers must arrive within this many seconds of its first
  // byte; its body within this plus 1 s per min_body_rate bytes.
  double request_timeout_seconds = 10;
  size_t min_body_rate = 16384;  // bytes per s
  size_t max_connections = 256;  // open at once; beyond, the oldest waiting one is closed
  // Candidates (positions x pitches) a request's options may ask for;
  // at least the server's own (pipeline) defaults.
  int64_t max_candidates = 10000;
  // A planning job's longest run, s; past it the job fails (its plan is
  // cancelled). The queue plans robot captures before replans.
  double job_budget_seconds = 120;
  int preview_width = 320;          // default preview width, px
  size_t scene_max_points = 25000;  // cloud points sent to the 3D view
  // Plan contexts (capture + extraction + renders) kept in memory; as many
  // parsed plans are kept for re-ranking.
  size_t cached_plans = 6;
  // HTTP worker threads (4..256): requests being served at once. Slow
  // clients wait without one (app/server/connections.h); a long-poll holds
  // one, hence max_waits.
  int threads = 32;
  bool verbose = false;  // log every request to stderr
  bool IsValid(std::string* error) const;
};

// True for 127.0.0.1 (any 127/8), ::1 and localhost.
bool IsLoopbackHost(const std::string& host);

class OperatorServer {
 public:
  // Opens the store and the active session; makes the token when none is
  // given. Throws InputError for invalid options (e.g. --no-token on a
  // non-loopback host) or an unusable db.
  explicit OperatorServer(const ServerOptions& options);
  ~OperatorServer();
  OperatorServer(const OperatorServer&) = delete;
  OperatorServer& operator=(const OperatorServer&) = delete;

  // Binds and serves on background threads; returns the bound port.
  // Throws RuntimeError when the address cannot be bound.
  int Start();
  // Blocks until Stop() (from another thread or a signal handler thread).
  void Wait();
  void Stop();
  std::string Url() const;           // http://host:port/?token=TOKEN (no query with --no-token)
  const std::string& Token() const;  // "" only with --no-token
  // The node_modules the page's three.js comes from; "" = no 3D view.
  const std::string& VendorDir() const;

  // Plans a capture directory into the active session in the background
  // (what `--plan DIR` and `oanbv demo` use); returns the job id.
  int64_t EnqueueCaptureDir(const std::string& capture_dir);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Starts the server, prints its URL (with the token: the operator opens
// it), serves until SIGINT or SIGTERM.
int RunServerUntilSignal(const ServerOptions& options);

}  // namespace oanbv::app
