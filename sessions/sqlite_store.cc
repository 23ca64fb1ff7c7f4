#include <sqlite3.h>

#include <chrono>
#include <map>
#include <mutex>
#include <set>
#include <utility>
#include <vector>

#include "core/geometry/error.h"
#include "sessions/session_store.h"

namespace oanbv {

const char* ToString(DecisionAction a) {
  switch (a) {
    case DecisionAction::kApprove:
      return "approve";
    case DecisionAction::kOverride:
      return "override";
    case DecisionAction::kReject:
      return "reject";
    case DecisionAction::kReplan:
      return "replan";
  }
  return "?";
}

bool DecisionActionFromString(const std::string& s, DecisionAction* a) {
  for (auto v : {DecisionAction::kApprove, DecisionAction::kOverride, DecisionAction::kReject,
                 DecisionAction::kReplan})
    if (s == ToString(v)) {
      *a = v;
      return true;
    }
  return false;
}

bool MovesRobot(DecisionAction a) {
  return a == DecisionAction::kApprove || a == DecisionAction::kOverride;
}

std::optional<DecisionRecord> GoalOf(const std::vector<DecisionRecord>& decisions) {
  if (decisions.empty() || !MovesRobot(decisions.back().action)) return std::nullopt;
  return decisions.back();
}

namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS missions (
  id INTEGER PRIMARY KEY, name TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
  id INTEGER PRIMARY KEY, mission_id INTEGER NOT NULL REFERENCES missions(id),
  name TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS plans (
  id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
  plan_id TEXT NOT NULL, capture_hash TEXT NOT NULL, capture_dir TEXT NOT NULL,
  robot_pose TEXT NOT NULL, weights TEXT NOT NULL, plan_json TEXT NOT NULL,
  created REAL NOT NULL, superseded INTEGER NOT NULL DEFAULT 0,
  superseded_reason TEXT NOT NULL DEFAULT '', observed TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS decisions (
  id INTEGER PRIMARY KEY, plan INTEGER NOT NULL REFERENCES plans(id),
  operator TEXT NOT NULL, time REAL NOT NULL, action TEXT NOT NULL,
  candidate_id INTEGER, custom_pose TEXT NOT NULL DEFAULT '', reason TEXT NOT NULL DEFAULT '',
  goal TEXT NOT NULL DEFAULT '', credential TEXT NOT NULL DEFAULT 'unknown',
  remote_addr TEXT NOT NULL DEFAULT 'unknown', request_id TEXT NOT NULL DEFAULT '',
  request TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS audit (
  id INTEGER PRIMARY KEY, time REAL NOT NULL, event TEXT NOT NULL, detail TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS plans_by_session ON plans(session_id, id);
CREATE INDEX IF NOT EXISTS decisions_by_plan ON decisions(plan, id);
INSERT OR IGNORE INTO meta(key, value) VALUES ('schema', 'oanbv-sessions-1');
)sql";

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw RuntimeError(std::string("sqlite prepare: ") + sqlite3_errmsg(db));
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt& Bind(int i, int64_t v) {
    sqlite3_bind_int64(s_, i, v);
    return *this;
  }
  Stmt& Bind(int i, double v) {
    sqlite3_bind_double(s_, i, v);
    return *this;
  }
  Stmt& Bind(int i, const std::string& v) {
    sqlite3_bind_text(s_, i, v.c_str(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindNull(int i) {
    sqlite3_bind_null(s_, i);
    return *this;
  }
  bool Step() {
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw RuntimeError(std::string("sqlite step: ") + sqlite3_errmsg(db_));
  }
  int64_t Int(int c) { return sqlite3_column_int64(s_, c); }
  double Real(int c) { return sqlite3_column_double(s_, c); }
  bool IsNull(int c) { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
  std::string Text(int c) {
    const unsigned char* t = sqlite3_column_text(s_, c);
    return t ? std::string(reinterpret_cast<const char*>(t), sqlite3_column_bytes(s_, c)) : "";
  }

 private:
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
};

class SqliteStore final : public SessionStore {
 public:
  explicit SqliteStore(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db_,
                        SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                        nullptr) != SQLITE_OK) {
      const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
      sqlite3_close(db_);
      throw InputError(path, "", "cannot open the session database: " + msg);
    }
    sqlite3_busy_timeout(db_, 5000);
    try {
      Exec("PRAGMA journal_mode=WAL");
      Exec("PRAGMA synchronous=FULL");
      Exec("PRAGMA foreign_keys=ON");
      Exec(kSchema);
      Migrate();
      Stmt s(db_, "SELECT value FROM meta WHERE key='schema'");
      if (!s.Step() || s.Text(0) != "oanbv-sessions-1")
        throw InputError(path, "", "not an oanbv session database");
    } catch (const RuntimeError& e) {
      sqlite3_close(db_);
      throw InputError(path, "", std::string("not a usable session database: ") + e.what());
    }
  }
  ~SqliteStore() override { sqlite3_close(db_); }

  MissionRecord CreateMission(const std::string& name) override {
    std::lock_guard<std::mutex> lock(mu_);
    Tx tx(this);
    MissionRecord m{0, name, Now()};
    Stmt(db_, "INSERT INTO missions(name, created) VALUES (?, ?)")
        .Bind(1, name)
        .Bind(2, m.created)
        .Step();
    m.id = sqlite3_last_insert_rowid(db_);
    AuditLocked("mission.create", nlohmann::json{{"mission", m.id}, {"name", name}});
    tx.Commit();
    return m;
  }

  SessionRecord CreateSession(int64_t mission_id, const std::string& name) override {
    std::lock_guard<std::mutex> lock(mu_);
    Tx tx(this);
    Stmt check(db_, "SELECT id FROM missions WHERE id=?");
    check.Bind(1, mission_id);
    if (!check.Step())
      throw InputError("session", "mission", "unknown mission " + std::to_string(mission_id));
    SessionRecord s{0, mission_id, name, Now()};
    Stmt(db_, "INSERT INTO sessions(mission_id, name, created) VALUES (?, ?, ?)")
        .Bind(1, mission_id)
        .Bind(2, name)
        .Bind(3, s.created)
        .Step();
    s.id = sqlite3_last_insert_rowid(db_);
    AuditLocked("session.create", nlohmann::json{{"session", s.id}, {"mission", mission_id}});
    tx.Commit();
    return s;
  }

  std::vector<MissionRecord> Missions() override {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<MissionRecord> out;
    Stmt s(db_, "SELECT id, name, created FROM missions ORDER BY id");
    while (s.Step()) out.push_back({s.Int(0), s.Text(1), s.Real(2)});
    return out;
  }

  std::vector<SessionRecord> Sessions(int64_t mission_id) override {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<SessionRecord> out;
    Stmt s(db_,
           "SELECT id, mission_id, name, created FROM sessions WHERE mission_id=? ORDER BY id");
    s.Bind(1, mission_id);
    while (s.Step()) out.push_back({s.Int(0), s.Int(1), s.Text(2), s.Real(3)});
    return out;
  }

  std::optional<SessionRecord> Session(int64_t id) override {
    std::lock_guard<std::mutex> lock(mu_);
    Stmt s(db_, "SELECT id, mission_id, name, created FROM sessions WHERE id=?");
    s.Bind(1, id);
    if (!s.Step()) return std::nullopt;
    return SessionRecord{s.Int(0), s.Int(1), s.Text(2), s.Real(3)};
  }

  PlanRecord AddPlan(int64_t session_id, const PlanRecord& in) override {
    std::lock_guard<std::mutex> lock(mu_);
    Tx tx(this);
    Stmt check(db_, "SELECT id FROM sessions WHERE id=?");
    check.Bind(1, session_id);
    if (!check.Step())
      throw InputError("plan", "session", "unknown session " + std::to_string(session_id));
    // Supersede older plans, saying what changed.
    {
      Stmt prev(
          db_,
          "SELECT id, capture_hash, robot_pose FROM plans WHERE session_id=? AND superseded=0");
      prev.Bind(1, session_id);
      std::vector<std::pair<int64_t, std::string>> updates;
      while (prev.Step()) {
        std::string why;
        if (prev.Text(1) != in.capture_hash) why = "a newer capture arrived";
        if (prev.Text(2) != in.robot_pose)
          why += std::string(why.empty() ? "" : " and ") + "the robot pose changed";
        if (why.empty()) why = "the plan was recomputed";
        updates.push_back({prev.Int(0), why});
      }
      for (const auto& [id, why] : updates)
        Stmt(db_, "UPDATE plans SET superseded=1, superseded_reason=? WHERE id=?")
            .Bind(1, why)
            .Bind(2, id)
            .Step();
    }
    PlanRecord p = in;
    p.session_id = session_id;
    p.created = Now();
    p.superseded = false;
    p.superseded_reason.clear();
    Stmt(db_,
         "INSERT INTO plans(session_id, plan_id, capture_hash, capture_dir, robot_pose, weights, "
         "plan_json, created, observed)"
         " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)")
        .Bind(1, session_id)
        .Bind(2, p.plan_id)
        .Bind(3, p.capture_hash)
        .Bind(4, p.capture_dir)
        .Bind(5, p.robot_pose)
        .Bind(6, p.weights)
        .Bind(7, p.plan_json)
        .Bind(8, p.created)
        .Bind(9, p.observed)
        .Step();
    p.id = sqlite3_last_insert_rowid(db_);
    AuditLocked("plan.add",
                nlohmann::json{{"plan", p.id}, {"session", session_id}, {"plan_id", p.plan_id}});
    tx.Commit();
    return p;
  }

  std::optional<PlanRecord> GetPlan(int64_t id) override {
    std::lock_guard<std::mutex> lock(mu_);
    return GetPlanLocked(id);
  }

  std::vector<PlanRecord> Plans(int64_t session_id) override {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<PlanRecord> out;
    Stmt s(db_, (std::string(kPlanCols) + " WHERE session_id=? ORDER BY id").c_str());
    s.Bind(1, session_id);
    while (s.Step()) out.push_back(ReadPlan(s));
    return out;
  }

  std::optional<PlanRecord> CurrentPlan(int64_t session_id) override {
    std::lock_guard<std::mutex> lock(mu_);
    Stmt s(db_, (std::string(kPlanCols) + " WHERE session_id=? ORDER BY id DESC LIMIT 1").c_str());
    s.Bind(1, session_id);
    if (!s.Step()) return std::nullopt;
    return ReadPlan(s);
  }

  DecisionOutcome Decide(const DecisionRecord& d) override {
    std::lock_guard<std::mutex> lock(mu_);
    using Refusal = DecisionOutcome::Refusal;
    auto refuse = [](Refusal why, std::string message) {
      DecisionOutcome out;
      out.refused = why;
      out.refusal = std::move(message);
      return out;
    };
    if (d.operator_name.empty()) return refuse(Refusal::kInvalid, "an operator name is required");
    Tx tx(this);
    const auto plan = GetPlanLocked(d.plan);
    if (!plan) return refuse(Refusal::kUnknownPlan, "unknown plan " + std::to_string(d.plan));
    if (auto replayed = ReplayedLocked(d)) return *replayed;
    const bool moves = MovesRobot(d.action);
    if (moves && plan->superseded)
      return refuse(Refusal::kNotCurrent, "plan " + std::to_string(d.plan) +
                                              " is no longer current: " + plan->superseded_reason +
                                              "; review the current plan before approving");
    if (d.action == DecisionAction::kApprove && !d.candidate_id)
      return refuse(Refusal::kInvalid, "approve needs a candidate id");
    if (d.action == DecisionAction::kOverride && !d.candidate_id && d.custom_pose.empty())
      return refuse(Refusal::kInvalid, "override needs a candidate id or a custom pose");
    if (!moves && d.reason.empty())
      return refuse(Refusal::kInvalid, std::string(ToString(d.action)) + " needs a reason");
    if (moves && d.request_id.empty()) {
      // A client that did not say which action this is (no request_id) and
      // repeats the latest decision exactly is re-sending it, not deciding
      // twice: the robot already has this goal.
      Stmt last(db_,
                (std::string(kDecisionCols) + " WHERE plan=? ORDER BY id DESC LIMIT 1").c_str());
      last.Bind(1, d.plan);
      if (last.Step()) {
        const DecisionRecord l = ReadDecision(last);
        if (l.action == d.action && l.operator_name == d.operator_name &&
            l.candidate_id == d.candidate_id && l.custom_pose == d.custom_pose &&
            l.goal == d.goal && l.reason == d.reason) {
          DecisionOutcome out;
          out.stored = out.already_stored = true;
          out.record = l;
          return out;
        }
      }
    }
    DecisionRecord r = d;
    r.time = Now();
    if (r.credential.empty()) r.credential = "unknown";
    Stmt ins(db_,
             "INSERT INTO decisions(plan, operator, time, action, candidate_id, custom_pose, "
             "reason, goal, credential, remote_addr, request_id, request)"
             " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    ins.Bind(1, r.plan)
        .Bind(2, r.operator_name)
        .Bind(3, r.time)
        .Bind(4, std::string(ToString(r.action)));
    if (r.candidate_id)
      ins.Bind(5, static_cast<int64_t>(*r.candidate_id));
    else
      ins.BindNull(5);
    ins.Bind(6, r.custom_pose)
        .Bind(7, r.reason)
        .Bind(8, r.goal)
        .Bind(9, r.credential)
        .Bind(10, r.remote_addr)
        .Bind(11, r.request_id)
        .Bind(12, r.request)
        .Step();
    r.id = sqlite3_last_insert_rowid(db_);
    nlohmann::json detail = {{"decision", r.id},
                             {"plan", r.plan},
                             {"operator", r.operator_name},
                             {"credential", r.credential},
                             {"remote_addr", r.remote_addr}};
    if (!r.request_id.empty()) detail["request_id"] = r.request_id;
    AuditLocked("decision." + std::string(ToString(r.action)), detail);
    tx.Commit();
    DecisionOutcome out;
    out.stored = true;
    out.record = r;
    return out;
  }

  std::optional<DecisionOutcome> Replayed(const DecisionRecord& d) override {
    std::lock_guard<std::mutex> lock(mu_);
    return ReplayedLocked(d);
  }

  std::vector<DecisionRecord> Decisions(int64_t plan) override {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<DecisionRecord> out;
    Stmt s(db_, (std::string(kDecisionCols) + " WHERE plan=? ORDER BY id").c_str());
    s.Bind(1, plan);
    while (s.Step()) out.push_back(ReadDecision(s));
    return out;
  }

  std::optional<DecisionRecord> GoalDecision(int64_t plan) override {
    std::lock_guard<std::mutex> lock(mu_);
    // GoalOf looks at the latest decision only, so that is all it is given.
    Stmt s(db_, (std::string(kDecisionCols) + " WHERE plan=? ORDER BY id DESC LIMIT 1").c_str());
    s.Bind(1, plan);
    std::vector<DecisionRecord> latest;
    if (s.Step()) latest.push_back(ReadDecision(s));
    return GoalOf(latest);
  }

  std::vector<nlohmann::json> Audit(int64_t limit) override {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<nlohmann::json> out;
    Stmt s(db_, "SELECT id, time, event, detail FROM audit ORDER BY id DESC LIMIT ?");
    s.Bind(1, limit);
    while (s.Step())
      out.push_back({{"id", s.Int(0)},
                     {"time", s.Real(1)},
                     {"event", s.Text(2)},
                     {"detail", nlohmann::json::parse(s.Text(3), nullptr, false)}});
    return out;
  }

 private:
  static constexpr const char* kPlanCols =
      "SELECT id, session_id, plan_id, capture_hash, capture_dir, robot_pose, weights, plan_json, "
      "created,"
      " superseded, superseded_reason, observed FROM plans";
  static constexpr const char* kDecisionCols =
      "SELECT id, plan, operator, time, action, candidate_id, custom_pose, reason, goal, "
      "credential, remote_addr, request_id, request FROM decisions";

  struct Tx {
    explicit Tx(SqliteStore* s) : store(s) { store->Exec("BEGIN IMMEDIATE"); }
    ~Tx() {
      if (!done) store->ExecNoThrow("ROLLBACK");
    }
    void Commit() {
      store->Exec("COMMIT");
      done = true;
    }
    SqliteStore* store;
    bool done = false;
  };

  void Exec(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string msg = err ? err : "unknown error";
      sqlite3_free(err);
      throw RuntimeError("sqlite: " + msg);
    }
  }
  void ExecNoThrow(const char* sql) { sqlite3_exec(db_, sql, nullptr, nullptr, nullptr); }

  // Columns added since the first schema; a database made before them gets
  // them, its rows with the default (decisions: "unknown": who decided was
  // not recorded; "": no request_id; plans: "": no observation recorded).
  void Migrate() {
    struct Column {
      const char* table;
      const char* name;
      const char* type;
    };
    static const std::vector<Column> kAdded = {
        {"decisions", "credential", "TEXT NOT NULL DEFAULT 'unknown'"},
        {"decisions", "remote_addr", "TEXT NOT NULL DEFAULT 'unknown'"},
        {"decisions", "request_id", "TEXT NOT NULL DEFAULT ''"},
        {"decisions", "request", "TEXT NOT NULL DEFAULT ''"},
        {"plans", "observed", "TEXT NOT NULL DEFAULT ''"},
    };
    auto missing = [this] {
      std::map<std::string, std::set<std::string>> have;
      for (const char* table : {"decisions", "plans"}) {
        Stmt s(db_, (std::string("PRAGMA table_info(") + table + ")").c_str());
        while (s.Step()) have[table].insert(s.Text(1));
      }
      std::vector<Column> out;
      for (const Column& column : kAdded)
        if (!have[column.table].count(column.name)) out.push_back(column);
      return out;
    };
    const char* kRequestIndex =
        "CREATE UNIQUE INDEX IF NOT EXISTS decisions_by_request ON decisions(request_id)"
        " WHERE request_id <> ''";
    if (missing().empty()) {
      Exec(kRequestIndex);
      return;
    }
    // Checked again under the write lock: another process may have migrated.
    Exec("BEGIN IMMEDIATE");
    try {
      for (const Column& c : missing())
        Exec((std::string("ALTER TABLE ") + c.table + " ADD COLUMN " + c.name + " " + c.type)
                 .c_str());
      Exec(kRequestIndex);
      Exec("COMMIT");
    } catch (...) {
      ExecNoThrow("ROLLBACK");
      throw;
    }
  }

  void AuditLocked(const std::string& event, const nlohmann::json& detail) {
    Stmt(db_, "INSERT INTO audit(time, event, detail) VALUES (?, ?, ?)")
        .Bind(1, Now())
        .Bind(2, event)
        .Bind(3, detail.dump())
        .Step();
  }

  static PlanRecord ReadPlan(Stmt& s) {
    PlanRecord p;
    p.id = s.Int(0);
    p.session_id = s.Int(1);
    p.plan_id = s.Text(2);
    p.capture_hash = s.Text(3);
    p.capture_dir = s.Text(4);
    p.robot_pose = s.Text(5);
    p.weights = s.Text(6);
    p.plan_json = s.Text(7);
    p.created = s.Real(8);
    p.superseded = s.Int(9) != 0;
    p.superseded_reason = s.Text(10);
    p.observed = s.Text(11);
    return p;
  }
  static DecisionRecord ReadDecision(Stmt& s) {
    DecisionRecord d;
    d.id = s.Int(0);
    d.plan = s.Int(1);
    d.operator_name = s.Text(2);
    d.time = s.Real(3);
    DecisionActionFromString(s.Text(4), &d.action);
    if (!s.IsNull(5)) d.candidate_id = static_cast<int>(s.Int(5));
    d.custom_pose = s.Text(6);
    d.reason = s.Text(7);
    d.goal = s.Text(8);
    d.credential = s.Text(9);
    d.remote_addr = s.Text(10);
    d.request_id = s.Text(11);
    d.request = s.Text(12);
    return d;
  }

  std::optional<DecisionOutcome> ReplayedLocked(const DecisionRecord& d) {
    if (d.request_id.empty()) return std::nullopt;
    Stmt s(db_, (std::string(kDecisionCols) + " WHERE request_id=?").c_str());
    s.Bind(1, d.request_id);
    if (!s.Step()) return std::nullopt;
    DecisionOutcome out;
    out.record = ReadDecision(s);
    if (out.record.plan == d.plan && out.record.request == d.request) {
      out.stored = out.already_stored = true;
    } else {
      out.refused = DecisionOutcome::Refusal::kRequestIdReused;
      out.refusal = "request_id '" + d.request_id + "' is already stored with decision " +
                    std::to_string(out.record.id) + " (" + ToString(out.record.action) +
                    " on plan " + std::to_string(out.record.plan) +
                    "), a different request; a new decision needs a new request_id";
    }
    return out;
  }
  std::optional<PlanRecord> GetPlanLocked(int64_t id) {
    Stmt s(db_, (std::string(kPlanCols) + " WHERE id=?").c_str());
    s.Bind(1, id);
    if (!s.Step()) return std::nullopt;
    return ReadPlan(s);
  }

  sqlite3* db_ = nullptr;
  std::mutex mu_;
};

}  // namespace

std::unique_ptr<SessionStore> OpenSqliteSessionStore(const std::string& path) {
  return std::make_unique<SqliteStore>(path);
}

}  // namespace oanbv
