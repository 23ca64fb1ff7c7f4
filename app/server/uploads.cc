#include "app/server/uploads.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "app/server/http_util.h"
#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/bag_import.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The libcpp-httplib the server links refuses the part after this many;
// the header this build compiles against states the same number.
static_assert(kMaxUploadParts == CPPHTTPLIB_MULTIPART_FORM_DATA_FILE_MAX_COUNT,
              "kMaxUploadParts must be the HTTP library's multipart part limit");

std::string RandomName(const std::string& prefix) {
  std::random_device rd;
  return prefix + std::to_string(rd()) + std::to_string(rd());
}

PublicNames NamesFor(const SubmissionPolicy& policy) {
  PublicNames names;
  names.Add(policy.captures_dir, "captures");
  return names;
}

// What the server reads of a submission: the policy's limits, and never a
// link out of the capture.
CaptureReadOptions ReadOptions(const SubmissionPolicy& policy) {
  CaptureReadOptions o = policy.read;
  o.allow_outside_links = false;
  return o;
}

// ReadCapture's verdict as an HTTP error whose message names the capture
// by its public name.
void Validate(const fs::path& dir, const PublicNames& names, const CaptureReadOptions& options) {
  try {
    ReadCapture(dir.string(), options);
  } catch (const InputError& e) {
    throw HttpError(400, names.Apply(e.what()));
  } catch (const fs::filesystem_error& e) {
    throw HttpError(400, "the capture cannot be read: " + e.code().message());
  } catch (const std::exception& e) {
    std::cerr << "serve: reading " << dir.string() << ": " << e.what() << "\n";
    throw HttpError(500, "the capture could not be read: " + names.Apply(e.what()));
  }
}

// The canonical directory `given` names when the policy allows it (a
// relative path is taken inside the captures directory); else 400 with
// one message for every refused path, so the answer does not tell whether
// the path exists, is a directory or can be read.
fs::path AllowedCaptureDir(const std::string& given, const SubmissionPolicy& policy) {
  fs::path p(given);
  if (p.is_relative()) p = fs::path(policy.captures_dir) / p;
  std::error_code ec;
  const fs::path real = fs::weakly_canonical(p, ec);
  auto canonical = [](const std::string& dir, fs::path* out) {
    std::error_code e;
    *out = fs::canonical(dir, e);
    return !e;
  };
  if (!ec) {
    fs::path root;
    if (canonical(policy.captures_dir, &root) && IsWithin(root, real)) return real;
    for (const auto& dir : policy.allowed_dirs)
      if (canonical(dir, &root) && IsWithin(root, real)) return real;
    for (const auto& dir : policy.allowed_captures)
      if (canonical(dir, &root) && root == real) return real;
  }
  throw HttpError(400,
                  "field 'capture_dir' names a directory this server may not read: it must lie "
                  "under the captures directory (--captures) or an --allow-dir directory, or be "
                  "a --plan directory (docs/API.md)");
}

// The part names of an upload, checked before anything is written: each a
// safe relative path, none twice, none both a file and a folder.
std::vector<const httplib::MultipartFormData*> UploadParts(const httplib::Request& req) {
  if (req.files.size() > kMaxUploadParts)
    throw HttpError(400, "too many parts in one upload: " + std::to_string(req.files.size()) +
                             " (at most " + std::to_string(kMaxUploadParts) +
                             ", files and fields together)");
  std::vector<const httplib::MultipartFormData*> files;
  std::set<std::string> names;
  for (const auto& [name, part] : req.files) {
    if (name == "options" || name == "session" || name == "at" || name == "topics") {
      if (req.files.count(name) > 1)
        throw HttpError(400, "multipart field '" + name + "' is given more than once");
      continue;
    }
    if (part.filename.empty())
      throw HttpError(400, "multipart field '" + Clip(name) +
                               "' is not a file (only options and session may be fields)");
    if (!IsSafeRelativePath(name, kMaxUploadDepth))
      throw HttpError(400, "refusing upload path '" + Clip(name) +
                               "': use a relative path of at most " +
                               std::to_string(kMaxUploadDepth) + " [A-Za-z0-9._-] segments");
    if (!names.insert(name).second)
      throw HttpError(400, "upload part '" + name + "' is given more than once");
    files.push_back(&part);
  }
  for (const auto& name : names)
    for (size_t slash = name.find('/'); slash != std::string::npos;
         slash = name.find('/', slash + 1))
      if (names.count(name.substr(0, slash)))
        throw HttpError(400, "upload part '" + name.substr(0, slash) + "' is a file, but part '" +
                                 name + "' needs a folder of that name");
  if (files.empty())
    throw HttpError(400, "the upload holds no files (name each part by its path in the capture)");
  if (!names.count(kManifestName))
    throw HttpError(400, std::string("the upload has no ") + kManifestName);
  return files;
}

