#include "app/server/connections.h"

#include <fcntl.h>
#include <linux/sockios.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/epoll.h>
#include <sys/eventfd.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

bool ConnectionOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (threads < 4 || threads > 256) return fail("--threads must be 4..256");
  if (max_connections < 8 || max_connections > 65536)
    return fail("--max-connections must be 8..65536");
  if (!(request_timeout >= 0.1 && request_timeout <= 3600))
    return fail("--request-timeout must be in [0.1, 3600] s");
  if (min_body_rate < 1024) return fail("--min-body-rate must be >= 1 KiB/s");
  if (!(keep_alive_timeout > 0 && keep_alive_timeout <= 3600))
    return fail("the keep-alive timeout must be in (0, 3600] s");
  if (keep_alive_max_count < 1) return fail("keep_alive_max_count must be >= 1");
  if (!(write_timeout > 0 && write_timeout <= 3600))
    return fail("the write timeout must be in (0, 3600] s");
  if (max_header_bytes < 8192) return fail("max_header_bytes must be >= 8 KiB");
  return true;
}

namespace {

using Clock = std::chrono::steady_clock;

// A connection closed after an answer to an unread body reads and drops at
// most this much of what the client still sends (see the header).
constexpr size_t kDrainBytes = size_t{8} << 20;
constexpr double kDrainSeconds = 2;
constexpr size_t kRecvChunk = 16384;

Clock::duration Dur(double seconds) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

int PollMs(Clock::time_point until) {
  const double ms = std::chrono::duration<double, std::milli>(until - Clock::now()).count();
  return static_cast<int>(std::clamp(std::ceil(ms), 0.0, 1000.0));
}

void Address(int fd, bool peer, std::string* ip, int* port) {
  sockaddr_storage a{};
  socklen_t n = sizeof a;
  const int rc = peer ? getpeername(fd, reinterpret_cast<sockaddr*>(&a), &n)
                      : getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  if (rc != 0) return;
  char host[NI_MAXHOST], serv[NI_MAXSERV];
  if (getnameinfo(reinterpret_cast<sockaddr*>(&a), n, host, sizeof host, serv, sizeof serv,
                  NI_NUMERICHOST | NI_NUMERICSERV) == 0) {
    *ip = host;
    *port = std::atoi(serv);
  }
}

// What the waiting room needs of a request's headers to know when it is
// complete; httplib parses them for real.
struct Head {
  size_t end = 0;        // bytes up to and including the blank line
  bool streams = false;  // its body is read from the socket (chunked, large, Expect)
  uint64_t length = 0;   // Content-Length (0 when absent)
};

bool EqualsNoCase(const char* a, size_t n, const char* lower) {
  if (std::strlen(lower) != n) return false;
  for (size_t i = 0; i < n; ++i)
    if (std::tolower(static_cast<unsigned char>(a[i])) != lower[i]) return false;
  return true;
}

Head ScanHead(const char* data, size_t end, size_t small_body) {
  Head h;
  h.end = end;
  const char* p = static_cast<const char*>(std::memchr(data, '\n', end));  // after the request line
  while (p && p + 1 < data + end) {
    const char* line = p + 1;
    const char* eol = static_cast<const char*>(std::memchr(line, '\n', data + end - line));
    if (!eol) break;
    const char* colon = static_cast<const char*>(std::memchr(line, ':', eol - line));
    if (colon) {
      const size_t n = static_cast<size_t>(colon - line);
      std::string value(colon + 1, eol);
      value.erase(0, value.find_first_not_of(" \t"));
      while (!value.empty() && (value.back() == '\r' || value.back() == ' ')) value.pop_back();
      if (EqualsNoCase(line, n, "transfer-encoding") || EqualsNoCase(line, n, "expect")) {
        h.streams = true;
      } else if (EqualsNoCase(line, n, "content-length")) {
        char* stop = nullptr;
        errno = 0;
        const unsigned long long v = std::strtoull(value.c_str(), &stop, 10);
        if (value.empty() || *stop != '\0' || errno == ERANGE)
          h.streams = true;  // httplib answers it
        else
          h.length = v;
      }
    }
    p = eol;
  }
  if (h.length > small_body) h.streams = true;
  return h;
}

struct Conn {
  enum class State { kFresh, kIdle, kHeaders, kDraining };
  int fd = -1;
  uint64_t seq = 0;
  State state = State::kFresh;
  // When the current wait began: accepted (kFresh), last answered (kIdle),
  // the request's first byte (kHeaders), the close began (kDraining).
  Clock::time_point since;
  std::string in;  // received and not yet consumed by httplib
  size_t in_off = 0;
  size_t requests = 0;  // answered on this connection
  size_t drained = 0;
  bool peer_closed = false;  // the client shut its side after sending
  std::string remote_ip, local_ip;
  int remote_port = -1, local_port = -1;

