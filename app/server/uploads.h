// What POST /api/captures hands in (docs/API.md): a capture directory on
// this machine (JSON {"capture_dir"}) or the capture's files uploaded as
// multipart/form-data, each part named by its path inside the capture. An
// upload is written to a staging directory, validated as a whole capture
// (format v1) and filed by content hash as <captures_dir>/capture-<hash>/,
// so the same capture uploaded twice is stored once. A bad capture is
// refused whole and leaves nothing behind.
#pragma once

#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

namespace httplib {
struct Request;
}  // namespace httplib

namespace oanbv::app {

struct CaptureSubmission {
  // The request's other fields: "options" (object), "session" (id), "wait".
  nlohmann::json body = nlohmann::json::object();
  std::string capture_dir;  // canonical path of a validated capture
  bool uploaded = false;    // this request created capture_dir
};

// Parses and validates a submission; an upload is stored under
// `captures_dir`. Throws HttpError (400, 413) or InputError (a bad capture,
// naming the file and field).
CaptureSubmission ReadSubmission(const httplib::Request& req, const std::string& captures_dir,
                                 size_t max_json_bytes);

// Removes the capture directory if this submission created it (the request
// failed after the upload was stored).
void DiscardUpload(const CaptureSubmission& submission);

}  // namespace oanbv::app
