#include "app/server/auth.h"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <netinet/in.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cstdio>
#include <fstream>
#include <utility>

#include "app/server/http_util.h"
#include "app/server/server.h"
#include "core/geometry/error.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

bool IsLoopbackHost(const std::string& host) {
  return host == "localhost" || host == "::1" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

std::string BindingError(const std::string& host, const std::string& token, bool no_token) {
  if (no_token && !token.empty()) return "give --token or --no-token, not both";
  if (no_token && !IsLoopbackHost(host))
    return "--no-token is allowed on loopback only (binding " + host +
           "): every request must carry a token";
  if (token.empty()) return "";
  if (token.size() < 8 || token.size() > 200) return "--token must be 8..200 characters";
  for (char c : token)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '~' ||
          c == '-'))
      return "--token may only hold letters, digits and . _ ~ -";
  return "";
}

std::string NewToken() {
  std::ifstream in("/dev/urandom", std::ios::binary);
  std::array<unsigned char, 24> bytes{};
  if (!in.read(reinterpret_cast<char*>(bytes.data()), bytes.size()))
    throw RuntimeError("cannot read /dev/urandom to make the server's token (pass --token)");
  std::string hex;
  char b[3];
  for (unsigned char c : bytes) {
    std::snprintf(b, sizeof b, "%02x", c);
    hex += b;
  }
  return hex;
}

namespace {

uint32_t Rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

constexpr std::array<uint32_t, 64> kSha256K = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

// Host values for a wildcard bind: every local interface address.
std::vector<std::string> InterfaceAddresses(bool ipv6) {
  std::vector<std::string> out;
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) return out;
  for (ifaddrs* a = list; a; a = a->ifa_next) {
    if (!a->ifa_addr) continue;
    char buf[INET6_ADDRSTRLEN] = {0};
    if (a->ifa_addr->sa_family == AF_INET) {
      inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(a->ifa_addr)->sin_addr, buf, sizeof buf);
      out.push_back(buf);
    } else if (ipv6 && a->ifa_addr->sa_family == AF_INET6) {
      inet_ntop(AF_INET6, &reinterpret_cast<sockaddr_in6*>(a->ifa_addr)->sin6_addr, buf,
                sizeof buf);
      if (std::string(buf).rfind("fe80", 0) != 0) out.push_back("[" + std::string(buf) + "]");
    }
  }
  freeifaddrs(list);
  return out;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// "application/json; charset=utf-8" -> "application/json".
std::string MediaType(const std::string& content_type) {
  std::string t = content_type.substr(0, content_type.find(';'));
  const auto not_space = [](unsigned char c) { return !std::isspace(c); };
  t.erase(t.begin(), std::find_if(t.begin(), t.end(), not_space));
  t.erase(std::find_if(t.rbegin(), t.rend(), not_space).base(), t.end());
  return Lower(t);
}

}  // namespace

