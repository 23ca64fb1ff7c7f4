#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <sqlite3.h>

#include <filesystem>

#include "core/geometry/error.h"
#include "sessions/html_report.h"
#include "sessions/session_store.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

PlanRecord MakePlan(const std::string& capture_hash, const std::string& pose) {
  PlanRecord p;
  p.plan_id = "plan-" + capture_hash + pose;
  p.capture_hash = capture_hash;
  p.capture_dir = "/captures/" + capture_hash;
  p.robot_pose = pose;
  p.weights = R"({"w_v":0.03,"w_a":0.14,"w_o":0.83})";
  p.plan_json = "{}";
  return p;
}

DecisionRecord Approve(int64_t plan, int candidate) {
  DecisionRecord d;
  d.plan = plan;
  d.operator_name = "medic-1";
  d.action = DecisionAction::kApprove;
  d.candidate_id = candidate;
  d.goal = R"({"x":1})";
  return d;
}

TEST(SessionStore, MissionsSessionsPlansAndDecisions) {
  const std::string db = test::TempDir() + "/s.db";
  auto store = OpenSqliteSessionStore(db);
  const auto m = store->CreateMission("rubble-field-A");
  const auto s = store->CreateSession(m.id, "person-1");
  const auto p = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  EXPECT_FALSE(p.superseded);
  const auto out = store->Decide(Approve(p.id, 7));
  ASSERT_TRUE(out.stored) << out.refusal;
  EXPECT_EQ(store->Decisions(p.id).size(), 1u);
  const auto goal = store->GoalDecision(p.id);
  ASSERT_TRUE(goal);
  EXPECT_EQ(*goal->candidate_id, 7);
  EXPECT_EQ(goal->operator_name, "medic-1");
  EXPECT_EQ(store->Missions().size(), 1u);
  EXPECT_EQ(store->Sessions(m.id).size(), 1u);
  EXPECT_GE(store->Audit(100).size(), 4u);
}

TEST(SessionStore, StaleApprovalIsRefusedWithTheReason) {
  auto store = OpenSqliteSessionStore(test::TempDir() + "/s.db");
  const auto s = store->CreateSession(store->CreateMission("m").id, "s");
  const auto old_plan = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  const auto new_plan = store->AddPlan(s.id, MakePlan("c2", "[1]"));
  const auto refused = store->Decide(Approve(old_plan.id, 3));
  EXPECT_FALSE(refused.stored);
  EXPECT_NE(refused.refusal.find("no longer current"), std::string::npos);
  EXPECT_NE(refused.refusal.find("newer capture"), std::string::npos);
  EXPECT_NE(refused.refusal.find("robot pose"), std::string::npos);
  EXPECT_TRUE(store->Decisions(old_plan.id).empty());
  // A reject of an old plan is still recorded (it moves nothing).
  DecisionRecord reject;
  reject.plan = old_plan.id;
  reject.operator_name = "medic-1";
  reject.action = DecisionAction::kReject;
  reject.reason = "wrong person";
  EXPECT_TRUE(store->Decide(reject).stored);
  EXPECT_TRUE(store->Decide(Approve(new_plan.id, 3)).stored);
  EXPECT_EQ(store->CurrentPlan(s.id)->id, new_plan.id);
}

TEST(SessionStore, BadDecisionsChangeNothing) {
  auto store = OpenSqliteSessionStore(test::TempDir() + "/s.db");
  const auto s = store->CreateSession(store->CreateMission("m").id, "s");
  const auto p = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  const size_t audit = store->Audit(1000).size();
  EXPECT_FALSE(store->Decide(Approve(p.id + 99, 1)).stored);  // unknown plan
  DecisionRecord no_name = Approve(p.id, 1);
  no_name.operator_name.clear();
  EXPECT_FALSE(store->Decide(no_name).stored);
  DecisionRecord no_candidate = Approve(p.id, 1);
  no_candidate.candidate_id.reset();
  EXPECT_FALSE(store->Decide(no_candidate).stored);
  DecisionRecord reject;
  reject.plan = p.id;
  reject.operator_name = "x";
  reject.action = DecisionAction::kReject;  // without a reason
  EXPECT_FALSE(store->Decide(reject).stored);
  EXPECT_TRUE(store->Decisions(p.id).empty());
  EXPECT_EQ(store->Audit(1000).size(), audit);
  EXPECT_THROW(store->CreateSession(12345, "s"), InputError);
  EXPECT_THROW(store->AddPlan(999, MakePlan("c", "p")), InputError);
}

