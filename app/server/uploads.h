// What POST /api/captures hands in (docs/API.md): a capture directory on
// this machine (JSON {"capture_dir"}) or the capture's files uploaded as
// multipart/form-data, each part named by its path inside the capture. An
// upload is written to a staging directory, validated as a whole capture
// (format v1) and filed by content hash as <captures_dir>/capture-<hash>/,
// so the same capture uploaded twice is stored once. A bad capture is
// refused whole and leaves nothing behind.
//
// A request may only make the server read what it was allowed to: a
// capture_dir must lie, after symbolic links and ".." are resolved, under
// the captures directory or an --allow-dir directory, or be one of the
// --plan directories; else 400, with one message whether or not the path
// exists. No capture file may be a link that leads out of its capture.
// Error messages name the field and the problem, and a capture by the
// name the client gave (an upload as "upload/", the captures directory as
// "captures/"), never by the server's own absolute paths.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/capture.h"

namespace httplib {
struct Request;
}  // namespace httplib

namespace oanbv::app {

// The most parts one multipart request may carry, files and the options
// and session fields together. The HTTP library refuses the 1,025th part
// itself (CPPHTTPLIB_MULTIPART_FORM_DATA_FILE_MAX_COUNT, compiled into
// libcpp-httplib), before any handler runs; see UploadParseError.
inline constexpr size_t kMaxUploadParts = 1024;
inline constexpr size_t kMaxUploadDepth = 4;  // path segments of one part's name

// Where a submission may come from and what it may hold.
struct SubmissionPolicy {
  std::string captures_dir;  // uploads land here; capture_dir may name any capture below
  std::vector<std::string>
      allowed_dirs;  // more directories capture_dir may lie under (--allow-dir)
  std::vector<std::string> allowed_captures;  // capture directories it may name exactly (--plan)
  CaptureReadOptions read;  // reader limits; links out of a capture are never followed
  size_t max_json_bytes = size_t{1} << 20;  // the JSON body and the options field
};

struct CaptureSubmission {
  // The request's other fields: "options" (object), "session" (id), "wait".
  nlohmann::json body = nlohmann::json::object();
  std::string capture_dir;  // canonical path of a validated capture
  bool uploaded = false;    // this request created capture_dir
};

// Parses and validates a submission; an upload is stored under
// policy.captures_dir. Throws HttpError: 400 (a bad field, part or
// capture, naming the file and field, or a capture_dir outside what the
// policy allows), 413, or 500 (the upload could not be stored).
CaptureSubmission ReadSubmission(const httplib::Request& req, const SubmissionPolicy& policy);

// Removes the capture directory if this submission created it (the request
// failed after the upload was stored).
void DiscardUpload(const CaptureSubmission& submission);

// The message of a 400 the HTTP library raised itself while reading a
// multipart body (before any handler ran): too many parts (naming
// kMaxUploadParts), or a malformed body.
std::string UploadParseError(const httplib::Request& req);

}  // namespace oanbv::app
