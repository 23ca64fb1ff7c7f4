// What a request may make `oanbv serve` read, and what its errors may say:
// a capture_dir must lie under --captures or an --allow-dir directory (or
// be a --plan directory), else 400 with one message whether or not the
// path exists; no capture file may be a link out of its capture; error
// bodies name fields and the client's own names, never the server's paths,
// PID or working directory. Also the numeric parameters and multipart parts
// that used to answer 500 or a bare "bad request". Nothing refused changes
// what is stored.
#include <gtest/gtest.h>

#include <algorithm>

#include <filesystem>
#include <string>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "datasets/capture.h"
#include "tests/app/server_harness.h"
#include "tests/test_util.h"

#include <httplib.h>

namespace oanbv {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace test;  // the server harness

// Every regular file of a capture directory as multipart parts named by
// their path inside it.
httplib::MultipartFormDataItems UploadItems(const std::string& capture) {
  httplib::MultipartFormDataItems items;
  for (const auto& e : fs::recursive_directory_iterator(capture)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), capture).string();
    items.push_back({rel, ReadText(e.path().string()), rel, "application/octet-stream"});
  }
  return items;
}

size_t PlanCount(httplib::Client& c) { return GetJson(c, "/api/plans")["plans"].size(); }

size_t StagingDirs(const std::string& captures) {
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(captures))
    n += e.path().filename().string().rfind(".upload-", 0) == 0 ? 1 : 0;
  return n;
}

class ServerPathsTest : public ServerTest {
 protected:
  // A valid capture outside every directory the server may read: a sibling
  // of the test directory whose name starts with the test directory's
  // name. Its camera image is the fixture's, inverted, so that a test can
  // tell it from the fixture's.
  std::string Outside() {
    if (!outside_.empty()) return outside_;
    outside_ = WriteFixture(TempDir("outside") + "/capture", 5);
    const cv::Mat rgb = cv::imread(outside_ + "/rgb.png", cv::IMREAD_COLOR);
    cv::imwrite(outside_ + "/rgb.png", cv::Scalar::all(255) - rgb);
    return outside_;
  }
  // What no error body may hold: the server's own absolute paths, its
  // working directory (the test's: the child inherits it) and its PID.
  void ExpectNothingOfTheServer(const json& answer, const std::string& what) {
    const std::string body = answer.dump();
    const std::string root = fs::canonical(dir_ + "/captures").string();
    EXPECT_EQ(body.find(root), std::string::npos) << what << ": " << body;
    EXPECT_EQ(body.find(".upload-"), std::string::npos) << what << ": " << body;
    const std::string cwd = fs::current_path().string();
    if (cwd.size() > 1 && dir_.rfind(cwd, 0) != 0) {
      EXPECT_EQ(body.find(cwd), std::string::npos) << what << ": " << body;
    }
    EXPECT_EQ(body.find("/proc/" + std::to_string(server_->pid())), std::string::npos)
        << what << ": " << body;
    EXPECT_EQ(body.find("/" + std::to_string(server_->pid()) + "/"), std::string::npos)
        << what << ": " << body;
  }
  std::string outside_;
};

