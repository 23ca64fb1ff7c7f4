// API tests of `oanbv serve` against a real server on loopback:
// the server runs as a child process of the built binary, on a free port,
// with its own session database and the token it made at start (read from
// --token-file); requests go through cpp-httplib's client, and the attacks
// that need exact headers (Host, Origin, Content-Type) through a raw socket.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <regex>
#include <set>
#include <thread>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/pipeline/operator.h"
#include "core/planning/plan.h"
#include "datasets/bag/bag_import.h"
#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "sessions/session_store.h"
#include "tests/app/server_harness.h"
#include "tests/test_util.h"

// After Eigen (via the project headers): <resolv.h>, pulled in by httplib,
// defines a macro `_res` that collides with Eigen parameter names.
#include <httplib.h>

extern char** environ;

namespace oanbv {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace test;  // the server harness

TEST_F(ServerTest, ServesThePageAndItsAssets) {
  auto c = server_->Client();
  auto r = c.Get("/");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_NE(r->body.find("OA-NBV Operator"), std::string::npos);
  EXPECT_EQ(r->body.find("__OANBV_Q__"), std::string::npos) << "template marks must be replaced";
  r = c.Get("/assets/app.js");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_NE(r->get_header_value("Content-Type").find("javascript"), std::string::npos);
  r = c.Get("/assets/style.css");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  const json h = GetJson(c, "/api/health");
  EXPECT_EQ(h["ok"], true);
  if (h["three"] == true) {
    r = c.Get("/vendor/three/build/three.module.js");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_GT(r->body.size(), 100000u);
  }
}

// A browser accepts "gzip, deflate, br"; the answer is gzip, because
// httplib's Brotli runs at its slowest quality (docs/BENCHMARKS.md).
TEST_F(ServerTest, AssetsAndJsonAreGzippedForABrowserThatAlsoAcceptsBrotli) {
  auto c = server_->Client();
  c.set_decompress(false);
  const httplib::Headers browser = {{"Accept-Encoding", "gzip, deflate, br"}};
  for (const char* path : {"/assets/app.js", "/api/plans"}) {
    auto r = c.Get(path, browser);
    ASSERT_TRUE(r) << path;
    EXPECT_EQ(r->status, 200) << path;
    EXPECT_EQ(r->get_header_value("Content-Encoding"), "gzip") << path;
  }
  // A client that accepts only Brotli still gets it.
  auto r = c.Get("/assets/style.css", {{"Accept-Encoding", "br"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->get_header_value("Content-Encoding"), "br");
}

TEST_F(ServerTest, PathTraversalInAssetUrlsIsRefused) {
  auto c = server_->Client();
  for (const char* path :
       {"/vendor/three/../../../etc/passwd", "/vendor/three/..%2f..%2fpackage.json",
        "/vendor/three/build/../../../package.json", "/assets/..%2fserver.cc",
        "/assets/../../CMakeLists.txt", "/vendor/three/%2e%2e/%2e%2e/package.json"}) {
    auto r = c.Get(path);
    ASSERT_TRUE(r) << path;
    EXPECT_GE(r->status, 400) << path;
    EXPECT_LT(r->status, 500) << path;
    EXPECT_EQ(r->body.find("root:"), std::string::npos) << path;
    EXPECT_EQ(r->body.find("\"name\""), std::string::npos) << path << ": " << r->body;
    EXPECT_TRUE(Body(r).contains("error")) << path << ": " << r->body;
  }
}

TEST_F(ServerTest, SubmitPlanPreviewsDecideAndReadTheGoal) {
  auto c = server_->Client();
  const json sub = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
  ASSERT_EQ(sub["_status"], 201) << sub.dump();
  const int64_t row = sub["plan"]["plan"];
  const int rec = sub["plan"]["recommended_id"];
  ASSERT_GE(rec, 0);
  EXPECT_EQ(sub["recommended"]["id"], rec);
  const std::string base = "/api/plans/" + std::to_string(row);

  const json plan = GetJson(c, base);
  EXPECT_EQ(plan["state"], "pending");
  EXPECT_EQ(plan["current"], true);
  EXPECT_EQ(plan["plan_json"]["candidates"].size(), 24u);  // 8 positions x 3 pitches

  for (const std::string& img : {base + "/overlay.png", base + "/camera.png",
                                 base + "/previews/" + std::to_string(rec) + ".png",
                                 base + "/previews/" + std::to_string(rec) + ".png?width=96"}) {
    auto r = c.Get(img);
    ASSERT_TRUE(r) << img;
    EXPECT_EQ(r->status, 200) << img << r->body;
    EXPECT_EQ(r->body.substr(1, 3), "PNG") << img;
    EXPECT_EQ(r->get_header_value("Content-Type"), "image/png");
  }
  EXPECT_EQ(GetJson(c, base + "/previews/99999.png")["_status"], 404);

  const json scene = GetJson(c, base + "/scene");
  EXPECT_GT(scene["cloud"]["positions"].size(), 300u);
  EXPECT_EQ(scene["cloud"]["positions"].size(), scene["cloud"]["colors"].size());
  EXPECT_GT(scene["mesh"]["faces"].size(), 300u);
  EXPECT_EQ(scene["elevation"]["state"].size(),
            scene["elevation"]["width"].get<size_t>() * scene["elevation"]["height"].get<size_t>());
  EXPECT_EQ(scene["robot"]["world_from_base"].size(), 16u);

  // No decision yet: the long-poll times out and says pending.
  const json pending = GetJson(c, base + "/decision?wait=0.3");
  EXPECT_EQ(pending["state"], "pending");
  EXPECT_EQ(pending["timed_out"], true);
  EXPECT_EQ(GetJson(c, base + "/goal")["_status"], 404);

  // A robot long-polls while the operator approves.
  json polled;
  std::thread robot([&] {
    auto rc = server_->Client();
    polled = GetJson(rc, base + "/decision?wait=15");
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = std::chrono::steady_clock::now();
  const json d = PostJson(c, base + "/decisions", {{"operator", "ana"}, {"action", "approve"}});
  robot.join();
  const double waited =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(d["_status"], 201) << d.dump();
  EXPECT_EQ(d["state"], "approved");
  EXPECT_LT(waited, 5.0) << "the long-poll must return as soon as the decision is stored";
  EXPECT_EQ(polled["state"], "approved") << polled.dump();
  EXPECT_EQ(polled["timed_out"], false);

  const json goal = GetJson(c, base + "/goal");
  ASSERT_EQ(goal["_status"], 200) << goal.dump();
  EXPECT_EQ(goal["candidate_id"], rec);
  EXPECT_EQ(goal["plan"], row);
  EXPECT_EQ(goal["plan_id"], plan["plan_id"]);
  EXPECT_EQ(goal["operator"], "ana");
  for (const char* k : {"x", "y", "z", "yaw"})
    EXPECT_TRUE(goal["base_pose_in_world"][k].is_number()) << k;
  EXPECT_TRUE(goal["camera_pitch"].is_number());
  EXPECT_EQ(goal["world_from_camera"].size(), 16u);
  // The goal is the plan's candidate, exactly.
  for (const auto& cand : plan["plan_json"]["candidates"])
    if (cand["id"] == rec) {
      EXPECT_EQ(goal["world_from_camera"], cand["world_from_camera"]);
      EXPECT_EQ(goal["camera_pitch"], cand["pitch"]);
      EXPECT_EQ(goal["base_pose_in_world"]["x"], cand["base"]["x"]);
    }
}

TEST_F(ServerTest, OverrideWithACustomCellIsCheckedAndScored) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const std::string base = "/api/plans/" + std::to_string(row);
  const auto [rx, ry] = CellInState(row, 4);  // reachable
  ASSERT_GE(rx, 0);
  const json v = PostJson(c, base + "/viewpoint", {{"cell", {rx, ry}}, {"pitch", 0.1}});
  ASSERT_EQ(v["_status"], 200) << v.dump();
  EXPECT_EQ(v["reachable"], true);
  EXPECT_EQ(v["cell_state"], "reachable");
  EXPECT_TRUE(v["score"]["S_total"].is_number());
  // The fixture capture has a map: the custom view says how much of it is unmapped.
  ASSERT_TRUE(v["unmapped_share"].is_number()) << v.dump();
  EXPECT_GE(v["unmapped_share"].get<double>(), 0.0);
  EXPECT_LE(v["unmapped_share"].get<double>(), 1.0);
  EXPECT_EQ(v["world_from_camera"].size(), 16u);
  auto png = c.Get(v["preview_url"].get<std::string>());
  ASSERT_TRUE(png);
  EXPECT_EQ(png->status, 200);

  const size_t audit = AuditCount(c);
  // An unreachable cell and a cell off the map are refused, nothing stored.
  const auto [ux, uy] = CellInState(row, 1);  // step too high
  if (ux >= 0) {
    const json bad = PostJson(c, base + "/decisions",
                              {{"operator", "ana"},
                               {"action", "override"},
                               {"custom", {{"cell", {ux, uy}}, {"pitch", 0.0}}}});
    EXPECT_EQ(bad["_status"], 400) << bad.dump();
    EXPECT_NE(bad["error"].get<std::string>().find("not reachable"), std::string::npos)
        << bad.dump();
  }
  const json off = PostJson(c, base + "/decisions",
                            {{"operator", "ana"},
                             {"action", "override"},
                             {"custom", {{"cell", {-3, 5000}}, {"pitch", 0.0}}}});
  EXPECT_EQ(off["_status"], 400) << off.dump();
  const json pitch = PostJson(c, base + "/viewpoint", {{"cell", {rx, ry}}, {"pitch", 3.0}});
  EXPECT_EQ(pitch["_status"], 400) << pitch.dump();
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(GetJson(c, base)["decision_list"].size(), 0u);

  const json d = PostJson(c, base + "/decisions",
                          {{"operator", "bo"},
                           {"action", "override"},
                           {"custom", {{"cell", {rx, ry}}, {"pitch", 0.1}}},
                           {"weights", {{"w_v", 0.5}, {"w_a", 0.2}, {"w_o", 0.3}}},
                           {"reason", "closer"}});
  ASSERT_EQ(d["_status"], 201) << d.dump();
  EXPECT_EQ(d["state"], "overridden");
  const json goal = GetJson(c, base + "/goal");
  EXPECT_EQ(goal["custom"], true);
  EXPECT_TRUE(goal["candidate_id"].is_null());
  EXPECT_EQ(goal["cell"], json({rx, ry}));
  EXPECT_DOUBLE_EQ(goal["camera_pitch"].get<double>(), 0.1);
  EXPECT_EQ(goal["world_from_camera"], v["world_from_camera"]);
  EXPECT_DOUBLE_EQ(goal["weights"]["w_v"].get<double>(), 0.5);
}

TEST_F(ServerTest, StaleApprovalIsRefusedWithTheReason) {
  const int64_t first = Submit(capture_a_);
  const int64_t second = Submit(capture_b_);
  ASSERT_GT(second, first);
  auto c = server_->Client();
  const std::string base = "/api/plans/" + std::to_string(first);
  const size_t audit = AuditCount(c);
  const json r = PostJson(c, base + "/decisions", {{"operator", "ana"}, {"action", "approve"}});
  EXPECT_EQ(r["_status"], 409) << r.dump();
  EXPECT_NE(r["error"].get<std::string>().find("no longer current"), std::string::npos) << r.dump();
  EXPECT_NE(r["error"].get<std::string>().find("newer capture"), std::string::npos) << r.dump();
  const json o = PostJson(c, base + "/decisions",
                          {{"operator", "ana"}, {"action", "override"}, {"candidate_id", 0}});
  EXPECT_EQ(o["_status"], 409) << o.dump();
  EXPECT_EQ(AuditCount(c), audit);
  const json p = GetJson(c, base);
  EXPECT_EQ(p["state"], "superseded");
  EXPECT_EQ(p["current"], false);
  EXPECT_EQ(p["decision_list"].size(), 0u);
  // A robot waiting on the old plan learns that it was superseded.
  const json w = GetJson(c, base + "/decision?wait=5");
  EXPECT_EQ(w["state"], "superseded");
  EXPECT_EQ(w["current"], false);
  // The current plan can be approved; rejecting the old one is allowed (a record, no goal).
  EXPECT_EQ(PostJson(c, "/api/plans/" + std::to_string(second) + "/decisions",
                     {{"operator", "ana"}, {"action", "approve"}})["_status"],
            201);
  EXPECT_EQ(PostJson(c, base + "/decisions",
                     {{"operator", "ana"}, {"action", "reject"}, {"reason", "old"}})["_status"],
            201);
}

TEST_F(ServerTest, BadRequestsGetA4xxAndChangeNothing) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const std::string dec = "/api/plans/" + std::to_string(row) + "/decisions";
  const size_t audit = AuditCount(c);
  struct Case {
    std::string path, body;
    int status;
  };
  const std::string big(2u << 20, ' ');
  const std::vector<Case> cases = {
      {dec, "{\"operator\": \"ana\", \"action\": ", 400},        // malformed JSON
      {dec, "[1, 2]", 400},                                      // not an object
      {dec, R"({"operator": "ana", "action": "launch"})", 400},  // unknown action
      {dec, R"({"action": "approve"})", 400},                    // no operator
      {dec, R"({"operator": "", "action": "approve"})", 400},    // empty operator
      {dec, R"({"operator": "ana", "action": "reject"})", 400},  // reject without reason
      {dec, R"({"operator": "ana", "action": "approve", "candidate_id": 99999})",
       400},  // unknown candidate
      {dec, R"({"operator": "ana", "action": "approve", "candidate_id": "x"})", 400},
      {dec, R"({"operator": "ana", "action": "approve", "weights": [0.5, 0.5, 0.5]})", 400},
      {dec, R"({"operator": "ana", "action": "override"})", 400},  // override of nothing
      {"/api/plans/9999/decisions", R"({"operator": "ana", "action": "approve"})",
       404},  // unknown plan
      {dec, "{\"operator\": \"ana\", \"action\": \"approve\", \"reason\": \"" + big + "\"}",
       413},  // > 1 MiB
      {"/api/captures", "{nope", 400},
      {"/api/captures", R"({"capture_dir": "/nonexistent/capture"})", 400},
      {"/api/captures", R"({"capture_dir": 42})", 400},
      {"/api/captures", R"({"capture_dir": ")" + capture_a_ + R"(", "options": {"positions": -5}})",
       400},
      {"/api/captures", R"({"capture_dir": ")" + capture_a_ + R"(", "options": {"bogus": 1}})",
       400},
      {"/api/captures",
       R"({"capture_dir": ")" + capture_a_ + R"(", "options": {"map_occluders": "yes"}})", 400},
      {"/api/captures", R"({"capture_dir": ")" + capture_a_ + R"(", "session": 777})", 404},
      {"/api/plans/" + std::to_string(row) + "/viewpoint", R"({"cell": [1], "pitch": 0})", 400},
  };
  for (const auto& k : cases) {
    auto r = c.Post(k.path, k.body, "application/json");
    ASSERT_TRUE(r) << k.path << " " << k.body.substr(0, 80);
    EXPECT_EQ(r->status, k.status) << k.path << " " << k.body.substr(0, 80) << " -> " << r->body;
    const json j = json::parse(r->body, nullptr, false);
    ASSERT_TRUE(j.is_object()) << r->body;
    EXPECT_TRUE(j["error"].is_string() && !j["error"].get<std::string>().empty()) << r->body;
  }
  // A capture that breaks the contract is refused whole.
  const std::string broken = dir_ + "/broken";
  fs::copy(capture_a_, broken, fs::copy_options::recursive);
  test::WriteText(broken + "/capture.json", "{\"format\": \"oanbv-capture\"");
  const json b = PostJson(c, "/api/captures", {{"capture_dir", broken}});
  EXPECT_EQ(b["_status"], 400) << b.dump();
  EXPECT_NE(b["error"].get<std::string>().find("capture.json"), std::string::npos) << b.dump();

  for (const char* path :
       {"/api/plans/9999", "/api/plans/9999/goal", "/api/plans/9999/overlay.png",
        "/api/sessions/9999/timeline", "/api/jobs/9999", "/api/no/such/endpoint"}) {
    const json j = GetJson(c, path);
    EXPECT_EQ(j["_status"], 404) << path << j.dump();
    EXPECT_TRUE(j["error"].is_string()) << path;
  }
  EXPECT_EQ(GetJson(c, "/api/plans/abc")["_status"], 404);
  EXPECT_EQ(GetJson(c, "/api/plans/1/decision?wait=soon")["_status"], 400);

  EXPECT_EQ(AuditCount(c), audit) << "a refused request must not write anything";
  EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 1u);
  EXPECT_EQ(GetJson(c, "/api/plans/" + std::to_string(row))["state"], "pending");
  EXPECT_EQ(GetJson(c, "/api/health")["ok"], true) << "the server survives every bad request";
}

TEST_F(ServerTest, MultipartUploadStoresTheCaptureAndRefusesBadPaths) {
  auto c = server_->Client();
  httplib::MultipartFormDataItems items;
  for (const auto& e : fs::recursive_directory_iterator(capture_a_)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), capture_a_).string();
    items.push_back({rel, test::ReadText(e.path().string()), rel, "application/octet-stream"});
  }
  items.push_back({"options", R"({"seed": 3})", "", ""});
  auto r = c.Post("/api/captures", items);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 201) << r->body;
  const json j = json::parse(r->body);
  const std::string stored = j["plan"]["capture_dir"];
  EXPECT_EQ(stored.rfind(fs::weakly_canonical(dir_ + "/captures").string(), 0), 0u) << stored;
  EXPECT_TRUE(fs::exists(stored + "/capture.json"));
  EXPECT_EQ(j["plan"]["capture_hash"], CaptureHash(capture_a_));

  const size_t audit = AuditCount(c);
  httplib::MultipartFormDataItems evil = items;
  evil.push_back({"../../evil.txt", "x", "../../evil.txt", "text/plain"});
  r = c.Post("/api/captures", evil);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400) << r->body;
  EXPECT_FALSE(fs::exists(dir_ + "/evil.txt"));
  EXPECT_FALSE(fs::exists(fs::path(dir_).parent_path() / "evil.txt"));
  // No manifest: refused, nothing left behind.
  httplib::MultipartFormDataItems no_manifest;
  for (const auto& it : items)
    if (it.name != "capture.json") no_manifest.push_back(it);
  r = c.Post("/api/captures", no_manifest);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400) << r->body;
  EXPECT_EQ(AuditCount(c), audit);
  size_t staging = 0;
  for (const auto& e : fs::directory_iterator(dir_ + "/captures"))
    staging += e.path().filename().string().rfind(".upload-", 0) == 0 ? 1 : 0;
  EXPECT_EQ(staging, 0u);
}