  size_t Pending() const { return in.size() - in_off; }
  const char* Data() const { return in.data() + in_off; }
  void Consume(size_t n) {
    in_off += n;
    if (in_off == in.size()) {
      in.clear();
      in_off = 0;
    } else if (in_off > (size_t{1} << 16)) {
      in.erase(0, in_off);
      in_off = 0;
    }
  }
};
using ConnPtr = std::unique_ptr<Conn>;

// httplib reads the request through this: the bytes the waiting room
// buffered first, then the socket, within the request's deadline and the
// body limit.
class ConnStream final : public httplib::Stream {
 public:
  ConnStream(Conn& c, const ConnectionOptions& o, const std::atomic<bool>& stopping)
      : c_(c), o_(o), stopping_(stopping) {}

  bool is_readable() const override {
    if (c_.Pending() > 0) return true;
    pollfd p{c_.fd, POLLIN, 0};
    return ::poll(&p, 1, PollMs(Deadline())) > 0;
  }
  bool is_writable() const override {
    pollfd p{c_.fd, POLLOUT, 0};
    return ::poll(&p, 1, static_cast<int>(o_.write_timeout * 1000)) > 0 &&
           !(p.revents & (POLLERR | POLLHUP));
  }

  ssize_t read(char* ptr, size_t size) override {
    if (size == 0) return 0;
    if (body_start_ != kNone) {
      const size_t used = consumed_ - body_start_;
      if (used >= wire_limit_) return Fail(BodyReadFailure::kTooLarge);
      size = std::min(size, wire_limit_ - used);
    }
    if (c_.Pending() == 0) {
      const ssize_t got = Fill();
      if (got <= 0) return got;
    }
    const size_t n = std::min(size, c_.Pending());
    std::memcpy(ptr, c_.Data(), n);
    c_.Consume(n);
    consumed_ += n;
    return static_cast<ssize_t>(n);
  }

  // The answer has a deadline too, counted from its first byte:
  // request_timeout plus 1 s per min_body_rate bytes the client has taken
  // (acknowledged, not merely queued in the kernel), so a client that
  // reads a large answer a trickle at a time frees its worker.
  ssize_t write(const char* ptr, size_t size) override {
    if (written_ == 0) answer_since_ = Clock::now();
    for (;;) {
      const ssize_t n = ::send(c_.fd, ptr, size, MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n >= 0) {
        written_ += static_cast<size_t>(n);
        return n;
      }
      if (errno == EINTR) continue;
      if (errno != EAGAIN && errno != EWOULDBLOCK) return -1;
      int queued = 0;
      const size_t taken =
          ::ioctl(c_.fd, SIOCOUTQ, &queued) == 0 && static_cast<size_t>(queued) <= written_
              ? written_ - static_cast<size_t>(queued)
              : 0;
      const Clock::time_point deadline =
          answer_since_ + Dur(o_.request_timeout + double(taken) / double(o_.min_body_rate));
      if (Clock::now() >= deadline || stopping_.load(std::memory_order_acquire)) return -1;
      pollfd p{c_.fd, POLLOUT, 0};
      if (::poll(&p, 1, PollMs(deadline)) < 0 && errno != EINTR) return -1;
      if (p.revents & (POLLERR | POLLHUP)) return -1;
    }
  }

  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    ip = c_.remote_ip;
    port = c_.remote_port;
  }
  void get_local_ip_and_port(std::string& ip, int& port) const override {
    ip = c_.local_ip;
    port = c_.local_port;
  }
  socket_t socket() const override { return c_.fd; }