TEST_F(ServerPathsTest, ACaptureDirOutsideTheAllowedDirsIs400WhetherOrNotItExists) {
  auto c = server_->Client();
  const size_t audit = AuditCount(c), plans = PlanCount(c);
  fs::create_directory_symlink(fs::path(Outside()).parent_path(), dir_ + "/link_out");
  const std::string rel_escape =
      fs::relative(Outside(), dir_ + "/captures").string();  // "../../<test>.outside/capture"
  ASSERT_NE(rel_escape.find(".."), std::string::npos);
  const std::vector<std::string> refused = {
      "/etc",
      "/etc/no-such-dir",
      "/proc/self",
      "/proc/self/cwd",
      Outside(),               // a valid capture elsewhere
      Outside() + "-missing",  // the same, not there
      dir_ + "/../" + fs::path(dir_).filename().string() + ".outside/capture",  // via ..
      dir_ + "/capture_a/../../" + fs::path(Outside()).parent_path().filename().string() +
          "/capture",
      dir_ + "/link_out/capture",  // a link inside the allowed dir that leads out
      dir_ + "/link_out/missing",
      rel_escape,  // relative: taken inside --captures, then .. out
      "../../../../../../etc",
  };
  std::string message;
  for (const auto& path : refused) {
    const json r = PostJson(c, "/api/captures", {{"capture_dir", path}});
    EXPECT_EQ(r["_status"], 400) << path << " -> " << r.dump();
    ASSERT_TRUE(r["error"].is_string()) << r.dump();
    if (message.empty()) message = r["error"];
    EXPECT_EQ(r["error"], message) << path << ": one message for every refused path";
    EXPECT_EQ(r["error"].get<std::string>().find(path), std::string::npos) << r.dump();
    ExpectNothingOfTheServer(r, path);
  }
  EXPECT_NE(message.find("capture_dir"), std::string::npos) << message;
  EXPECT_NE(message.find("--allow-dir"), std::string::npos) << message;
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(PlanCount(c), plans);

  // Inside: an absolute path under --allow-dir, a path relative to
  // --captures, and a link that stays inside are planned.
  fs::create_directory_symlink(capture_b_, dir_ + "/link_in");
  EXPECT_GT(Submit(dir_ + "/link_in"), 0);
  fs::copy(capture_a_, dir_ + "/captures/mine", fs::copy_options::recursive);
  const json rel = PostJson(c, "/api/captures", {{"capture_dir", "mine"}});
  EXPECT_EQ(rel["_status"], 201) << rel.dump();
  const json missing = PostJson(c, "/api/captures", {{"capture_dir", "not-there"}});
  EXPECT_EQ(missing["_status"], 400) << missing.dump();
  EXPECT_NE(missing["error"].get<std::string>().find("'not-there' is not a directory"),
            std::string::npos)
      << missing.dump();
  ExpectNothingOfTheServer(missing, "not-there");
}

TEST_F(ServerPathsTest, AFileLinkedOutOfItsCaptureIsRefused) {
  auto c = server_->Client();
  const size_t audit = AuditCount(c), plans = PlanCount(c);
  // By capture_dir: a capture inside the allowed dir whose rgb.png (or
  // human.json) is a link to a file outside.
  for (const std::string& rel : std::vector<std::string>{"rgb.png", "human.json", "capture.json"}) {
    const std::string linked = WriteFixture(dir_ + "/linked", 1);
    fs::remove(linked + "/" + rel);
    fs::create_symlink(Outside() + "/" + rel, linked + "/" + rel);
    const json r = PostJson(c, "/api/captures", {{"capture_dir", linked}});
    EXPECT_EQ(r["_status"], 400) << rel << " -> " << r.dump();
    const std::string error = r.value("error", "");
    EXPECT_NE(error.find("symbolic link"), std::string::npos) << error;
    EXPECT_NE(error.find(rel), std::string::npos) << error;
    EXPECT_EQ(error.find(Outside()), std::string::npos) << "names the target: " << error;
    ExpectNothingOfTheServer(r, rel);
  }
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(PlanCount(c), plans);

  // By upload: a copy planted in the captures folder under the upload's
  // own name, its rgb.png a link to another image, is not what the upload
  // is filed as: the upload replaces it, and camera.png is the uploaded one.
  const std::string planted = dir_ + "/captures/capture-" + CaptureHash(capture_a_);
  fs::copy(capture_a_, planted, fs::copy_options::recursive);
  fs::remove(planted + "/rgb.png");
  fs::create_symlink(Outside() + "/rgb.png", planted + "/rgb.png");
  auto r = c.Post("/api/captures", UploadItems(capture_a_));
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 201) << r->body;
  const json j = json::parse(r->body);
  EXPECT_FALSE(fs::is_symlink(planted + "/rgb.png"));
  auto png =
      c.Get("/api/plans/" + std::to_string(j["plan"]["plan"].get<int64_t>()) + "/camera.png");
  ASSERT_TRUE(png);
  ASSERT_EQ(png->status, 200);
  const std::vector<uchar> bytes(png->body.begin(), png->body.end());
  const cv::Mat served = cv::imdecode(bytes, cv::IMREAD_COLOR);
  const cv::Mat uploaded = cv::imread(capture_a_ + "/rgb.png", cv::IMREAD_COLOR);
  const cv::Mat other = cv::imread(Outside() + "/rgb.png", cv::IMREAD_COLOR);
  ASSERT_EQ(served.size(), uploaded.size());
  EXPECT_EQ(cv::norm(served, uploaded, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(served, other, cv::NORM_INF), 0.0) << "served the linked image";
}