// A ROS 2 bag uploaded as the one file of a multipart body is imported
// (its newest colour image, or the one nearest the "at" field) and planned
// like the capture it was written from; a bad bag is a 400 that names the
// problem and leaves nothing under the captures directory.
TEST_F(ServerTest, ABagUploadIsImportedAndPlanned) {
  auto c = server_->Client();
  const json direct = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
  ASSERT_EQ(direct["_status"], 201) << direct.dump();
  const std::string bag_path = test::TempDir("bag_upload") + "/a.mcap";
  bag::WriteCaptureBag(ReadCapture(capture_a_), bag_path);
  const std::string bag_bytes = test::ReadText(bag_path);
  auto r = c.Post("/api/captures", httplib::MultipartFormDataItems{
                                       {"bag", bag_bytes, "a.mcap", "application/octet-stream"},
                                       {"at", "0", "", ""}});
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 201) << r->body;
  const json j = json::parse(r->body);
  EXPECT_EQ(j["plan"]["recommended_id"], direct["plan"]["recommended_id"]) << r->body;
  const Capture stored = ReadCapture(j["plan"]["capture_dir"].get<std::string>());
  EXPECT_EQ(stored.source, "import");
  EXPECT_EQ(stored.provenance["bag"], "upload.mcap");
  // Damaged: refused, nothing left.
  std::string broken = bag_bytes;
  broken.resize(broken.size() / 2);
  const size_t before = std::distance(fs::directory_iterator(dir_ + "/captures"), {});
  r = c.Post("/api/captures", httplib::MultipartFormDataItems{
                                  {"bag", broken, "a.mcap", "application/octet-stream"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400) << r->body;
  EXPECT_NE(r->body.find("the uploaded bag cannot be imported"), std::string::npos) << r->body;
  EXPECT_EQ(r->body.find(dir_), std::string::npos) << "no server path in " << r->body;
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_ + "/captures"), {}), before);
  // A bag with other files: which capture is meant is unclear.
  r = c.Post("/api/captures", httplib::MultipartFormDataItems{
                                  {"bag", bag_bytes, "a.mcap", "application/octet-stream"},
                                  {"rgb.png", "x", "rgb.png", "image/png"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400) << r->body;
}

TEST_F(ServerTest, OversizeUploadIs413) {
  ServerProcess small(test::TempDir("small"), {"--max-upload-mb", "0.5"});
  ASSERT_TRUE(small.running()) << small.Log();
  auto c = small.Client();
  httplib::MultipartFormDataItems items = {
      {"rgb.png", std::string(1u << 20, 'x'), "rgb.png", "image/png"}};
  auto r = c.Post("/api/captures", items);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 413);
  EXPECT_TRUE(json::parse(r->body, nullptr, false).contains("error")) << r->body;
  EXPECT_EQ(GetJson(c, "/api/health")["ok"], true);
}