  void LimitBody(size_t wire, size_t limit, const std::string& what) {
    body_start_ = consumed_;
    wire_limit_ = wire;
    limit_ = limit;
    what_ = what;
  }
  void CloseAfter() { close_after_ = true; }
  bool close_after() const { return close_after_; }
  bool read_failed() const { return read_failed_; }
  BodyReadFailure failure() const { return failure_; }
  std::string FailureMessage() const {
    if (failure_ == BodyReadFailure::kTooLarge)
      return what_ + " exceeds the limit of " + std::to_string(limit_) + " bytes";
    if (failure_ == BodyReadFailure::kTimedOut) {
      char line[200];
      std::snprintf(line, sizeof line,
                    "the request was not received in time (%g s, plus 1 s per %zu bytes of body; "
                    "--request-timeout, --min-body-rate)",
                    o_.request_timeout, o_.min_body_rate);
      return line;
    }
    return "";
  }

 private:
  static constexpr size_t kNone = std::numeric_limits<size_t>::max();

  // The whole-request deadline: request_timeout from the request's first
  // byte, plus 1 s per min_body_rate body bytes read.
  Clock::time_point Deadline() const {
    const size_t body = body_start_ == kNone ? 0 : consumed_ - body_start_;
    return c_.since + Dur(o_.request_timeout + double(body) / double(o_.min_body_rate));
  }

  ssize_t Fail(BodyReadFailure f) {
    read_failed_ = true;
    if (failure_ == BodyReadFailure::kNone) failure_ = f;
    return -1;
  }

  // More bytes into c_.in: > 0, or 0 at the end of the stream, or -1.
  ssize_t Fill() {
    char buf[kRecvChunk];
    for (;;) {
      if (stopping_.load(std::memory_order_acquire)) return Fail(BodyReadFailure::kNone);
      const Clock::time_point deadline = Deadline();
      if (Clock::now() >= deadline) return Fail(BodyReadFailure::kTimedOut);
      pollfd p{c_.fd, POLLIN, 0};
      const int r = ::poll(&p, 1, PollMs(deadline));
      if (r < 0 && errno != EINTR) return Fail(BodyReadFailure::kNone);
      if (r <= 0) continue;
      const ssize_t n = ::recv(c_.fd, buf, sizeof buf, MSG_DONTWAIT);
      if (n > 0) {
        c_.in.append(buf, static_cast<size_t>(n));
        return n;
      }
      if (n == 0) {
        read_failed_ = true;
        return 0;
      }
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)
        return Fail(BodyReadFailure::kNone);
    }
  }

  Conn& c_;
  const ConnectionOptions& o_;
  const std::atomic<bool>& stopping_;
  size_t consumed_ = 0;  // bytes httplib has read of this request
  size_t written_ = 0;   // bytes of the answer sent
  Clock::time_point answer_since_;
  size_t body_start_ = kNone, wire_limit_ = kNone, limit_ = 0;
  std::string what_ = "request body";
  bool close_after_ = false, read_failed_ = false;
  BodyReadFailure failure_ = BodyReadFailure::kNone;
};

// The request this thread is serving.
thread_local ConnStream* t_current = nullptr;

// Runs each accepted socket's task at once on the listening thread: the task
// only hands the socket to the waiting room.
class InlineQueue final : public httplib::TaskQueue {
 public:
  void enqueue(std::function<void()> fn) override { fn(); }
  void shutdown() override {}
};

}  // namespace

struct Connections::Impl {
  // httplib's request processing, on connections this file owns.
  class Server final : public httplib::Server {
   public:
    explicit Server(Impl& owner) : owner_(owner) {}
    bool Process(httplib::Stream& s, bool last, bool& closed) {
      return process_request(s, last, closed, nullptr);
    }
    void RaiseBacklog() {
      const int fd = svr_sock_;
      if (fd >= 0) ::listen(fd, SOMAXCONN);
    }

   private:
    bool process_and_close_socket(socket_t sock) override {
      owner_.Admit(sock);
      return true;
    }
    Impl& owner_;
  };

  ConnectionOptions o;
  Server http{*this};
  std::atomic<bool> stopping{false};
  bool closed = false;
  std::atomic<size_t> open{0};
  std::atomic<uint64_t> next_seq{1};

  // The waiting room: its thread owns `room`; others hand connections in
  // through `inbox` and wake it with `wake_fd`.
  int epoll_fd = -1, wake_fd = -1;
  std::thread room_thread;
  std::mutex inbox_mu;
  std::vector<ConnPtr> inbox;
  std::map<int, ConnPtr> room;

  // Workers.
  std::mutex pool_mu;
  std::condition_variable pool_cv;
  std::deque<ConnPtr> quick, streaming;  // requests ready to serve
  int active_streaming = 0;
  int max_streaming = 1;
  std::set<int> serving;  // fds being served (shut down by Close)
  std::vector<std::thread> workers;