TEST_F(ServerPathsTest, AFilePlannedAtStartMustNotLinkOutEither) {
  const std::string dir = TempDir("start");
  const std::string linked = WriteFixture(dir + "/capture", 1);
  fs::remove(linked + "/rgb.png");
  fs::create_symlink(Outside() + "/rgb.png", linked + "/rgb.png");
  ServerProcess s(dir, {"--plan", linked});
  // The server checks its --plan directories once listening (the port file
  // may already be written), then stops with the reader's message.
  for (int i = 0; i < 200 && s.Log().find("symbolic link") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_NE(s.Log().find("field 'files.rgb': is a symbolic link"), std::string::npos) << s.Log();
  EXPECT_EQ(s.Log().find("serve: plan "), std::string::npos) << s.Log();
}

TEST_F(ServerPathsTest, APlanDirectoryIsAllowedByItselfAndNothingBesideIt) {
  // --plan names a capture outside --captures and --allow-dir: that capture
  // may be submitted again, its neighbours may not.
  const std::string dir = TempDir("plan");
  const std::string planned = Outside();
  const std::string neighbour =
      WriteFixture(fs::path(planned).parent_path().string() + "/other", 6);
  std::vector<std::string> args = {OANBV_CLI,     "serve",       "--port",       "0",
                                   "--port-file", dir + "/port", "--token-file", dir + "/token",
                                   "--db",        dir + "/s.db", "--captures",   dir + "/captures",
                                   "--positions", "8",           "--pitches",    "3",
                                   "--plan",      planned};
  // Not ServerProcess: it allows its whole directory.
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  ASSERT_EQ(posix_spawn(&pid, argv[0], nullptr, nullptr, argv.data(), environ), 0);
  for (int i = 0; i < 400 && !fs::exists(dir + "/port"); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_TRUE(fs::exists(dir + "/port"));
  std::string token = ReadText(dir + "/token");
  while (!token.empty() && token.back() == '\n') token.pop_back();
  httplib::Client c("127.0.0.1", std::stoi(ReadText(dir + "/port")));
  c.set_read_timeout(60, 0);
  c.set_bearer_token_auth(token.c_str());
  EXPECT_EQ(PostJson(c, "/api/captures", {{"capture_dir", planned}})["_status"], 201);
  EXPECT_EQ(PostJson(c, "/api/captures", {{"capture_dir", neighbour}})["_status"], 400);
  EXPECT_EQ(PostJson(c, "/api/captures", {{"capture_dir", capture_a_}})["_status"], 400)
      << "the test directory is not allowed without --allow-dir";
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
}

TEST_F(ServerPathsTest, ErrorBodiesNameFieldsNotTheServersPaths) {
  auto c = server_->Client();
  const size_t audit = AuditCount(c);
  // A broken capture inside --captures, by capture_dir: named as given.
  fs::copy(capture_a_, dir_ + "/captures/broken", fs::copy_options::recursive);
  test::WriteText(dir_ + "/captures/broken/capture.json", "{\"format\": 1}");
  json r = PostJson(c, "/api/captures", {{"capture_dir", "broken"}});
  EXPECT_EQ(r["_status"], 400) << r.dump();
  EXPECT_NE(r["error"].get<std::string>().find("broken/capture.json"), std::string::npos) << r;
  ExpectNothingOfTheServer(r, "broken by name");
  r = PostJson(c, "/api/captures",
               {{"capture_dir", fs::canonical(dir_ + "/captures/broken").string()}});
  EXPECT_EQ(r["_status"], 400) << r.dump();
  ExpectNothingOfTheServer(r, "broken by absolute path");
  EXPECT_NE(r["error"].get<std::string>().find("captures/broken/capture.json"), std::string::npos)
      << r;

  // Uploads: named "upload/...", never by the staging directory.
  const auto good = UploadItems(capture_a_);
  auto with = [&](const std::string& name, const std::string& content) {
    httplib::MultipartFormDataItems items;
    for (const auto& it : good)
      if (it.name != name) items.push_back(it);
    items.push_back({name, content, name, "application/octet-stream"});
    auto res = c.Post("/api/captures", items);
    json j = res ? json::parse(res->body, nullptr, false) : json();
    j["_status"] = res ? res->status : -1;
    return j;
  };
  for (const auto& [name, content, needle] :
       std::vector<std::tuple<std::string, std::string, std::string>>{
           {"capture.json", "{", "upload/capture.json"},
           {"rgb.png", "not a png", "upload/rgb.png"},
           {"human.json", "[1]", "upload/human.json"},
           {"cloud.pcd", "# .PCD\nVERSION 0.7\n", "upload/cloud.pcd"}}) {
    const json u = with(name, content);
    EXPECT_EQ(u["_status"], 400) << name << " -> " << u.dump();
    EXPECT_NE(u.value("error", "").find(needle), std::string::npos) << u.dump();
    ExpectNothingOfTheServer(u, name);
  }
  EXPECT_EQ(StagingDirs(dir_ + "/captures"), 0u);
  EXPECT_EQ(AuditCount(c), audit);
}

TEST_F(ServerPathsTest, NumbersOutOfRangeInPathsAndQueriesAre4xx) {
  const int64_t row = Submit(capture_a_);
  ASSERT_GT(row, 0);
  auto c = server_->Client();
  const size_t audit = AuditCount(c);
  const std::string P = "/api/plans/" + std::to_string(row);
  const std::string C = std::to_string(
      GetJson(c, P)["plan_json"]["candidates"][0]["id"].get<int>());  // a candidate of the plan
  const auto preview = c.Get(P + "/previews/" + C + ".png");
  ASSERT_TRUE(preview && preview->status == 200) << "candidate " << C << " has a preview";
  const std::string huge = "99999999999999999999";
  const std::vector<std::pair<std::string, int>> cases = {
      {P + "/previews/" + huge + ".png", 404},
      {P + "/previews/-" + huge + ".png", 404},
      {P + "/previews/2147483648.png", 404},
      {P + "/previews/" + C + ".png?width=nan", 400},
      {P + "/previews/" + C + ".png?width=1e400", 400},
      {P + "/previews/" + C + ".png?width=-320", 400},
      {"/api/plans/" + huge, 400},
      {"/api/plans/" + huge + "/previews/" + C + ".png", 400},
      {"/api/plans/" + huge + "/decision", 400},
      {"/api/jobs/" + huge, 400},
      {"/api/sessions/" + huge + "/timeline", 400},
      {"/api/plans?session=" + huge, 400},
      {"/api/plans?session=-1", 400},
      {P + "/decision?wait=1e400", 400},
      {P + "/decision?wait=nan", 400},
      {"/api/jobs/1?wait=inf", 400},
      {P + "/viewpoint.png?ix=1e300&iy=0&pitch=0", 400},
      {P + "/viewpoint.png?ix=0&iy=-1e300&pitch=0", 400},
      {P + "/viewpoint.png?ix=0.5&iy=0&pitch=0", 400},
      {P + "/viewpoint.png?ix=0&iy=0&pitch=nan", 400},
      {P + "/ranking?w_v=1e400&w_a=0&w_o=0", 400},
      {"/api/audit?limit=1e400", 400},
  };
  for (const auto& [path, status] : cases) {
    const json j = GetJson(c, path);
    EXPECT_EQ(j["_status"], status) << path << " -> " << j.dump();
    EXPECT_TRUE(j["error"].is_string() && !j["error"].get<std::string>().empty()) << path;
  }
  const json pv = GetJson(c, P + "/previews/" + huge + ".png");
  EXPECT_NE(pv["error"].get<std::string>().find("no candidate"), std::string::npos) << pv;
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(GetJson(c, "/api/health")["ok"], true);
}

TEST_F(ServerPathsTest, UploadPartsThatCollideOrExceedTheLimitAre400NamingWhy) {
  auto c = server_->Client();
  const size_t audit = AuditCount(c), plans = PlanCount(c);
  const auto good = UploadItems(capture_a_);
  auto post = [&](const httplib::MultipartFormDataItems& items) {
    auto res = c.Post("/api/captures", items);
    json j = res ? json::parse(res->body, nullptr, false) : json();
    j["_status"] = res ? res->status : -1;
    return j;
  };
  // A file and a folder of the same name.
  auto items = good;
  items.push_back({"zz", "file", "zz", "text/plain"});
  items.push_back({"zz/sub", "file below", "zz/sub", "text/plain"});
  json r = post(items);
  EXPECT_EQ(r["_status"], 400) << r.dump();
  EXPECT_NE(r.value("error", "").find("'zz' is a file, but part 'zz/sub'"), std::string::npos)
      << r.dump();
  ExpectNothingOfTheServer(r, "zz");
  // The same part twice.
  items = good;
  items.push_back({"rgb.png", "again", "rgb.png", "image/png"});
  r = post(items);
  EXPECT_EQ(r["_status"], 400) << r.dump();
  EXPECT_NE(r.value("error", "").find("'rgb.png' is given more than once"), std::string::npos)
      << r.dump();
  // 1,025 parts: refused by the HTTP library, with the limit in the message.
  items = good;
  for (size_t i = items.size(); i < 1025; ++i) {
    const std::string name = "extra/f" + std::to_string(i);
    items.push_back({name, "x", name, "text/plain"});
  }
  r = post(items);
  EXPECT_EQ(r["_status"], 400) << r.dump().substr(0, 300);
  EXPECT_NE(r.value("error", "").find("at most 1024"), std::string::npos) << r.dump();
  EXPECT_EQ(StagingDirs(dir_ + "/captures"), 0u);
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(PlanCount(c), plans);
  // 1,024 parts is within the limit (the docs' number).
  items.pop_back();
  ASSERT_EQ(items.size(), 1024u);
  r = post(items);
  EXPECT_EQ(r["_status"], 201) << r.dump().substr(0, 300);
}

TEST(ServerPathsOptions, AllowDirMustBeADirectoryAndNotTheRoot) {
  const std::string dir = TempDir();
  for (const std::string& bad : std::vector<std::string>{dir + "/missing", std::string("/"),
                                                         dir + "/../../../../../../.."}) {
    ServerProcess s(TempDir("s"), {"--allow-dir", bad});
    EXPECT_FALSE(s.running()) << bad;
    EXPECT_EQ(s.exit_code(), 2) << bad << s.Log();
    EXPECT_NE(s.Log().find("--allow-dir"), std::string::npos) << s.Log();
  }
  ServerProcess limits(TempDir("s"), {"--max-points", "0"});
  EXPECT_FALSE(limits.running());
  EXPECT_EQ(limits.exit_code(), 2);
  EXPECT_NE(limits.Log().find("--max-points"), std::string::npos) << limits.Log();
}

TEST(ServerPathsOptions, TheServerReadsSubmittedCapturesWithItsLimitFlags) {
  const std::string dir = TempDir();
  const std::string capture = WriteFixture(dir + "/capture", 1);
  ServerProcess s(dir, {"--max-points", "1000"});
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  EXPECT_EQ(r["_status"], 400) << r.dump();
  const std::string error = r.value("error", "");
  EXPECT_NE(error.find("limit of 1000 (max_points, --max-points)"), std::string::npos) << error;
  EXPECT_NE(error.find("files.cloud"), std::string::npos) << error;
  auto up = c.Post("/api/captures", UploadItems(capture));
  ASSERT_TRUE(up);
  EXPECT_EQ(up->status, 400) << up->body;
  EXPECT_NE(up->body.find("upload/cloud.pcd"), std::string::npos) << up->body;
  EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 0u);
}

// The limits given to serve hold for every read of a capture, not only the
// check at submission: the planning job and the reload of a plan after a
// restart read it with the same --max-manifest-bytes.
TEST(ServerPathsOptions, ARaisedLimitHoldsForPlanningAndForTheReloadAfterARestart) {
  const std::string dir = TempDir();
  const std::string capture = WriteFixture(dir + "/capture", 1);
  json manifest = json::parse(ReadText(capture + "/capture.json"));
  manifest["padding"] = std::string(3u << 19, ' ');  // 1.5 MiB: over the 1 MiB default
  WriteText(capture + "/capture.json", manifest.dump());
  int64_t row = 0;
  {
    ServerProcess s(dir, {"--max-manifest-bytes", "4MiB"});
    ASSERT_TRUE(s.running()) << s.Log();
    auto c = s.Client();
    const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}});
    ASSERT_EQ(r["_status"], 201) << r.dump();
    row = r["plan"]["plan"].get<int64_t>();
  }
  ServerProcess s(dir, {"--max-manifest-bytes", "4MiB"});
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  auto overlay = c.Get("/api/plans/" + std::to_string(row) + "/overlay.png");
  ASSERT_TRUE(overlay);
  EXPECT_EQ(overlay->status, 200) << overlay->body;
  // With the default limit the same capture is refused, naming the limit.
  ServerProcess strict(TempDir("strict"), {"--allow-dir", dir});
  ASSERT_TRUE(strict.running()) << strict.Log();
  auto sc = strict.Client();
  const json refused = PostJson(sc, "/api/captures", {{"capture_dir", capture}});
  EXPECT_GE(refused["_status"].get<int>(), 400) << refused.dump();
  EXPECT_NE(refused.value("error", "").find("--max-manifest-bytes"), std::string::npos)
      << refused.dump();
}

