// The operator server's route table (docs/API.md is the contract): each
// route parses its request and calls the part of the server that owns the
// concern. Every handler maps bad input to a 4xx with {"error": message}
// and changes nothing stored; an unexpected failure is a 500 with a
// message, never a crash.
#pragma once

#include <memory>
#include <string>

#include "app/server/assets.h"
#include "app/server/auth.h"
#include "app/server/decisions.h"
#include "app/server/events.h"
#include "app/server/jobs.h"
#include "app/server/plan_cache.h"
#include "app/server/ranking.h"
#include "app/server/server.h"
#include "sessions/session_store.h"

namespace httplib {
class Server;
}  // namespace httplib

namespace oanbv::app {

// What the routes call into; every part outlives the HTTP server.
struct ServerParts {
  const ServerOptions& options;  // validated; the session name filled in
  SessionStore& store;
  const SessionRecord& active_session;
  const MissionRecord& active_mission;
  const std::string& captures_dir;
  const PageAssets& assets;
  Events& events;
  PlanCache& plans;
  JobQueue& jobs;
  PlanRankings& rankings;
  Decisions& decisions;
  // Made when the port is bound, before any request is read.
  const std::unique_ptr<AccessPolicy>& access;
};

void AddRoutes(httplib::Server& http, const ServerParts& parts);

}  // namespace oanbv::app
