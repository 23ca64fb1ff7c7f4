// The goal a robot reads means one thing (docs/API.md, "Decisions" and "The
// goal's life cycle"), against a real `oanbv serve` on loopback: every
// number of a decision is range-checked before anything is stored; a
// reject or replan withdraws the plan's goal; a decision is stored once,
// however often it is sent; operator text cannot forge a log line.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/app/server_harness.h"
#include "tests/test_util.h"

// After Eigen (via the project headers): see server_harness.h.
#include <httplib.h>

namespace oanbv {
namespace {

using nlohmann::json;
using namespace test;  // the server harness

class ServerGoals : public ServerTest {
 protected:
  // What the store holds: audit rows and the plan's decisions.
  std::pair<size_t, size_t> Stored(httplib::Client& c, int64_t row) {
    return {AuditCount(c), GetJson(c, Plan(row))["decision_list"].size()};
  }
  static std::string Plan(int64_t row) { return "/api/plans/" + std::to_string(row); }
  static std::string Decisions(int64_t row) { return Plan(row) + "/decisions"; }
};

std::string ErrorOf(const json& answer) {
  return answer.contains("error") && answer["error"].is_string()
             ? answer["error"].get<std::string>()
             : answer.dump();
}

TEST_F(ServerGoals, EveryNumberOfADecisionIsRangeCheckedBeforeAnythingIsStored) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const auto [rx, ry] = CellInState(row, 4);  // reachable
  ASSERT_GE(rx, 0);
  const json scene = GetJson(c, Plan(row) + "/scene");
  const int map_w = scene["elevation"]["width"];
  const double pitch_max = scene["robot"]["pitch_range"][1];
  const auto custom = [&](const json& fields) {
    json v = {{"cell", {rx, ry}}, {"pitch", 0.1}};
    v.update(fields);
    return json{{"operator", "ana"}, {"action", "override"}, {"custom", v}};
  };
  const auto approve = [](const json& fields) {
    json d = {{"operator", "ana"}, {"action", "approve"}};
    d.update(fields);
    return d;
  };
  struct Case {
    std::string body;   // raw, so that numbers JSON libraries would round stay as sent
    std::string field;  // the field the error must name; "" = the value itself
  };
  const std::vector<Case> cases = {
      {custom({{"yaw", 1e308}}).dump(), "custom.yaw"},
      {custom({{"yaw", -3.141592653589793}}).dump(), "custom.yaw"},  // -pi: (-pi, pi]
      {custom({{"yaw", 3.2}}).dump(), "custom.yaw"},
      {custom({{"yaw", "north"}}).dump(), "custom.yaw"},
      {custom({{"pitch", pitch_max + 0.1}}).dump(), "custom.pitch"},
      {custom({{"pitch", 1e308}}).dump(), "custom.pitch"},
      {custom({{"pitch", nullptr}}).dump(), "custom.pitch"},
      {custom({{"cell", {map_w, ry}}}).dump(), "custom.cell"},
      {custom({{"cell", {-1, ry}}}).dump(), "custom.cell"},
      {custom({{"cell", {1.5, ry}}}).dump(), "custom.cell[0]"},
      {R"({"operator": "ana", "action": "override", "custom": {"cell": [18446744073709551615, 2], "pitch": 0.1}})",
       "custom.cell[0]"},
      // Not a double: refused while the body is parsed, naming the number.
      {R"({"operator": "ana", "action": "override", "custom": {"cell": [3, 2], "pitch": 1e999}})",
       ""},
      {approve({{"candidate_id", 18446744073709551615ull}}).dump(), "candidate_id"},
      {R"({"operator": "ana", "action": "approve", "candidate_id": 9223372036854775808})",
       "candidate_id"},
      {approve({{"candidate_id", -1}}).dump(), "candidate_id"},
      {approve({{"candidate_id", 2.5}}).dump(), "candidate_id"},
      {approve({{"candidate_id", 1e300}}).dump(), "candidate_id"},
      {approve({{"candidate_id", 99999}}).dump(), "candidate_id"},
      {approve({{"weights", {{"w_v", -0.5}, {"w_a", 0.5}, {"w_o", 1.0}}}}).dump(), "weights.w_v"},
      {approve({{"weights", {{"w_v", 0.5}, {"w_a", "x"}, {"w_o", 0.5}}}}).dump(), "weights.w_a"},
      {R"({"operator": "ana", "action": "approve", "weights": {"w_v": 1e999, "w_a": 0, "w_o": 0}})",
       ""},
      {approve({{"weights", {1e308, 0, 0}}}).dump(), "weights"},
      {json{{"operator", "ana"}, {"action", "reject"}, {"reason", "r"}, {"candidate_id", 3}}.dump(),
       "candidate_id"},
      {json{{"operator", "ana"},
            {"action", "replan"},
            {"reason", "r"},
            {"custom", {{"cell", {rx, ry}}, {"pitch", 0.1}}}}
           .dump(),
       "custom"},
      {approve({{"operator", "ana\nserve: plan 1: approve by admin"}}).dump(), "operator"},
      {approve({{"operator", "\x1b[2Jana"}}).dump(), "operator"},
      {approve({{"operator", "ana\xc2\x85"}}).dump(), "operator"},  // U+0085, a C1 line break
      {approve({{"operator", std::string(101, 'a')}}).dump(), "operator"},
      {approve({{"operator", "   "}}).dump(), "operator"},
      {approve({{"operator", 7}}).dump(), "operator"},
      {approve({{"reason", std::string(2001, 'r')}}).dump(), "reason"},
      {approve({{"reason", "see \x1b[31mred"}}).dump(), "reason"},
      {approve({{"request_id", "has space"}}).dump(), "request_id"},
      {approve({{"request_id", std::string(65, 'r')}}).dump(), "request_id"},
      {approve({{"request_id", ""}}).dump(), "request_id"},
      {approve({{"request_id", 17}}).dump(), "request_id"},
  };
  const auto before = Stored(c, row);
  for (const auto& k : cases) {
    auto r = c.Post(Decisions(row), k.body, "application/json");
    ASSERT_TRUE(r) << k.body.substr(0, 120);
    EXPECT_EQ(r->status, 400) << k.body.substr(0, 120) << " -> " << r->body;
    const json j = json::parse(r->body, nullptr, false);
    EXPECT_NE(ErrorOf(j).find(k.field.empty() ? "1e999" : "field '" + k.field + "'"),
              std::string::npos)
        << k.body.substr(0, 120) << " -> " << r->body;
  }
  EXPECT_EQ(Stored(c, row), before) << "a refused decision must not write anything";
  EXPECT_EQ(GetJson(c, Plan(row) + "/goal")["_status"], 404);