TEST_F(ServerTest, ReplanMakesANewPlanThatSupersedesTheOld) {
  const int64_t row = Submit(capture_a_);
  auto c = server_->Client();
  const json r = PostJson(c, "/api/plans/" + std::to_string(row) + "/decisions",
                          {{"operator", "ana"}, {"action", "replan"}, {"reason", "robot slipped"}});
  ASSERT_EQ(r["_status"], 201) << r.dump();
  EXPECT_EQ(r["state"], "replan");
  const json job = GetJson(c, "/api/jobs/" + std::to_string(r["job"].get<int64_t>()) + "?wait=20");
  ASSERT_EQ(job["state"], "done") << job.dump();
  const int64_t next = job["plan"];
  EXPECT_GT(next, row);
  const json old = GetJson(c, "/api/plans/" + std::to_string(row));
  EXPECT_EQ(old["current"], false);
  EXPECT_EQ(GetJson(c, "/api/plans/current")["plan"], next);
}

TEST_F(ServerTest, MapOccludersCanBeTurnedOffPerRequest) {
  auto c = server_->Client();
  const json on =
      PostJson(c, "/api/captures", {{"capture_dir", capture_a_}, {"options", {{"positions", 20}}}});
  const json off = PostJson(
      c, "/api/captures",
      {{"capture_dir", capture_a_}, {"options", {{"positions", 20}, {"map_occluders", false}}}});
  ASSERT_EQ(on["_status"], 201) << on.dump();
  ASSERT_EQ(off["_status"], 201) << off.dump();
  const json a = GetJson(c, "/api/plans/" + std::to_string(on["plan"]["plan"].get<int64_t>()));
  const json b = GetJson(c, "/api/plans/" + std::to_string(off["plan"]["plan"].get<int64_t>()));
  EXPECT_EQ(a["plan_json"]["options"]["map_occluders"], true) << a["plan_json"]["options"].dump();
  EXPECT_EQ(b["plan_json"]["options"]["map_occluders"], false);
  EXPECT_NE(a["plan_json"]["plan_id"], b["plan_json"]["plan_id"]);
}