TEST(SessionStore, ReopenKeepsEverything) {
  const std::string db = test::TempDir() + "/s.db";
  int64_t plan = 0;
  {
    auto store = OpenSqliteSessionStore(db);
    const auto s = store->CreateSession(store->CreateMission("m").id, "s");
    plan = store->AddPlan(s.id, MakePlan("c1", "[0]")).id;
    ASSERT_TRUE(store->Decide(Approve(plan, 2)).stored);
  }
  auto store = OpenSqliteSessionStore(db);
  EXPECT_EQ(store->Decisions(plan).size(), 1u);
  EXPECT_EQ(store->GetPlan(plan)->capture_hash, "c1");
}

TEST(SessionStore, NotADatabaseIsAClearError) {
  const std::string path = test::TempDir() + "/junk.db";
  test::WriteText(path, std::string(4096, 'x'));
  try {
    OpenSqliteSessionStore(path);
    FAIL() << "opened a junk file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("junk.db"), std::string::npos);
  }
}

// kill -9 in the middle of writing: every decision the child acknowledged
// (after Decide returned) must be in the database afterwards.
TEST(SessionStore, KillNineLosesNothingAcknowledged) {
  const std::string db = test::TempDir() + "/s.db";
  int64_t plan = 0;
  {
    auto store = OpenSqliteSessionStore(db);
    const auto s = store->CreateSession(store->CreateMission("m").id, "s");
    plan = store->AddPlan(s.id, MakePlan("c1", "[0]")).id;
  }
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(fds[0]);
    auto store = OpenSqliteSessionStore(db);
    for (int i = 0;; ++i) {
      if (!store->Decide(Approve(plan, i)).stored) _exit(3);
      const int32_t ack = i;
      if (write(fds[1], &ack, sizeof ack) != sizeof ack) _exit(4);
    }
  }
  close(fds[1]);
  int32_t last = -1, v = 0;
  while (last < 60 && read(fds[0], &v, sizeof v) == sizeof v) last = v;
  kill(child, SIGKILL);
  while (read(fds[0], &v, sizeof v) == sizeof v) last = v;  // acks written before the kill
  close(fds[0]);
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  auto store = OpenSqliteSessionStore(db);
  const auto decisions = store->Decisions(plan);
  ASSERT_GE(static_cast<int64_t>(decisions.size()), last + 1);
  for (int i = 0; i <= last; ++i) EXPECT_EQ(*decisions[i].candidate_id, i);
}

TEST(SessionStore, DecisionsKeepTheCredentialAndTheAddress) {
  auto store = OpenSqliteSessionStore(test::TempDir("who") + "/s.db");
  const auto m = store->CreateMission("m");
  const auto s = store->CreateSession(m.id, "s");
  const auto p = store->AddPlan(s.id, MakePlan("cap", "pose"));
  DecisionRecord d = Approve(p.id, 1);
  d.credential = "token:0bc2893d";
  d.remote_addr = "192.168.1.20";
  ASSERT_TRUE(store->Decide(d).stored);
  DecisionRecord unnamed = Approve(p.id, 2);
  ASSERT_TRUE(store->Decide(unnamed).stored);
  const auto ds = store->Decisions(p.id);
  ASSERT_EQ(ds.size(), 2u);
  EXPECT_EQ(ds[0].credential, "token:0bc2893d");
  EXPECT_EQ(ds[0].remote_addr, "192.168.1.20");
  EXPECT_EQ(ds[1].credential, "unknown") << "a decision that does not say is stored as unknown";
  EXPECT_EQ(store->Audit(1)[0]["detail"]["credential"], "unknown");
}