// A capture that is read but cannot be planned (no estimate, no mask, and
// no one the detector can find) fails its job with a message that names
// the capture under "captures/", not where the server keeps it.
TEST(ServerPathsOptions, AFailedJobNamesTheCaptureByItsPublicName) {
  const std::string dir = TempDir();
  const std::string capture = WriteFixture(dir + "/captures/nobody", 1);
  json manifest = json::parse(ReadText(capture + "/capture.json"));
  manifest["files"].erase("human");
  manifest["files"].erase("mask");
  WriteText(capture + "/capture.json", manifest.dump());
  fs::remove(capture + "/human.json");
  fs::remove(capture + "/mask.png");
  cv::Mat rgb = cv::imread(capture + "/rgb.png");
  rgb.setTo(cv::Scalar(90, 90, 90));
  cv::imwrite(capture + "/rgb.png", rgb);
  ServerProcess s(dir);
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  EXPECT_EQ(r["_status"], 422) << r.dump();
  const std::string error = r.value("error", "");
  EXPECT_NE(error.find("no person found"), std::string::npos) << error;
  EXPECT_NE(error.find("captures/nobody"), std::string::npos) << error;
  EXPECT_EQ(error.find(fs::canonical(dir).string()), std::string::npos) << error;
  EXPECT_EQ(error.find(dir), std::string::npos) << error;
}