std::string RankingPath(int64_t row, double w_v, double w_a, double w_o) {
  return "/api/plans/" + std::to_string(row) + "/ranking?w_v=" + json(w_v).dump() +
         "&w_a=" + json(w_a).dump() + "&w_o=" + json(w_o).dump();
}

// The page's re-ranking is the C++ rule: for each weight triple the
// endpoint's order, ranks and S_total are what Reweighted gives on the
// stored plan, candidate by candidate.
TEST_F(ServerTest, RankingEqualsReweightedOnTheStoredPlan) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const Plan stored = Plan::FromJson(GetJson(c, "/api/plans/" + std::to_string(row))["plan_json"]);
  ASSERT_FALSE(stored.ranked.empty());
  std::vector<std::vector<int>> orders;
  for (const auto& [w_v, w_a, w_o] : {std::tuple{0.7, 0.2, 0.1}, std::tuple{0.0, 0.05, 0.95}}) {
    const Plan want = Reweighted(stored, w_v, w_a, w_o);
    const json got = GetJson(c, RankingPath(row, w_v, w_a, w_o));
    ASSERT_EQ(got["_status"], 200) << got.dump();
    EXPECT_EQ(got["plan"], row);
    EXPECT_EQ(got["plan_id"], stored.plan_id);
    EXPECT_DOUBLE_EQ(got["weights"]["w_v"].get<double>(), w_v);
    EXPECT_DOUBLE_EQ(got["weights"]["w_a"].get<double>(), w_a);
    EXPECT_DOUBLE_EQ(got["weights"]["w_o"].get<double>(), w_o);
    EXPECT_EQ(got["recommended_id"], want.recommended_id);
    const json& list = got["candidates"];
    ASSERT_EQ(list.size(), want.ranked.size());
    std::vector<int> order;
    for (size_t i = 0; i < list.size(); ++i) {
      const RankedCandidate& r = want.ranked[i];
      ASSERT_EQ(list[i].size(), 3u) << list[i].dump();
      EXPECT_EQ(list[i][0], r.candidate.id) << "position " << i;
      EXPECT_EQ(list[i][1], r.rank) << "position " << i;
      EXPECT_DOUBLE_EQ(list[i][2].get<double>(), r.score.S_total) << "position " << i;
      order.push_back(r.candidate.id);
    }
    // The eligible block (reachable, sees the target, enough in frame) comes first.
    const size_t n_eligible = got["n_eligible"];
    ASSERT_LE(n_eligible, want.ranked.size());
    EXPECT_GT(n_eligible, 0u);
    for (size_t i = 0; i < want.ranked.size(); ++i) {
      const RankedCandidate& r = want.ranked[i];
      const bool eligible = r.candidate.reachable && r.score.n_in > 0 &&
                            r.score.S_v >= stored.options.evaluator.min_in_frame;
      EXPECT_EQ(eligible, i < n_eligible) << "position " << i;
    }
    orders.push_back(order);
  }
  EXPECT_NE(orders[0], orders[1]) << "the two weight triples should rank differently";

  // Weights off 1 by less than 1e-3 are normalised as WeightsFromJson does.
  const app::Weights w =
      app::WeightsFromJson(json{{"w_v", 0.3}, {"w_a", 0.3}, {"w_o", 0.4005}}, "test");
  const json near = GetJson(c, RankingPath(row, 0.3, 0.3, 0.4005));
  ASSERT_EQ(near["_status"], 200) << near.dump();
  EXPECT_DOUBLE_EQ(near["weights"]["w_o"].get<double>(), w.w_o);
  EXPECT_EQ(near["recommended_id"], Reweighted(stored, w.w_v, w.w_a, w.w_o).recommended_id);
}

TEST_F(ServerTest, RankingRefusesBadWeightsAndUnknownPlans) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const std::string base = "/api/plans/" + std::to_string(row) + "/ranking";
  struct Case {
    std::string query, names;
  };
  const std::vector<Case> cases = {
      {"?w_v=-0.1&w_a=0.6&w_o=0.5", "'w_v'"},     // negative
      {"?w_v=0.2&w_a=-0.2&w_o=1", "'w_a'"},       // negative, summing to 1
      {"?w_v=0.5&w_a=0.5&w_o=0.5", "'weights'"},  // not summing to 1
      {"?w_v=0.1&w_a=0.1&w_o=0.7", "'weights'"},  // off by more than 1e-3
      {"?w_v=NaN&w_a=0.5&w_o=0.5", "'w_v'"},      // NaN
      {"?w_v=0.1&w_a=0.1&w_o=inf", "'w_o'"},      // infinite
      {"?w_v=0.1&w_a=abc&w_o=0.8", "'w_a'"},      // text
      {"?w_v=0.1&w_a=0.1&w_o=0.8x", "'w_o'"},     // trailing text
      {"?w_v=0.1&w_a=&w_o=0.8", "'w_a'"},         // empty
      {"?w_a=0.5&w_o=0.5", "'w_v'"},              // missing
      {"?w_v=0.5&w_a=0.5", "'w_o'"},              // missing
      {"", "'w_v'"},                              // none
  };
  for (const auto& k : cases) {
    const json r = GetJson(c, base + k.query);
    EXPECT_EQ(r["_status"], 400) << k.query << " -> " << r.dump();
    ASSERT_TRUE(r["error"].is_string()) << k.query << " -> " << r.dump();
    EXPECT_NE(r["error"].get<std::string>().find(k.names), std::string::npos)
        << k.query << ": the message should name " << k.names << ": " << r["error"];
  }
  const json unknown = GetJson(c, "/api/plans/9999/ranking?w_v=0.1&w_a=0.1&w_o=0.8");
  EXPECT_EQ(unknown["_status"], 404) << unknown.dump();
  EXPECT_NE(unknown["error"].get<std::string>().find("unknown plan 9999"), std::string::npos)
      << unknown.dump();
  EXPECT_EQ(GetJson(c, "/api/health")["ok"], true);
}

// Three plans are queued on the one planning worker; the last one is still
// queued or running after the other requests are answered, so they were
// answered while planning went on (no clock involved).
TEST_F(ServerTest, PlanningDoesNotBlockOtherRequests) {
  auto c = server_->Client();
  std::vector<std::string> jobs;
  for (int i = 0; i < 3; ++i) {
    const json r = PostJson(c, "/api/captures?wait=false",
                            {{"capture_dir", capture_a_}, {"options", {{"positions", 60}}}});
    ASSERT_EQ(r["_status"], 202) << r.dump();
    jobs.push_back(r["url"].get<std::string>());
  }
  EXPECT_EQ(GetJson(c, "/api/health")["ok"], true);
  EXPECT_EQ(GetJson(c, "/api/missions")["_status"], 200);
  EXPECT_EQ(GetJson(c, "/api/plans")["_status"], 200);
  const json last = GetJson(c, jobs.back());
  EXPECT_TRUE(last["state"] == "queued" || last["state"] == "running")
      << "the requests above were answered after planning ended: " << last.dump();
  const json state = GetJson(c, "/api/state");
  EXPECT_FALSE(state["jobs"].empty()) << state.dump();
  for (const auto& url : jobs) {
    const json job = GetJson(c, url + "?wait=20");
    EXPECT_EQ(job["state"], "done") << job.dump();
  }
}

