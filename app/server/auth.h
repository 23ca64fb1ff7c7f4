// Who may talk to the operator server (DESIGN.md, "Operator loop"): it binds
// loopback by default; any other address needs a shared token, and then
// every request (page, assets, API) must carry it. IsLoopbackHost
// (server.h) is defined here.
#pragma once

#include <string>

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace oanbv::app {

// Why `host` and `token` cannot be served as given ("" when they can): a
// non-loopback host without a token, or a token that is not 8..200
// characters of [A-Za-z0-9._~-].
std::string BindingError(const std::string& host, const std::string& token);

// Compares without an early exit, so the time taken does not reveal the
// matching prefix. An empty `expected` never matches.
bool ConstantTimeEquals(const std::string& got, const std::string& expected);

// The token a request carries: "Authorization: Bearer TOKEN", else the
// query parameter ?token=TOKEN; "" when it carries none.
std::string RequestToken(const httplib::Request& req);

// True when the request may proceed: the server has no token, or the
// request carries it. Otherwise answers 401 (with WWW-Authenticate) and
// returns false.
bool Authorize(const httplib::Request& req, httplib::Response& res, const std::string& token);

}  // namespace oanbv::app
