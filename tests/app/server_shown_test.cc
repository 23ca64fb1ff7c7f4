// A decision sends what the operator saw (docs/API.md, "What the operator
// saw"): the page sends the view it showed with every approve / override,
// and the server refuses (409, nothing stored) a request whose candidate or
// custom viewpoint differs from it; requests without "shown" (robots,
// scripts) are accepted as before. Also the compact plan the page loads
// first ("Compact plan") and the plan state it polls, against a real
// `oanbv serve` on loopback.
#include <gtest/gtest.h>

#include <string>

#include <nlohmann/json.hpp>

#include "tests/app/server_harness.h"

// After Eigen (via the project headers): see server_harness.h.
#include <httplib.h>

namespace oanbv {
namespace {

using nlohmann::json;
using namespace test;  // the server harness

class ServerShown : public ServerTest {
 protected:
  static std::string Plan(int64_t row) { return "/api/plans/" + std::to_string(row); }
  static std::string Decisions(int64_t row) { return Plan(row) + "/decisions"; }
  size_t Stored(httplib::Client& c, int64_t row) {
    return GetJson(c, Plan(row))["decision_list"].size();
  }
  // The first two eligible candidates at the plan's weights.
  std::pair<int, int> TwoEligible(httplib::Client& c, int64_t row) {
    const json w = GetJson(c, Plan(row))["plan_json"]["options"]["weights"];
    const json r = GetJson(c, Plan(row) + "/ranking?w_v=" + w["w_v"].dump() +
                                  "&w_a=" + w["w_a"].dump() + "&w_o=" + w["w_o"].dump());
    if (r["n_eligible"].get<int>() < 2) return {-1, -1};
    return {r["candidates"][0][0].get<int>(), r["candidates"][1][0].get<int>()};
  }
};

std::string ErrorOf(const json& answer) {
  return answer.contains("error") && answer["error"].is_string()
             ? answer["error"].get<std::string>()
             : answer.dump();
}

TEST_F(ServerShown, AnApprovalOfAnotherCandidateThanTheOneShownIsRefusedAndNotStored) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const auto [first, second] = TwoEligible(c, row);
  ASSERT_GE(second, 0) << "the fixture plan needs two eligible candidates";
  const json refused = PostJson(c, Decisions(row),
                                {{"operator", "ana"},
                                 {"action", "approve"},
                                 {"candidate_id", second},
                                 {"shown", {{"plan", row}, {"candidate_id", first}}}});
  EXPECT_EQ(refused["_status"], 409) << refused.dump();
  const std::string e = ErrorOf(refused);
  EXPECT_NE(e.find("showed candidate " + std::to_string(first)), std::string::npos) << e;
  EXPECT_NE(e.find("sends candidate " + std::to_string(second)), std::string::npos) << e;
  EXPECT_EQ(Stored(c, row), 0u);

  // The recommendation stands for an approve without candidate_id.
  const json implicit =
      PostJson(c, Decisions(row),
               {{"operator", "ana"}, {"action", "approve"}, {"shown", {{"candidate_id", second}}}});
  EXPECT_EQ(implicit["_status"], 409) << implicit.dump();
  EXPECT_EQ(Stored(c, row), 0u);