// The fixture capture `seed` under `dir` without its mesh estimate (the
// mask stays); `person` receives the true person's box (the mask's).
std::string WriteFixtureWithoutEstimate(const std::string& dir, uint32_t seed, cv::Rect* person) {
  const std::string capture = WriteFixture(dir, seed);
  json manifest = json::parse(ReadText(capture + "/capture.json"));
  manifest["files"].erase("human");
  WriteText(capture + "/capture.json", manifest.dump());
  fs::remove(capture + "/human.json");
  const cv::Mat mask = cv::imread(capture + "/mask.png", cv::IMREAD_GRAYSCALE);
  *person = mask.empty() ? cv::Rect() : cv::boundingRect(mask);
  return capture;
}

// A capture whose estimator saw no one plans (201, not 422): the person
// is found (its mask, or the operator's box sent as options.person) and
// the body model fitted to their points.
TEST(ServerPathsOptions, ACaptureWithoutAMeshEstimatePlans) {
  const std::string dir = TempDir();
  cv::Rect r;
  const std::string capture = WriteFixtureWithoutEstimate(dir + "/captures/nomesh", 1, &r);
  ASSERT_FALSE(r.empty());
  json manifest = json::parse(ReadText(capture + "/capture.json"));
  ServerProcess s(dir);
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  json made = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  ASSERT_EQ(made["_status"], 201) << made.dump();
  json plan = GetJson(c, "/api/plans/" + std::to_string(made["plan"]["plan"].get<int64_t>()));
  EXPECT_NE(plan.dump().find("template fit (capture mask)"), std::string::npos)
      << plan.dump().substr(0, 800);
  // Without the mask: the operator's box.
  manifest["files"].erase("mask");
  WriteText(capture + "/capture.json", manifest.dump());
  fs::remove(capture + "/mask.png");
  const json box = {{"box", {r.x, r.y, r.x + r.width, r.y + r.height}}};
  made = PostJson(c, "/api/captures", {{"capture_dir", capture}, {"options", {{"person", box}}}});
  ASSERT_EQ(made["_status"], 201) << made.dump();
  plan = GetJson(c, "/api/plans/" + std::to_string(made["plan"]["plan"].get<int64_t>()));
  EXPECT_NE(plan.dump().find("template fit (operator box)"), std::string::npos)
      << plan.dump().substr(0, 800);
  const json bad =
      PostJson(c, "/api/captures",
               {{"capture_dir", capture}, {"options", {{"person", {{"box", {1, 2, 3}}}}}}});
  EXPECT_EQ(bad["_status"], 400) << bad.dump();
  EXPECT_NE(bad.value("error", "").find("options.person"), std::string::npos) << bad.dump();
}

