#include "app/server/http_util.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <iterator>

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

using nlohmann::json;

void SendJson(httplib::Response& res, int status, const json& body) {
  res.status = status;
  // Invalid UTF-8 (e.g. echoed from a malformed request body in an error
  // message) is replaced, not thrown: the answer is still sent.
  res.set_content(body.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

void SendError(httplib::Response& res, int status, const std::string& message) {
  SendJson(res, status, json{{"error", message}, {"status", status}});
}

void SendPng(httplib::Response& res, const std::string& png) {
  res.set_header("Cache-Control", "private, max-age=3600");
  res.set_content(png, "image/png");
}

std::string StatusText(int status) {
  switch (status) {
    case 400:
      return "bad request";
    case 401:
      return "unauthorized";
    case 403:
      return "forbidden";
    case 404:
      return "not found";
    case 405:
      return "method not allowed";
    case 408:
      return "request timeout";
    case 409:
      return "conflict";
    case 413:
      return "request body too large";
    case 414:
      return "request URI too long";
    case 415:
      return "unsupported media type";
    case 416:
      return "range not satisfiable";
    default:
      return "HTTP error " + std::to_string(status);
  }
}

int64_t ParseId(const std::string& s, const char* what) {
  int64_t v = 0;
  const bool digits =
      !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (!digits || ec != std::errc() || end != s.data() + s.size() || v <= 0)
    throw HttpError(400, std::string(what) + " must be a positive integer id below 2^63 (got '" +
                             Clip(s) + "')");
  return v;
}

std::optional<int> ParseInt(const std::string& s) {
  int v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || ec != std::errc() || end != s.data() + s.size()) return std::nullopt;
  return v;
}

double ParamNumber(const httplib::Request& req, const char* name, double fallback) {
  if (!req.has_param(name)) return fallback;
  const std::string s = req.get_param_value(name);
  try {
    size_t used = 0;
    const double v = std::stod(s, &used);
    if (used != s.size() || !std::isfinite(v)) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw HttpError(400, std::string("query parameter '") + name +
                             "' must be a finite number (got '" + Clip(s) + "')");
  }
}

int64_t ParamInteger(const httplib::Request& req, const char* name, int64_t fallback, int64_t lo,
                     int64_t hi) {
  if (!req.has_param(name)) return fallback;
  const double v = ParamNumber(req, name, 0);
  // Compared as doubles before the cast: a cast of a value outside int64's
  // range is undefined.
  if (!(v >= static_cast<double>(lo) && v <= static_cast<double>(hi)) || v != std::floor(v))
    throw HttpError(400, std::string("query parameter '") + name + "' must be a whole number in [" +
                             std::to_string(lo) + ", " + std::to_string(hi) + "] (got '" +
                             Clip(req.get_param_value(name)) + "')");
  return static_cast<int64_t>(v);
}

bool ParamBool(const httplib::Request& req, const char* name, bool fallback) {
  if (!req.has_param(name)) return fallback;
  const std::string s = req.get_param_value(name);
  if (s == "1" || s == "true" || s == "yes") return true;
  if (s == "0" || s == "false" || s == "no") return false;
  throw HttpError(400, std::string("query parameter '") + name + "' must be true or false");
}

json JsonBody(const httplib::Request& req, size_t max_bytes) {
  if (req.body.size() > max_bytes)
    throw HttpError(413, "JSON body of " + std::to_string(req.body.size()) +
                             " bytes exceeds the limit of " + std::to_string(max_bytes) + " bytes");
  if (req.body.empty()) throw HttpError(400, "the request needs a JSON body");
  try {
    return json::parse(req.body);
  } catch (const json::parse_error& e) {
    throw HttpError(400, std::string("malformed JSON: ") + e.what());
  }
}

bool IsSafeRelativePath(const std::string& path, size_t max_depth) {
  if (path.empty() || path.size() > 512 || path.front() == '/') return false;
  size_t depth = 0, start = 0;
  while (start <= path.size()) {
    const size_t end = std::min(path.find('/', start), path.size());
    const std::string seg = path.substr(start, end - start);
    if (seg.empty() || seg == "." || seg == "..") return false;
    for (char c : seg)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-'))
        return false;
    if (++depth > max_depth) return false;
    start = end + 1;
  }
  return true;
}

bool IsWithin(const std::filesystem::path& root, const std::filesystem::path& path) {
  auto p = path.begin();
  for (const auto& part : root) {
    if (part.empty()) continue;  // a trailing "/" of root
    if (p == path.end() || *p != part) return false;
    ++p;
  }
  return true;
}

std::string Clip(const std::string& text, size_t max_chars) {
  return text.size() <= max_chars ? text : text.substr(0, max_chars) + "...";
}

std::string MimeOf(const std::string& name) {
  auto ends = [&](const char* s) {
    const std::string e(s);
    return name.size() >= e.size() && name.compare(name.size() - e.size(), e.size(), e) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".js") || ends(".mjs")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".png")) return "image/png";
  if (ends(".svg")) return "image/svg+xml";
  return "application/octet-stream";
}

std::string ReadFileBytes(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void PublicNames::Add(const std::filesystem::path& path, const std::string& shown) {
  std::error_code ec;
  for (const std::filesystem::path& p :
       {path, std::filesystem::absolute(path, ec), std::filesystem::weakly_canonical(path, ec)}) {
    std::string s = p.lexically_normal().string();
    while (s.size() > 1 && s.back() == '/') s.pop_back();
    if (s.size() > 1 && s != shown) names_.emplace_back(s, shown);
  }
  std::sort(names_.begin(), names_.end(),
            [](const auto& a, const auto& b) { return a.first.size() > b.first.size(); });
}

std::string PublicNames::Apply(std::string text) const {
  for (const auto& [path, shown] : names_)
    for (size_t at = text.find(path); at != std::string::npos;
         at = text.find(path, at + shown.size()))
      text.replace(at, path.size(), shown);
  return text;
}

}  // namespace oanbv::app
