// HTTP plumbing every handler of the operator server shares: the typed error
// a handler throws, JSON answers, query parameters, request bodies, MIME
// types and the safe-path rule for asset and upload paths.
//
// Headers of app/server declare httplib types only: <httplib.h> pulls in
// <resolv.h>, whose macro `_res` collides with Eigen parameter names, so a
// .cc file includes it after every project header.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace oanbv::app {

// An HTTP error with its status; what() is the message sent as {"error"}.
class HttpError : public std::runtime_error {
 public:
  HttpError(int status, const std::string& message)
      : std::runtime_error(message), status_(status) {}
  int status() const { return status_; }

 private:
  int status_;
};

void SendJson(httplib::Response& res, int status, const nlohmann::json& body);
// {"error": message, "status": status} (docs/API.md, Conventions).
void SendError(httplib::Response& res, int status, const std::string& message);
void SendPng(httplib::Response& res, const std::string& png);
// A short reason phrase for an error status httplib raised itself.
std::string StatusText(int status);

// A positive integer id (decimal digits only, below 2^63) from a path
// segment or field; else 400 naming `what`.
int64_t ParseId(const std::string& s, const char* what);
// An int from a path segment ("-" and decimal digits), or nullopt when the
// text is not one or lies outside int's range.
std::optional<int> ParseInt(const std::string& s);
// A finite number from the query (`fallback` when absent); text, NaN or an
// infinity (also one by overflow, e.g. 1e400) is a 400 naming the parameter.
double ParamNumber(const httplib::Request& req, const char* name, double fallback);
// A whole number in [lo, hi] from the query (`fallback` when absent); what
// ParamNumber refuses, a fraction or a value outside the range is a 400
// naming the parameter and the range.
int64_t ParamInteger(const httplib::Request& req, const char* name, int64_t fallback, int64_t lo,
                     int64_t hi);
// true / false (also 1 / 0, yes / no); else 400 naming the parameter.
bool ParamBool(const httplib::Request& req, const char* name, bool fallback);
// The request body as JSON: 413 over `max_bytes`, 400 when empty or malformed.
nlohmann::json JsonBody(const httplib::Request& req, size_t max_bytes);

// A relative path inside an asset or capture directory: at most `max_depth`
// segments of [A-Za-z0-9._-], none empty, "." or ".."; no absolute paths.
bool IsSafeRelativePath(const std::string& path, size_t max_depth);
// True when `path` is `root` or lies below it, compared segment by segment
// (both canonical: symbolic links and ".." already resolved).
bool IsWithin(const std::filesystem::path& root, const std::filesystem::path& path);
// At most `max_chars` of client text for an error message ("..." marks a cut).
std::string Clip(const std::string& text, size_t max_chars = 64);
std::string MimeOf(const std::string& name);
std::string ReadFileBytes(const std::filesystem::path& p);

// The server's own paths as a client may see them: each absolute path
// added (as configured, absolute and canonical) is replaced by a public
// name, longest first, so a message names "captures/capture-1f2e/rgb.png"
// or "upload/rgb.png", never where the server keeps them.
class PublicNames {
 public:
  void Add(const std::filesystem::path& path, const std::string& shown);
  std::string Apply(std::string text) const;

 private:
  std::vector<std::pair<std::string, std::string>> names_;
};

}  // namespace oanbv::app