// On a template-fit plan the operator re-plans with their mark of the
// person or with another of the fit's hypotheses: each is checked before
// anything is stored, keeps the plan's candidate seed, and the new plan
// records what it was made on. The hypotheses' overlays are served.
TEST(ServerPathsOptions, AReplanWithTheOperatorsMarkOrAnotherHypothesis) {
  const std::string dir = TempDir();
  cv::Rect r;
  const std::string capture = WriteFixtureWithoutEstimate(dir + "/captures/nomesh", 1, &r);
  ASSERT_FALSE(r.empty());
  const std::string with_mesh = WriteFixture(dir + "/captures/mesh", 2);
  ServerProcess s(dir);
  ASSERT_TRUE(s.running()) << s.Log();
  auto c = s.Client();
  const json mesh_made = PostJson(c, "/api/captures", {{"capture_dir", with_mesh}});
  ASSERT_EQ(mesh_made["_status"], 201) << mesh_made.dump();
  const int64_t mesh_row = mesh_made["plan"]["plan"];
  const json made = PostJson(c, "/api/captures", {{"capture_dir", capture}});
  ASSERT_EQ(made["_status"], 201) << made.dump();
  const int64_t row = made["plan"]["plan"];
  const std::string base = "/api/plans/" + std::to_string(row);
  const json plan = GetJson(c, base);
  const json& fit = plan["plan_json"]["template_fit"];
  ASSERT_TRUE(fit.is_object()) << plan.dump().substr(0, 600);
  EXPECT_EQ(fit["person"]["provider"], "capture mask");
  const size_t n_hyp = fit["hypotheses"].size();
  ASSERT_GE(n_hyp, 2u);
  EXPECT_EQ(fit["hypotheses"][1]["overlay_url"], base + "/hypotheses/1/overlay.png");
  EXPECT_EQ(
      GetJson(c, base + "/compact")["plan_json"]["template_fit"]["hypotheses"][1]["overlay_url"],
      base + "/hypotheses/1/overlay.png");
  auto png = c.Get(base + "/hypotheses/1/overlay.png");
  ASSERT_TRUE(png);
  EXPECT_EQ(png->status, 200);
  EXPECT_EQ(png->body.substr(1, 3), "PNG");
  EXPECT_NE(png->body, c.Get(base + "/hypotheses/0/overlay.png")->body);
  EXPECT_EQ(c.Get(base + "/hypotheses/" + std::to_string(n_hyp) + "/overlay.png")->status, 404);
  EXPECT_EQ(c.Get("/api/plans/" + std::to_string(mesh_row) + "/hypotheses/0/overlay.png")->status,
            404);

  // The recommendation's details carry the walk there: from the robot's
  // position to its base, as long as plan.json says.
  const int rec_id = plan["plan_json"]["recommended_id"];
  const json details = GetJson(c, base + "/candidates/" + std::to_string(rec_id));
  ASSERT_TRUE(details["walk"].is_object()) << details.dump().substr(0, 400);
  EXPECT_NEAR(details["walk"]["length_m"].get<double>(), details["walk_m"].get<double>(), 1e-9);
  const json& xy = details["walk"]["xy"];
  ASSERT_GE(xy.size(), 2u);
  EXPECT_NEAR(xy.back()[0].get<double>(), details["base"]["x"].get<double>(), 1e-3);
  EXPECT_NEAR(xy.back()[1].get<double>(), details["base"]["y"].get<double>(), 1e-3);
  const json compact = GetJson(c, base + "/compact")["candidates"];
  const json& cols = compact["columns"];
  const auto walk_col = std::find(cols.begin(), cols.end(), "walk_m");
  ASSERT_NE(walk_col, cols.end()) << cols.dump();
  // The body prediction's columns: a template fit is the body model's mesh.
  const auto regions_col = std::find(cols.begin(), cols.end(), "regions");
  ASSERT_NE(regions_col, cols.end()) << cols.dump();
  const size_t ri = static_cast<size_t>(regions_col - cols.begin());
  const size_t wi = static_cast<size_t>(walk_col - cols.begin());
  int rows_with_body = 0;
  for (const json& row : compact["rows"]) {
    if (row[0] == rec_id) {
      EXPECT_NEAR(row[wi].get<double>(), details["walk_m"].get<double>(), 1e-3);
    }
    if (row[ri].is_array()) {
      ++rows_with_body;
      EXPECT_EQ(row[ri].size(), 6u);
    }
  }
  EXPECT_GT(rows_with_body, 0);
  ASSERT_TRUE(details["body"].is_object()) << details.dump().substr(0, 400);

  // Refused, and nothing stored: each names its field.
  const json box = {{"box", {r.x, r.y, r.x + r.width, r.y + r.height}}};
  const json replan = {{"operator", "ana"}, {"action", "replan"}, {"reason", "wrong person"}};
  auto with = [&](json extra) {
    json b = replan;
    b.update(extra);
    return b;
  };
  for (const auto& [path, body, says] : std::vector<std::tuple<std::string, json, std::string>>{
           {base, with({{"hypothesis", static_cast<int>(n_hyp)}}), "there is no hypothesis"},
           {base, with({{"hypothesis", 1}, {"person", box}}), "not both"},
           {base, with({{"person", {{"box", {500, 500, 600, 600}}}}}), "lies outside"},
           {base, with({{"person", json::object()}}), "person"},
           {base, with({{"person", {{"box", {0, 0, 30, 6}}}}}), "draw the box around the person"},
           {base, with({{"action", "approve"}, {"person", box}}), "replan"},
           {base, with({{"action", "reject"}, {"hypothesis", 1}}), "replan"},
           {"/api/plans/" + std::to_string(mesh_row), with({{"person", box}}),
            "not on a template fit"}}) {
    const json answer = PostJson(c, path + "/decisions", body);
    EXPECT_EQ(answer["_status"], 400) << body.dump() << " -> " << answer.dump();
    EXPECT_NE(answer.value("error", "").find(says), std::string::npos)
        << body.dump() << " -> " << answer.dump();
    EXPECT_EQ(answer.value("error", "").find(dir), std::string::npos) << answer.dump();
  }
  EXPECT_EQ(GetJson(c, base + "/decisions")["decision_list"].size(), 0u);
  EXPECT_EQ(GetJson(c, "/api/plans/current")["plan"], row);

  // The operator's box: a new plan on it, the same candidate seed.
  json answer = PostJson(c, base + "/decisions", with({{"person", box}}));
  ASSERT_EQ(answer["_status"], 201) << answer.dump();
  json job = GetJson(c, "/api/jobs/" + std::to_string(answer["job"].get<int64_t>()) + "?wait=60");
  ASSERT_EQ(job["state"], "done") << job.dump();
  const int64_t boxed = job["plan"];
  const json bp = GetJson(c, "/api/plans/" + std::to_string(boxed))["plan_json"];
  EXPECT_EQ(bp["template_fit"]["person"]["provider"], "operator box") << bp["template_fit"].dump();
  EXPECT_EQ(bp["template_fit"]["person"]["box"], box["box"]);
  EXPECT_EQ(bp["extraction_options"]["person_hint"], box);
  EXPECT_EQ(bp["options"]["seed"], plan["plan_json"]["options"]["seed"]);
  EXPECT_EQ(GetJson(c, "/api/plans/current")["plan"], boxed);

  // Another hypothesis of that fit: the box is kept, the pick recorded.
  const std::string bbase = "/api/plans/" + std::to_string(boxed);
  answer = PostJson(c, bbase + "/decisions", with({{"hypothesis", 1}}));
  ASSERT_EQ(answer["_status"], 201) << answer.dump();
  job = GetJson(c, "/api/jobs/" + std::to_string(answer["job"].get<int64_t>()) + "?wait=60");
  ASSERT_EQ(job["state"], "done") << job.dump();
  const json hp =
      GetJson(c, "/api/plans/" + std::to_string(job["plan"].get<int64_t>()))["plan_json"];
  EXPECT_EQ(hp["template_fit"]["chosen"], 1);
  EXPECT_EQ(hp["extraction_options"]["template_hypothesis"], 1);
  EXPECT_EQ(hp["extraction_options"]["person_hint"], box);
  EXPECT_EQ(hp["template_fit"]["person"]["provider"], "operator box");
  // The stored decision carries what the operator asked for.
  const json ds = GetJson(c, bbase + "/decisions")["decision_list"];
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0]["hypothesis"], 1) << ds.dump();
  EXPECT_EQ(GetJson(c, base + "/decisions")["decision_list"][0]["person"], box);

  // The session report shows each plan's hypotheses over the camera image.
  const std::string out = dir + "/report";
  const auto rep = test::RunCli("report " + std::to_string(plan["session"].get<int64_t>()) +
                                " --db " + s.db() + " --out " + out);
  ASSERT_EQ(rep.exit_code, 0) << rep.out << rep.err;
  const std::string html = ReadText(out + "/report.html");
  EXPECT_NE(html.find("Hypothesis 1 (the plan&#39;s target)"), std::string::npos);
  for (size_t k = 0; k < n_hyp; ++k)
    EXPECT_TRUE(fs::exists(out + "/images/plan" + std::to_string(row) + "_hypothesis" +
                           std::to_string(k) + ".png"))
        << k;
  EXPECT_FALSE(fs::exists(out + "/images/plan" + std::to_string(mesh_row) + "_hypothesis0.png"));
}

}  // namespace
}  // namespace oanbv