  explicit Impl(const ConnectionOptions& options) : o(options) {
    std::string err;
    if (!o.IsValid(&err)) throw std::invalid_argument(err);
    max_streaming = std::max(1, o.threads / 4);
    http.new_task_queue = [] { return new InlineQueue; };
    http.set_keep_alive_timeout(static_cast<time_t>(std::ceil(o.keep_alive_timeout)));
    http.set_keep_alive_max_count(o.keep_alive_max_count);
    epoll_fd = epoll_create1(EPOLL_CLOEXEC);
    wake_fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    if (epoll_fd < 0 || wake_fd < 0)
      throw std::runtime_error(std::string("epoll: ") + std::strerror(errno));
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = wake_fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_ADD, wake_fd, &ev);
    room_thread = std::thread([this] { RoomLoop(); });
    for (int i = 0; i < o.threads; ++i) workers.emplace_back([this] { WorkerLoop(); });
  }

  ~Impl() {
    Close();
    if (epoll_fd >= 0) ::close(epoll_fd);
    if (wake_fd >= 0) ::close(wake_fd);
  }

  void Wake() {
    const uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(wake_fd, &one, sizeof one);
  }

  void CloseFd(int fd) {
    ::shutdown(fd, SHUT_RDWR);
    ::close(fd);
    open.fetch_sub(1);
  }

  // On the listening thread: a new connection.
  void Admit(int fd) {
    open.fetch_add(1);
    if (stopping.load()) {
      CloseFd(fd);
      return;
    }
    ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK);
    const int one = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    auto c = std::make_unique<Conn>();
    c->fd = fd;
    c->seq = next_seq.fetch_add(1);
    c->since = Clock::now();
    Address(fd, true, &c->remote_ip, &c->remote_port);
    Address(fd, false, &c->local_ip, &c->local_port);
    ToRoom(std::move(c));
  }

  void ToRoom(ConnPtr c) {
    {
      std::lock_guard<std::mutex> lock(inbox_mu);
      if (!stopping.load()) {
        inbox.push_back(std::move(c));
        c = nullptr;
      }
    }
    if (c) {
      CloseFd(c->fd);
      return;
    }
    Wake();
  }

  // ----------------------------------------------------------- the room --

  void RoomLoop() {
    std::vector<epoll_event> events(64);
    while (!stopping.load()) {
      const int n = epoll_wait(epoll_fd, events.data(), static_cast<int>(events.size()), 100);
      std::vector<ConnPtr> arrived;
      {
        std::lock_guard<std::mutex> lock(inbox_mu);
        arrived.swap(inbox);
      }
      for (auto& c : arrived) Adopt(std::move(c));
      for (int i = 0; i < n; ++i) {
        if (events[i].data.fd == wake_fd) {
          uint64_t v;
          while (::read(wake_fd, &v, sizeof v) > 0) {
          }
          continue;
        }
        OnReadable(events[i].data.fd);
      }
      CheckDeadlines();
    }
    for (auto& [fd, c] : room) CloseFd(fd);
    room.clear();
    std::lock_guard<std::mutex> lock(inbox_mu);
    for (auto& c : inbox) CloseFd(c->fd);
    inbox.clear();
  }

  void Adopt(ConnPtr c) {
    const int fd = c->fd;
    if (c->state == Conn::State::kFresh && open.load() > o.max_connections && !EvictOldest()) {
      CloseFd(fd);
      return;
    }
    epoll_event ev{};
    ev.events = EPOLLIN | EPOLLRDHUP;
    ev.data.fd = fd;
    if (epoll_ctl(epoll_fd, EPOLL_CTL_ADD, fd, &ev) != 0) {
      CloseFd(fd);
      return;
    }
    Conn& r = *c;
    room[fd] = std::move(c);
    if (r.state == Conn::State::kIdle && r.Pending() > 0) {
      r.state = Conn::State::kHeaders;  // a pipelined request
      r.since = Clock::now();
    }
    if (r.state == Conn::State::kHeaders) Classify(r);
  }

  // Frees a place for a new connection: the oldest one waiting here (an
  // idle one first), which under a flood of slow connections is the
  // flood's. False when none waits here.
  bool EvictOldest() {
    auto oldest = room.end();
    for (auto it = room.begin(); it != room.end(); ++it) {
      const Conn& c = *it->second;
      if (oldest == room.end()) {
        oldest = it;
        continue;
      }
      const Conn& o = *oldest->second;
      const bool idle = c.state == Conn::State::kIdle, o_idle = o.state == Conn::State::kIdle;
      if (idle != o_idle ? idle : c.seq < o.seq) oldest = it;
    }
    if (oldest == room.end()) return false;
    Drop(oldest->first);
    return true;
  }

  void Drop(int fd) {
    epoll_ctl(epoll_fd, EPOLL_CTL_DEL, fd, nullptr);
    room.erase(fd);
    CloseFd(fd);
  }

  void OnReadable(int fd) {
    auto it = room.find(fd);
    if (it == room.end()) return;
    Conn& c = *it->second;
    const size_t cap = o.max_header_bytes + o.small_body + 4;
    char buf[kRecvChunk];
    for (;;) {
      if (c.state != Conn::State::kDraining && c.Pending() >= cap) break;
      const ssize_t n = ::recv(fd, buf, sizeof buf, MSG_DONTWAIT);
      if (n == 0 && c.state == Conn::State::kHeaders) {
        // Sent its request and shut its side (e.g. `nc -q`): serve what
        // came, if it is complete.
        c.peer_closed = true;
        Classify(c);
        if (room.count(fd)) Drop(fd);
        return;
      }
      if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
        Drop(fd);  // the client went away
        return;
      }
      if (n < 0) {
        if (errno == EINTR) continue;
        break;
      }
      if (c.state == Conn::State::kDraining) {
        c.drained += static_cast<size_t>(n);
        if (c.drained >= kDrainBytes) {
          Drop(fd);
          return;
        }
        continue;
      }
      if (c.state == Conn::State::kIdle) c.since = Clock::now();
      c.state = Conn::State::kHeaders;
      c.in.append(buf, static_cast<size_t>(n));
    }
    if (c.state == Conn::State::kHeaders) Classify(c);
  }

  // Hands the connection to a worker once its request can be served
  // without waiting for the client (headers complete, small body too).
  void Classify(Conn& c) {
    const char* data = c.Data();
    const size_t pending = c.Pending();
    const char* blank = nullptr;
    const size_t scan = std::min(pending, o.max_header_bytes);
    for (size_t i = 0; i + 3 < scan; ++i)
      if (data[i] == '\r' && data[i + 1] == '\n' && data[i + 2] == '\r' && data[i + 3] == '\n') {
        blank = data + i;
        break;
      }
    if (!blank) {
      if (pending >= o.max_header_bytes)
        Reject(c, 431, "request headers exceed " + std::to_string(o.max_header_bytes) + " bytes");
      return;
    }
    const Head head = ScanHead(data, static_cast<size_t>(blank - data) + 4, o.small_body);
    if (!head.streams && pending < head.end + head.length) return;  // the small body is coming
    const int fd = c.fd;
    epoll_ctl(epoll_fd, EPOLL_CTL_DEL, fd, nullptr);
    ConnPtr owned = std::move(room[fd]);
    room.erase(fd);
    {
      std::lock_guard<std::mutex> lock(pool_mu);
      (head.streams ? streaming : quick).push_back(std::move(owned));
    }
    pool_cv.notify_one();
  }

  // The room's own answer (the request never reached httplib), then a
  // gentle close.
  void Reject(Conn& c, int status, const std::string& message) {
    const std::string body = nlohmann::json{{"error", message}, {"status", status}}.dump(
        -1, ' ', false, nlohmann::json::error_handler_t::replace);
    const char* reason = status == 408 ? "Request Timeout" : "Request Header Fields Too Large";
    std::string out =
        "HTTP/1.1 " + std::to_string(status) + " " + reason +
        "\r\nContent-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) +
        "\r\nConnection: close\r\n" + o.extra_headers + "\r\n" + body;
    // Best effort: an answer this small fits the socket's send buffer.
    [[maybe_unused]] const ssize_t n =
        ::send(c.fd, out.data(), out.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    StartDraining(c);
  }

  void StartDraining(Conn& c) {
    ::shutdown(c.fd, SHUT_WR);
    c.state = Conn::State::kDraining;
    c.since = Clock::now();
    c.in.clear();
    c.in_off = 0;
  }

  void CheckDeadlines() {
    const Clock::time_point now = Clock::now();
    std::vector<int> drop;
    std::vector<Conn*> late;
    for (auto& [fd, cp] : room) {
      Conn& c = *cp;
      switch (c.state) {
        case Conn::State::kFresh:
          if (now - c.since > Dur(o.request_timeout)) drop.push_back(fd);
          break;
        case Conn::State::kIdle:
          if (now - c.since > Dur(o.keep_alive_timeout)) drop.push_back(fd);
          break;
        case Conn::State::kHeaders:
          // The small body counts like a streamed one: 1 s more per min_body_rate bytes.
          if (now - c.since >
              Dur(o.request_timeout + double(c.Pending()) / double(o.min_body_rate)))
            late.push_back(&c);
          break;
        case Conn::State::kDraining:
          if (now - c.since > Dur(kDrainSeconds)) drop.push_back(fd);
          break;
      }
    }
    for (int fd : drop) Drop(fd);
    char line[200];
    std::snprintf(line, sizeof line,
                  "the request was not received in time (%g s, plus 1 s per %zu bytes of body; "
                  "--request-timeout, --min-body-rate)",
                  o.request_timeout, o.min_body_rate);
    for (Conn* c : late) Reject(*c, 408, line);
  }

  // ------------------------------------------------------------ workers --

  void WorkerLoop() {
    for (;;) {
      ConnPtr c;
      bool streams = false;
      {
        std::unique_lock<std::mutex> lock(pool_mu);
        pool_cv.wait(lock, [&] {
          return stopping.load() || !quick.empty() ||
                 (!streaming.empty() && active_streaming < max_streaming);
        });
        if (stopping.load()) return;
        if (!quick.empty()) {
          c = std::move(quick.front());
          quick.pop_front();
        } else {
          c = std::move(streaming.front());
          streaming.pop_front();
          streams = true;
          ++active_streaming;
        }
        serving.insert(c->fd);
      }
      Serve(std::move(c));
      {
        std::lock_guard<std::mutex> lock(pool_mu);
        if (streams) --active_streaming;
      }
      if (streams) pool_cv.notify_all();
    }
  }

  // One request; the connection then goes back to the room (kept alive)
  // or is closed.
  void Serve(ConnPtr c) {
    ConnStream s(*c, o, stopping);
    t_current = &s;
    const bool last = c->requests + 1 >= o.keep_alive_max_count;
    bool closed = false;
    const bool ok = http.Process(s, last, closed);
    t_current = nullptr;
    ++c->requests;
    {
      std::lock_guard<std::mutex> lock(pool_mu);
      serving.erase(c->fd);
    }
    const bool linger = s.close_after() || s.read_failed();
    if (stopping.load() || !ok || closed || last || linger || c->peer_closed) {
      if (linger && ok && !stopping.load()) {
        StartDraining(*c);
        ToRoom(std::move(c));
      } else {
        CloseFd(c->fd);
      }
      return;
    }
    c->state = Conn::State::kIdle;
    c->since = Clock::now();
    ToRoom(std::move(c));
  }

  void Close() {
    if (closed) return;
    closed = true;
    stopping.store(true);
    {
      std::lock_guard<std::mutex> lock(pool_mu);
      for (int fd : serving) ::shutdown(fd, SHUT_RDWR);
    }
    pool_cv.notify_all();
    Wake();
    if (room_thread.joinable()) room_thread.join();
    for (auto& t : workers)
      if (t.joinable()) t.join();
    for (auto* q : {&quick, &streaming})
      for (auto& c : *q) CloseFd(c->fd);
    quick.clear();
    streaming.clear();
  }
};

Connections::Connections(const ConnectionOptions& options)
    : impl_(std::make_unique<Impl>(options)) {}

Connections::~Connections() = default;

httplib::Server& Connections::http() { return impl_->http; }

void Connections::RaiseBacklog() { impl_->http.RaiseBacklog(); }

void Connections::Close() { impl_->Close(); }

void LimitRequestBody(size_t wire_bytes, size_t limit_bytes, const std::string& what) {
  if (t_current) t_current->LimitBody(wire_bytes, limit_bytes, what);
}

void CloseAfterAnswer(httplib::Response& res) {
  res.set_header("Connection", "close");
  if (t_current) t_current->CloseAfter();
}

BodyReadFailure RequestBodyFailure() {
  return t_current ? t_current->failure() : BodyReadFailure::kNone;
}

std::string RequestBodyFailureMessage() {
  return t_current ? t_current->FailureMessage() : std::string();
}

}  // namespace oanbv::app