TEST_F(ServerTest, ReviewTimelineShowsDecisionsAndTheAfterMoveCapture) {
  const int64_t first = Submit(capture_a_);
  auto c = server_->Client();
  ASSERT_EQ(PostJson(c, "/api/plans/" + std::to_string(first) + "/decisions",
                     {{"operator", "ana"}, {"action", "approve"}})["_status"],
            201);
  const int64_t second = Submit(capture_b_);
  const json state = GetJson(c, "/api/state");
  const int64_t session = state["session"];
  const json t = GetJson(c, "/api/sessions/" + std::to_string(session) + "/timeline");
  ASSERT_EQ(t["entries"].size(), 2u) << t.dump();
  const auto& e0 = t["entries"][0];
  EXPECT_EQ(e0["state"], "approved");
  ASSERT_EQ(e0["decision_list"].size(), 1u);
  EXPECT_EQ(e0["decision_list"][0]["operator"], "ana");
  EXPECT_TRUE(e0["decision_list"][0]["preview_url"].is_string());
  EXPECT_EQ(e0["after_move"]["plan"], second);
  EXPECT_TRUE(t["entries"][1]["after_move"].is_null());
  const json m = GetJson(c, "/api/missions");
  ASSERT_FALSE(m["missions"].empty());
  EXPECT_EQ(m["missions"][0]["sessions"][0]["plans"], 2);
}

// A plan made with non-default options is re-made from its own options
// after a restart, whatever the new server's defaults: a custom viewpoint
// placed exactly on a stored candidate (its cell, yaw and pitch) gets that
// candidate's stored n_in and n_occ, before and after the restart.
TEST(ServerReload, APlanIsReMadeFromItsOwnOptionsAfterARestart) {
  const std::string dir = test::TempDir();
  const std::string capture = WriteFixture(dir + "/capture", 3);
  const json options = {{"seed", 4},           {"positions", 12},
                        {"pitches", 3},        {"weights", {0.2, 0.3, 0.5}},
                        {"min_in_frame", 0.1}, {"max_unmapped", 0.5}};
  int64_t row = 0;
  json stored;
  std::vector<json> before;
  auto probe = [&](httplib::Client& c, const json& cand, const json& map) {
    const double res = map["resolution"], ox = map["origin"][0], oy = map["origin"][1];
    const int ix = static_cast<int>(std::lround((cand["base"]["x"].get<double>() - ox) / res));
    const int iy = static_cast<int>(std::lround((cand["base"]["y"].get<double>() - oy) / res));
    return PostJson(c, "/api/plans/" + std::to_string(row) + "/viewpoint",
                    {{"cell", {ix, iy}}, {"pitch", cand["pitch"]}, {"yaw", cand["base"]["yaw"]}});
  };
  std::vector<json> probed;  // the candidates probed: reachable ones that see the person
  {
    ServerProcess server(dir + "");
    ASSERT_TRUE(server.running()) << server.Log();
    auto c = server.Client();
    const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}, {"options", options}});
    ASSERT_EQ(r["_status"], 201) << r.dump();
    row = r["plan"]["plan"].get<int64_t>();
    stored = GetJson(c, "/api/plans/" + std::to_string(row))["plan_json"];
    ASSERT_TRUE(stored.is_object());
    EXPECT_EQ(stored["options"]["seed"], 4);
    EXPECT_EQ(stored["options"]["map_occluders"], true);
    const json map = GetJson(c, "/api/plans/" + std::to_string(row) + "/scene")["elevation"];
    for (const json& cand : stored["candidates"]) {
      if (!cand["reachable"].get<bool>() || cand["n_in"].get<int>() == 0) continue;
      const json v = probe(c, cand, map);
      ASSERT_EQ(v["_status"], 200) << v.dump();
      EXPECT_EQ(v["score"]["n_in"], cand["n_in"]) << "candidate " << cand["id"];
      EXPECT_EQ(v["score"]["n_occ"], cand["n_occ"]) << "candidate " << cand["id"];
      probed.push_back(cand);
      if (probed.size() >= 8) break;
    }
    ASSERT_GE(probed.size(), 3u);
  }
  // Restarted with other defaults: the reload must not use them.
  ServerProcess server(dir + "", {"--no-map-occluders", "--seed", "9", "--min-in-frame", "0.4"});
  ASSERT_TRUE(server.running()) << server.Log();
  auto c = server.Client();
  const json again = GetJson(c, "/api/plans/" + std::to_string(row));
  ASSERT_EQ(again["_status"], 200) << again.dump();
  EXPECT_EQ(again["plan_json"]["plan_id"], stored["plan_id"]);
  const json map = GetJson(c, "/api/plans/" + std::to_string(row) + "/scene")["elevation"];
  for (const json& cand : probed) {
    const json v = probe(c, cand, map);
    ASSERT_EQ(v["_status"], 200) << v.dump();
    EXPECT_EQ(v["score"]["n_in"], cand["n_in"]) << "candidate " << cand["id"] << " after restart";
    EXPECT_EQ(v["score"]["n_occ"], cand["n_occ"]) << "candidate " << cand["id"] << " after restart";
  }
}

// A token is made at every start, printed in the page's URL and written to
// --token-file; two starts make two different tokens.
TEST(ServerAuth, ATokenIsMadeAtEveryStartAndPrintedInTheUrl) {
  std::string first;
  for (int i = 0; i < 2; ++i) {
    ServerProcess s(test::TempDir("newtoken"));
    ASSERT_TRUE(s.running()) << s.Log();
    EXPECT_TRUE(std::regex_match(s.token(), std::regex("[0-9a-f]{48}"))) << s.token();
    EXPECT_NE(s.Log().find("http://127.0.0.1:" + std::to_string(s.port()) + "/?token=" + s.token()),
              std::string::npos)
        << s.Log();
    EXPECT_NE(s.token(), first);
    first = s.token();
  }
}

TEST(ServerAuth, NoTokenIsForLoopbackOnlyAndWarns) {
  ServerProcess wide(test::TempDir("notoken"), {"--host", "0.0.0.0", "--no-token"});
  EXPECT_FALSE(wide.running());
  EXPECT_EQ(wide.exit_code(), 2);
  EXPECT_NE(wide.Log().find("--no-token is allowed on loopback only"), std::string::npos)
      << wide.Log();
  ServerProcess both(test::TempDir("notoken"), {"--no-token", "--token", "abcdefgh12"});
  EXPECT_FALSE(both.running());
  EXPECT_EQ(both.exit_code(), 2);

  const std::string dir = test::TempDir("notoken");
  const std::string capture = WriteFixture(dir + "/capture", 1);
  ServerProcess s(dir, {"--no-token"});
  ASSERT_TRUE(s.running()) << s.Log();
  EXPECT_NE(s.Log().find("warning: --no-token"), std::string::npos) << s.Log();
  auto c = s.ClientWith("");
  const json sub = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  ASSERT_EQ(sub["_status"], 201) << sub.dump();
  const json d =
      PostJson(c, "/api/plans/" + std::to_string(sub["plan"]["plan"].get<int64_t>()) + "/decisions",
               {{"operator", "ana"}, {"action", "reject"}, {"reason", "test"}});
  ASSERT_EQ(d["_status"], 201) << d.dump();
  EXPECT_EQ(d["decision"]["credential"], "no-token");
  // Without a token the Host and Origin rules still hold.
  const RawAnswer evil = RawRequest(s.port(), "POST", "/api/sessions",
                                    {{"Host", "127.0.0.1:" + std::to_string(s.port())},
                                     {"Origin", "http://evil.example"},
                                     {"Content-Type", "application/json"}},
                                    R"({"name": "x"})");
  EXPECT_EQ(evil.status, 403);
}

