#include "app/server/decisions.h"

#include <chrono>
#include <climits>
#include <cmath>
#include <cstdio>
#include <functional>
#include <iostream>
#include <optional>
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

namespace {

int StatusOf(DecisionOutcome::Refusal why) {
  switch (why) {
    case DecisionOutcome::Refusal::kUnknownPlan:
      return 404;
    case DecisionOutcome::Refusal::kNotCurrent:
    case DecisionOutcome::Refusal::kRequestIdReused:
      return 409;
    case DecisionOutcome::Refusal::kNone:
    case DecisionOutcome::Refusal::kInvalid:
      break;
  }
  return 400;
}

// Operator-typed text in a log line, with backslashes and control
// characters escaped (a line break as \n, ESC as \x1b, a C1 control by its
// code point), so that it cannot start a forged line or drive the terminal
// that shows the log.
std::string ForLog(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    char hex[8];
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (c < 0x20 || c == 0x7F) {
      std::snprintf(hex, sizeof hex, "\\x%02x", c);
      out += hex;
    } else if (c == 0xC2 && i + 1 < s.size() && static_cast<unsigned char>(s[i + 1]) <= 0x9F) {
      std::snprintf(hex, sizeof hex, "\\u%04x", static_cast<unsigned char>(s[++i]));
      out += hex;  // C1 control (U+0080..U+009F)
    } else {
      out += s[i];
    }
  }
  return out;
}

// "candidate 823", "custom cell (81, 107), pitch -0.3", with the yaw when given.
std::string ViewName(std::optional<int> candidate, const std::optional<CustomViewpointRequest>& c) {
  if (c)
    return "custom cell (" + std::to_string(c->ix) + ", " + std::to_string(c->iy) + "), pitch " +
           json(c->pitch).dump() + (c->yaw ? ", yaw " + json(*c->yaw).dump() : "");
  if (candidate) return "candidate " + std::to_string(*candidate);
  return "no viewpoint";
}

// What the client says it showed the operator when the decision was made
// (docs/API.md, "What the operator saw"): {"plan"?, "candidate_id"? |
// "custom"?}. An approve or override must send exactly that view, so a
// page whose selection moved under the operator's eyes cannot send a view
// nobody looked at: 409 naming both. Requests without "shown" (robots,
// scripts) are not checked. `recommended` resolves an approve that names
// no candidate.
void CheckShown(const json& body, int64_t row, const DecisionRequest& request,
                const std::function<int()>& recommended) {
  if (!body.is_object() || !body.contains("shown") || !MovesRobot(request.action)) return;
  const json& shown = body["shown"];
  if (!shown.is_object()) throw InputError("decision", "shown", "must be an object");
  if (shown.contains("plan") && !shown["plan"].is_null()) {
    if (!shown["plan"].is_number_integer())
      throw InputError("decision", "shown.plan", "must be a plan id");
    if (shown["plan"].get<int64_t>() != row)
      throw HttpError(409, "the page showed plan " + shown["plan"].dump() +
                               ", the decision was sent for plan " + std::to_string(row) +
                               "; nothing was stored");
  }
  std::optional<int> shown_candidate;
  std::optional<CustomViewpointRequest> shown_custom;
  if (shown.contains("custom") && !shown["custom"].is_null())
    shown_custom = CustomViewpointFromJson(shown["custom"], "decision: shown");
  else if (shown.contains("candidate_id") && !shown["candidate_id"].is_null()) {
    if (!shown["candidate_id"].is_number_integer() || shown["candidate_id"].get<int64_t>() < 0 ||
        shown["candidate_id"].get<int64_t>() > INT_MAX)
      throw InputError("decision", "shown.candidate_id", "must be an integer >= 0");
    shown_candidate = shown["candidate_id"].get<int>();
  }
  std::optional<int> sent_candidate = request.candidate_id;
  if (!sent_candidate && !request.custom && request.action == DecisionAction::kApprove) {
    const int id = recommended();
    if (id >= 0) sent_candidate = id;
  }
  bool same = false;
  if (shown_custom && request.custom) {
    const auto& a = *shown_custom;
    const auto& b = *request.custom;
    same = a.ix == b.ix && a.iy == b.iy && std::abs(a.pitch - b.pitch) <= 1e-9 &&
           a.yaw.has_value() == b.yaw.has_value() && (!a.yaw || std::abs(*a.yaw - *b.yaw) <= 1e-9);
  } else if (shown_candidate && !request.custom) {
    same = sent_candidate == shown_candidate;
  }
  if (!same)
    throw HttpError(409, "the page showed " + ViewName(shown_candidate, shown_custom) +
                             " but the " + ToString(request.action) + " sends " +
                             ViewName(sent_candidate, request.custom) +
                             "; nothing was stored: look at the view again and send what you see");
}

