// The harness of the server API tests: `oanbv serve` as a child process of
// the built binary on a free port, with its own session database, captures
// folder and the token it made at start (read from --token-file), allowed
// to read captures anywhere under the test's directory (--allow-dir); clients
// that send the token; a raw-socket request for attacks that need exact
// headers; and the ServerTest fixture (one server and two fixture captures
// per test).
#pragma once

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

// After Eigen (via the project headers): <resolv.h>, pulled in by httplib,
// defines a macro `_res` that collides with Eigen parameter names.
#include <httplib.h>

extern char** environ;

namespace oanbv::test {

namespace fs = std::filesystem;
using nlohmann::json;

// A small fixture capture; `seed` changes the depth noise, so two seeds are
// two different captures of the same scene (same robot pose).
inline std::string WriteFixture(const std::string& dir, uint32_t seed) {
  FixtureOptions o;
  o.width = 160;
  o.height = 120;
  o.seed = seed;
  o.depth_noise = 0.002;
  WriteCapture(MakeFixtureCapture(o), dir, WriteOptions{true});
  return dir;
}

class ServerProcess {
 public:
  explicit ServerProcess(const std::string& dir, std::vector<std::string> extra = {}) : dir_(dir) {
    db_ = dir + "/sessions.db";
    const std::string port_file = dir + "/port";
    const std::string token_file = dir + "/token";
    fs::remove(port_file);
    fs::remove(token_file);
    std::vector<std::string> args = {OANBV_CLI, "serve", "--port", "0", "--port-file", port_file,
                                     "--token-file", token_file, "--db", db_, "--captures",
                                     dir + "/captures", "--positions", "8", "--pitches", "3",
                                     "--max-wait", "20",
                                     // The tests write their captures next to the captures folder.
                                     "--allow-dir", dir};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, (dir + "/stdout").c_str(),
                                     O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, (dir + "/stderr").c_str(),
                                     O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int rc = posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) {
      pid_ = -1;
      return;
    }
    for (int i = 0; i < 400 && !fs::exists(port_file); ++i) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        pid_ = -1;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    port_ = std::stoi(test::ReadText(port_file));
    // Written before the port file.
    token_ = test::ReadText(token_file);
    while (!token_.empty() && token_.back() == '\n') token_.pop_back();
  }
  ~ServerProcess() { Stop(SIGTERM); }