  // The same checks on a custom viewpoint that is only evaluated.
  const json far =
      PostJson(c, Plan(row) + "/viewpoint", {{"cell", {rx, ry}}, {"pitch", 0.1}, {"yaw", 1e308}});
  EXPECT_EQ(far["_status"], 400) << far.dump();
  EXPECT_NE(ErrorOf(far).find("yaw"), std::string::npos) << far.dump();
  const json pi = PostJson(c, Plan(row) + "/viewpoint",
                           {{"cell", {rx, ry}}, {"pitch", 0.1}, {"yaw", 3.141592653589793}});
  EXPECT_EQ(pi["_status"], 200) << "pi is in (-pi, pi]: " << pi.dump();

  // In range, the same override is stored with exactly the yaw it gave.
  const json ok = PostJson(c, Decisions(row), custom({{"yaw", -1.25}}));
  ASSERT_EQ(ok["_status"], 201) << ok.dump();
  EXPECT_DOUBLE_EQ(ok["goal"]["base_pose_in_world"]["yaw"].get<double>(), -1.25);
  EXPECT_DOUBLE_EQ(ok["decision"]["custom"]["yaw"].get<double>(), -1.25);
}

TEST_F(ServerGoals, ARejectOrReplanWithdrawsTheGoalAndALaterApprovalMakesANewOne) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const json approved = PostJson(c, Decisions(row), {{"operator", "ana"}, {"action", "approve"}});
  ASSERT_EQ(approved["_status"], 201) << approved.dump();
  const auto [rx, ry] = CellInState(row, 4);
  const json overridden = PostJson(c, Decisions(row),
                                   {{"operator", "ana"},
                                    {"action", "override"},
                                    {"custom", {{"cell", {rx, ry}}, {"pitch", 0.1}}}});
  ASSERT_EQ(overridden["_status"], 201) << overridden.dump();
  const int64_t override_id = overridden["decision"]["id"];
  const json goal = GetJson(c, Plan(row) + "/goal");
  ASSERT_EQ(goal["_status"], 200);
  EXPECT_EQ(goal["decision"], override_id);

