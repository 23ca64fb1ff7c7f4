// The operator's decisions on a stored plan (docs/API.md, "Decisions" and
// "The goal's life cycle"): approve / override are checked against the
// plan's context and refused (409) on a plan that is no longer current;
// reject / replan need only a reason, withdraw the plan's goal, and replan
// queues a new plan of the same capture. A decision re-sent with its
// request_id is answered with the stored one (200, already_stored) and not
// stored twice. A robot long-polls for the decision and reads the goal.
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "app/pipeline/plan_path.h"
#include "app/server/events.h"
#include "app/server/jobs.h"
#include "app/server/plan_cache.h"
#include "sessions/session_store.h"

namespace oanbv::app {

// Who sent a decision request: the credential it was admitted with
// (AccessPolicy::credential) and the client address.
struct Requester {
  std::string credential;
  std::string remote_addr;
};

// An answer's HTTP status and body.
struct DecisionAnswer {
  int status = 200;
  nlohmann::json body;
};

class Decisions {
 public:
  // `defaults`: the server's options for a replan of a plan whose stored
  // options cannot be read.
  Decisions(SessionStore& store, PlanCache& plans, JobQueue& jobs, Events& events,
            PipelineOptions defaults);

  // Stores the decision of a request body (DecisionRequestFromJson) on store
  // row `row`, with who sent it. Answers 201 {"decision", "state", "goal"
  // (the plan's goal now, or null), "already_stored": false, "job"?}, or 200
  // with "already_stored": true and the stored decision when it was stored
  // before (SessionStore::Decide). Throws HttpError (404, 409) or
  // InputError (400); a refusal stores nothing.
  DecisionAnswer Decide(int64_t row, const nlohmann::json& body, const Requester& who);

  // GET /api/plans/P/goal: 200 with the goal, or 404 {"error" (why there is
  // none), "status", "plan", "state", "current", "decision": latest | null}.
  DecisionAnswer Goal(int64_t row);

  // Answers at once when the plan has a decision newer than decision id
  // `since` or is superseded, else waits up to `seconds` for one. The answer
  // is State() plus "timed_out".
  nlohmann::json Wait(int64_t row, double seconds, int64_t since);

  // {"plan", "plan_id", "state", "current", "superseded_reason",
  //  "decision": latest | null, "goal": latest goal | null}
  nlohmann::json State(const PlanRecord& plan);

 private:
  SessionStore& store_;
  PlanCache& plans_;
  JobQueue& jobs_;
  Events& events_;
  PipelineOptions defaults_;
};

}  // namespace oanbv::app
