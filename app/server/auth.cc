#include "app/server/auth.h"

#include <cctype>

#include "app/server/http_util.h"
#include "app/server/server.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

bool IsLoopbackHost(const std::string& host) {
  return host == "localhost" || host == "::1" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

std::string BindingError(const std::string& host, const std::string& token) {
  if (!IsLoopbackHost(host) && token.empty())
    return "binding " + host +
           " (not loopback) requires --token (or $OANBV_TOKEN): every request must then carry it";
  if (token.empty()) return "";
  if (token.size() < 8 || token.size() > 200) return "--token must be 8..200 characters";
  for (char c : token)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '~' ||
          c == '-'))
      return "--token may only hold letters, digits and . _ ~ -";
  return "";
}

bool ConstantTimeEquals(const std::string& got, const std::string& expected) {
  if (got.size() != expected.size() || expected.empty()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < got.size(); ++i) diff |= static_cast<unsigned char>(got[i] ^ expected[i]);
  return diff == 0;
}

std::string RequestToken(const httplib::Request& req) {
  const std::string auth = req.get_header_value("Authorization");
  if (auth.rfind("Bearer ", 0) == 0) return auth.substr(7);
  if (req.has_param("token")) return req.get_param_value("token");
  return "";
}

bool Authorize(const httplib::Request& req, httplib::Response& res, const std::string& token) {
  if (token.empty()) return true;
  const std::string got = RequestToken(req);
  if (ConstantTimeEquals(got, token)) return true;
  res.set_header("WWW-Authenticate", "Bearer");
  SendError(res, 401,
            got.empty()
                ? "this server requires a token: send 'Authorization: Bearer TOKEN' or ?token=TOKEN"
                : "wrong token");
  return false;
}

}  // namespace oanbv::app