  const json ok = PostJson(c, Decisions(row),
                           {{"operator", "ana"},
                            {"action", "approve"},
                            {"candidate_id", second},
                            {"shown", {{"plan", row}, {"candidate_id", second}}}});
  ASSERT_EQ(ok["_status"], 201) << ok.dump();
  EXPECT_EQ(ok["decision"]["candidate_id"], second);
  EXPECT_EQ(Stored(c, row), 1u);
}

TEST_F(ServerShown, AnOverrideMustSendTheCustomViewShownCellPitchAndYaw) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const auto [rx, ry] = CellInState(row, 4);  // reachable
  ASSERT_GE(rx, 0);
  const auto [first, second] = TwoEligible(c, row);
  ASSERT_GE(first, 0);
  const json view = {{"cell", {rx, ry}}, {"pitch", -0.3}};
  const auto override_with = [&](const json& sent, const json& shown) {
    json body = {{"operator", "ana"}, {"action", "override"}, {"shown", shown}};
    body.update(sent);
    return PostJson(c, Decisions(row), body);
  };
  struct Case {
    const char* what;
    json sent, shown;
  };
  const json other_pitch = {{"cell", {rx, ry}}, {"pitch", 0.2}};
  const json other_cell = {{"cell", {rx + 1, ry}}, {"pitch", -0.3}};
  const json with_yaw = {{"cell", {rx, ry}}, {"pitch", -0.3}, {"yaw", 0.5}};
  const Case cases[] = {
      {"another pitch", {{"custom", view}}, {{"custom", other_pitch}}},
      {"another cell", {{"custom", view}}, {{"custom", other_cell}}},
      {"a yaw not shown", {{"custom", with_yaw}}, {{"custom", view}}},
      {"a candidate while a custom view was shown", {{"candidate_id", first}}, {{"custom", view}}},
      {"a custom view while a candidate was shown", {{"custom", view}}, {{"candidate_id", first}}},
      {"a view while none was shown", {{"custom", view}}, json::object()},
      {"another plan", {{"custom", view}}, {{"plan", row + 1}, {"custom", view}}},
  };
  for (const Case& k : cases) {
    const json r = override_with(k.sent, k.shown);
    EXPECT_EQ(r["_status"], 409) << k.what << ": " << r.dump();
    EXPECT_NE(ErrorOf(r).find("nothing was stored"), std::string::npos) << k.what;
  }
  EXPECT_EQ(Stored(c, row), 0u);
  const json named = override_with({{"custom", view}}, {{"custom", other_pitch}});
  EXPECT_NE(ErrorOf(named).find("showed custom cell (" + std::to_string(rx) + ", " +
                                std::to_string(ry) + "), pitch 0.2"),
            std::string::npos)
      << ErrorOf(named);

  const json ok = override_with({{"custom", view}}, {{"plan", row}, {"custom", view}});
  ASSERT_EQ(ok["_status"], 201) << ok.dump();
  EXPECT_EQ(ok["goal"]["cell"], json({rx, ry}));
  EXPECT_EQ(Stored(c, row), 1u);
}

TEST_F(ServerShown, RequestsWithoutShownStayAcceptedAndAMalformedShownIs400) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const auto [first, second] = TwoEligible(c, row);
  ASSERT_GE(second, 0);
  for (const json& bad :
       {json("candidate 3"), json({{"candidate_id", "3"}}), json({{"candidate_id", -1}}),
        json({{"plan", "one"}}), json({{"custom", {{"cell", {1}}, {"pitch", 0}}}})}) {
    const json r = PostJson(
        c, Decisions(row),
        {{"operator", "ana"}, {"action", "approve"}, {"candidate_id", first}, {"shown", bad}});
    EXPECT_EQ(r["_status"], 400) << bad.dump() << ": " << r.dump();
    EXPECT_NE(ErrorOf(r).find("shown"), std::string::npos) << ErrorOf(r);
  }
  EXPECT_EQ(Stored(c, row), 0u);
  // A robot or a script sends no "shown".
  const json robot = PostJson(
      c, Decisions(row), {{"operator", "robot"}, {"action", "approve"}, {"candidate_id", second}});
  EXPECT_EQ(robot["_status"], 201) << robot.dump();
  // A reject sends the robot nowhere: what was shown does not matter.
  const json reject = PostJson(c, Decisions(row),
                               {{"operator", "ana"},
                                {"action", "reject"},
                                {"reason", "wrong person"},
                                {"shown", {{"candidate_id", first}}}});
  EXPECT_EQ(reject["_status"], 201) << reject.dump();
  EXPECT_EQ(Stored(c, row), 2u);
}

