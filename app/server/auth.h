// Who may talk to the operator server, and from where (docs/API.md,
// "Access"). An approval makes a robot walk, so any web page the operator
// has open must not be able to send one, nor read what the server holds:
//
//   1. Host: the request's Host header must name the bound address (for a
//      loopback bind also localhost / 127.0.0.1 / [::1]; for a wildcard bind
//      any local interface address) at the bound port, or a name given with
//      --allow-host. Otherwise 403: this is what defeats DNS rebinding.
//   2. Origin: when present it must be the server's own origin, scheme://Host,
//      else 403. Browsers send it on every cross-origin request and on
//      same-origin POSTs, so a hostile page's request is refused before it
//      is read.
//   3. OPTIONS (a CORS preflight) is refused with 405 and no
//      Access-Control-Allow-* header anywhere, so no other origin is ever
//      allowed to read an answer.
//   4. Token: every /api request but /api/health carries the server's token
//      ("Authorization: Bearer TOKEN", or ?token=TOKEN) unless the server
//      runs with --no-token (loopback only); else 401. The page and its
//      static files need none: they hold no data, and the page gets the
//      token from the URL `oanbv serve` prints.
//   5. Content type: POST, PUT, PATCH and DELETE carry Content-Type:
//      application/json (POST /api/captures may also be multipart/form-data),
//      else 415: a form or a text/plain fetch needs no CORS preflight, so a
//      cross-origin page could send one; a JSON body cannot be sent that way.
//
// IsLoopbackHost (server.h) is defined here.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace oanbv::app {

// Why `host` and `token` cannot be served as given ("" when they can): a
// non-loopback host without a token (`no_token`), a token that is not
// 8..200 characters of [A-Za-z0-9._~-], or --no-token together with a token.
std::string BindingError(const std::string& host, const std::string& token, bool no_token);

// A fresh random token: 48 hex digits (192 bits) from /dev/urandom. Throws
// RuntimeError when /dev/urandom cannot be read.
std::string NewToken();

// SHA-256 of `bytes` (FIPS 180-4): 32 raw bytes, and as 64 lowercase hex digits.
std::string Sha256(const std::string& bytes);
std::string Sha256Hex(const std::string& bytes);

// What a decision records as the credential it was made with: "token:" and
// the first 8 hex digits of the token's SHA-256 (never the token), or
// "no-token" for a server started with --no-token.
std::string CredentialOf(const std::string& token);

// Compares without an early exit, so the time taken does not reveal the
// matching prefix. An empty `expected` never matches.
bool ConstantTimeEquals(const std::string& got, const std::string& expected);

// The token a request carries: "Authorization: Bearer TOKEN", else the
// query parameter ?token=TOKEN; "" when it carries none.
std::string RequestToken(const httplib::Request& req);

// The rules above for one running server.
class AccessPolicy {
 public:
  // `bind_host` as given to --host, `port` the bound port, `token` "" only
  // with --no-token, `allowed_hosts` the --allow-host names.
  AccessPolicy(const std::string& bind_host, int port, std::string token,
               const std::vector<std::string>& allowed_hosts);

  // True when the request may proceed (rules 1-5); otherwise sets the
  // answer (403, 405, 401 with WWW-Authenticate, 415) and returns false.
  bool Admit(const httplib::Request& req, httplib::Response& res) const;

  // True when the request carries the token (always, with --no-token).
  bool Authorized(const httplib::Request& req) const;

  // The credential an admitted request used (CredentialOf).
  const std::string& credential() const { return credential_; }
  // The Host values accepted, e.g. "127.0.0.1:8080" (docs, error messages, tests).
  const std::vector<std::string>& allowed_hosts() const { return hosts_; }

 private:
  bool HostAllowed(const std::string& host) const;

  std::string token_, credential_;
  std::vector<std::string> hosts_;
};

}  // namespace oanbv::app