// True when `dir` is a directory of its own (not a link) holding a valid
// capture whose hash is `hash`.
bool StoredCopyIntact(const fs::path& dir, const std::string& hash,
                      const CaptureReadOptions& options) {
  std::error_code ec;
  if (fs::is_symlink(fs::symlink_status(dir, ec)) || !fs::is_directory(dir, ec)) return false;
  try {
    ReadCapture(dir.string(), options);
    return CaptureHash(dir.string(), options) == hash;
  } catch (const std::exception&) {
    return false;
  }
}

// Files the validated staging directory as <captures_dir>/capture-<hash>.
// A copy stored before is kept when it still is this capture; one that is
// not (changed on disk, or a link planted in its place) is replaced.
fs::path File(const fs::path& staging, const fs::path& root, const std::string& hash,
              const CaptureReadOptions& options, bool* created) {
  const fs::path final_dir = root / ("capture-" + hash);
  std::error_code ec;
  fs::rename(staging, final_dir, ec);  // fails when final_dir exists and is not empty
  if (!ec) {
    *created = true;
  } else if (StoredCopyIntact(final_dir, hash, options)) {
    fs::remove_all(staging, ec);
    *created = false;
  } else {
    const fs::path old = root / RandomName(".replaced-");
    fs::rename(final_dir, old);  // moves a link itself, never its target
    fs::rename(staging, final_dir);
    fs::remove_all(old, ec);
    *created = true;
  }
  return fs::canonical(final_dir);
}

// The part's file name (else its field name), lower case.
std::string LowerName(const httplib::MultipartFormData& part) {
  std::string s = part.filename.empty() ? part.name : part.filename;
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool EndsWith(const std::string& s, const std::string& ext) {
  return s.size() > ext.size() && s.compare(s.size() - ext.size(), ext.size(), ext) == 0;
}

// The one part of an upload that is a ROS 2 bag (a .mcap file or a
// rosbag2 SQLite .db3), or null when the upload is a capture's files.
const httplib::MultipartFormData* BagPart(const httplib::Request& req) {
  const httplib::MultipartFormData* bag = nullptr;
  size_t files = 0;
  for (const auto& [name, part] : req.files) {
    if (name == "options" || name == "session" || name == "at" || name == "topics") continue;
    ++files;
    const std::string lower = LowerName(part);
    if (EndsWith(lower, ".mcap") || EndsWith(lower, ".db3")) bag = &part;
  }
  if (bag && files != 1)
    throw HttpError(400, "an upload with a bag ('" + Clip(bag->name) +
                             "') must hold only that file (and the options, session, at and "
                             "topics fields)");
  return bag;
}

// Imports the uploaded bag's newest colour image (or the one nearest the
// "at" field) into a capture under the captures directory, filed by hash
// like any upload; the bag itself is not kept.
std::string StoreBagUpload(const httplib::Request& req, const httplib::MultipartFormData& part,
                           const SubmissionPolicy& policy, bool* created) {
  const fs::path root(policy.captures_dir);
  const fs::path work = root / RandomName(".bag-");
  const fs::path bag_file =
      work / (EndsWith(LowerName(part), ".db3") ? "upload.db3" : "upload.mcap");
  const fs::path staging = work / "capture";
  PublicNames names = NamesFor(policy);
  names.Add(staging, "upload");
  names.Add(bag_file, "the uploaded bag");
  const CaptureReadOptions options = ReadOptions(policy);
  std::error_code ec;
  try {
    fs::create_directory(work);
    {
      std::ofstream out(bag_file, std::ios::binary);
      out.write(part.content.data(), static_cast<std::streamsize>(part.content.size()));
      out.close();
      if (!out) throw HttpError(500, "cannot store the uploaded bag");
    }
    bag::ImportSelection sel;
    if (req.has_file("at")) sel = bag::SelectionAt(Clip(req.get_file_value("at").content, 64));
    bag::ImportTopics topics;
    if (req.has_file("topics")) {
      const std::string text = req.get_file_value("topics").content;
      if (text.size() > policy.max_json_bytes) throw HttpError(413, "topics field too large");
      const json j = json::parse(text, nullptr, false);
      if (j.is_discarded()) throw HttpError(400, "the topics field is not valid JSON");
      topics = bag::ImportTopics::FromJson(j, "topics");
    }
    std::vector<bag::ImportedFrame> frames;
    try {
      auto reader = bag::OpenBag(bag_file.string());
      frames = bag::ImportFrames(*reader, topics, sel);
    } catch (const InputError& e) {
      throw HttpError(400, "the uploaded bag cannot be imported: " + names.Apply(e.what()));
    }
    WriteCapture(frames.front().capture, staging.string());
    Validate(staging, names, options);
    const std::string dir =
        File(staging, root, CaptureHash(staging.string(), options), options, created).string();
    fs::remove_all(work, ec);
    return dir;
  } catch (const fs::filesystem_error& e) {
    fs::remove_all(work, ec);
    std::cerr << "serve: cannot store a bag upload: " << e.what() << "\n";
    throw HttpError(500, "cannot store the upload: " + e.code().message());
  } catch (...) {
    fs::remove_all(work, ec);
    throw;
  }
}

// Writes the multipart files into a new directory under the captures
// directory, validates it as a capture and files it by content hash.
std::string StoreUpload(const httplib::Request& req, const SubmissionPolicy& policy,
                        bool* created) {
  if (const auto* bag = BagPart(req)) return StoreBagUpload(req, *bag, policy, created);
  const auto files = UploadParts(req);
  const fs::path root(policy.captures_dir);
  const fs::path staging = root / RandomName(".upload-");
  PublicNames names = NamesFor(policy);
  names.Add(staging, "upload");
  const CaptureReadOptions options = ReadOptions(policy);
  std::error_code ec;
  try {
    fs::create_directory(staging);
    for (const auto* part : files) {
      const fs::path p = staging / part->name;
      fs::create_directories(p.parent_path());
      std::ofstream out(p, std::ios::binary);
      out.write(part->content.data(), static_cast<std::streamsize>(part->content.size()));
      out.close();
      if (!out) {
        std::cerr << "serve: cannot write " << p.string() << "\n";
        throw HttpError(500, "cannot store upload part '" + part->name + "'");
      }
    }
    Validate(staging, names, options);  // the contract: a bad capture is refused whole
    return File(staging, root, CaptureHash(staging.string(), options), options, created).string();
  } catch (const fs::filesystem_error& e) {
    fs::remove_all(staging, ec);
    std::cerr << "serve: cannot store an upload: " << e.what() << "\n";
    throw HttpError(500, "cannot store the upload: " + e.code().message());
  } catch (...) {
    fs::remove_all(staging, ec);
    throw;
  }
}

}  // namespace

