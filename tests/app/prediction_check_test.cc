// Predicted vs actual in the review (app/pipeline/prediction_check.h): a
// simulated scene planned through `oanbv serve`, the recommendation
// approved, and the robot's next capture rendered by the simulator from the
// goal's camera (the move as predicted) or from an occluded pose (the move
// that went wrong). The timeline, `oanbv review` and `oanbv report` compare
// the plan's prediction with that capture's own extraction.
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "app/pipeline/prediction_check.h"
#include "datasets/simulator.h"
#include "tests/app/server_harness.h"

namespace oanbv::test {
namespace {

TEST(PredictionHeld, TwoKeypointsOfSlackAndAPredictedFaceMustBeSeen) {
  using app::PredictionHeld;
  EXPECT_TRUE(PredictionHeld(14, false, 14, false));
  EXPECT_TRUE(PredictionHeld(14, false, 12, false)) << "two fewer keypoints still hold";
  EXPECT_FALSE(PredictionHeld(14, false, 11, false)) << "three fewer do not";
  EXPECT_TRUE(PredictionHeld(2, false, 0, false));
  EXPECT_TRUE(PredictionHeld(10, false, 17, true)) << "more than predicted holds";
  EXPECT_FALSE(PredictionHeld(14, true, 17, false)) << "a predicted face must be observed";
  EXPECT_TRUE(PredictionHeld(14, true, 13, true));
}

TEST(PredictionTotals, SayHowManyMovesHeld) {
  app::PredictionTotals t;
  EXPECT_EQ(t.Text(), "no move with an after capture");
  app::PredictionCheck held, failed, custom;
  held.compared = held.held = true;
  failed.compared = true;
  t.Add(held);
  EXPECT_EQ(t.Text(), "predictions held on 1 of 1 move");
  t.Add(failed);
  t.Add(custom);
  EXPECT_EQ(t.Text(), "predictions held on 1 of 2 moves; 1 move not compared");
  EXPECT_EQ(t.ToJson()["moves"], 3);
  EXPECT_EQ(t.ToJson()["compared"], 2);
  EXPECT_EQ(t.ToJson()["held"], 1);
  app::PredictionTotals only_custom;
  only_custom.Add(custom);
  EXPECT_EQ(only_custom.Text(), "no prediction compared; 1 move not compared");
}

// The scene of the test: outdoor env 3, seed 7 at 320 x 240 (the person
// sits against a wall behind clutter; the initial view sees 4 of 17
// keypoints).
SimulatorOptions SceneOptions() {
  SimulatorOptions so;
  so.scene.family = SceneFamily::kOutdoor;
  so.scene.env = 3;
  so.scene.seed = 7;
  so.sensor.camera.width = 320;
  so.sensor.camera.height = 240;
  so.write_scene_meshes = false;
  // The comparison measures "observed" with the aligned estimate, so the
  // test uses the milder estimator the numbers below were made with: no
  // occlusion-graded joints, isotropic root noise, no size error.
  EstimatorNoiseOptions& e = so.estimator;
  e.global_orient_sigma = e.global_orient_depth_sigma = 0.10;
  e.occluded_pose_sigma = e.body_pose_sigma;
  e.size_sigma_rel = 0;
  e.depth_follows_size = false;
  e.depth_error_rel = 0.15;
  return so;
}

Rigid3d RigidOf(const json& sixteen) {
  std::array<double, 16> m{};
  for (size_t i = 0; i < 16; ++i) m[i] = sixteen[i].get<double>();
  Rigid3d t;
  std::string err;
  EXPECT_TRUE(FromRowMajor(m, &t, &err)) << err;
  return t;
}

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since)
      .count();
}

int Keypoints(const json& view) { return view["n_keypoints"].get<int>(); }

// The rule, applied here to the numbers the check reports.
bool Held(const json& check) {
  const json& p = check["predicted"];
  const json& o = check["observed"];
  return Keypoints(o) >= Keypoints(p) - 2 && (!p["face"].get<bool>() || o["face"].get<bool>());
}

class ReviewPredictionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = TempDir();
    sim_ = std::make_unique<Simulator>(SceneOptions());
    ASSERT_TRUE(sim_->human().ok);
    const InitialView start = sim_->SampleInitialView(7);
    ASSERT_TRUE(start.found) << start.message;
    start_ = Observe(start.pose, 0, "start");
    server_ = std::make_unique<ServerProcess>(dir_, std::vector<std::string>{"--mission", "m"});
    ASSERT_TRUE(server_->running()) << server_->Log();
  }

  // A capture from a robot pose; the truth it was rendered with in `truth`.
  std::string Observe(const RobotPose& pose, int view, const std::string& name,
                      SimObservation* truth = nullptr) {
    const SimObservation seen = sim_->Observe(pose, view, 100 + view);
    EXPECT_TRUE(seen.person_detected) << name;
    WriteCapture(seen.capture, dir_ + "/" + name, WriteOptions{true});
    if (truth) *truth = seen;
    return dir_ + "/" + name;
  }
  std::string ObserveCamera(const Rigid3d& world_from_camera, int view, const std::string& name,
                            SimObservation* truth) {
    *truth = sim_->ObserveCamera(world_from_camera, view, 100 + view);
    EXPECT_TRUE(truth->person_detected) << name;
    WriteCapture(truth->capture, dir_ + "/" + name, WriteOptions{true});
    return dir_ + "/" + name;
  }

  // Plans `capture` in session `session`; the stored plan row.
  int64_t Submit(const std::string& capture, int64_t session) {
    auto c = server_->Client();
    const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}, {"session", session}});
    EXPECT_EQ(r["_status"], 201) << r.dump();
    return r.contains("plan") && r["plan"].is_object() ? r["plan"]["plan"].get<int64_t>() : 0;
  }
  int64_t NewSession(const std::string& name) {
    auto c = server_->Client();
    const json s = PostJson(c, "/api/sessions", {{"name", name}, {"mission", "m"}});
    EXPECT_EQ(s["_status"], 201) << s.dump();
    return s["id"].get<int64_t>();
  }
  // Approves the recommendation of plan `row`; the goal.
  json Approve(int64_t row) {
    auto c = server_->Client();
    const json d = PostJson(c, "/api/plans/" + std::to_string(row) + "/decisions",
                            {{"operator", "ana"}, {"action", "approve"}});
    EXPECT_EQ(d["_status"], 201) << d.dump();
    return d["goal"];
  }
  json Timeline(int64_t session) {
    auto c = server_->Client();
    const json t = GetJson(c, "/api/sessions/" + std::to_string(session) + "/timeline");
    EXPECT_EQ(t["_status"], 200) << t.dump();
    return t;
  }

  std::string dir_;
  std::unique_ptr<Simulator> sim_;
  std::string start_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(ReviewPredictionTest, AnApprovedMoveIsComparedWithTheCaptureTakenThere) {
  // Session 1: the robot went where the plan said.
  const int64_t s1 = NewSession("went-there");
  const int64_t p1 = Submit(start_, s1);
  const json goal = Approve(p1);
  ASSERT_TRUE(goal.is_object());
  const int candidate = goal["candidate_id"];
  SimObservation at_goal;
  const std::string after =
      ObserveCamera(RigidOf(goal["world_from_camera"]), 1, "at_goal", &at_goal);
  const int64_t p2 = Submit(after, s1);

  // Session 2 of the same mission: the same approval, but the robot's next
  // capture comes from another occluded start pose.
  const int64_t s2 = NewSession("went-wrong");
  const int64_t q1 = Submit(start_, s2);
  const json goal2 = Approve(q1);
  EXPECT_EQ(goal2["candidate_id"], candidate) << "the same plan recommends the same view";
  const InitialView elsewhere = sim_->SampleInitialView(8);
  ASSERT_TRUE(elsewhere.found) << elsewhere.message;
  SimObservation occluded;
  const std::string wrong = Observe(elsewhere.pose, 2, "occluded", &occluded);
  const int64_t q2 = Submit(wrong, s2);

  // Session 3: an override to a custom viewpoint (on the recommendation's
  // cell, pitch and yaw, so the robot sees the same view), which has
  // scores but no body prediction.
  const int64_t s3 = NewSession("custom-view");
  const int64_t u1 = Submit(start_, s3);
  json custom_goal;
  {
    auto c = server_->Client();
    const json map = GetJson(c, "/api/plans/" + std::to_string(u1) + "/scene")["elevation"];
    const double res = map["resolution"], ox = map["origin"][0], oy = map["origin"][1];
    const json base = goal["base_pose_in_world"];
    const int ix = static_cast<int>(std::lround((base["x"].get<double>() - ox) / res));
    const int iy = static_cast<int>(std::lround((base["y"].get<double>() - oy) / res));
    const json d = PostJson(
        c, "/api/plans/" + std::to_string(u1) + "/decisions",
        {{"operator", "ana"},
         {"action", "override"},
         {"custom", {{"cell", {ix, iy}}, {"pitch", goal["camera_pitch"]}, {"yaw", base["yaw"]}}}});
    ASSERT_EQ(d["_status"], 201) << d.dump();
    custom_goal = d["goal"];
  }
  SimObservation at_custom;
  Submit(ObserveCamera(RigidOf(custom_goal["world_from_camera"]), 3, "at_custom", &at_custom), s3);

  const auto t_stored = std::chrono::steady_clock::now();
  const json t1 = Timeline(s1);
  const double ms_stored = Ms(t_stored);
  ASSERT_EQ(t1["entries"].size(), 2u) << t1.dump();
  const json& c1 = t1["entries"][0]["prediction_check"];
  ASSERT_TRUE(c1.is_object()) << t1["entries"][0].dump();
  EXPECT_TRUE(t1["entries"][1]["prediction_check"].is_null()) << "no move after the last plan";
  EXPECT_EQ(c1["plan"], p1);
  EXPECT_EQ(c1["after_plan"], p2);
  EXPECT_EQ(c1["candidate_id"], candidate);
  ASSERT_TRUE(c1["compared"].get<bool>()) << c1["summary"];

  // Predicted: the approved candidate's body prediction (the goal carries
  // it) and Eq. 3 counts, as the stored plan has them.
  auto client = server_->Client();
  const json plan = GetJson(client, "/api/plans/" + std::to_string(p1))["plan_json"];
  json stored;
  for (const json& cand : plan["candidates"])
    if (cand["id"] == candidate) stored = cand;
  ASSERT_TRUE(stored.is_object());
  EXPECT_EQ(goal["body"], stored["body"]);
  const json& pred = c1["predicted"];
  EXPECT_EQ(pred["keypoints"], stored["body"]["keypoints"]);
  EXPECT_EQ(pred["face"], stored["body"]["face"]);
  EXPECT_EQ(pred["n_in"], stored["n_in"]);
  EXPECT_NEAR(pred["visible_share"].get<double>(),
              (stored["n_in"].get<double>() - stored["n_occ"].get<double>()) /
                  (stored["n_in"].get<double>() / stored["S_v"].get<double>()),
              1e-12);

  // Observed: the new capture's own camera, which is the goal's.
  const json& obs = c1["observed"];
  EXPECT_LT(c1["pose_error"]["position_m"].get<double>(), 1e-6);
  EXPECT_LT(c1["pose_error"]["angle_rad"].get<double>(), 1e-6);
  EXPECT_GT(obs["n_in"].get<int>(), 0);
  EXPECT_GT(obs["n_m"].get<int>(), 0);
  EXPECT_LE(obs["n_on_mask"].get<int>(), obs["n_in"].get<int>());
  EXPECT_NEAR(obs["visible_share"].get<double>(),
              obs["n_on_mask"].get<double>() / obs["n_m"].get<double>(), 1e-12);
  EXPECT_EQ(obs["image_pixels"], 320 * 240);
  EXPECT_NEAR(obs["area"].get<double>(), obs["mask_pixels"].get<double>() / (320.0 * 240.0), 1e-12);
  // The measurement agrees with what the simulator rendered there: the
  // person's pixels (ground-truth instance mask) and the keypoints the
  // ray-casting oracle sees.
  EXPECT_NEAR(obs["area"].get<double>(), at_goal.normalized_area, 0.25 * at_goal.normalized_area);
  // (within 5: "observed" counts the aligned estimate's keypoints on the
  // mask, so it inherits the estimate's pose error)
  EXPECT_NEAR(Keypoints(obs), at_goal.keypoints.n_visible, 5);
  EXPECT_EQ(c1["held"].get<bool>(), Held(c1));
  EXPECT_TRUE(c1["held"].get<bool>()) << c1["summary"];
  EXPECT_GT(obs["area"].get<double>(), c1["before"]["area"].get<double>())
      << "the person is larger in the view the robot moved to";
  std::printf(
      "went there: predicted %d keypoints (face %d), share %.3f; observed %d (face %d, "
      "oracle %d), share %.3f, A %.4f (truth %.4f; before %.4f)\n",
      Keypoints(pred), pred["face"].get<bool>(), pred["visible_share"].get<double>(),
      Keypoints(obs), obs["face"].get<bool>(), at_goal.keypoints.n_visible,
      obs["visible_share"].get<double>(), obs["area"].get<double>(), at_goal.normalized_area,
      c1["before"]["area"].get<double>());

  const json t2 = Timeline(s2);
  const json& c2 = t2["entries"][0]["prediction_check"];
  ASSERT_TRUE(c2.is_object()) << t2.dump();
  EXPECT_EQ(c2["after_plan"], q2);
  ASSERT_TRUE(c2["compared"].get<bool>()) << c2["summary"];
  EXPECT_EQ(c2["predicted"]["keypoints"], pred["keypoints"]);
  EXPECT_GT(c2["pose_error"]["position_m"].get<double>(), 0.5) << "the robot stopped elsewhere";
  EXPECT_LT(Keypoints(c2["observed"]), Keypoints(pred) - 2) << c2["summary"];
  EXPECT_FALSE(c2["held"].get<bool>()) << c2["summary"];
  EXPECT_EQ(c2["held"].get<bool>(), Held(c2));
  EXPECT_NE(c2["summary"].get<std::string>().find("not held: "), std::string::npos);
  std::printf(
      "went wrong: observed %d keypoints (oracle %d), share %.3f, A %.4f, %.2f m from "
      "the goal\n",
      Keypoints(c2["observed"]), occluded.keypoints.n_visible,
      c2["observed"]["visible_share"].get<double>(), c2["observed"]["area"].get<double>(),
      c2["pose_error"]["position_m"].get<double>());

  const json t3 = Timeline(s3);
  const json& c3 = t3["entries"][0]["prediction_check"];
  ASSERT_TRUE(c3.is_object()) << t3.dump();
  EXPECT_FALSE(c3["compared"].get<bool>());
  EXPECT_TRUE(c3["held"].is_null());
  EXPECT_EQ(c3["summary"], "not compared: no prediction for a custom view");
  EXPECT_TRUE(c3["candidate_id"].is_null());
  EXPECT_TRUE(c3["predicted"]["keypoints"].is_null());
  EXPECT_NEAR(c3["predicted"]["visible_share"].get<double>(), pred["visible_share"].get<double>(),
              1e-9)
      << "the custom view on the recommendation's cell, pitch and yaw scores the same";
  EXPECT_GT(Keypoints(c3["observed"]), 0) << "what the robot saw is still shown";

  // Totals: per session, and over the mission's sessions.
  EXPECT_EQ(t1["predictions"]["session"]["text"], "predictions held on 1 of 1 move");
  EXPECT_EQ(t2["predictions"]["session"]["text"], "predictions held on 0 of 1 move");
  EXPECT_EQ(t3["predictions"]["session"]["text"], "no prediction compared; 1 move not compared");
  EXPECT_EQ(t1["predictions"]["mission"]["text"],
            "predictions held on 1 of 2 moves; 1 move not compared");
  EXPECT_EQ(t1["predictions"]["mission"]["moves"], 3);
  EXPECT_EQ(t2["predictions"]["mission"], t1["predictions"]["mission"]);

  // `oanbv review` and `oanbv report` read the same checks.
  const std::string db = server_->db();
  CliResult r = RunCli("review --db " + db + " --session " + std::to_string(s1));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("after the move (plan " + std::to_string(p2) +
                       "): " + c1["summary"].get<std::string>()),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("this session: predictions held on 1 of 1 move"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find(": predictions held on 1 of 2 moves; 1 move not compared"),
            std::string::npos)
      << r.out;
  r = RunCli("review --db " + db);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("mission: predictions held on 1 of 2 moves; 1 move not compared"),
            std::string::npos)
      << r.out;
  r = RunCli("review --db " + db + " --session " + std::to_string(s2) + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json listed = json::parse(r.out);
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_EQ(listed[0]["prediction_check"], c2);
  r = RunCli("report " + std::to_string(s2) + " --db " + db + " --out " + dir_ + "/report");
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const std::string html = ReadText(dir_ + "/report/report.html");
  EXPECT_NE(html.find("this session: predictions held on 0 of 1 move"), std::string::npos);
  EXPECT_NE(html.find("predictions held on 1 of 2 moves"), std::string::npos) << "mission";
  EXPECT_NE(html.find("<div class=\"pc failed\"><b>Predicted vs actual</b>"), std::string::npos);
  EXPECT_NE(html.find(std::to_string(Keypoints(c2["observed"])) + " of 17: "), std::string::npos);

  // A plan stored without its capture's view and a goal stored without its
  // prediction (an older database): the view is measured by re-making the
  // plan through the plan path, the prediction read from the stored plan.
  // The same numbers.
  ASSERT_EQ(server_->Stop(SIGTERM), 0);
  {
    sqlite3* h = nullptr;
    ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(h,
                           "UPDATE plans SET observed=''; "
                           "UPDATE decisions SET goal=json_remove(goal, '$.body')",
                           nullptr, nullptr, nullptr),
              SQLITE_OK)
        << sqlite3_errmsg(h);
    sqlite3_close(h);
  }
  server_ = std::make_unique<ServerProcess>(dir_, std::vector<std::string>{"--mission", "m"});
  ASSERT_TRUE(server_->running()) << server_->Log();
  const auto t_reload = std::chrono::steady_clock::now();
  const json again = Timeline(s1);
  std::printf(
      "timeline of session %lld: %.1f ms from the stored views, %.1f ms re-making its "
      "plans' views after a restart\n",
      static_cast<long long>(s1), ms_stored, Ms(t_reload));
  EXPECT_EQ(again["entries"][0]["prediction_check"], c1);
  EXPECT_EQ(again["predictions"], t1["predictions"]);
}

}  // namespace
}  // namespace oanbv::test
