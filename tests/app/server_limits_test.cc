// A server that cannot be starved (docs/API.md, "Limits"): bodies are
// limited while they stream (chunked and compressed ones too), slow
// clients and long-polls do not take the threads that answer everyone
// else, plan options are bounded, a planning job has a time budget and a
// priority, SIGTERM stops the server while it plans, and job ids stay
// unique across restarts. Each test runs a real `oanbv serve` on loopback
// (server_harness.h) and attacks it the way a hostile client would.
#include <poll.h>
#include <zlib.h>

#include <atomic>
#include <fstream>
#include <functional>
#include <mutex>

#include "tests/app/server_harness.h"

namespace oanbv::test {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

constexpr size_t kMiB = size_t{1} << 20;

// The server's peak resident memory so far (VmHWM), in bytes.
size_t PeakRss(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmHWM:", 0) == 0) return std::stoul(line.substr(6)) * 1024;
  return 0;
}

int Connect(int port) { return ConnectLoopback(port); }

// What a client streaming a body got back: the answer, if one came, and
// how many body bytes the server let it send before it stopped reading.
struct Streamed {
  int status = -1;
  json body;
  size_t sent = 0;      // bytes the client could send, headers included
  bool closed = false;  // the server closed the connection
};

// Sends `head`, then the body in pieces from `piece` (given the bytes sent
// so far; "" = the body is complete) while reading the answer as it comes,
// as a client must when a server may answer before the body is sent.
Streamed StreamRequest(int port, const std::string& head,
                       const std::function<std::string(size_t)>& piece, double timeout = 60) {
  Streamed r;
  const int fd = Connect(port);
  if (fd < 0) return r;
  fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
  std::string out = head, got;
  size_t out_off = 0;
  bool body_done = false, can_send = true;
  const auto t0 = Clock::now();
  while (Since(t0) < timeout) {
    if (can_send && out_off == out.size() && !body_done) {
      out = piece(r.sent);
      out_off = 0;
      if (out.empty()) body_done = true;
    }
    const bool want_out = can_send && out_off < out.size();
    pollfd p{fd, static_cast<short>(POLLIN | (want_out ? POLLOUT : 0)), 0};
    if (poll(&p, 1, 100) < 0) break;
    if (p.revents & (POLLIN | POLLHUP | POLLERR)) {
      char buf[65536];
      const ssize_t n = recv(fd, buf, sizeof buf, 0);
      if (n > 0) got.append(buf, static_cast<size_t>(n));
      if (n == 0 || (n < 0 && errno != EAGAIN)) {
        r.closed = true;
        break;
      }
      const size_t split = got.find("\r\n\r\n");
      if (split != std::string::npos) {
        std::string lower = got.substr(0, split);
        for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        const size_t cl = lower.find("content-length:");
        if (cl != std::string::npos && got.size() >= split + 4 + std::stoul(lower.substr(cl + 15)))
          break;  // the whole answer
      }
    }
    if (want_out && (p.revents & POLLOUT)) {
      const ssize_t n = send(fd, out.data() + out_off, out.size() - out_off, MSG_NOSIGNAL);
      if (n > 0) {
        r.sent += static_cast<size_t>(n);
        out_off += static_cast<size_t>(n);
      } else if (n < 0 && errno != EAGAIN) {
        can_send = false;  // the server stopped reading
      }
    }
  }
  close(fd);
  const size_t split = got.find("\r\n\r\n");
  if (got.rfind("HTTP/1.1 ", 0) == 0 && split != std::string::npos) {
    r.status = std::stoi(got.substr(9, 3));
    r.body = json::parse(got.substr(split + 4), nullptr, false);
  }
  return r;
}

std::string Head(int port, const std::string& method, const std::string& path,
                 const std::string& token,
                 const std::vector<std::pair<std::string, std::string>>& headers) {
  std::string h = method + " " + path + " HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) +
                  "\r\nAuthorization: Bearer " + token + "\r\n";
  for (const auto& [k, v] : headers) h += k + ": " + v + "\r\n";
  return h + "\r\n";
}

// 64 KiB chunks of 'x' until about `total` bytes are sent, then the last chunk.
std::function<std::string(size_t)> Chunked(size_t total) {
  return [total, done = false](size_t sent) mutable -> std::string {
    if (sent >= total) {
      if (done) return "";
      done = true;
      return "0\r\n\r\n";
    }
    return "10000\r\n" + std::string(65536, 'x') + "\r\n";
  };
}

// `prefix`, `n` bytes of 'x' and `suffix`, gzip-compressed as a stream (the
// test never holds the inflated body).
std::string GzipOf(const std::string& prefix, size_t n, const std::string& suffix) {
  z_stream z{};
  deflateInit2(&z, 9, Z_DEFLATED, 15 + 16, 9, Z_DEFAULT_STRATEGY);
  std::string out;
  std::vector<unsigned char> buf(1 << 16);
  auto feed = [&](const std::string& in, int flush) {
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
    z.avail_in = static_cast<uInt>(in.size());
    do {
      z.next_out = buf.data();
      z.avail_out = static_cast<uInt>(buf.size());
      deflate(&z, flush);
      out.append(reinterpret_cast<char*>(buf.data()), buf.size() - z.avail_out);
    } while (z.avail_out == 0);
  };
  feed(prefix, Z_NO_FLUSH);
  const std::string block(kMiB, 'x');
  for (size_t left = n; left > 0; left -= std::min(left, block.size()))
    feed(block.substr(0, std::min(left, block.size())), Z_NO_FLUSH);
  feed(suffix, Z_FINISH);
  deflateEnd(&z);
  return out;
}

std::function<std::string(size_t)> Whole(const std::string& body) {
  return [body, done = false](size_t) mutable -> std::string {
    if (done) return "";
    done = true;
    return body;
  };
}

// How long GET /api/health takes on a new connection (-1: no answer).
double HealthSeconds(int port) {
  httplib::Client c("127.0.0.1", port);
  c.set_connection_timeout(5, 0);
  c.set_read_timeout(10, 0);
  const auto t0 = Clock::now();
  auto r = c.Get("/api/health");
  return r && r->status == 200 ? Since(t0) : -1;
}

std::string ErrorOf(const json& body) {
  return body.is_object() && body["error"].is_string() ? body["error"].get<std::string>() : "";
}

class ServerLimitsTest : public ::testing::Test {
 protected:
  void Start(std::vector<std::string> flags = {}) {
    dir_ = TempDir();
    capture_a_ = WriteFixture(dir_ + "/capture_a", 1);
    capture_b_ = WriteFixture(dir_ + "/capture_b", 2);
    server_ = std::make_unique<ServerProcess>(dir_, std::move(flags));
    ASSERT_TRUE(server_->running()) << server_->Log();
  }
  int port() const { return server_->port(); }
  std::string head(const std::string& method, const std::string& path,
                   const std::vector<std::pair<std::string, std::string>>& headers) const {
    return Head(port(), method, path, server_->token(), headers);
  }
  json Job(int64_t id) {
    auto c = server_->Client();
    return GetJson(c, "/api/jobs/" + std::to_string(id));
  }
  // Polls the job until it is in `state` (or 60 s pass).
  json WaitForState(int64_t id, const std::string& state) {
    json j;
    for (const auto t0 = Clock::now(); Since(t0) < 60;) {
      j = Job(id);
      if (j["state"] == state) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return j;
  }
  int64_t Queue(const std::string& capture, const json& options) {
    auto c = server_->Client();
    const json r = PostJson(c, "/api/captures",
                            {{"capture_dir", capture}, {"options", options}, {"wait", false}});
    EXPECT_EQ(r["_status"], 202) << r.dump();
    return r.value("job", int64_t{0});
  }

  std::string dir_, capture_a_, capture_b_;
  std::unique_ptr<ServerProcess> server_;
};

// A 300 MiB chunked body used to be read in full before the 1 MiB JSON
// limit answered 413 (+550 MB of server memory). Now the read stops at
// the limit, on a route with a plain JSON handler and on the submit route.
TEST_F(ServerLimitsTest, AChunkedBodyStopsAtTheJsonLimit) {
  Start();
  const size_t before = PeakRss(server_->pid());
  ASSERT_GT(before, 0u);
  for (const std::string path : {"/api/sessions", "/api/captures"}) {
    const Streamed r = StreamRequest(
        port(),
        head("POST", path,
             {{"Content-Type", "application/json"}, {"Transfer-Encoding", "chunked"}}),
        Chunked(300 * kMiB));
    EXPECT_EQ(r.status, 413) << path << ": " << r.body.dump();
    EXPECT_NE(ErrorOf(r.body).find("exceeds the limit of 1048576 bytes"), std::string::npos)
        << path << ": " << r.body.dump();
    // What the kernel buffers and the server drains after its answer, not 300 MiB.
    std::cout << "[ measure ] chunked 300 MiB to " << path << ": 413 after the client sent "
              << r.sent / kMiB << " MiB\n";
    EXPECT_LT(r.sent, 64 * kMiB) << path;
  }
  const size_t grew = PeakRss(server_->pid()) - before;
  RecordProperty("peak_rss_growth_bytes", std::to_string(grew));
  std::cout << "[ measure ] chunked 300 MiB x2: server peak RSS +" << grew / kMiB << " MiB\n";
  EXPECT_LT(grew, 100 * kMiB);
  EXPECT_GT(HealthSeconds(port()), 0);
  auto c = server_->Client();
  EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 0u);
}

// 300 KB of gzip that inflates to 300 MiB: httplib inflates while it
// reads, so the submit route counts the inflated bytes and stops at its
// limit; a route without that count refuses compressed bodies.
TEST_F(ServerLimitsTest, ACompressedBodyStopsAtItsLimitWhileItInflates) {
  Start({"--max-upload-mb", "8"});
  const size_t before = PeakRss(server_->pid());
  const std::string json_bomb = GzipOf("{\"capture_dir\": \"", 300 * kMiB, "\"}");
  ASSERT_LT(json_bomb.size(), 2 * kMiB);
  Streamed r = StreamRequest(port(),
                             head("POST", "/api/captures",
                                  {{"Content-Type", "application/json"},
                                   {"Content-Encoding", "gzip"},
                                   {"Content-Length", std::to_string(json_bomb.size())}}),
                             Whole(json_bomb));
  EXPECT_EQ(r.status, 413) << r.body.dump();
  EXPECT_NE(ErrorOf(r.body).find("JSON body exceeds the limit of 1048576 bytes"), std::string::npos)
      << r.body.dump();

  const std::string part =
      "--B0undary\r\nContent-Disposition: form-data; name=\"rgb.png\"; filename=\"rgb.png\"\r\n"
      "Content-Type: application/octet-stream\r\n\r\n";
  const std::string upload_bomb = GzipOf(part, 300 * kMiB, "\r\n--B0undary--\r\n");
  r = StreamRequest(port(),
                    head("POST", "/api/captures",
                         {{"Content-Type", "multipart/form-data; boundary=B0undary"},
                          {"Content-Encoding", "gzip"},
                          {"Content-Length", std::to_string(upload_bomb.size())}}),
                    Whole(upload_bomb));
  EXPECT_EQ(r.status, 413) << r.body.dump();
  EXPECT_NE(ErrorOf(r.body).find("upload exceeds the limit of 8388608 bytes"), std::string::npos)
      << r.body.dump();

  r = StreamRequest(port(),
                    head("POST", "/api/sessions",
                         {{"Content-Type", "application/json"},
                          {"Content-Encoding", "gzip"},
                          {"Content-Length", std::to_string(json_bomb.size())}}),
                    Whole(json_bomb));
  EXPECT_EQ(r.status, 415) << r.body.dump();
  EXPECT_NE(ErrorOf(r.body).find("accepted only by POST /api/captures"), std::string::npos)
      << r.body.dump();

  const size_t grew = PeakRss(server_->pid()) - before;
  std::cout << "[ measure ] gzip 300 MiB (JSON, upload): server peak RSS +" << grew / kMiB
            << " MiB\n";
  EXPECT_LT(grew, 100 * kMiB);

  // A compressed submission within the limit is read and planned.
  const std::string small = GzipOf("{\"capture_dir\": \"" + capture_a_ + "\"}", 0, "");
  r = StreamRequest(port(),
                    head("POST", "/api/captures",
                         {{"Content-Type", "application/json"},
                          {"Content-Encoding", "gzip"},
                          {"Content-Length", std::to_string(small.size())}}),
                    Whole(small));
  EXPECT_EQ(r.status, 201) << r.body.dump();
}

// A declared length over the limit is refused from the headers: the body
// is never read (the server closes the connection after its answer).
TEST_F(ServerLimitsTest, ADeclaredLengthOverTheLimitIsRefusedBeforeTheBody) {
  Start();
  const auto t0 = Clock::now();
  const Streamed r = StreamRequest(
      port(),
      head("POST", "/api/sessions",
           {{"Content-Type", "application/json"}, {"Content-Length", std::to_string(300 * kMiB)}}),
      [](size_t) { return std::string(65536, 'x'); });
  EXPECT_EQ(r.status, 413) << r.body.dump();
  EXPECT_NE(ErrorOf(r.body).find("JSON body of 314572800 bytes exceeds the limit"),
            std::string::npos)
      << r.body.dump();
  EXPECT_LT(r.sent, 64 * kMiB);
  EXPECT_LT(Since(t0), 30);
}

// One byte per second on 32 connections used to hold the 32 worker
// threads (health took 20 s). Headers trickle in the waiting room without
// a thread; bodies that trickle hold at most a quarter of the workers.
// Each kind on its own: 40 of them would starve the workers without its rule.
TEST_F(ServerLimitsTest, FortySlowConnectionsDoNotDelayHealth) {
  Start();
  for (const bool bodies : {false, true}) {
    const std::string kind = bodies ? "chunked bodies" : "headers";
    std::vector<int> slow;
    for (int i = 0; i < 40; ++i) {
      const int fd = Connect(port());
      ASSERT_GE(fd, 0);
      const std::string start =
          bodies ? head("POST", "/api/sessions",
                        {{"Content-Type", "application/json"}, {"Transfer-Encoding", "chunked"}}) +
                       "1000\r\n"
                 : "POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port()) +
                       "\r\nX-Slow: ";
      send(fd, start.data(), start.size(), MSG_NOSIGNAL);
      slow.push_back(fd);
    }
    std::atomic<bool> done{false};
    std::thread trickle([&] {
      while (!done) {
        for (int fd : slow) send(fd, "a", 1, MSG_NOSIGNAL | MSG_DONTWAIT);
        for (int i = 0; i < 10 && !done; ++i)
          std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    double worst = 0;
    for (int i = 0; i < 12; ++i) {
      const double s = HealthSeconds(port());
      EXPECT_GE(s, 0) << kind << ": health did not answer";
      worst = std::max(worst, s);
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
    std::cout << "[ measure ] 40 slow connections (" << kind << "): slowest /api/health "
              << worst * 1000 << " ms\n";
    EXPECT_LT(worst, 1.0) << kind;
    // They were served or wait their turn, not cut: every one is still
    // open (the request deadline is 10 s).
    for (size_t i = 0; i < slow.size(); ++i) {
      pollfd p{slow[i], POLLIN, 0};
      if (poll(&p, 1, 0) != 0) {
        char buf[512] = {0};
        recv(slow[i], buf, sizeof buf - 1, MSG_DONTWAIT);
        ADD_FAILURE() << kind << ": slow connection " << i << " closed early: " << buf;
      }
    }
    done = true;
    trickle.join();
    for (int fd : slow) close(fd);
  }
}

// A trickle cannot extend its request: the whole request has a deadline
// (--request-timeout, plus 1 s per --min-body-rate bytes of body), not
// only each read.
TEST_F(ServerLimitsTest, ATrickleCannotExtendItsRequestPastTheDeadline) {
  Start({"--request-timeout", "2"});
  for (const bool body : {false, true}) {
    const auto t0 = Clock::now();
    const std::string start =
        body ? head("POST", "/api/sessions",
                    {{"Content-Type", "application/json"}, {"Transfer-Encoding", "chunked"}}) +
                   "1000\r\n"
             : "POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port()) +
                   "\r\nX-Slow: ";
    const Streamed r = StreamRequest(
        port(), start,
        [](size_t) {
          std::this_thread::sleep_for(std::chrono::milliseconds(200));
          return std::string("a");
        },
        30);
    const double took = Since(t0);
    EXPECT_EQ(r.status, 408) << (body ? "body" : "headers") << ": " << r.body.dump();
    EXPECT_NE(ErrorOf(r.body).find("--request-timeout"), std::string::npos) << r.body.dump();
    EXPECT_GE(took, 1.5) << (body ? "body" : "headers");
    EXPECT_LT(took, 10) << (body ? "body" : "headers") << ": the trickle kept the request open";
  }
  EXPECT_GT(HealthSeconds(port()), 0);
}

// An answer has a deadline too: clients that read a large answer (a
// 10,000-candidate plan, 6.8 MB) a trickle at a time are cut off after
// --request-timeout (plus 1 s per --min-body-rate bytes they took) instead
// of each holding a worker until they have read it all. More of them than
// there are workers would otherwise stop /api/health.
TEST_F(ServerLimitsTest, ClientsReadingATrickleFreeTheirWorkers) {
  Start({"--request-timeout", "2"});
  auto c = server_->Client();
  const json plan =
      PostJson(c, "/api/captures?timeout=60",
               {{"capture_dir", capture_a_}, {"options", {{"positions", 100}, {"pitches", 100}}}});
  ASSERT_EQ(plan["_status"], 201) << plan.dump();
  const std::string get =
      head("GET", "/api/plans/" + std::to_string(plan["plan"]["plan"].get<int64_t>()), {});
  std::vector<int> slow;
  for (int i = 0; i < 34; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    const int small = 4096;  // set before connect: the window the server sees
    setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(port()));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    send(fd, get.data(), get.size(), MSG_NOSIGNAL);
    slow.push_back(fd);
  }
  std::atomic<bool> done{false};
  std::atomic<size_t> answering{0};  // clients whose answer has begun
  std::thread read([&] {
    std::vector<bool> begun(slow.size(), false);
    char buf[64];
    while (!done) {
      for (size_t i = 0; i < slow.size(); ++i)
        if (recv(slow[i], buf, sizeof buf, MSG_DONTWAIT) > 0 && !begun[i]) {
          begun[i] = true;
          ++answering;
        }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  // Every answer is made (0.4 s of CPU each) and being sent; then the
  // 2 s deadline passes.
  for (const auto t0 = Clock::now(); answering < slow.size() && Since(t0) < 120;)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_EQ(answering.load(), slow.size());
  std::this_thread::sleep_for(std::chrono::seconds(4));
  double worst = 0;
  for (int i = 0; i < 8; ++i) {
    const double s = HealthSeconds(port());
    EXPECT_GE(s, 0) << "health did not answer";
    worst = std::max(worst, s);
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  std::cout << "[ measure ] 34 clients reading a 6.8 MB answer at 640 B/s: slowest /api/health "
            << worst * 1000 << " ms\n";
  EXPECT_LT(worst, 1.0);
  done = true;
  read.join();
  for (int fd : slow) close(fd);
}

// Long-polls hold a worker each, so at most --max-waits wait; the others
// answer at once with their state and timed_out. Health answers meanwhile.
TEST_F(ServerLimitsTest, LongPollsBeyondTheCapAnswerAtOnce) {
  Start({"--max-waits", "4"});
  auto c = server_->Client();
  const json plan = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
  ASSERT_EQ(plan["_status"], 201) << plan.dump();
  const std::string row = std::to_string(plan["plan"]["plan"].get<int64_t>());
  constexpr int kPolls = 40;
  std::mutex mu;
  std::vector<std::pair<double, json>> answers;
  std::vector<std::thread> polls;
  const auto t0 = Clock::now();
  for (int i = 0; i < kPolls; ++i)
    polls.emplace_back([&] {
      auto pc = server_->Client();
      const json a = GetJson(pc, "/api/plans/" + row + "/decision?wait=15");
      std::lock_guard<std::mutex> lock(mu);
      answers.push_back({Since(t0), a});
    });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  double worst = 0;
  for (int i = 0; i < 5; ++i) worst = std::max(worst, HealthSeconds(port()));
  std::cout << "[ measure ] " << kPolls << " long-polls: slowest /api/health " << worst * 1000
            << " ms\n";
  EXPECT_GT(worst, 0);
  EXPECT_LT(worst, 1.0);
  {
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_EQ(answers.size(), size_t{kPolls - 4}) << "only --max-waits polls may wait";
    for (const auto& [at, a] : answers) {
      EXPECT_EQ(a["_status"], 200) << a.dump();
      EXPECT_EQ(a["timed_out"], true) << a.dump();
      EXPECT_EQ(a["state"], "pending") << a.dump();
      EXPECT_LT(at, 1.5);
    }
  }
  // The four that wait see the decision.
  const json d = PostJson(c, "/api/plans/" + row + "/decisions",
                          {{"operator", "ana"}, {"action", "reject"}, {"reason", "test"}});
  ASSERT_EQ(d["_status"], 201) << d.dump();
  for (auto& t : polls) t.join();
  int decided = 0;
  for (const auto& [at, a] : answers)
    if (a["timed_out"] == false) {
      ++decided;
      EXPECT_EQ(a["decision"]["action"], "reject") << a.dump();
    }
  EXPECT_EQ(decided, 4);
}

// The options a request may set are range-checked, each named in its 400;
// positions x pitches is capped (--max-candidates). Nothing is stored.
TEST_F(ServerLimitsTest, PlanOptionsAreBoundedAndTheOptionIsNamed) {
  Start();
  auto c = server_->Client();
  const size_t audit = AuditCount(c);
  const std::vector<std::pair<json, std::string>> bad = {
      {{{"positions", 10000}, {"pitches", 1000}}, "'positions'"},
      {{{"positions", 11}, {"pitches", 1000}}, "'positions'"},
      {{{"positions", 0}}, "'positions'"},
      {{{"positions", 2.5}}, "'positions'"},
      {{{"pitches", 1001}}, "'pitches'"},
      {{{"pitches", "3"}}, "'pitches'"},
      {{{"top_k", 0}}, "'top_k'"},
      {{{"top_k", 101}}, "'top_k'"},
      {{{"seed", -1}}, "'seed'"},
      {{{"seed", 4294967296ll}}, "'seed'"},
      {{{"min_in_frame", 1.5}}, "'min_in_frame'"},
      {{{"max_unmapped", -0.1}}, "'max_unmapped'"},
  };
  for (const auto& [options, names] : bad) {
    const json r =
        PostJson(c, "/api/captures", {{"capture_dir", capture_a_}, {"options", options}});
    EXPECT_EQ(r["_status"], 400) << options.dump() << ": " << r.dump();
    EXPECT_NE(ErrorOf(r).find(names), std::string::npos) << options.dump() << ": " << r.dump();
  }
  const json over = PostJson(
      c, "/api/captures",
      {{"capture_dir", capture_a_}, {"options", {{"positions", 10000}, {"pitches", 1000}}}});
  EXPECT_NE(ErrorOf(over).find("10000000 candidates exceed this server's limit of 10000"),
            std::string::npos)
      << over.dump();
  EXPECT_EQ(AuditCount(c), audit);
  EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 0u);
  EXPECT_EQ(GetJson(c, "/api/state")["jobs"].size(), 0u);
  // The cap itself is allowed.
  Queue(capture_a_, {{"positions", 100}, {"pitches", 100}});
}

// An oversized (but allowed) job cannot hold the queue: a robot capture
// preempts it (it goes back to the queue), a replan waits behind the
// capture, and the oversized job fails at its time budget.
TEST_F(ServerLimitsTest, AnOversizedJobFailsAtItsBudgetAndTheNextCapturePlans) {
  Start({"--max-candidates", "100000", "--job-budget", "4"});
  auto c = server_->Client();
  const json first = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
  ASSERT_EQ(first["_status"], 201) << first.dump();
  const std::string row = std::to_string(first["plan"]["plan"].get<int64_t>());

  const int64_t big = Queue(capture_b_, {{"positions", 1000}, {"pitches", 100}});
  ASSERT_EQ(WaitForState(big, "running")["state"], "running");
  const json replan = PostJson(c, "/api/plans/" + row + "/decisions",
                               {{"operator", "ana"}, {"action", "replan"}, {"reason", "again"}});
  ASSERT_EQ(replan["_status"], 201) << replan.dump();
  const int64_t replan_job = replan["job"].get<int64_t>();

  const auto t0 = Clock::now();
  const json next = PostJson(c, "/api/captures?timeout=20", {{"capture_dir", capture_a_}});
  EXPECT_EQ(next["_status"], 201) << next.dump();
  const double waited = Since(t0);
  EXPECT_LT(waited, 4) << "the capture waited for the oversized job's budget";

  const json failed = WaitForState(big, "failed");
  EXPECT_EQ(failed["state"], "failed") << failed.dump();
  EXPECT_NE(ErrorOf(failed).find("job budget of 4 s"), std::string::npos) << failed.dump();
  const double ran = failed["finished"].get<double>() - failed["started"].get<double>();
  std::cout << "[ measure ] job budget 4 s: a capture behind an oversized job was answered in "
            << waited << " s; the oversized job failed after " << ran << " s of its second run\n";
  EXPECT_GE(ran, 3.9) << failed.dump();
  EXPECT_LT(ran, 12) << failed.dump();
  EXPECT_NE(server_->Log().find("job " + std::to_string(big) + " preempted"), std::string::npos);

  // In order: the capture, then the replan queued before it, then the
  // oversized job again.
  const json done_replan = WaitForState(replan_job, "done");
  ASSERT_EQ(done_replan["state"], "done") << done_replan.dump();
  const json capture_job = Job(next["job"].get<int64_t>());
  EXPECT_LE(capture_job["finished"].get<double>(), done_replan["started"].get<double>())
      << capture_job.dump() << " / " << done_replan.dump();
  EXPECT_LE(done_replan["finished"].get<double>(), failed["started"].get<double>())
      << done_replan.dump() << " / " << failed.dump();
  EXPECT_EQ(GetJson(c, "/api/plans")["plans"].size(), 3u);
}

// SIGTERM while a large plan is being made (and a slow client and a
// long-poll are connected) stops the server within 2 s.
TEST_F(ServerLimitsTest, SigtermStopsTheServerWithinTwoSecondsWhilePlanning) {
  Start({"--max-candidates", "100000"});
  auto c = server_->Client();
  const json first = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
  ASSERT_EQ(first["_status"], 201) << first.dump();
  const std::string row = std::to_string(first["plan"]["plan"].get<int64_t>());
  const int64_t big = Queue(capture_b_, {{"positions", 1000}, {"pitches", 100}});
  ASSERT_EQ(WaitForState(big, "running")["state"], "running");
  std::this_thread::sleep_for(std::chrono::seconds(1));  // well into the plan
  const int slow = Connect(port());
  const std::string part = "GET /api/health HTTP/1.1\r\nHost: 127.0.0.1:";
  send(slow, part.data(), part.size(), MSG_NOSIGNAL);
  std::thread poll([&] {
    auto pc = server_->Client();
    GetJson(pc, "/api/plans/" + row + "/decision?wait=15");
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = Clock::now();
  const int code = server_->Stop(SIGTERM);
  const double took = Since(t0);
  std::cout << "[ measure ] SIGTERM while planning: exited in " << took * 1000 << " ms\n";
  EXPECT_EQ(code, 0) << server_->Log();
  EXPECT_LT(took, 2.0) << server_->Log();
  poll.join();
  close(slow);
}

// After a restart the first request for a stored plan re-makes it, which
// takes as long as the plan did; SIGTERM during that reload stops the
// server within 2 s, and the request in flight is answered 503 or dropped,
// never left hanging.
TEST_F(ServerLimitsTest, SigtermStopsTheServerWithinTwoSecondsWhileItReloadsAPlan) {
  const std::vector<std::string> flags = {"--max-candidates", "100000"};
  Start(flags);
  auto c = server_->Client();
  const auto t_plan = Clock::now();
  const json made =
      PostJson(c, "/api/captures",
               {{"capture_dir", capture_b_}, {"options", {{"positions", 1000}, {"pitches", 40}}}});
  ASSERT_EQ(made["_status"], 201) << made.dump();
  const double plan_seconds = Since(t_plan);
  std::cout << "[ measure ] the plan to reload took " << plan_seconds * 1000 << " ms\n";
  // The reload takes about as long; the signal comes 1.5 s into it, so a
  // reload that is not cancelled would keep the server up past 2 s.
  ASSERT_GT(plan_seconds, 3.5);
  const std::string row = std::to_string(made["plan"]["plan"].get<int64_t>());
  ASSERT_EQ(server_->Stop(SIGTERM), 0) << server_->Log();

  server_ = std::make_unique<ServerProcess>(dir_, flags);
  ASSERT_TRUE(server_->running()) << server_->Log();
  std::atomic<int> status{0};
  std::thread reload([&] {
    auto rc = server_->Client();
    rc.set_read_timeout(30, 0);
    const auto r = rc.Get("/api/plans/" + row + "/camera.png");
    status = r ? r->status : -1;  // -1: the connection closed without an answer
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // well into the reload
  ASSERT_EQ(status.load(), 0) << "the reload ended before the signal";
  const auto t0 = Clock::now();
  const int code = server_->Stop(SIGTERM);
  const double took = Since(t0);
  reload.join();
  std::cout << "[ measure ] SIGTERM while reloading a plan: exited in " << took * 1000
            << " ms; the request in flight got " << status.load() << "\n";
  EXPECT_EQ(code, 0) << server_->Log();
  EXPECT_LT(took, 2.0) << server_->Log();
  EXPECT_TRUE(status.load() == 503 || status.load() == -1) << status.load();
}

// Job ids continue after a restart, so an id a client kept never names
// another job.
TEST_F(ServerLimitsTest, JobIdsAreUniqueAcrossRestarts) {
  Start();
  auto c = server_->Client();
  std::vector<int64_t> ids;
  for (int i = 0; i < 2; ++i) {
    const json r = PostJson(c, "/api/captures", {{"capture_dir", capture_a_}});
    ASSERT_EQ(r["_status"], 201) << r.dump();
    ids.push_back(r["job"].get<int64_t>());
  }
  EXPECT_LT(ids[0], ids[1]);
  EXPECT_EQ(server_->Stop(SIGTERM), 0);
  server_ = std::make_unique<ServerProcess>(dir_);
  ASSERT_TRUE(server_->running()) << server_->Log();
  auto c2 = server_->Client();
  const json r = PostJson(c2, "/api/captures", {{"capture_dir", capture_b_}});
  ASSERT_EQ(r["_status"], 201) << r.dump();
  EXPECT_GT(r["job"].get<int64_t>(), ids[1]) << r.dump();
  EXPECT_EQ(GetJson(c2, "/api/jobs/" + std::to_string(ids[0]))["_status"], 404);
}

}  // namespace
}  // namespace oanbv::test