std::string Sha256(const std::string& bytes) {
  std::array<uint32_t, 8> h = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                               0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  std::string m = bytes;
  const uint64_t bits = static_cast<uint64_t>(bytes.size()) * 8;
  m.push_back(static_cast<char>(0x80));
  while (m.size() % 64 != 56) m.push_back('\0');
  for (int i = 7; i >= 0; --i) m.push_back(static_cast<char>((bits >> (8 * i)) & 0xff));
  for (size_t block = 0; block < m.size(); block += 64) {
    std::array<uint32_t, 64> w{};
    for (int i = 0; i < 16; ++i)
      for (int k = 0; k < 4; ++k)
        w[i] = (w[i] << 8) | static_cast<unsigned char>(m[block + 4 * i + k]);
    for (int i = 16; i < 64; ++i) {
      const uint32_t s0 = Rotr(w[i - 15], 7) ^ Rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      const uint32_t s1 = Rotr(w[i - 2], 17) ^ Rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    std::array<uint32_t, 8> v = h;
    for (int i = 0; i < 64; ++i) {
      const uint32_t S1 = Rotr(v[4], 6) ^ Rotr(v[4], 11) ^ Rotr(v[4], 25);
      const uint32_t ch = (v[4] & v[5]) ^ (~v[4] & v[6]);
      const uint32_t t1 = v[7] + S1 + ch + kSha256K[i] + w[i];
      const uint32_t S0 = Rotr(v[0], 2) ^ Rotr(v[0], 13) ^ Rotr(v[0], 22);
      const uint32_t maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
      const uint32_t t2 = S0 + maj;
      v = {t1 + t2, v[0], v[1], v[2], v[3] + t1, v[4], v[5], v[6]};
    }
    for (int i = 0; i < 8; ++i) h[i] += v[i];
  }
  std::string out;
  for (uint32_t x : h)
    for (int k = 3; k >= 0; --k) out.push_back(static_cast<char>((x >> (8 * k)) & 0xff));
  return out;
}

std::string Sha256Hex(const std::string& bytes) {
  std::string hex;
  char b[3];
  for (unsigned char c : Sha256(bytes)) {
    std::snprintf(b, sizeof b, "%02x", c);
    hex += b;
  }
  return hex;
}

std::string CredentialOf(const std::string& token) {
  return token.empty() ? "no-token" : "token:" + Sha256Hex(token).substr(0, 8);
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

AccessPolicy::AccessPolicy(const std::string& bind_host, int port, std::string token,
                           const std::vector<std::string>& allowed_hosts)
    : token_(std::move(token)), credential_(CredentialOf(token_)) {
  const std::string p = ":" + std::to_string(port);
  auto add = [&](const std::string& h) {
    const std::string v = Lower(h);
    if (std::find(hosts_.begin(), hosts_.end(), v) == hosts_.end()) hosts_.push_back(v);
  };
  const std::string bracketed = bind_host.find(':') != std::string::npos && bind_host.front() != '['
                                    ? "[" + bind_host + "]"
                                    : bind_host;
  if (bind_host == "0.0.0.0" || bind_host == "::" || bind_host == "[::]") {
    for (const auto& a : InterfaceAddresses(bind_host != "0.0.0.0")) add(a + p);
    add("localhost" + p);
  } else {
    add(bracketed + p);
  }
  if (IsLoopbackHost(bind_host))
    for (const char* h : {"127.0.0.1", "localhost", "[::1]"}) add(h + p);
  // A name may be reached through a proxy on another port, so it is also
  // accepted without one.
  for (const auto& n : allowed_hosts) {
    add(n);
    if (n.find(':') == std::string::npos || n.front() == '[') add(n + p);
  }
}

bool AccessPolicy::HostAllowed(const std::string& host) const {
  return std::find(hosts_.begin(), hosts_.end(), Lower(host)) != hosts_.end();
}

bool AccessPolicy::Authorized(const httplib::Request& req) const {
  return token_.empty() || ConstantTimeEquals(RequestToken(req), token_);
}

bool AccessPolicy::Admit(const httplib::Request& req, httplib::Response& res) const {
  auto refuse = [&](int status, const std::string& message) {
    SendError(res, status, message);
    return false;
  };
  // 1. Host (DNS rebinding).
  const std::string host = req.get_header_value("Host");
  if (!HostAllowed(host))
    return refuse(403, "Host '" + host + "' is not this server's address (allowed: " +
                           hosts_.front() + "; add names with --allow-host)");
  // 2. Origin (cross-site requests from the operator's own browser).
  if (req.has_header("Origin")) {
    const std::string origin = Lower(req.get_header_value("Origin"));
    const std::string h = Lower(host);
    if (origin != "http://" + h && origin != "https://" + h)
      return refuse(403, "cross-origin request refused: Origin '" + req.get_header_value("Origin") +
                             "' is not this server's (http://" + host + ")");
  }
  // 3. No CORS: a preflight is never granted.
  if (req.method == "OPTIONS")
    return refuse(405, "OPTIONS is not supported: this server takes no cross-origin requests");
  // 4. Token, for the API (the page and its static files hold no data).
  const bool api = req.path.rfind("/api/", 0) == 0;
  if (api && req.path != "/api/health" && !Authorized(req)) {
    res.set_header("WWW-Authenticate", "Bearer");
    return refuse(401, RequestToken(req).empty()
                           ? "this server requires its token: send 'Authorization: Bearer TOKEN' "
                             "(the token is in the URL `oanbv serve` printed)"
                           : "wrong token (a new one is made at every start of `oanbv serve`)");
  }
  // 5. Content type of state-changing requests.
  if (req.method == "POST" || req.method == "PUT" || req.method == "PATCH" ||
      req.method == "DELETE") {
    const std::string type = MediaType(req.get_header_value("Content-Type"));
    const bool upload = req.method == "POST" && req.path == "/api/captures";
    if (type != "application/json" && !(upload && type == "multipart/form-data"))
      return refuse(415, req.method + " " + req.path + " needs Content-Type: application/json" +
                             (upload ? " or multipart/form-data" : "") + " (got '" +
                             req.get_header_value("Content-Type") + "')");
  }
  return true;
}

}  // namespace oanbv::app
