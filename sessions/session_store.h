// Sessions: missions, the plans an operator saw and the decisions made on
// them (DESIGN.md "Operator loop"; STYLE.md 8: persistence behind an
// interface with one SQLite backend).
//
// A mission has sessions; a session is one robot's search for one person
// and holds a sequence of plans. The newest plan of a session is its
// current plan; a plan is superseded when a newer capture or robot pose
// arrives. Decisions are stored with the plan they were made on; approving
// or overriding a plan that is not current is refused with the reason.
// A plan's goal is its latest decision when that is an approve or override
// (GoalOf): a later reject or replan withdraws it, a later approve or
// override replaces it.
//
// Decisions are idempotent: one carrying a request_id that is already
// stored is not stored again (the stored one is answered, or a different
// request under the same id is refused), and an approve / override without
// a request_id that repeats the plan's latest decision exactly is answered
// with that decision. Every write is one transaction; an acknowledged write
// survives the process being killed (WAL, synchronous=FULL).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace oanbv {

struct MissionRecord {
  int64_t id = 0;
  std::string name;
  double created = 0;  // UNIX seconds
};

struct SessionRecord {
  int64_t id = 0;
  int64_t mission_id = 0;
  std::string name;
  double created = 0;
};

struct PlanRecord {
  int64_t id = 0;  // store row id ("plan" in the API)
  int64_t session_id = 0;
  std::string plan_id;  // the plan's own inputs hash
  std::string capture_hash;
  std::string capture_dir;
  std::string robot_pose;  // JSON: world_from_base row-major
  std::string weights;     // JSON: {"w_v","w_a","w_o"}
  std::string plan_json;   // the whole plan as shown to the operator
  // What the plan's capture shows of the person from its own camera (JSON,
  // app/pipeline/prediction_check.h ObservedView, or {"error": message}),
  // measured when the plan was made: the "after" of the previous plan's
  // move. "" for plans stored before it was recorded.
  std::string observed;
  double created = 0;
  bool superseded = false;
  std::string superseded_reason;
};

enum class DecisionAction { kApprove, kOverride, kReject, kReplan };
const char* ToString(DecisionAction a);  // "approve", "override", "reject", "replan"
bool DecisionActionFromString(const std::string& s, DecisionAction* a);
// True for the actions that give the robot a goal (approve, override).
bool MovesRobot(DecisionAction a);

struct DecisionRecord {
  int64_t id = 0;
  int64_t plan = 0;  // PlanRecord::id the decision was made on
  std::string operator_name;
  double time = 0;
  DecisionAction action = DecisionAction::kApprove;
  std::optional<int> candidate_id;  // approve / override of a listed candidate
  std::string custom_pose;          // JSON, override with a custom viewpoint
  std::string reason;
  std::string goal;  // JSON goal for the robot (approve / override)
  // The credential the decision was made with: "token:" + the first 8 hex
  // digits of the token's SHA-256, "no-token" (a server run without one),
  // "terminal" (`oanbv plan --ask`), or "unknown" (stored before this was
  // recorded, or not given).
  std::string credential;
  // The client's address (the server's view of it); "" from the terminal,
  // "unknown" for decisions stored before this was recorded.
  std::string remote_addr;
  // The client's idempotency key; "" when it gave none. Unique in the store.
  std::string request_id;
  // The request as parsed (canonical JSON), so that a re-sent request_id
  // can be told from another request under the same id; "" for decisions
  // stored before this was recorded.
  std::string request;
};

// The plan's goal among its decisions (in store order): the latest
// decision if it is an approve or override, else none (no decision yet, or
// a reject / replan withdrew the goal). The one rule for "the goal".
std::optional<DecisionRecord> GoalOf(const std::vector<DecisionRecord>& decisions);

// Outcome of a decision request: stored (now, or already before), or
// refused with a reason. Refusals change nothing.
struct DecisionOutcome {
  enum class Refusal {
    kNone,
    kInvalid,          // a missing field (operator, candidate, reason)
    kUnknownPlan,      // no such plan
    kNotCurrent,       // approve / override of a superseded plan
    kRequestIdReused,  // the request_id is stored with another request
  };
  // The decision is in the store: `record` is it, with its id.
  bool stored = false;
  // It was there before this request (same request_id, or an identical
  // repeat of the latest approve / override): nothing was written.
  bool already_stored = false;
  Refusal refused = Refusal::kNone;
  std::string refusal;  // why not stored
  DecisionRecord record;
};

class SessionStore {
 public:
  virtual ~SessionStore() = default;
  virtual MissionRecord CreateMission(const std::string& name) = 0;
  virtual SessionRecord CreateSession(int64_t mission_id, const std::string& name) = 0;
  virtual std::vector<MissionRecord> Missions() = 0;
  virtual std::vector<SessionRecord> Sessions(int64_t mission_id) = 0;
  virtual std::optional<SessionRecord> Session(int64_t session_id) = 0;
  // Stores a plan; every older plan of the session becomes superseded (with
  // the reason: new capture or new robot pose). Throws InputError for an
  // unknown session.
  virtual PlanRecord AddPlan(int64_t session_id, const PlanRecord& plan) = 0;
  virtual std::optional<PlanRecord> GetPlan(int64_t plan) = 0;
  virtual std::vector<PlanRecord> Plans(int64_t session_id) = 0;
  virtual std::optional<PlanRecord> CurrentPlan(int64_t session_id) = 0;
  // Stores a decision if allowed: approve/override only on the current plan;
  // reject/replan on any plan. Refusals are data. In this order: a
  // request_id already stored is answered by Replayed (before the plan's
  // currency is checked: the decision was accepted when first sent); an
  // approve / override without a request_id whose action, operator,
  // candidate or custom pose, goal (weights included) and reason equal the
  // plan's latest decision is answered with that one (already_stored).
  virtual DecisionOutcome Decide(const DecisionRecord& decision) = 0;
  // What storing `decision` again would answer if its request_id is already
  // stored: already_stored with the stored decision when it was the same
  // plan and request, else refused (kRequestIdReused). None when its
  // request_id is empty or unknown.
  virtual std::optional<DecisionOutcome> Replayed(const DecisionRecord& decision) = 0;
  virtual std::vector<DecisionRecord> Decisions(int64_t plan) = 0;
  // The plan's goal (GoalOf its decisions), if it has one.
  virtual std::optional<DecisionRecord> GoalDecision(int64_t plan) = 0;
  // Audit trail: every write appends an event.
  virtual std::vector<nlohmann::json> Audit(int64_t limit) = 0;
};

// Opens (creating if needed) an SQLite store in WAL mode. Throws InputError
// when the file cannot be opened or is not a session database.
std::unique_ptr<SessionStore> OpenSqliteSessionStore(const std::string& path);

}  // namespace oanbv