CaptureSubmission ReadSubmission(const httplib::Request& req, const SubmissionPolicy& policy) {
  CaptureSubmission s;
  if (req.is_multipart_form_data()) {
    if (req.has_file("options")) {
      const std::string text = req.get_file_value("options").content;
      if (text.size() > policy.max_json_bytes) throw HttpError(413, "options field too large");
      try {
        s.body["options"] = json::parse(text);
      } catch (const json::parse_error& e) {
        throw HttpError(400, std::string("malformed JSON in the options field: ") + e.what());
      }
    }
    if (req.has_file("session"))
      s.body["session"] = ParseId(req.get_file_value("session").content, "session");
    s.capture_dir = StoreUpload(req, policy, &s.uploaded);
    return s;
  }
  s.body = JsonBody(req, policy.max_json_bytes);
  if (!s.body.is_object()) throw HttpError(400, "the body must be a JSON object");
  if (!s.body.contains("capture_dir") || !s.body["capture_dir"].is_string())
    throw HttpError(400,
                    "field 'capture_dir' (a capture directory on this machine) is required, "
                    "or upload the capture's files as multipart/form-data");
  const std::string given = s.body["capture_dir"].get<std::string>();
  if (given.empty() || given.size() > 4096 || given.find('\0') != std::string::npos)
    throw HttpError(400, "field 'capture_dir' must be a path of 1 to 4096 characters");
  const fs::path dir = AllowedCaptureDir(given, policy);
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw HttpError(400, "field 'capture_dir': '" + Clip(given, 256) + "' is not a directory");
  PublicNames names = NamesFor(policy);
  names.Add(dir, given);
  Validate(dir, names, ReadOptions(policy));  // now: a bad capture is a 400, nothing stored
  s.capture_dir = dir.string();
  return s;
}

void DiscardUpload(const CaptureSubmission& submission) {
  if (!submission.uploaded) return;
  std::error_code ec;
  fs::remove_all(submission.capture_dir, ec);
}

std::string UploadParseError(const httplib::Request& req) {
  if (req.files.size() >= kMaxUploadParts)
    return "too many parts in one upload: at most " + std::to_string(kMaxUploadParts) +
           " (files and the options and session fields together; docs/API.md)";
  return "malformed multipart/form-data body: every part needs a Content-Disposition header "
         "with its name, and the body must end with the closing boundary";
}

}  // namespace oanbv::app
