// The operator server's connections (docs/API.md, "Limits"). cpp-httplib
// parses requests and writes answers; this file decides when a connection
// is read and by which thread, so that slow, idle or oversized requests
// cannot hold the threads that serve the others.
//
//  * A waiting room (one thread, epoll) holds every connection while its
//    request headers arrive, and while it is idle between requests. A
//    request goes to a worker thread only once its headers are complete
//    (and its body too, when Content-Length is at most `small_body`), so a
//    client that trickles its headers holds no thread. Headers not complete
//    within request_timeout are answered 408, a header block larger than
//    max_header_bytes 431; an idle connection closes after
//    keep_alive_timeout.
//  * Workers (`threads` of them) run httplib's request processing. A body
//    that is read from the socket (chunked, or larger than small_body) has
//    a whole-request deadline: request_timeout from the request's first
//    byte, plus 1 s per min_body_rate bytes received. A trickle cannot
//    extend it (one byte per second buys 1/min_body_rate s per second); the
//    request is answered 408. At most a quarter of the workers read bodies
//    from the socket at once, so uploads and slow bodies never take every
//    worker. An answer has the same deadline from its first byte, counting
//    the bytes the client has acknowledged: a client that reads a large
//    answer a trickle at a time is cut off and frees its worker.
//  * LimitRequestBody (called by the pre-routing handler) bounds the bytes
//    a request's body may send, chunked framing included: a read beyond
//    fails, and the answer is 413. (A compressed body is bounded by its
//    route, which counts the decompressed bytes: httplib inflates while it
//    reads.)
//  * A connection whose request was answered before its body was read
//    (refused, too large, timed out) is closed after the answer, so that
//    body is never read as the next request. It is closed gently: FIN, then
//    whatever the client still sends (at most 8 MiB, 2 s) is read and
//    dropped, so the client reads the answer instead of a reset.
//  * At most max_connections are open; beyond that a new connection closes
//    the oldest one in the waiting room.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

namespace httplib {
class Server;
struct Response;
}  // namespace httplib

namespace oanbv::app {

struct ConnectionOptions {
  int threads = 32;               // worker threads: requests being served at once; >= 4
  size_t max_connections = 256;   // open at once
  double request_timeout = 10;    // s: for the headers; for a body plus 1 s per min_body_rate bytes
  size_t min_body_rate = 16384;   // bytes per s a body keeps its deadline with
  double keep_alive_timeout = 5;  // s an idle connection stays open
  size_t keep_alive_max_count = 100;   // requests per connection
  double write_timeout = 30;           // s a client may take to accept part of an answer
  size_t max_header_bytes = 64 << 10;  // request line and headers
  size_t small_body = 64 << 10;        // bodies up to this are read in the waiting room
  std::string extra_headers;           // "Name: value\r\n" lines on the room's own answers
  bool IsValid(std::string* error) const;
};

// The HTTP server and its connections. Add the handlers to http(), bind
// and listen as usual; Close() after http().stop().
class Connections {
 public:
  explicit Connections(const ConnectionOptions& options);
  ~Connections();  // Close()
  Connections(const Connections&) = delete;
  Connections& operator=(const Connections&) = delete;

  httplib::Server& http();
  // Call once bound: raises the listen backlog from httplib's 5, so that a
  // burst of connections (a page loading, a flood of slow clients) is
  // queued by the kernel instead of waiting for SYN retries.
  void RaiseBacklog();
  // Closes every connection (a request being served sees its socket shut
  // and ends) and joins the threads. Idempotent.
  void Close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// For the handlers of the request this thread is serving (they run on the
// worker that serves it); outside one these do nothing.

// The request's body may send at most `wire_bytes` (as sent: chunk
// framing included); `limit_bytes` and `what` ("JSON body", "upload") name
// the limit in the 413 message.
void LimitRequestBody(size_t wire_bytes, size_t limit_bytes, const std::string& what);
// Closes the connection after this answer (and says so in its headers):
// for an answer given before the body was read.
void CloseAfterAnswer(httplib::Response& res);

enum class BodyReadFailure { kNone, kTooLarge, kTimedOut };
// Why reading the current request's body failed, if it did.
BodyReadFailure RequestBodyFailure();
// The 413 / 408 message for RequestBodyFailure().
std::string RequestBodyFailureMessage();

}  // namespace oanbv::app
