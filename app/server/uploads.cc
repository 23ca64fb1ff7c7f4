#include "app/server/uploads.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

#include "app/server/http_util.h"
#include "core/geometry/error.h"
#include "datasets/capture.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr size_t kMaxUploadFiles = 2000;
constexpr size_t kMaxUploadDepth = 4;  // path segments of one part's name

// Writes the multipart files into a new directory under captures_dir,
// validates it as a capture and files it by content hash.
std::string StoreUpload(const httplib::Request& req, const std::string& captures_dir,
                        bool* created) {
  std::vector<const httplib::MultipartFormData*> files;
  for (const auto& [name, part] : req.files) {
    if (name == "options" || name == "session") continue;
    if (part.filename.empty())
      throw HttpError(400, "multipart field '" + name +
                               "' is not a file (only options and session may be fields)");
    if (!IsSafeRelativePath(name, kMaxUploadDepth))
      throw HttpError(400, "refusing upload path '" + name +
                               "': use a relative path of [A-Za-z0-9._-] segments");
    files.push_back(&part);
  }
  if (files.empty())
    throw HttpError(400, "the upload holds no files (name each part by its path in the capture)");
  if (files.size() > kMaxUploadFiles)
    throw HttpError(400,
                    "too many files in one upload (limit " + std::to_string(kMaxUploadFiles) + ")");
  if (!req.has_file(kManifestName))
    throw HttpError(400, std::string("the upload has no ") + kManifestName);
  std::random_device rd;
  const fs::path staging =
      fs::path(captures_dir) / (".upload-" + std::to_string(rd()) + std::to_string(rd()));
  std::error_code ec;
  try {
    for (const auto* part : files) {
      const fs::path p = staging / part->name;
      fs::create_directories(p.parent_path());
      std::ofstream out(p, std::ios::binary);
      out.write(part->content.data(), static_cast<std::streamsize>(part->content.size()));
      if (!out) throw RuntimeError("cannot write " + p.string());
    }
    ReadCapture(staging.string());  // the contract: a bad capture is refused whole
    const std::string hash = CaptureHash(staging.string());
    const fs::path final_dir = fs::path(captures_dir) / ("capture-" + hash);
    if (fs::exists(final_dir)) {
      fs::remove_all(staging, ec);
      *created = false;
    } else {
      fs::rename(staging, final_dir);
      *created = true;
    }
    return fs::weakly_canonical(final_dir).string();
  } catch (...) {
    fs::remove_all(staging, ec);
    throw;
  }
}

}  // namespace

CaptureSubmission ReadSubmission(const httplib::Request& req, const std::string& captures_dir,
                                 size_t max_json_bytes) {
  CaptureSubmission s;
  if (req.is_multipart_form_data()) {
    if (req.has_file("options")) {
      const std::string text = req.get_file_value("options").content;
      if (text.size() > max_json_bytes) throw HttpError(413, "options field too large");
      try {
        s.body["options"] = json::parse(text);
      } catch (const json::parse_error& e) {
        throw HttpError(400, std::string("malformed JSON in the options field: ") + e.what());
      }
    }
    if (req.has_file("session"))
      s.body["session"] = ParseId(req.get_file_value("session").content, "session");
    s.capture_dir = StoreUpload(req, captures_dir, &s.uploaded);
    return s;
  }
  s.body = JsonBody(req, max_json_bytes);
  if (!s.body.is_object()) throw HttpError(400, "the body must be a JSON object");
  if (!s.body.contains("capture_dir") || !s.body["capture_dir"].is_string())
    throw HttpError(400,
                    "field 'capture_dir' (a capture directory on this machine) is required, "
                    "or upload the capture's files as multipart/form-data");
  s.capture_dir = s.body["capture_dir"].get<std::string>();
  std::error_code ec;
  if (s.capture_dir.empty() || !fs::is_directory(s.capture_dir, ec))
    throw HttpError(400, "capture_dir " + s.capture_dir + " is not a directory on this machine");
  s.capture_dir = fs::weakly_canonical(s.capture_dir, ec).string();
  ReadCapture(s.capture_dir);  // validate now: a bad capture is a 400, nothing stored
  return s;
}

void DiscardUpload(const CaptureSubmission& submission) {
  if (!submission.uploaded) return;
  std::error_code ec;
  fs::remove_all(submission.capture_dir, ec);
}

}  // namespace oanbv::app