TEST(ServerAuth, AGivenTokenGuardsTheApiOnAWildcardBind) {
  const std::string token = "s3cret-token-123";
  const std::string dir = test::TempDir("token");
  ServerProcess s(dir, {"--host", "0.0.0.0", "--token", token});
  ASSERT_TRUE(s.running()) << s.Log();
  EXPECT_EQ(s.token(), token);
  auto anon = s.ClientWith("");
  for (const char* path : {"/api/plans", "/api/state", "/api/missions", "/api/audit",
                           "/api/plans/1", "/api/plans/1/overlay.png", "/api/jobs/1"}) {
    auto r = anon.Get(path);
    ASSERT_TRUE(r) << path;
    EXPECT_EQ(r->status, 401) << path;
    EXPECT_EQ(r->get_header_value("WWW-Authenticate"), "Bearer") << path;
    const json j = json::parse(r->body, nullptr, false);
    EXPECT_NE(j.value("error", "").find("requires its token"), std::string::npos) << r->body;
  }
  auto wrong = s.ClientWith("wrong-token-456");
  auto r = wrong.Get("/api/plans");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 401);
  EXPECT_NE(Body(r).value("error", "").find("wrong token"), std::string::npos) << r->body;
  EXPECT_EQ(s.Client().Get("/api/plans")->status, 200);
  EXPECT_EQ(anon.Get(("/api/plans?token=" + token).c_str())->status, 200);
  // The health check needs no token and then says nothing but "ok".
  const json h = GetJson(anon, "/api/health");
  EXPECT_EQ(h["_status"], 200);
  EXPECT_EQ(h.size(), 2u) << h.dump();  // ok and the test's _status
  auto full = s.Client();
  EXPECT_TRUE(GetJson(full, "/api/health").contains("session"));
  // The page and its static files hold no data and need no token; the page
  // carries no token either.
  for (const char* path : {"/", "/assets/app.js", "/assets/style.css"}) {
    auto p = anon.Get(path);
    ASSERT_TRUE(p) << path;
    EXPECT_EQ(p->status, 200) << path;
    EXPECT_EQ(p->body.find(token), std::string::npos) << path;
  }
}

// Every refusal below answers 4xx with a message and stores nothing: the
// decisions of the plan and the audit trail are counted before and after.
class ServerAttackTest : public ServerTest {
 protected:
  void SetUp() override {
    ServerTest::SetUp();
    row_ = Submit(capture_a_);
    ASSERT_GT(row_, 0);
    auto c = server_->Client();
    audit_ = AuditCount(c);
    host_ = "127.0.0.1:" + std::to_string(server_->port());
  }
  void ExpectNothingStored() {
    auto c = server_->Client();
    EXPECT_EQ(AuditCount(c), audit_) << "a refused request must not write anything";
    const json plan = GetJson(c, "/api/plans/" + std::to_string(row_));
    EXPECT_EQ(plan["decision_list"].size(), 0u) << plan["decision_list"].dump();
    EXPECT_EQ(plan["state"], "pending");
    EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 1u);
  }
  static void ExpectRefused(const RawAnswer& a, int status, const std::string& what,
                            const std::string& says) {
    EXPECT_EQ(a.status, status) << what << ": " << a.body.dump();
    ASSERT_TRUE(a.body.is_object()) << what;
    ASSERT_TRUE(a.body["error"].is_string()) << what << ": " << a.body.dump();
    EXPECT_NE(a.body["error"].get<std::string>().find(says), std::string::npos)
        << what << ": " << a.body["error"];
    EXPECT_FALSE(a.head.find("access-control-allow") != std::string::npos) << what << a.head;
  }
  std::string Decisions() const { return "/api/plans/" + std::to_string(row_) + "/decisions"; }
  std::string Bearer() const { return "Bearer " + server_->token(); }

  int64_t row_ = 0;
  size_t audit_ = 0;
  std::string host_;
};

// The request any web page could make from the operator's browser: a
// text/plain POST needs no CORS preflight.
TEST_F(ServerAttackTest, CrossOriginTextPlainApproveIsRefused) {
  const std::string approve = R"({"operator": "mallory", "action": "approve"})";
  const int port = server_->port();
  ExpectRefused(
      RawRequest(
          port, "POST", Decisions(),
          {{"Host", host_}, {"Origin", "http://evil.example"}, {"Content-Type", "text/plain"}},
          approve),
      403, "the issue's curl", "cross-origin");
  // Each rule holds on its own, even with the token.
  ExpectRefused(RawRequest(port, "POST", Decisions(),
                           {{"Host", host_},
                            {"Origin", "http://evil.example"},
                            {"Content-Type", "application/json"},
                            {"Authorization", Bearer()}},
                           approve),
                403, "foreign origin with the token", "cross-origin");
  ExpectRefused(RawRequest(port, "POST", Decisions(),
                           {{"Host", host_},
                            {"Origin", "http://" + host_},
                            {"Content-Type", "text/plain"},
                            {"Authorization", Bearer()}},
                           approve),
                415, "text/plain from the page's own origin", "application/json");
  ExpectRefused(
      RawRequest(port, "POST", Decisions(),
                 {{"Host", host_}, {"Origin", "null"}, {"Content-Type", "text/plain"}}, approve),
      403, "Origin null (sandboxed frame)", "cross-origin");
  ExpectRefused(RawRequest(port, "POST", Decisions(),
                           {{"Host", host_}, {"Content-Type", "text/plain"}}, approve),
                401, "no Origin, no token", "token");
  // A refused request's body is read, never taken as the next request.
  const std::string smuggled =
      std::string(5000, 'x') + "POST " + Decisions() + " HTTP/1.1\r\nHost: " + host_ +
      "\r\nContent-Type: application/json\r\nAuthorization: " + Bearer() +
      "\r\nContent-Length: " + std::to_string(approve.size()) + "\r\n\r\n" + approve;
  ExpectRefused(
      RawRequest(
          port, "POST", Decisions(),
          {{"Host", host_}, {"Origin", "http://evil.example"}, {"Content-Type", "text/plain"}},
          smuggled),
      403, "a request hidden in a refused body", "cross-origin");
  ExpectNothingStored();
  // The same decision through the page's way is stored.
  const RawAnswer ok = RawRequest(port, "POST", Decisions(),
                                  {{"Host", host_},
                                   {"Origin", "http://" + host_},
                                   {"Content-Type", "application/json; charset=utf-8"},
                                   {"Authorization", Bearer()}},
                                  R"({"operator": "ana", "action": "approve"})");
  EXPECT_EQ(ok.status, 201) << ok.body.dump();
}

// DNS rebinding: a hostile name resolved to 127.0.0.1 reaches the server
// with its own name in Host.
TEST_F(ServerAttackTest, ForeignHostIsRefused) {
  const int port = server_->port();
  const std::string p = std::to_string(port);
  for (const std::string& host :
       std::vector<std::string>{"evil.example:" + p, "evil.example", "127.0.0.1:1",
                                "localhost.evil.example:" + p, std::string("")}) {
    for (const char* path : {"/api/plans", "/", "/assets/app.js", "/api/health"})
      ExpectRefused(RawRequest(port, "GET", path, {{"Host", host}, {"Authorization", Bearer()}}),
                    403, "Host '" + host + "' " + path, "not this server's address");
    ExpectRefused(
        RawRequest(
            port, "POST", Decisions(),
            {{"Host", host}, {"Content-Type", "application/json"}, {"Authorization", Bearer()}},
            R"({"operator": "mallory", "action": "approve"})"),
        403, "Host '" + host + "' approve", "not this server's address");
  }
  ExpectNothingStored();
  for (const std::string& host : {host_, "localhost:" + p, "LOCALHOST:" + p, "[::1]:" + p}) {
    const RawAnswer a =
        RawRequest(port, "GET", "/api/plans", {{"Host", host}, {"Authorization", Bearer()}});
    EXPECT_EQ(a.status, 200) << host << ": " << a.body.dump();
  }
}

TEST(ServerAuth, AllowHostAddsANameToTheHostRule) {
  ServerProcess s(test::TempDir("allowhost"), {"--allow-host", "robot.local"});
  ASSERT_TRUE(s.running()) << s.Log();
  const std::string p = std::to_string(s.port());
  for (const std::string& host :
       std::vector<std::string>{"robot.local:" + p, "robot.local", "127.0.0.1:" + p})
    EXPECT_EQ(RawRequest(s.port(), "GET", "/api/plans",
                         {{"Host", host}, {"Authorization", "Bearer " + s.token()}})
                  .status,
              200)
        << host;
  EXPECT_EQ(RawRequest(s.port(), "GET", "/api/plans",
                       {{"Host", "other.local:" + p}, {"Authorization", "Bearer " + s.token()}})
                .status,
            403);
  // The origin of an allowed name is the server's own.
  EXPECT_EQ(RawRequest(s.port(), "POST", "/api/sessions",
                       {{"Host", "robot.local:" + p},
                        {"Origin", "http://robot.local:" + p},
                        {"Content-Type", "application/json"},
                        {"Authorization", "Bearer " + s.token()}},
                       R"({"name": "field"})")
                .status,
            201);
}

