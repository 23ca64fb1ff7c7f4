// `oanbv serve` — the operator page and the robot API (docs/API.md,
// docs/OPERATOR.md). Parses flags into ServerOptions and runs the server.
#include <cstdlib>
#include <memory>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/pipeline/app_util.h"
#include "app/server/server.h"
#include "core/geometry/error.h"

namespace oanbv::app {
namespace {

struct ServeArgs {
  ServerOptions server;
  PlanFlags planning;   // for submitted captures
  ReaderFlags readers;  // reader limits for submitted captures, --max-body-model-bytes
  double max_upload_mb = 256;
};

int RunServe(ServeArgs a) {
  ServerOptions& o = a.server;
  if (o.token.empty() && !o.no_token)
    if (const char* env = std::getenv("OANBV_TOKEN")) o.token = env;
  ApplyPlanFlags(a.planning, &o.pipeline.plan);
  o.capture_read = CaptureReadOptionsFrom(a.readers);
  o.body_model_read = BodyModelReadOptionsFrom(a.readers);
  if (!(a.max_upload_mb >= 0.01 && a.max_upload_mb <= 65536))
    throw InputError("--max-upload-mb", "", "must be in [0.01, 65536] MiB");
  o.max_upload_bytes = static_cast<size_t>(a.max_upload_mb * 1024 * 1024);
  o.verbose = o.verbose || Globals().verbose;
  std::string err;
  if (!o.IsValid(&err)) throw InputError("serve", "", err);
  return RunServerUntilSignal(o);
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd = parent.add_subcommand(
      "serve",
      "Operator page and robot API on http://127.0.0.1:8080 (docs/API.md): plans submitted "
      "captures, stores approve / override / reject / replan decisions in the session database. "
      "Prints the page's URL with a new token at every start");
  auto a = std::make_shared<ServeArgs>();
  ServerOptions& o = a->server;
  cmd->add_option("--host", o.host, "Address to bind (0.0.0.0 = every interface)")
      ->capture_default_str();
  cmd->add_option("--port", o.port, "Port (0 = any free port; see --port-file)")
      ->capture_default_str();
  cmd->add_option("--token", o.token,
                  "Secret every API request must carry (Authorization: Bearer TOKEN); default "
                  "$OANBV_TOKEN, else a new random one at every start");
  cmd->add_flag("--no-token", o.no_token,
                "Serve the API without a token (loopback only; any local program can then "
                "approve motions)");
  cmd->add_option("--allow-host", o.allowed_hosts,
                  "Also accept this Host header name (as NAME and NAME:PORT), e.g. the robot's "
                  "DNS name; repeatable");
  cmd->add_option("--token-file", o.token_file,
                  "Write the token to this file (mode 0600) once listening, before --port-file");
  cmd->add_option("--db", o.db_path, "Session database (SQLite, WAL)")->capture_default_str();
  cmd->add_option("--captures", o.captures_dir,
                  "Where uploaded captures are stored (default: <db>.captures)");
  cmd->add_option("--mission", o.mission, "Active mission name (found or created)")
      ->capture_default_str();
  cmd->add_option("--session", o.session, "Active session name (default: today's date, UTC)");
  cmd->add_option("--plan", o.plan_at_start, "Capture directory to plan at start (repeatable)");
  cmd->add_option("--allow-dir", o.allowed_dirs,
                  "Also let POST /api/captures name capture directories under DIR by "
                  "capture_dir (besides --captures and the --plan directories); repeatable");
  cmd->add_option("--port-file", o.port_file, "Write the bound port to this file once listening");
  cmd->add_option("--vendor-dir", o.vendor_dir,
                  "node_modules directory holding three/ (default: searched)");
  cmd->add_option("--body-model", o.body_model,
                  "SMPL .npz (default: $OANBV_BODY_MODEL, else the open model)");
  AddPlanFlags(cmd, &a->planning, "Candidate sampling seed for submitted captures");
  AddCaptureLimitFlags(cmd, &a->readers);
  AddBodyModelLimitFlag(cmd, &a->readers);
  // Limits (docs/API.md, "Limits").
  cmd->add_option("--threads", o.threads,
                  "HTTP worker threads: requests served at once (slow clients wait without one)")
      ->capture_default_str();
  cmd->add_option("--max-wait", o.max_wait_seconds, "Longest long-poll wait, s")
      ->capture_default_str();
  cmd->add_option("--max-waits", o.max_waits,
                  "Requests that may wait at once (long-polls, synchronous submits); beyond, a "
                  "wait answers at once with timed_out; at most --threads / 2")
      ->capture_default_str();
  cmd->add_option("--max-upload-mb", a->max_upload_mb, "Largest capture upload, MiB")
      ->capture_default_str();
  cmd->add_option("--request-timeout", o.request_timeout_seconds,
                  "A request's headers must arrive within this many s of its first byte, its body "
                  "within this plus 1 s per --min-body-rate bytes (else 408)")
      ->capture_default_str();
  cmd->add_option("--min-body-rate", o.min_body_rate,
                  "Bytes per s a request body must keep up (see --request-timeout)")
      ->capture_default_str();
  cmd->add_option("--max-connections", o.max_connections,
                  "Connections open at once; beyond, the oldest waiting one is closed")
      ->capture_default_str();
  cmd->add_option("--max-candidates", o.max_candidates,
                  "Most candidates (positions x pitches) a submitted capture's options may ask for")
      ->capture_default_str();
  cmd->add_option("--job-budget", o.job_budget_seconds,
                  "Longest a planning job may run, s; past it the job fails and the next one "
                  "plans (robot captures before replans)")
      ->capture_default_str();
  cmd->add_flag("--log-requests", o.verbose, "Log every request to stderr");
  cmd->callback([a, action] { *action = [a] { return RunServe(*a); }; });
}

}  // namespace
OANBV_REGISTER_COMMAND(serve, Setup);
}  // namespace oanbv::app