// A database made before decisions recorded who made them and plans their
// capture's view: its decisions read as "unknown", its plans have no
// observation, and new ones store the credential, address and observation.
TEST(SessionStore, AnOlderDatabaseIsMigrated) {
  const std::string db = test::TempDir("migrate") + "/old.db";
  {
    sqlite3* h = nullptr;
    ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
    const char* old_schema = R"sql(
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE missions (id INTEGER PRIMARY KEY, name TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE sessions (id INTEGER PRIMARY KEY, mission_id INTEGER NOT NULL REFERENCES missions(id),
  name TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE plans (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
  plan_id TEXT NOT NULL, capture_hash TEXT NOT NULL, capture_dir TEXT NOT NULL,
  robot_pose TEXT NOT NULL, weights TEXT NOT NULL, plan_json TEXT NOT NULL,
  created REAL NOT NULL, superseded INTEGER NOT NULL DEFAULT 0,
  superseded_reason TEXT NOT NULL DEFAULT '');
CREATE TABLE decisions (id INTEGER PRIMARY KEY, plan INTEGER NOT NULL REFERENCES plans(id),
  operator TEXT NOT NULL, time REAL NOT NULL, action TEXT NOT NULL,
  candidate_id INTEGER, custom_pose TEXT NOT NULL DEFAULT '', reason TEXT NOT NULL DEFAULT '',
  goal TEXT NOT NULL DEFAULT '');
CREATE TABLE audit (id INTEGER PRIMARY KEY, time REAL NOT NULL, event TEXT NOT NULL, detail TEXT NOT NULL);
INSERT INTO meta VALUES ('schema', 'oanbv-sessions-1');
INSERT INTO missions VALUES (1, 'm', 1.0);
INSERT INTO sessions VALUES (1, 1, 's', 1.0);
INSERT INTO plans(id, session_id, plan_id, capture_hash, capture_dir, robot_pose, weights,
  plan_json, created) VALUES (1, 1, 'p', 'c', '/c', '[]', '{}', '{}', 1.0);
INSERT INTO decisions(id, plan, operator, time, action, candidate_id, goal)
  VALUES (1, 1, 'old-operator', 2.0, 'approve', 3, '{}');
)sql";
    ASSERT_EQ(sqlite3_exec(h, old_schema, nullptr, nullptr, nullptr), SQLITE_OK)
        << sqlite3_errmsg(h);
    sqlite3_close(h);
  }
  for (int open = 0; open < 2; ++open) {  // the second open finds it migrated
    auto store = OpenSqliteSessionStore(db);
    const auto ds = store->Decisions(1);
    ASSERT_GE(ds.size(), 1u);
    EXPECT_EQ(ds[0].operator_name, "old-operator");
    EXPECT_EQ(ds[0].credential, "unknown");
    EXPECT_EQ(ds[0].remote_addr, "unknown");
    EXPECT_EQ(ds[0].request_id, "");
    ASSERT_TRUE(store->GetPlan(1));
    EXPECT_EQ(store->GetPlan(1)->observed, "") << "an older plan has no observation recorded";
    DecisionRecord d;
    d.plan = 1;
    d.operator_name = "new-operator";
    d.action = DecisionAction::kReject;
    d.reason = "r";
    d.credential = "terminal";
    d.request_id = "after-migration";
    d.request = "{}";
    if (open == 0) {
      ASSERT_TRUE(store->Decide(d).stored);
      PlanRecord later = MakePlan("c2", "[1]");
      later.observed = R"({"n_m":10})";
      EXPECT_EQ(store->AddPlan(1, later).observed, later.observed);
    } else {
      EXPECT_EQ(store->Plans(1).back().observed, R"({"n_m":10})") << "stored after the migration";
      ASSERT_EQ(ds.size(), 2u);
      EXPECT_EQ(ds[1].credential, "terminal");
      EXPECT_EQ(ds[1].remote_addr, "");
      EXPECT_EQ(ds[1].request_id, "after-migration");
      EXPECT_TRUE(store->Decide(d).already_stored) << "the request_id is found after a reopen";
    }
  }
}

DecisionRecord Withdraw(int64_t plan, DecisionAction action, const std::string& reason) {
  DecisionRecord d;
  d.plan = plan;
  d.operator_name = "medic-2";
  d.action = action;
  d.reason = reason;
  return d;
}

// The goal is the latest decision when it moves the robot: a reject or
// replan withdraws it, a later approve or override makes a new one.
TEST(SessionStore, ARejectOrReplanWithdrawsTheGoal) {
  auto store = OpenSqliteSessionStore(test::TempDir("goal") + "/s.db");
  const auto s = store->CreateSession(store->CreateMission("m").id, "s");
  const auto p = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  EXPECT_FALSE(store->GoalDecision(p.id));
  const auto approved = store->Decide(Approve(p.id, 4));
  ASSERT_TRUE(approved.stored);
  EXPECT_EQ(store->GoalDecision(p.id)->id, approved.record.id);
  DecisionRecord override = Approve(p.id, 6);
  override.action = DecisionAction::kOverride;
  const auto overridden = store->Decide(override);
  ASSERT_TRUE(overridden.stored);
  EXPECT_EQ(store->GoalDecision(p.id)->id, overridden.record.id);
  ASSERT_TRUE(store->Decide(Withdraw(p.id, DecisionAction::kReject, "wrong person")).stored);
  EXPECT_FALSE(store->GoalDecision(p.id)) << "a rejected plan still has a goal";
  EXPECT_FALSE(GoalOf(store->Decisions(p.id)));
  const auto again = store->Decide(Approve(p.id, 4));
  ASSERT_TRUE(again.stored);
  EXPECT_FALSE(again.already_stored) << "an approval after a reject is a new decision";
  EXPECT_EQ(store->GoalDecision(p.id)->id, again.record.id);
  ASSERT_TRUE(store->Decide(Withdraw(p.id, DecisionAction::kReplan, "robot slipped")).stored);
  EXPECT_FALSE(store->GoalDecision(p.id));
  EXPECT_EQ(store->Decisions(p.id).size(), 5u);
}

TEST(SessionStore, GoalOfIsTheLatestDecisionWhenItMovesTheRobot) {
  EXPECT_FALSE(GoalOf({}));
  const DecisionRecord a = Approve(1, 2);
  const DecisionRecord r = Withdraw(1, DecisionAction::kReject, "no");
  EXPECT_EQ(GoalOf({a})->candidate_id, 2);
  EXPECT_FALSE(GoalOf({a, r}));
  EXPECT_EQ(GoalOf({r, a})->candidate_id, 2);
  EXPECT_TRUE(MovesRobot(DecisionAction::kOverride));
  EXPECT_FALSE(MovesRobot(DecisionAction::kReplan));
}

TEST(SessionStore, ARequestIdIsStoredOnce) {
  auto store = OpenSqliteSessionStore(test::TempDir("rid") + "/s.db");
  const auto s = store->CreateSession(store->CreateMission("m").id, "s");
  const auto p = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  DecisionRecord d = Approve(p.id, 3);
  d.request_id = "page-1";
  d.request = R"({"action":"approve","candidate_id":3})";
  const auto first = store->Decide(d);
  ASSERT_TRUE(first.stored) << first.refusal;
  EXPECT_FALSE(first.already_stored);
  const size_t audit = store->Audit(1000).size();
  const auto again = store->Decide(d);
  ASSERT_TRUE(again.stored);
  EXPECT_TRUE(again.already_stored);
  EXPECT_EQ(again.record.id, first.record.id);
  EXPECT_EQ(again.record.request_id, "page-1");
  const auto replayed = store->Replayed(d);
  ASSERT_TRUE(replayed);
  EXPECT_TRUE(replayed->already_stored);
  EXPECT_EQ(replayed->record.id, first.record.id);
  // The same id with another request is refused, whatever else it says.
  DecisionRecord other = d;
  other.request = R"({"action":"approve","candidate_id":4})";
  other.candidate_id = 4;
  const auto refused = store->Decide(other);
  EXPECT_FALSE(refused.stored);
  EXPECT_EQ(refused.refused, DecisionOutcome::Refusal::kRequestIdReused);
  EXPECT_NE(refused.refusal.find("page-1"), std::string::npos) << refused.refusal;
  // A re-send after the plan was superseded is still the stored decision.
  store->AddPlan(s.id, MakePlan("c2", "[1]"));
  const auto late = store->Decide(d);
  EXPECT_TRUE(late.already_stored) << late.refusal;
  EXPECT_EQ(late.record.id, first.record.id);
  DecisionRecord fresh = Approve(p.id, 3);
  fresh.request_id = "page-2";
  EXPECT_EQ(store->Decide(fresh).refused, DecisionOutcome::Refusal::kNotCurrent);
  EXPECT_EQ(store->Decisions(p.id).size(), 1u);
  EXPECT_FALSE(store->Replayed(fresh)) << "a refused request stores no request_id";
  EXPECT_EQ(store->Audit(1000).size(), audit + 1) << "only the new plan was written";
}

TEST(SessionStore, AnIdenticalApprovalWithoutARequestIdIsNotStoredTwice) {
  auto store = OpenSqliteSessionStore(test::TempDir("same") + "/s.db");
  const auto s = store->CreateSession(store->CreateMission("m").id, "s");
  const auto p = store->AddPlan(s.id, MakePlan("c1", "[0]"));
  const auto first = store->Decide(Approve(p.id, 3));
  const auto second = store->Decide(Approve(p.id, 3));
  ASSERT_TRUE(second.stored);
  EXPECT_TRUE(second.already_stored);
  EXPECT_EQ(second.record.id, first.record.id);
  EXPECT_EQ(store->Decisions(p.id).size(), 1u);
  DecisionRecord other_operator = Approve(p.id, 3);
  other_operator.operator_name = "medic-2";
  EXPECT_FALSE(store->Decide(other_operator).already_stored);
  EXPECT_FALSE(store->Decide(Approve(p.id, 5)).already_stored);
  ASSERT_TRUE(store->Decide(Withdraw(p.id, DecisionAction::kReject, "no")).stored);
  EXPECT_FALSE(store->Decide(Approve(p.id, 5)).already_stored) << "the latest is the reject";
  // A client that names its action (request_id) is never merged with another.
  DecisionRecord named = Approve(p.id, 5);
  named.request_id = "n-1";
  EXPECT_FALSE(store->Decide(named).already_stored);
  // Rejects are records of what was said, each stored.
  EXPECT_FALSE(store->Decide(Withdraw(p.id, DecisionAction::kReject, "no")).already_stored);
  EXPECT_FALSE(store->Decide(Withdraw(p.id, DecisionAction::kReject, "no")).already_stored);
  EXPECT_EQ(store->Decisions(p.id).size(), 8u);
}

TEST(HtmlReport, Base64AndEscaping) {
  EXPECT_EQ(Base64(""), "");
  EXPECT_EQ(Base64("f"), "Zg==");
  EXPECT_EQ(Base64("fo"), "Zm8=");
  EXPECT_EQ(Base64("foo"), "Zm9v");
  EXPECT_EQ(Base64("foobar"), "Zm9vYmFy");
  EXPECT_EQ(HtmlEscape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
}

}  // namespace
}  // namespace oanbv
