#include "app/server/decisions.h"

#include <chrono>
#include <iostream>
#include <string>
#include <utility>

#include "app/pipeline/operator.h"
#include "app/server/http_util.h"
#include "app/server/review.h"
#include "core/geometry/error.h"

namespace oanbv::app {

using nlohmann::json;

Decisions::Decisions(SessionStore& store, PlanCache& plans, JobQueue& jobs, Events& events,
                     PipelineOptions defaults)
    : store_(store), plans_(plans), jobs_(jobs), events_(events), defaults_(std::move(defaults)) {}

json Decisions::Decide(int64_t row, const json& body, const Requester& who) {
  DecisionRequest request = DecisionRequestFromJson(body);
  request.credential = who.credential;
  request.remote_addr = who.remote_addr;
  const PlanRecord rec = PlanOr404(store_, row);
  const bool moves =
      request.action == DecisionAction::kApprove || request.action == DecisionAction::kOverride;
  if (moves && rec.superseded)
    throw HttpError(409, "plan " + std::to_string(row) + " is no longer current: " +
                             rec.superseded_reason + "; review the current plan before approving");
  DecisionRecord record;
  if (moves) {
    auto ctx = plans_.Get(row);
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
    record.credential = request.credential;
    record.remote_addr = request.remote_addr;
  }
  const DecisionOutcome out = store_.Decide(record);
  if (!out.stored) {
    const int status = out.refusal.find("no longer current") != std::string::npos ? 409
                       : out.refusal.rfind("unknown plan", 0) == 0                ? 404
                                                                                  : 400;
    throw HttpError(status, out.refusal);
  }
  std::cerr << "serve: plan " << row << ": " << ToString(out.record.action) << " by "
            << out.record.operator_name << " (" << out.record.credential << " from "
            << out.record.remote_addr << ")"
            << (out.record.candidate_id
                    ? " (candidate " + std::to_string(*out.record.candidate_id) + ")"
                    : "")
            << (out.record.custom_pose.empty() ? "" : " (custom viewpoint)") << "\n";
  json j = {{"decision", DecisionJson(out.record)}};
  const PlanRecord now = PlanOr404(store_, row);
  j["state"] = PlanState(now, store_.Decisions(row));
  j["goal"] = moves ? GoalJson(now, out.record) : json(nullptr);
  if (request.action == DecisionAction::kReplan) {
    Job job;
    job.kind = "replan";
    job.session = rec.session_id;
    job.capture_dir = rec.capture_dir;
    PipelineOptions o = defaults_;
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
    const int64_t id = jobs_.Enqueue(job);
    j["job"] = id;
    j["job_url"] = "/api/jobs/" + std::to_string(id);
  }
  events_.Bump();
  return j;
}

json Decisions::Wait(int64_t row, double seconds, int64_t since) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  for (;;) {
    const uint64_t seen = events_.Version();
    const PlanRecord rec = PlanOr404(store_, row);
    const auto decisions = store_.Decisions(row);
    const bool news = !decisions.empty() && decisions.back().id > since;
    if (news || rec.superseded || std::chrono::steady_clock::now() >= deadline ||
        events_.Stopped()) {
      json j = State(rec);
      j["timed_out"] = !news && !rec.superseded;
      return j;
    }
    events_.WaitChange(seen, deadline);
  }
}

json Decisions::State(const PlanRecord& rec) {
  const auto decisions = store_.Decisions(rec.id);
  json j = {{"plan", rec.id},
            {"plan_id", rec.plan_id},
            {"state", PlanState(rec, decisions)},
            {"current", !rec.superseded},
            {"superseded_reason", rec.superseded_reason}};
  j["decision"] = decisions.empty() ? json(nullptr) : DecisionJson(decisions.back());
  const auto goal = store_.GoalDecision(rec.id);
  j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
  return j;
}

}  // namespace oanbv::app