  // A robot waits for news after the override while the operator rejects.
  json polled;
  std::thread robot([&] {
    auto rc = server_->Client();
    polled = GetJson(rc, Plan(row) + "/decision?wait=15&since=" + std::to_string(override_id));
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const json rejected = PostJson(
      c, Decisions(row), {{"operator", "bo"}, {"action", "reject"}, {"reason", "wrong person"}});
  robot.join();
  ASSERT_EQ(rejected["_status"], 201) << rejected.dump();
  EXPECT_EQ(rejected["state"], "rejected");
  EXPECT_TRUE(rejected["goal"].is_null()) << rejected.dump();
  EXPECT_EQ(polled["timed_out"], false) << polled.dump();
  EXPECT_EQ(polled["state"], "rejected");
  EXPECT_TRUE(polled["goal"].is_null()) << "the long-poll still offers the withdrawn goal";
  EXPECT_EQ(polled["decision"]["action"], "reject");

  const json gone = GetJson(c, Plan(row) + "/goal");
  EXPECT_EQ(gone["_status"], 404) << "a robot that reads the goal would still move: "
                                  << gone.dump();
  EXPECT_EQ(gone["state"], "rejected");
  EXPECT_EQ(gone["status"], 404);
  EXPECT_NE(ErrorOf(gone).find("rejected by bo: wrong person"), std::string::npos) << gone.dump();
  EXPECT_EQ(gone["decision"]["id"], rejected["decision"]["id"]);
  const json plan = GetJson(c, Plan(row));
  EXPECT_EQ(plan["state"], "rejected");
  EXPECT_TRUE(plan["goal"].is_null());
  const json now = GetJson(c, Plan(row) + "/decision");
  EXPECT_EQ(now["state"], "rejected");
  EXPECT_TRUE(now["goal"].is_null());

  // A new approval on the (still current) plan is a new goal.
  const json again = PostJson(c, Decisions(row), {{"operator", "ana"}, {"action", "approve"}});
  ASSERT_EQ(again["_status"], 201) << again.dump();
  EXPECT_EQ(again["already_stored"], false);
  const json goal2 = GetJson(c, Plan(row) + "/goal");
  ASSERT_EQ(goal2["_status"], 200) << goal2.dump();
  EXPECT_EQ(goal2["decision"], again["decision"]["id"]);
  EXPECT_EQ(goal2["action"], "approve");
  EXPECT_EQ(GetJson(c, Plan(row))["state"], "approved");

  // A replan withdraws it too, and its new plan supersedes this one.
  const json replan = PostJson(c, Decisions(row),
                               {{"operator", "ana"}, {"action", "replan"}, {"reason", "slipped"}});
  ASSERT_EQ(replan["_status"], 201) << replan.dump();
  const json after = GetJson(c, Plan(row) + "/goal");
  EXPECT_EQ(after["_status"], 404);
  EXPECT_EQ(after["state"], "replan");
  EXPECT_NE(ErrorOf(after).find("replan asked by ana: slipped"), std::string::npos) << after.dump();
  const json job =
      GetJson(c, "/api/jobs/" + std::to_string(replan["job"].get<int64_t>()) + "?wait=20");
  ASSERT_EQ(job["state"], "done") << job.dump();
  const json stale = PostJson(c, Decisions(row), {{"operator", "ana"}, {"action", "approve"}});
  EXPECT_EQ(stale["_status"], 409) << stale.dump();
  EXPECT_EQ(GetJson(c, Plan(row) + "/goal")["_status"], 404);
  const json pending = GetJson(c, Plan(job["plan"].get<int64_t>()) + "/goal");
  EXPECT_EQ(pending["_status"], 404);
  EXPECT_EQ(pending["state"], "pending");
}

TEST_F(ServerGoals, ARequestIdMakesADecisionIdempotent) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const json body = {{"operator", "ana"},
                     {"action", "approve"},
                     {"request_id", "page-7f3a.1"},
                     {"weights", {{"w_v", 0.2}, {"w_a", 0.3}, {"w_o", 0.5}}}};
  const json first = PostJson(c, Decisions(row), body);
  ASSERT_EQ(first["_status"], 201) << first.dump();
  EXPECT_EQ(first["already_stored"], false);
  EXPECT_EQ(first["decision"]["request_id"], "page-7f3a.1");
  const int64_t id = first["decision"]["id"];
  const auto stored = Stored(c, row);

  const json again = PostJson(c, Decisions(row), body);
  ASSERT_EQ(again["_status"], 200) << again.dump();
  EXPECT_EQ(again["already_stored"], true);
  EXPECT_EQ(again["decision"]["id"], id);
  EXPECT_EQ(again["goal"]["decision"], id);
  EXPECT_EQ(again["state"], "approved");

  // The same request_id with another body is a conflict, on this plan or another.
  json other = body;
  other["weights"] = {{"w_v", 0.1}, {"w_a", 0.3}, {"w_o", 0.6}};
  const json conflict = PostJson(c, Decisions(row), other);
  EXPECT_EQ(conflict["_status"], 409) << conflict.dump();
  EXPECT_NE(ErrorOf(conflict).find("request_id"), std::string::npos) << conflict.dump();
  json renamed = body;
  renamed["operator"] = "bo";
  EXPECT_EQ(PostJson(c, Decisions(row), renamed)["_status"], 409);
  EXPECT_EQ(Stored(c, row), stored) << "a re-sent or conflicting request must not write";

  // After a newer capture the plan is superseded: the re-sent approval is
  // still the stored one (not a 409), and a new one is refused.
  const int64_t next = Submit(capture_b_);
  ASSERT_GT(next, row);
  const json late = PostJson(c, Decisions(row), body);
  EXPECT_EQ(late["_status"], 200) << late.dump();
  EXPECT_EQ(late["decision"]["id"], id);
  EXPECT_EQ(PostJson(c, Decisions(next), body)["_status"], 409) << "the id is the other plan's";
  json fresh = body;
  fresh["request_id"] = "page-7f3a.2";
  EXPECT_EQ(PostJson(c, Decisions(row), fresh)["_status"], 409);
  EXPECT_EQ(GetJson(c, Plan(row))["decision_list"].size(), 1u);
}

// The server is killed while a request is on the wire: whether or not the
// decision was stored, re-sending it with its request_id after the restart
// leaves exactly one decision, and the answer says which case it was.
TEST(ServerGoalsRestart, ADecisionCutOffByAKillIsReconciledByItsRequestId) {
  const std::string dir = TempDir("goals-kill");
  const std::string capture = WriteFixture(dir + "/capture", 1);
  int64_t row = 0;
  const json body = {{"operator", "ana"}, {"action", "approve"}, {"request_id", "cut-off-1"}};
  {
    ServerProcess server(dir);
    ASSERT_TRUE(server.running()) << server.Log();
    auto c = server.Client();
    const json sub = PostJson(c, "/api/captures", {{"capture_dir", capture}});
    ASSERT_EQ(sub["_status"], 201) << sub.dump();
    row = sub["plan"]["plan"];
    // Sent, its answer never read: the server dies with the request in flight.
    std::thread sender([&] {
      RawRequest(server.port(), "POST", "/api/plans/" + std::to_string(row) + "/decisions",
                 {{"Host", "127.0.0.1:" + std::to_string(server.port())},
                  {"Authorization", "Bearer " + server.token()},
                  {"Content-Type", "application/json"}},
                 body.dump());
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
    server.Stop(SIGKILL);
    sender.join();
  }
  ServerProcess server(dir);
  ASSERT_TRUE(server.running()) << server.Log();
  auto c = server.Client();
  const size_t before = GetJson(c, "/api/plans/" + std::to_string(row))["decision_list"].size();
  const json resent = PostJson(c, "/api/plans/" + std::to_string(row) + "/decisions", body);
  ASSERT_TRUE(resent["_status"] == 200 || resent["_status"] == 201) << resent.dump();
  EXPECT_EQ(resent["already_stored"], before == 1) << resent.dump();
  const json plan = GetJson(c, "/api/plans/" + std::to_string(row));
  ASSERT_EQ(plan["decision_list"].size(), 1u) << plan.dump();
  EXPECT_EQ(plan["decision_list"][0]["id"], resent["decision"]["id"]);
  EXPECT_EQ(plan["decision_list"][0]["request_id"], "cut-off-1");
  EXPECT_EQ(GetJson(c, "/api/plans/" + std::to_string(row) + "/goal")["decision"],
            resent["decision"]["id"]);
}

TEST_F(ServerGoals, AnIdenticalApprovalWithoutARequestIdIsAcknowledgedNotStoredTwice) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const json body = {{"operator", "ana"}, {"action", "approve"}};
  const json first = PostJson(c, Decisions(row), body);
  ASSERT_EQ(first["_status"], 201) << first.dump();
  const auto stored = Stored(c, row);
  const json second = PostJson(c, Decisions(row), body);
  ASSERT_EQ(second["_status"], 200) << second.dump();
  EXPECT_EQ(second["already_stored"], true);
  EXPECT_EQ(second["decision"]["id"], first["decision"]["id"]);
  EXPECT_EQ(Stored(c, row), stored);
  // Another operator, other weights or a reject in between make it a new decision.
  EXPECT_EQ(PostJson(c, Decisions(row), {{"operator", "bo"}, {"action", "approve"}})["_status"],
            201);
  EXPECT_EQ(PostJson(c, Decisions(row),
                     {{"operator", "bo"},
                      {"action", "approve"},
                      {"weights", {{"w_v", 0.2}, {"w_a", 0.3}, {"w_o", 0.5}}}})["_status"],
            201);
  ASSERT_EQ(PostJson(c, Decisions(row),
                     {{"operator", "bo"}, {"action", "reject"}, {"reason", "no"}})["_status"],
            201);
  const json after_reject = PostJson(c, Decisions(row), body);
  EXPECT_EQ(after_reject["_status"], 201) << after_reject.dump();
  EXPECT_EQ(GetJson(c, Plan(row) + "/goal")["decision"], after_reject["decision"]["id"]);
  EXPECT_EQ(GetJson(c, Plan(row))["decision_list"].size(), 5u);
}

TEST_F(ServerGoals, OperatorTextCannotForgeALogLine) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const std::string forged = "serve: plan " + std::to_string(row) + ": approve by admin";
  const json r = PostJson(c, Decisions(row),
                          {{"operator", "ana"},
                           {"action", "reject"},
                           {"reason", "looks fine\n" + forged + "\r\tnow \\n"}});
  ASSERT_EQ(r["_status"], 201) << r.dump();
  EXPECT_EQ(r["decision"]["reason"], "looks fine\n" + forged + "\r\tnow \\n")
      << "the stored reason is what was typed";
  const json named = PostJson(
      c, Decisions(row), {{"operator", "ana\n" + forged}, {"action", "reject"}, {"reason", "x"}});
  EXPECT_EQ(named["_status"], 400) << named.dump();
  // The log has the decision on one line, the typed line break escaped.
  std::string log;
  for (int i = 0; i < 50 && log.find("reason \"looks fine") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    log = server_->Log();
  }
  EXPECT_NE(log.find("reason \"looks fine\\n" + forged + "\\r\\tnow \\\\n\""), std::string::npos)
      << log;
  std::istringstream lines(log);
  for (std::string line; std::getline(lines, line);)
    EXPECT_NE(line.rfind(forged, 0), 0u) << "a forged log line: " << line;
}

TEST_F(ServerGoals, SessionAndMissionNamesAreBounded) {
  auto c = server_->Client();
  const size_t missions = GetJson(c, "/api/missions")["missions"].size();
  const size_t audit = AuditCount(c);
  struct Case {
    json body;
    std::string field;
  };
  const std::vector<Case> cases = {
      {{{"name", "s1"}, {"mission", std::string(1000000, 'm')}}, "mission"},
      {{{"name", "s1"}, {"mission", std::string(201, 'm')}}, "mission"},
      {{{"name", "s1"}, {"mission", ""}}, "mission"},
      {{{"name", "s1"}, {"mission", "m\nserve: forged"}}, "mission"},
      {{{"name", "s1"}, {"mission", 3}}, "mission"},
      {{{"name", std::string(201, 's')}}, "name"},
      {{{"name", "s\x1b[2J"}}, "name"},
      {{{"mission", "m"}}, "name"},
  };
  for (const auto& k : cases) {
    const json r = PostJson(c, "/api/sessions", k.body);
    EXPECT_EQ(r["_status"], 400) << k.body.dump().substr(0, 100) << " -> "
                                 << r.dump().substr(0, 300);
    EXPECT_NE(ErrorOf(r).find("field '" + k.field + "'"), std::string::npos)
        << ErrorOf(r).substr(0, 300);
  }
  EXPECT_EQ(GetJson(c, "/api/missions")["missions"].size(), missions);
  EXPECT_EQ(AuditCount(c), audit);
  // Names of up to 200 characters, in any script, are fine.
  const std::string long_name(200, 'n');
  const json ok = PostJson(c, "/api/sessions", {{"name", "Zürich Süd"}, {"mission", long_name}});
  EXPECT_EQ(ok["_status"], 201) << ok.dump();
  EXPECT_EQ(ok["name"], "Zürich Süd");
}

}  // namespace
}  // namespace oanbv