TEST_F(ServerAttackTest, MissingOrWrongTokenIs401) {
  const int port = server_->port();
  const std::string approve = R"({"operator": "mallory", "action": "approve"})";
  for (const std::string& auth :
       {std::string(""), std::string("Bearer wrong-token-1234"), std::string("Bearer "),
        "Basic " + server_->token(), "Bearer " + server_->token() + "x"}) {
    std::vector<std::pair<std::string, std::string>> h = {{"Host", host_},
                                                          {"Content-Type", "application/json"}};
    if (!auth.empty()) h.push_back({"Authorization", auth});
    ExpectRefused(RawRequest(port, "POST", Decisions(), h, approve), 401,
                  "approve with '" + auth + "'", "token");
    ExpectRefused(
        RawRequest(port, "POST", "/api/captures", h, R"({"capture_dir": ")" + capture_b_ + R"("})"),
        401, "submit with '" + auth + "'", "token");
    ExpectRefused(RawRequest(port, "POST", "/api/sessions", h, R"({"name": "x"})"), 401,
                  "new session with '" + auth + "'", "token");
    ExpectRefused(RawRequest(port, "GET", "/api/plans/" + std::to_string(row_) + "/goal", h), 401,
                  "goal with '" + auth + "'", "token");
    ExpectRefused(RawRequest(port, "GET", Decisions() + "?token=wrong-token-1234", h), 401,
                  "wrong ?token", "token");
  }
  ExpectNothingStored();
}

TEST_F(ServerAttackTest, WrongContentTypeIs415OnEveryStateChangingRoute) {
  const int port = server_->port();
  const std::string r = std::to_string(row_);
  const std::vector<std::pair<std::string, std::string>> routes = {
      {"/api/plans/" + r + "/decisions", R"({"operator": "mallory", "action": "approve"})"},
      {"/api/plans/" + r + "/viewpoint", R"({"cell": [1, 1], "pitch": 0})"},
      {"/api/captures", R"({"capture_dir": ")" + capture_b_ + R"("})"},
      {"/api/sessions", R"({"name": "mallory"})"},
  };
  for (const auto& [path, body] : routes)
    for (const std::string& type : {std::string(""), std::string("text/plain"),
                                    std::string("application/x-www-form-urlencoded"),
                                    std::string("multipart/form-data; boundary=x"),
                                    std::string("application/jsonx"), std::string("text/json")}) {
      if (path == "/api/captures" && type.rfind("multipart/", 0) == 0) continue;  // an upload
      std::vector<std::pair<std::string, std::string>> h = {{"Host", host_},
                                                            {"Authorization", Bearer()}};
      if (!type.empty()) h.push_back({"Content-Type", type});
      ExpectRefused(RawRequest(port, "POST", path, h, body), 415,
                    "POST " + path + " as '" + type + "'", "Content-Type: application/json");
    }
  for (const char* method : {"PUT", "DELETE", "PATCH"})
    ExpectRefused(
        RawRequest(port, method, "/api/plans/" + r + "/decisions",
                   {{"Host", host_}, {"Authorization", Bearer()}, {"Content-Type", "text/plain"}},
                   "{}"),
        415, method, "Content-Type");
  ExpectNothingStored();
}

TEST_F(ServerAttackTest, OversizedAndMalformedBodiesAreRefused) {
  const int port = server_->port();
  const std::vector<std::pair<std::string, std::string>> h = {
      {"Host", host_}, {"Authorization", Bearer()}, {"Content-Type", "application/json"}};
  const std::string big = R"({"operator": "ana", "action": "approve", "reason": ")" +
                          std::string(2u << 20, 'x') + "\"}";
  ExpectRefused(RawRequest(port, "POST", Decisions(), h, big), 413, "2 MiB decision", "exceeds");
  ExpectRefused(RawRequest(port, "POST", "/api/sessions", h,
                           R"({"name": ")" + std::string(2u << 20, 'y') + "\"}"),
                413, "2 MiB session", "exceeds");
  for (const std::string& bad :
       {std::string("{\"operator\": \"ana\", \"action\": "), std::string("\xff\xfe{}"),
        std::string("{\"operator\": \"ana\"}}"), std::string("[[[[[[[[[[[["), std::string("")}) {
    const RawAnswer a = RawRequest(port, "POST", Decisions(), h, bad);
    ExpectRefused(a, 400, "body '" + bad + "'", bad.empty() ? "JSON body" : "JSON");
  }
  ExpectNothingStored();
}

// Every answer says nosniff and grants no other origin; the page has a
// strict Content-Security-Policy and sends no referrer (the token is in the
// URL it was opened with).
TEST_F(ServerAttackTest, SecurityHeadersOnEveryAnswer) {
  const int port = server_->port();
  const std::string r = std::to_string(row_);
  struct Case {
    std::string method, path;
    std::vector<std::pair<std::string, std::string>> headers;
    int status;
  };
  const auto tok = std::make_pair(std::string("Authorization"), Bearer());
  const auto host = std::make_pair(std::string("Host"), host_);
  const auto evil = std::make_pair(std::string("Origin"), std::string("http://evil.example"));
  const std::vector<Case> cases = {
      {"GET", "/", {host}, 200},
      {"GET", "/assets/app.js", {host}, 200},
      {"GET", "/api/plans", {host, tok}, 200},
      {"GET", "/api/plans/" + r + "/overlay.png", {host, tok}, 200},
      {"GET", "/api/plans", {host}, 401},
      {"GET", "/api/plans", {{"Host", "evil.example"}, tok}, 403},
      {"GET", "/api/plans", {host, tok, evil}, 403},
      {"GET", "/api/no/such", {host, tok}, 404},
      {"GET", "/assets/..%2fserver.cc", {host}, 400},
      {"POST", "/api/sessions", {host, tok, {"Content-Type", "text/plain"}}, 415},
      {"OPTIONS",
       "/api/plans/" + r + "/decisions",
       {host,
        evil,
        {"Access-Control-Request-Method", "POST"},
        {"Access-Control-Request-Headers", "content-type, authorization"}},
       403},
      {"OPTIONS", "/api/plans", {host, {"Access-Control-Request-Method", "GET"}}, 405},
  };
  for (const auto& k : cases) {
    const RawAnswer a = RawRequest(port, k.method, k.path, k.headers);
    const std::string what = k.method + " " + k.path;
    EXPECT_EQ(a.status, k.status) << what << ": " << a.body.dump();
    EXPECT_EQ(a.Header("x-content-type-options"), " nosniff") << what;
    EXPECT_EQ(a.Header("referrer-policy"), " no-referrer") << what;
    EXPECT_EQ(a.head.find("access-control-allow"), std::string::npos) << what << "\n" << a.head;
    EXPECT_EQ(a.head.find("set-cookie"), std::string::npos) << what;
    if (k.status >= 400) {
      EXPECT_TRUE(a.body.contains("error")) << what;
    }
  }
  const RawAnswer page = RawRequest(port, "GET", "/", {host});
  const std::string csp = page.Header("content-security-policy");
  for (const char* d : {"default-src 'self'", "img-src 'self' data: blob:", "connect-src 'self'",
                        "object-src 'none'", "base-uri 'none'", "frame-ancestors 'none'"})
    EXPECT_NE(csp.find(d), std::string::npos) << d << " missing from" << csp;
  // Scripts: files of this origin and the import map by its hash, nothing inline.
  EXPECT_TRUE(std::regex_search(csp, std::regex("script-src 'self' 'sha256-[A-Za-z0-9+/]+=*';")))
      << csp;
  EXPECT_EQ(csp.find("unsafe-inline"), std::string::npos) << csp;
  EXPECT_EQ(csp.find("unsafe-eval"), std::string::npos) << csp;
  auto c = server_->Client();
  const std::string html = c.Get("/")->body;
  std::smatch m;
  const std::regex script("<script([^>]*)>([^<]*)</script>");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), script);
       it != std::sregex_iterator(); ++it) {
    const std::string attrs = (*it)[1], text = (*it)[2];
    EXPECT_TRUE(attrs.find("src=") != std::string::npos ||
                attrs.find("importmap") != std::string::npos)
        << "inline script: " << it->str();
  }
  EXPECT_EQ(html.find(" style="), std::string::npos) << "inline style attributes";
  EXPECT_EQ(html.find("<style"), std::string::npos) << "inline style element";
}