// A replan with the operator's mark of the person or another hypothesis
// needs a plan whose target is a template fit; the mark must lie on the
// camera image and the hypothesis must exist. Checked before anything is
// stored, so a refused request leaves no decision and queues no job.
void CheckRefit(const PlanRecord& rec, const DecisionRequest& request) {
  const std::string field = request.person ? "person" : "hypothesis";
  if (request.action != DecisionAction::kReplan)
    throw InputError("decision", field,
                     std::string(ToString(request.action)) +
                         " makes no new plan; mark the person or pick a hypothesis with replan");
  json fit;
  try {
    const json plan = json::parse(rec.plan_json);
    if (plan.contains("template_fit")) fit = plan["template_fit"];
  } catch (const std::exception&) {
  }
  if (!fit.is_object())
    throw InputError("decision", field,
                     "plan " + std::to_string(rec.id) +
                         " was made on the capture's mesh estimate, not on a template fit; a "
                         "mark of the person or a hypothesis is only used without an estimate");
  if (request.hypothesis) {
    const size_t n = fit.contains("hypotheses") ? fit["hypotheses"].size() : 0;
    if (static_cast<size_t>(*request.hypothesis) >= n)
      throw InputError("decision", "hypothesis",
                       "plan " + std::to_string(rec.id) + " has " + std::to_string(n) +
                           " hypotheses (0.." + std::to_string(n == 0 ? 0 : n - 1) +
                           "); there is no hypothesis " + std::to_string(*request.hypothesis));
  }
  if (request.person && fit.contains("image_size") && fit["image_size"].size() == 2) {
    std::string error;
    if (!request.person->IsValidFor(fit["image_size"][0].get<int>(),
                                    fit["image_size"][1].get<int>(), &error))
      throw InputError("decision", "person", error);
  }
}

}  // namespace

DecisionAnswer Decisions::Decide(int64_t row, const json& body, const Requester& who) {
  DecisionRequest request = DecisionRequestFromJson(body);
  request.credential = who.credential;
  request.remote_addr = who.remote_addr;
  const PlanRecord rec = PlanOr404(store_, row);
  const bool moves = MovesRobot(request.action);
  if (request.person || request.hypothesis) CheckRefit(rec, request);
  if (request.person) {
    // The mark must find someone with depth before anything is stored (the
    // same person finder and lift the replan job runs); the message leaves
    // out where the server keeps the capture.
    auto ctx = plans_.Get(row);
    try {
      CheckPersonHint(ctx->capture(), *request.person);
    } catch (const InputError& e) {
      std::string why = e.what();
      const std::string prefix = e.where() + ": field '" + e.field() + "': ";
      if (why.rfind(prefix, 0) == 0) why = why.substr(prefix.size());
      throw InputError("decision", "person", why);
    }
  }
  CheckShown(body, row, request, [&] { return plans_.Get(row)->plan().recommended_id; });
  DecisionOutcome out;
  // A request re-sent with its request_id is answered from the store first:
  // it was accepted when it was first sent, even if the plan was superseded
  // or its capture moved since.
  DecisionRecord sent;
  sent.plan = row;
  sent.request_id = request.request_id;
  sent.request = DecisionRequestJson(request).dump();
  if (auto replayed = store_.Replayed(sent)) {
    out = *replayed;
  } else {
    if (moves && rec.superseded)
      throw HttpError(409, "plan " + std::to_string(row) +
                               " is no longer current: " + rec.superseded_reason +
                               "; review the current plan before approving");
    const DecisionRecord record =
        moves ? BuildDecision(*plans_.Get(row), rec, request) : BuildWithdrawal(rec, request);
    out = store_.Decide(record);
  }
  if (!out.stored) throw HttpError(StatusOf(out.refused), out.refusal);
  const DecisionRecord& d = out.record;
  std::cerr << "serve: plan " << row << ": " << ToString(d.action) << " by "
            << ForLog(d.operator_name) << " (" << d.credential << " from " << d.remote_addr << ")"
            << (d.candidate_id ? " (candidate " + std::to_string(*d.candidate_id) + ")" : "")
            << (d.custom_pose.empty() ? "" : " (custom viewpoint)")
            << (d.reason.empty() ? "" : " reason \"" + ForLog(d.reason) + "\"")
            << (d.request_id.empty() ? "" : " [request " + d.request_id + "]")
            << (out.already_stored ? ": already stored as decision " : ": stored as decision ")
            << d.id << "\n";
  const PlanRecord now = PlanOr404(store_, row);
  const auto decisions = store_.Decisions(row);
  const auto goal = GoalOf(decisions);
  json j = {{"decision", DecisionJson(d)},
            {"already_stored", out.already_stored},
            {"state", PlanState(now, decisions)},
            {"goal", goal ? GoalJson(now, *goal) : json(nullptr)}};
  if (out.already_stored) return {200, j};
  if (request.action == DecisionAction::kReplan) {
    Job job;
    job.kind = "replan";
    job.session = rec.session_id;
    job.capture_dir = rec.capture_dir;
    PipelineOptions o = defaults_;
    try {
      // The plan's own options, person hint and hypothesis included, so a
      // replan keeps what the operator marked before.
      o = PipelineOptionsOf(Plan::FromJson(json::parse(rec.plan_json)));
    } catch (const std::exception&) {
    }
    if (request.person) {
      // Only the target changes: the same candidates are scored.
      o.person = *request.person;
      o.hypothesis = 0;
    } else if (request.hypothesis) {
      o.hypothesis = *request.hypothesis;
    } else {
      o.plan.generator.seed += 1;  // a new candidate sample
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
  return {201, j};
}

DecisionAnswer Decisions::Goal(int64_t row) {
  const PlanRecord rec = PlanOr404(store_, row);
  const auto decisions = store_.Decisions(row);
  if (const auto goal = GoalOf(decisions)) return {200, GoalJson(rec, *goal)};
  return {
      404,
      {{"error", "plan " + std::to_string(row) + " has no goal: " + NoGoalReason(rec, decisions)},
       {"status", 404},
       {"plan", row},
       {"state", PlanState(rec, decisions)},
       {"current", !rec.superseded},
       {"decision", decisions.empty() ? json(nullptr) : DecisionJson(decisions.back())}}};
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
  const auto goal = GoalOf(decisions);
  j["goal"] = goal ? GoalJson(rec, *goal) : json(nullptr);
  return j;
}

}  // namespace oanbv::app
