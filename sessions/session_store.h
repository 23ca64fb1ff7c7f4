// Sessions: missions, the plans an operator saw and the decisions made on
// them (DESIGN.md "Operator loop"; STYLE.md 8: persistence behind an
// interface with one SQLite backend).
//
// A mission has sessions; a session is one robot's search for one person
// and holds a sequence of plans. The newest plan of a session is its
// current plan; a plan is superseded when a newer capture or robot pose
// arrives. Decisions are stored with the plan they were made on; approving
// or overriding a plan that is not current is refused with the reason.
// Every write is one transaction; an acknowledged write survives the process
// being killed (WAL, synchronous=FULL).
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
  double created = 0;
  bool superseded = false;
  std::string superseded_reason;
};

enum class DecisionAction { kApprove, kOverride, kReject, kReplan };
const char* ToString(DecisionAction a);  // "approve", "override", "reject", "replan"
bool DecisionActionFromString(const std::string& s, DecisionAction* a);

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
};

// Outcome of a decision request: stored, or refused with a reason (stale
// plan, unknown plan, missing operator, ...). Refusals change nothing.
struct DecisionOutcome {
  bool stored = false;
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
  // reject/replan on any plan. Refusals are data.
  virtual DecisionOutcome Decide(const DecisionRecord& decision) = 0;
  virtual std::vector<DecisionRecord> Decisions(int64_t plan) = 0;
  // The latest approve/override decision of a plan, if any.
  virtual std::optional<DecisionRecord> GoalDecision(int64_t plan) = 0;
  // Audit trail: every write appends an event.
  virtual std::vector<nlohmann::json> Audit(int64_t limit) = 0;
};

// Opens (creating if needed) an SQLite store in WAL mode. Throws InputError
// when the file cannot be opened or is not a session database.
std::unique_ptr<SessionStore> OpenSqliteSessionStore(const std::string& path);

}  // namespace oanbv