// Who decided: the credential (not the token) and the client address, in
// the decision, the timeline and `oanbv review`.
TEST_F(ServerAttackTest, DecisionsRecordTheCredentialAndTheAddress) {
  auto c = server_->Client();
  const json d = PostJson(c, Decisions(), {{"operator", "ana"}, {"action", "approve"}});
  ASSERT_EQ(d["_status"], 201) << d.dump();
  const std::string want = "token:" + Sha256Prefix(server_->token());
  EXPECT_EQ(d["decision"]["credential"], want) << d.dump();
  EXPECT_EQ(d["decision"]["remote_addr"], "127.0.0.1");
  EXPECT_EQ(d.dump().find(server_->token()), std::string::npos)
      << "the token itself is never stored";
  const json state = GetJson(c, "/api/state");
  const json t =
      GetJson(c, "/api/sessions/" + std::to_string(state["session"].get<int64_t>()) + "/timeline");
  EXPECT_EQ(t["entries"][0]["decision_list"][0]["credential"], want) << t.dump();
  EXPECT_EQ(t["entries"][0]["decision_list"][0]["remote_addr"], "127.0.0.1");
  const auto r = test::RunCli("review --db " + server_->db() + " --session " +
                              std::to_string(state["session"].get<int64_t>()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("[via " + want + " from 127.0.0.1]"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find(server_->token()), std::string::npos);
}

TEST(ServerDurability, KillNineLosesNoAcknowledgedDecision) {
  const std::string dir = test::TempDir("kill9");
  const std::string capture = WriteFixture(dir + "/capture", 1);
  ServerProcess s(dir);
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  const json sub = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  ASSERT_EQ(sub["_status"], 201) << sub.dump();
  const int64_t row = sub["plan"]["plan"];
  // Two writers hammer the decision endpoint; the server is killed mid-stream.
  std::mutex mu;
  std::vector<int64_t> acked;
  std::atomic<bool> stop{false};
  auto writer = [&](int w) {
    auto wc = s.Client();
    wc.set_read_timeout(2, 0);
    for (int i = 0; !stop; ++i) {
      const json d = PostJson(wc, "/api/plans/" + std::to_string(row) + "/decisions",
                              {{"operator", "w" + std::to_string(w)},
                               {"action", "reject"},
                               {"reason", "burst " + std::to_string(i)}});
      if (d["_status"] == 201) {
        std::lock_guard<std::mutex> lock(mu);
        acked.push_back(d["decision"]["id"]);
      } else if (d["_status"] == -1) {
        break;  // the server is gone
      }
    }
  };
  std::thread a(writer, 1), b(writer, 2);
  for (int i = 0; i < 200; ++i) {
    {
      std::lock_guard<std::mutex> lock(mu);
      if (acked.size() >= 40) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  s.Stop(SIGKILL);
  stop = true;
  a.join();
  b.join();
  ASSERT_GE(acked.size(), 10u);
  auto store = OpenSqliteSessionStore(s.db());
  std::set<int64_t> stored;
  for (const auto& d : store->Decisions(row)) stored.insert(d.id);
  for (int64_t id : acked)
    EXPECT_TRUE(stored.count(id)) << "acknowledged decision " << id << " was lost";
}

}  // namespace
}  // namespace oanbv

namespace oanbv {
namespace {

// `oanbv plan --ask` reads the decision from stdin and stores it in the same
// store; `oanbv review` and `oanbv report` read it back.
TEST(TerminalMode, AskStoresDecisionsReviewAndReportReadThem) {
  const std::string dir = test::TempDir("ask");
  const std::string capture = WriteFixture(dir + "/capture", 1);
  const std::string db = dir + "/sessions.db";
  const std::string flags =
      " --positions 8 --pitches 3 --ask --db " + db + " --operator tom --mission m --session s";
  test::WriteText(dir + "/in1", "a 99999\nw 0.5 0.2 0.3\na\n");
  auto r = test::RunCli("plan " + capture + flags + " < " + dir + "/in1");
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("not recorded"), std::string::npos)
      << "an unknown candidate is refused, then re-asked";
  EXPECT_NE(r.out.find("stored: approve"), std::string::npos) << r.out;
  test::WriteText(dir + "/in2", "r\nr too dark\n");
  r = test::RunCli("plan " + capture + flags + " < " + dir + "/in2");
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  test::WriteText(dir + "/in3", "");
  r = test::RunCli("plan " + capture + flags + " < " + dir + "/in3");
  EXPECT_EQ(r.exit_code, 2) << "end of input without a decision";

  auto store = OpenSqliteSessionStore(db);
  ASSERT_EQ(store->Missions().size(), 1u);
  const auto sessions = store->Sessions(store->Missions()[0].id);
  ASSERT_EQ(sessions.size(), 1u);
  const auto plans = store->Plans(sessions[0].id);
  ASSERT_EQ(plans.size(), 3u);
  const auto d1 = store->Decisions(plans[0].id);
  ASSERT_EQ(d1.size(), 1u);
  EXPECT_EQ(d1[0].action, DecisionAction::kApprove);
  EXPECT_EQ(d1[0].operator_name, "tom");
  EXPECT_EQ(d1[0].credential, "terminal");
  EXPECT_EQ(d1[0].remote_addr, "");
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(d1[0].goal)["weights"]["w_v"].get<double>(), 0.5);
  const auto d2 = store->Decisions(plans[1].id);
  ASSERT_EQ(d2.size(), 1u);
  EXPECT_EQ(d2[0].action, DecisionAction::kReject);
  EXPECT_EQ(d2[0].reason, "too dark");
  EXPECT_TRUE(store->Decisions(plans[2].id).empty());
  store.reset();

  r = test::RunCli("review --db " + db);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("3 plans, 2 decisions"), std::string::npos) << r.out;
  r = test::RunCli("review --db " + db + " --session " + std::to_string(sessions[0].id));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("[via terminal]"), std::string::npos) << r.out;
  r = test::RunCli("review --db " + db + " --session " + std::to_string(sessions[0].id) +
                   " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto timeline = nlohmann::json::parse(r.out);
  ASSERT_EQ(timeline.size(), 3u);
  EXPECT_EQ(timeline[0]["state"], "approved");
  EXPECT_EQ(timeline[0]["decisions"][0]["credential"], "terminal");
  EXPECT_EQ(timeline[1]["state"], "rejected");
  EXPECT_EQ(timeline[2]["state"], "pending");
  r = test::RunCli("review --db " + dir + "/missing.db");
  EXPECT_EQ(r.exit_code, 2);

  r = test::RunCli("report " + std::to_string(sessions[0].id) + " --db " + db + " --out " + dir +
                   "/report");
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const std::string html = test::ReadText(dir + "/report/report.html");
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);
  EXPECT_NE(html.find("too dark"), std::string::npos);
  EXPECT_NE(html.find("[via terminal]"), std::string::npos) << "the report says who decided";
  EXPECT_EQ(html.find("<script"), std::string::npos) << "self-contained and static";
  EXPECT_TRUE(
      fs::exists(dir + "/report/images/plan" + std::to_string(plans[0].id) + "_overlay.png"));
  r = test::RunCli("report 999 --db " + db + " --out " + dir + "/report2");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_FALSE(fs::exists(dir + "/report2"));
}

}  // namespace
}  // namespace oanbv