TEST_F(ServerShown, TheCompactPlanHasTheRankedListAndEveryCandidateInFewerBytes) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const auto full_answer = c.Get(Plan(row));
  const auto compact_answer = c.Get(Plan(row) + "/compact");
  ASSERT_TRUE(full_answer && compact_answer);
  ASSERT_EQ(compact_answer->status, 200) << compact_answer->body;
  EXPECT_LT(compact_answer->body.size(), full_answer->body.size() / 2);
  const json full = json::parse(full_answer->body);
  const json compact = json::parse(compact_answer->body);
  EXPECT_FALSE(compact["plan_json"].contains("candidates"));
  EXPECT_EQ(compact["plan_json"]["recommended_id"], full["plan_json"]["recommended_id"]);
  EXPECT_EQ(compact["plan_json"]["options"], full["plan_json"]["options"]);
  const json& cols = compact["candidates"]["columns"];
  const json& rows = compact["candidates"]["rows"];
  ASSERT_EQ(rows.size(), full["plan_json"]["candidates"].size());
  const auto col = [&](const std::string& name) {
    for (size_t i = 0; i < cols.size(); ++i)
      if (cols[i] == name) return i;
    ADD_FAILURE() << "no column " << name;
    return size_t{0};
  };
  for (size_t i = 0; i < rows.size(); ++i) {
    const json& f = full["plan_json"]["candidates"][i];
    EXPECT_EQ(rows[i][col("id")], f["id"]);
    EXPECT_NEAR(rows[i][col("S_total")].get<double>(), f["S_total"].get<double>(), 1e-6);
    EXPECT_NEAR(rows[i][col("yaw")].get<double>(), f["base"]["yaw"].get<double>(), 1e-4);
  }
  // The camera poses for the 3D view come on their own.
  const json frusta = GetJson(c, Plan(row) + "/frusta");
  ASSERT_EQ(frusta["rows"].size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    const json& f = full["plan_json"]["candidates"][i];
    EXPECT_EQ(frusta["rows"][i][0], f["id"]);
    ASSERT_EQ(frusta["rows"][i][1].size(), 12u);
    for (size_t k = 0; k < 12; ++k)
      EXPECT_NEAR(frusta["rows"][i][1][k].get<double>(), f["world_from_camera"][k].get<double>(),
                  1e-4);
  }
  // The ranked list at the plan's weights, as /ranking answers it.
  const json w = compact["plan_json"]["options"]["weights"];
  const json ranking = GetJson(c, Plan(row) + "/ranking?w_v=" + w["w_v"].dump() +
                                      "&w_a=" + w["w_a"].dump() + "&w_o=" + w["w_o"].dump());
  EXPECT_EQ(compact["ranking"]["candidates"], ranking["candidates"]);
  EXPECT_EQ(compact["ranking"]["recommended_id"], ranking["recommended_id"]);

  // Details of one candidate on selection; an unknown one is a 404.
  const json one = full["plan_json"]["candidates"][1];
  const json got = GetJson(c, Plan(row) + "/candidates/" + one["id"].dump());
  EXPECT_EQ(got["_status"], 200);
  json expected = one;
  expected["_status"] = 200;
  // Besides the plan's fields: the walk there, when the candidate has one.
  json walk = got.contains("walk") ? got["walk"] : json();
  json rest = got;
  rest.erase("walk");
  EXPECT_EQ(rest, expected);
  if (one["walk_m"].is_number()) {
    ASSERT_TRUE(walk.is_object()) << got.dump().substr(0, 300);
    EXPECT_DOUBLE_EQ(walk["length_m"].get<double>(), one["walk_m"].get<double>());
  } else {
    EXPECT_TRUE(walk.is_null());
  }
  EXPECT_EQ(GetJson(c, Plan(row) + "/candidates/999999")["_status"], 404);
  EXPECT_EQ(GetJson(c, Plan(row) + "/candidates/99999999999999999999")["_status"], 404);
  EXPECT_EQ(GetJson(c, Plan(row + 10) + "/compact")["_status"], 404);
}

TEST_F(ServerShown, ThePlanStateNamesTheNewestPlanOnceItIsSuperseded) {
  const int64_t a = Submit(capture_a_);
  ASSERT_GT(a, 0);
  auto c = server_->Client();
  json st = GetJson(c, Decisions(a));
  EXPECT_EQ(st["_status"], 200) << st.dump();
  EXPECT_EQ(st["state"], "pending");
  EXPECT_EQ(st["current"], true);
  EXPECT_EQ(st["current_plan"], a);
  EXPECT_EQ(st["decision_list"].size(), 0u);
  const json approved = PostJson(c, Decisions(a), {{"operator", "ana"}, {"action", "approve"}});
  ASSERT_EQ(approved["_status"], 201) << approved.dump();
  const int64_t b = Submit(capture_b_);
  ASSERT_GT(b, a);
  st = GetJson(c, Decisions(a));
  EXPECT_EQ(st["state"], "approved");  // its goal stays, no longer current
  EXPECT_EQ(st["current"], false);
  EXPECT_EQ(st["current_plan"], b);
  ASSERT_EQ(st["decision_list"].size(), 1u);
  EXPECT_EQ(st["decision_list"][0]["id"], approved["decision"]["id"]);
  EXPECT_FALSE(st["superseded_reason"].get<std::string>().empty());
}

}  // namespace
}  // namespace oanbv