  // Sends `sig` and reaps the child; returns its exit status. A server that
  // does not stop within 20 s is killed and the test fails, rather than the
  // test hanging until CTest's timeout.
  int Stop(int sig) {
    if (pid_ <= 0) return exit_code_;
    kill(pid_, sig);
    int status = 0;
    bool reaped = false;
    for (int i = 0; i < 2000 && !reaped; ++i) {
      reaped = waitpid(pid_, &status, WNOHANG) == pid_;
      if (!reaped) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    if (!reaped) {
      ADD_FAILURE() << "oanbv serve (pid " << pid_ << ") did not stop within 20 s of signal " << sig
                    << "; killed";
      kill(pid_, SIGKILL);
      waitpid(pid_, &status, 0);
    }
    pid_ = -1;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return exit_code_;
  }

  bool running() const { return pid_ > 0 && port_ > 0; }
  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  int exit_code() const { return exit_code_; }
  const std::string& db() const { return db_; }
  const std::string& token() const { return token_; }
  std::string Log() const {
    return test::ReadText(dir_ + "/stdout") + test::ReadText(dir_ + "/stderr");
  }

  // A client that sends the server's token.
  httplib::Client Client() const { return ClientWith(token_); }
  // A client that sends `token` ("" = none).
  httplib::Client ClientWith(const std::string& token) const {
    httplib::Client c("127.0.0.1", port_);
    c.set_read_timeout(60, 0);
    c.set_connection_timeout(5, 0);
    if (!token.empty()) c.set_bearer_token_auth(token.c_str());
    return c;
  }

 private:
  std::string dir_, db_, token_;
  pid_t pid_ = -1;
  int port_ = 0;
  int exit_code_ = -1;
};

inline json Body(const httplib::Result& r) {
  if (!r) return json{{"error", "no response"}};
  return json::parse(r->body, nullptr, false);
}

inline json PostJson(httplib::Client& c, const std::string& path, const json& body) {
  auto r = c.Post(path, body.dump(), "application/json");
  json j = Body(r);
  j["_status"] = r ? r->status : -1;
  return j;
}

inline json GetJson(httplib::Client& c, const std::string& path) {
  auto r = c.Get(path);
  json j = Body(r);
  j["_status"] = r ? r->status : -1;
  return j;
}

inline size_t AuditCount(httplib::Client& c) {
  return GetJson(c, "/api/audit?limit=10000")["events"].size();
}

// One request over a raw socket, exactly as written (Host, Origin and
// Content-Type included; httplib's client would fill some in itself).
struct RawAnswer {
  int status = -1;
  std::string head;  // status line and headers, lowercased
  json body;
  std::string Header(const std::string& lower_name) const {
    const size_t at = head.find("\r\n" + lower_name + ":");
    if (at == std::string::npos) return "";
    const size_t from = at + 2 + lower_name.size() + 1;
    return head.substr(from, head.find("\r\n", from) - from);
  }
};

// A TCP connection to 127.0.0.1:port; -1 when it cannot be made.
inline int ConnectLoopback(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

inline RawAnswer RawRequest(int port, const std::string& method, const std::string& path,
                            const std::vector<std::pair<std::string, std::string>>& headers,
                            const std::string& body = "") {
  RawAnswer a;
  const int fd = ConnectLoopback(port);
  if (fd < 0) return a;
  std::string req = method + " " + path + " HTTP/1.1\r\nConnection: close\r\n";
  for (const auto& [k, v] : headers) req += k + ": " + v + "\r\n";
  if (!body.empty() || method != "GET")
    req += "Content-Length: " + std::to_string(body.size()) + "\r\n";
  req += "\r\n" + body;
  size_t sent = 0;
  while (sent < req.size()) {
    const ssize_t n = send(fd, req.data() + sent, req.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += static_cast<size_t>(n);
  }
  std::string got;
  char buf[65536];
  for (ssize_t n; (n = recv(fd, buf, sizeof buf, 0)) > 0;) got.append(buf, static_cast<size_t>(n));
  close(fd);
  const size_t split = got.find("\r\n\r\n");
  if (got.rfind("HTTP/1.1 ", 0) != 0 || split == std::string::npos) return a;
  a.status = std::stoi(got.substr(9, 3));
  a.head = got.substr(0, split + 2);
  for (char& c : a.head) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  a.body = json::parse(got.substr(split + 4), nullptr, false);
  return a;
}

// The first 8 hex digits of SHA-256(text), by the system's sha256sum.
inline std::string Sha256Prefix(const std::string& text) {
  const std::string dir = test::TempDir("sha");
  test::WriteText(dir + "/in", text);
  FILE* p = popen(("sha256sum " + dir + "/in").c_str(), "r");
  char buf[128] = {0};
  const bool ok = p && fgets(buf, sizeof buf, p);
  if (p) pclose(p);
  return ok ? std::string(buf).substr(0, 8) : "";
}

class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::TempDir();
    capture_a_ = WriteFixture(dir_ + "/capture_a", 1);
    capture_b_ = WriteFixture(dir_ + "/capture_b", 2);
    server_ = std::make_unique<ServerProcess>(dir_ + "");
    ASSERT_TRUE(server_->running()) << server_->Log();
  }

  // Submits a capture directory and returns the stored plan row.
  int64_t Submit(const std::string& capture) {
    auto c = server_->Client();
    const json r = PostJson(c, "/api/captures", {{"capture_dir", capture}});
    EXPECT_EQ(r["_status"], 201) << r.dump();
    return r.contains("plan") && r["plan"].is_object() ? r["plan"]["plan"].get<int64_t>() : 0;
  }

  // A cell of the plan's elevation map in the given traversability state.
  std::pair<int, int> CellInState(int64_t row, int state) {
    auto c = server_->Client();
    const json scene = GetJson(c, "/api/plans/" + std::to_string(row) + "/scene");
    const auto& e = scene["elevation"];
    const int w = e["width"], h = e["height"];
    // Prefer cells near the robot (the fixture's reachable area is connected to it).
    for (int iy = 0; iy < h; ++iy)
      for (int ix = 0; ix < w; ++ix)
        if (e["state"][iy * w + ix] == state) return {ix, iy};
    return {-1, -1};
  }

  std::string dir_, capture_a_, capture_b_;
  std::unique_ptr<ServerProcess> server_;
};

}  // namespace oanbv::test
