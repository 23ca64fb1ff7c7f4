#include "datasets/capture.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <assimp/Importer.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/body/body_parts.h"
#include "core/geometry/error.h"
#include "core/geometry/hash.h"
#include "datasets/cloud_io.h"

namespace oanbv {
namespace fs = std::filesystem;
using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

namespace {

// ---------------------------------------------------------------- helpers --

std::string ReadFileBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw InputError(p.string(), "", "cannot open file");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void WriteFileBytes(const fs::path& p, const std::string& bytes) {
  fs::create_directories(p.parent_path());
  std::ofstream out(p, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) throw RuntimeError(p.string() + ": write failed");
}

std::string Num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// A JSON document in memory costs many times its text, so the file size is
// checked before it is read.
json ParseJsonFile(const fs::path& p, uint64_t max_bytes, const char* limit_name) {
  if (!fs::is_regular_file(p)) throw InputError(p.string(), "", "file does not exist");
  const uint64_t size = fs::file_size(p);
  if (size > max_bytes)
    throw InputError(p.string(), "",
                     "file has " + std::to_string(size) + " bytes, more than the limit of " +
                         std::to_string(max_bytes) + " (" + limit_name + ")");
  const std::string text = ReadFileBytes(p);
  try {
    return json::parse(text);
  } catch (const json::parse_error& e) {
    std::string hint;
    if (text.find("NaN") != std::string::npos || text.find("Infinity") != std::string::npos)
      hint = " (NaN and Infinity are not JSON numbers; write null for missing values)";
    throw InputError(p.string(), "", std::string("malformed JSON: ") + e.what() + hint);
  } catch (const json::exception& e) {
    // e.g. 1e999: a number outside double range, i.e. an infinite value.
    throw InputError(p.string(), "",
                     std::string("invalid JSON value (numbers must be finite): ") + e.what());
  }
}

// Typed field access that names the file and the dotted field path.
struct Fields {
  std::string file;
  std::vector<std::string>* warnings;

  const json* Find(const json& obj, const std::string& key) const {
    auto it = obj.find(key);
    return it == obj.end() ? nullptr : &*it;
  }
  const json& Require(const json& obj, const std::string& key, const std::string& path) const {
    const json* v = Find(obj, key);
    if (!v) throw InputError(file, path, "is missing");
    return *v;
  }
  const json& Object(const json& obj, const std::string& key, const std::string& path) const {
    const json& v = Require(obj, key, path);
    if (!v.is_object()) throw InputError(file, path, "must be a JSON object");
    return v;
  }
  double Number(const json& v, const std::string& path) const {
    if (!v.is_number()) throw InputError(file, path, "must be a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) throw InputError(file, path, "must be finite");
    return d;
  }
  double Number(const json& obj, const std::string& key, const std::string& path) const {
    return Number(Require(obj, key, path), path);
  }
  int Integer(const json& obj, const std::string& key, const std::string& path) const {
    const json& v = Require(obj, key, path);
    if (!v.is_number_integer()) throw InputError(file, path, "must be an integer");
    const auto i = v.get<int64_t>();
    if (i < -(1LL << 30) || i > (1LL << 30)) throw InputError(file, path, "is out of range");
    return static_cast<int>(i);
  }
  std::string String(const json& obj, const std::string& key, const std::string& path) const {
    const json& v = Require(obj, key, path);
    if (!v.is_string()) throw InputError(file, path, "must be a string");
    return v.get<std::string>();
  }
  template <size_t N>
  std::array<double, N> Array(const json& v, const std::string& path) const {
    if (!v.is_array() || v.size() != N)
      throw InputError(file, path, "must be an array of " + std::to_string(N) + " numbers");
    std::array<double, N> out{};
    for (size_t i = 0; i < N; ++i) out[i] = Number(v[i], path + "[" + std::to_string(i) + "]");
    return out;
  }
  std::vector<double> Vector(const json& v, const std::string& path, size_t max_len) const {
    if (!v.is_array() || v.size() > max_len)
      throw InputError(file, path,
                       "must be an array of at most " + std::to_string(max_len) + " numbers");
    std::vector<double> out;
    for (size_t i = 0; i < v.size(); ++i)
      out.push_back(Number(v[i], path + "[" + std::to_string(i) + "]"));
    return out;
  }
  void WarnUnknown(const json& obj, const std::set<std::string>& known,
                   const std::string& prefix) const {
    if (!warnings) return;
    for (auto it = obj.begin(); it != obj.end(); ++it)
      if (!known.count(it.key()))
        warnings->push_back(file + ": unknown key '" + prefix + it.key() + "' ignored");
  }
};

Rigid3d ParseTransform(const Fields& f, const json& v, const std::string& path) {
  const auto m = f.Array<16>(v, path);
  Rigid3d t;
  std::string err;
  if (!FromRowMajor(m, &t, &err)) throw InputError(f.file, path, err);
  return t;
}

constexpr const char* kJsonLimitName = "max_json_bytes, --max-json-bytes";

// A file name from the manifest must stay inside the capture directory.
void CheckRelative(const std::string& file, const std::string& field, const std::string& rel) {
  const fs::path p(rel);
  if (rel.empty() || p.is_absolute())
    throw InputError(file, field, "must be a relative path inside the capture (got '" + rel + "')");
  for (const auto& part : p)
    if (part == "..")
      throw InputError(file, field, "must not leave the capture directory (got '" + rel + "')");
}

// True when `p` is `root` or below it; both canonical.
bool IsWithin(const fs::path& root, const fs::path& p) {
  auto q = p.begin();
  for (const auto& part : root) {
    if (q == p.end() || *q != part) return false;
    ++q;
  }
  return true;
}

// Refuses `rel` (relative, without "..": CheckRelative) when a symbolic link
// on its way down from `root` (the canonical capture directory) leads
// outside root or dangles, unless options.allow_outside_links. The message
// is the same for a link to an existing file and to nothing, and never
// names the target, so an error tells nothing about the rest of the
// machine. A path that does not exist is left to the caller's own "does not
// exist".
void CheckInside(const fs::path& root, const std::string& rel, const std::string& file,
                 const std::string& field, const CaptureReadOptions& options) {
  if (options.allow_outside_links) return;
  fs::path at = root;
  for (const auto& part : fs::path(rel)) {
    if (part.empty() || part == ".") continue;
    at /= part;
    std::error_code ec;
    const fs::file_status st = fs::symlink_status(at, ec);
    if (ec || !fs::exists(st)) return;
    if (!fs::is_symlink(st)) continue;
    const fs::path real = fs::canonical(at, ec);
    if (ec || !IsWithin(root, real))
      throw InputError(file, field,
                       "is a symbolic link that leads outside the capture directory (or to "
                       "nothing); a capture's files must lie inside it (`oanbv` commands follow "
                       "such links with --allow-outside-links, the server never does)");
    at = real;
  }
}

uint32_t BigEndian32(const std::string& b, size_t pos) {
  return (uint32_t{static_cast<unsigned char>(b[pos])} << 24) |
         (uint32_t{static_cast<unsigned char>(b[pos + 1])} << 16) |
         (uint32_t{static_cast<unsigned char>(b[pos + 2])} << 8) |
         uint32_t{static_cast<unsigned char>(b[pos + 3])};
}

// The decoder allocates width x height from the IHDR chunk, and a few KB of
// deflate can claim gigapixels: the header is checked before decoding.
cv::Mat LoadPng(const fs::path& p, const std::string& field, const CaptureReadOptions& options) {
  if (!fs::is_regular_file(p)) throw InputError(p.string(), field, "file does not exist");
  const uint64_t file_size = fs::file_size(p);
  // Even uncompressed, a PNG at the pixel limit is at most 8 bytes a pixel
  // plus a filter byte a row; anything larger is not an image we accept.
  if (file_size > options.max_pixels * 8 + (64 << 20))
    throw InputError(p.string(), field,
                     "file has " + std::to_string(file_size) + " bytes, more than an image of " +
                         std::to_string(options.max_pixels) +
                         " pixels (max_pixels, --max-pixels) can need");
  const std::string b = ReadFileBytes(p);
  static const unsigned char kSig[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  if (b.size() < 8 || std::memcmp(b.data(), kSig, 8) != 0)
    throw InputError(p.string(), field, "not a PNG file (bad signature)");
  if (b.size() < 33 || b.compare(12, 4, "IHDR") != 0)
    throw InputError(p.string(), field, "corrupt PNG (no IHDR chunk first)");
  const uint64_t w = BigEndian32(b, 16), h = BigEndian32(b, 20);
  if (w == 0 || h == 0) throw InputError(p.string(), field, "corrupt PNG (IHDR size is 0)");
  if (w * h > options.max_pixels)
    throw InputError(p.string(), field,
                     "PNG IHDR declares " + std::to_string(w) + "x" + std::to_string(h) + " = " +
                         std::to_string(w * h) + " pixels, more than the limit of " +
                         std::to_string(options.max_pixels) + " (max_pixels, --max-pixels)");
  // PNG ends with an IEND chunk; a file cut short lacks it even when libpng
  // would decode the rows it has.
  if (b.size() < 12 || b.compare(b.size() - 8, 4, "IEND") != 0)
    throw InputError(p.string(), field, "PNG file is truncated (no IEND chunk)");
  cv::Mat m;
  try {
    const cv::Mat raw(1, static_cast<int>(b.size()), CV_8UC1, const_cast<char*>(b.data()));
    m = cv::imdecode(raw, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw InputError(p.string(), field, std::string("corrupt PNG: ") + e.what());
  }
  if (m.empty()) throw InputError(p.string(), field, "corrupt PNG (could not be decoded)");
  return m;
}

std::string SizeStr(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

const std::set<std::string> kTopKeys = {"format", "version", "stamp", "source", "camera",
                                        "frames", "robot",   "files", "truth",  "provenance"};
const std::set<std::string> kCameraKeys = {"width", "height", "K"};
const std::set<std::string> kFrameKeys = {"world_from_base", "base_from_camera"};
const std::set<std::string> kRobotKeys = {"standing_height", "step_height", "pitch_range",
                                          "footprint_radius"};
const std::set<std::string> kFileKeys = {"rgb", "depth", "cloud", "mask", "elevation", "human"};
const std::set<std::string> kHumanKeys = {"frame", "smpl",  "mesh",       "bbox",
                                          "score", "parts", "hmr_camera", "provider"};
const std::set<std::string> kSmplKeys = {"global_orient", "body_pose", "betas", "transl"};
const std::set<std::string> kElevationKeys = {"resolution", "width", "height", "origin", "data"};

void CheckMeshFile(const fs::path& p, const std::string& where, const MeshReadOptions& options) {
  if (!fs::is_regular_file(p))
    throw InputError(where, "mesh", "mesh file '" + p.string() + "' does not exist");
  CheckMeshFileLimits(p.string(), "human.mesh", options);
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(p.string(), aiProcess_Triangulate);
  if (!scene || !scene->HasMeshes() || scene->mMeshes[0]->mNumVertices == 0)
    throw InputError(p.string(), "human.mesh",
                     std::string("mesh file could not be read: ") + importer.GetErrorString());
}

}  // namespace

// ------------------------------------------------------------- read options --

bool CaptureReadOptions::IsValid(std::string* error) const {
  const std::pair<const char*, uint64_t> limits[] = {
      {"max_manifest_bytes (--max-manifest-bytes)", max_manifest_bytes},
      {"max_json_bytes (--max-json-bytes)", max_json_bytes},
      {"max_pixels (--max-pixels)", max_pixels},
      {"cloud.max_points (--max-points)", cloud.max_points},
      {"mesh.max_vertices (--max-mesh-vertices)", mesh.max_vertices},
      {"mesh.max_faces (--max-mesh-faces)", mesh.max_faces},
      {"mesh.max_file_bytes (--max-mesh-bytes)", mesh.max_file_bytes}};
  for (const auto& [name, value] : limits)
    if (value < 1 || value > kMaxReadLimit) {
      if (error)
        *error = std::string(name) + " must be in [1, " + std::to_string(kMaxReadLimit) +
                 "] (got " + std::to_string(value) + ")";
      return false;
    }
  return true;
}

// ------------------------------------------------------------- robot params --

bool RobotParams::IsValid(std::string* field, std::string* error) const {
  auto fail = [&](const char* f, const std::string& e) {
    if (field) *field = f;
    if (error) *error = e;
    return false;
  };
  auto length_ok = [](double v) { return std::isfinite(v) && v > 0 && v <= 5.0; };
  if (!length_ok(standing_height))
    return fail("robot.standing_height", "must be in (0, 5] m (got " + Num(standing_height) + ")");
  if (!length_ok(step_height))
    return fail("robot.step_height", "must be in (0, 5] m (got " + Num(step_height) + ")");
  if (!length_ok(footprint_radius))
    return fail("robot.footprint_radius",
                "must be in (0, 5] m (got " + Num(footprint_radius) + ")");
  if (!std::isfinite(pitch_range[0]) || !std::isfinite(pitch_range[1]) ||
      pitch_range[0] >= pitch_range[1] || pitch_range[0] < -M_PI / 2 || pitch_range[1] > M_PI / 2)
    return fail("robot.pitch_range", "must be [min, max] with min < max within [-pi/2, pi/2] rad");
  return true;
}

// --------------------------------------------------------- human / elevation --

HumanEstimate ParseHumanJson(const json& j, const std::string& where,
                             std::vector<std::string>* warnings) {
  Fields f{where, warnings};
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  f.WarnUnknown(j, kHumanKeys, "");
  HumanEstimate h;
  const std::string frame = f.String(j, "frame", "frame");
  if (frame == "camera")
    h.frame = HumanEstimate::Frame::kCamera;
  else if (frame == "world")
    h.frame = HumanEstimate::Frame::kWorld;
  else
    throw InputError(where, "frame", "must be \"camera\" or \"world\" (got \"" + frame + "\")");
  const json* smpl = f.Find(j, "smpl");
  const json* mesh = f.Find(j, "mesh");
  // Neither: a detector's box alone (the person found, no mesh estimated).
  if (smpl != nullptr && mesh != nullptr)
    throw InputError(where, "smpl", "at most one of \"smpl\" and \"mesh\" may be given");
  if (smpl == nullptr && mesh == nullptr && f.Find(j, "bbox") == nullptr)
    throw InputError(where, "smpl",
                     "one of \"smpl\" and \"mesh\" must be given, or a \"bbox\" alone (a "
                     "detection without a mesh)");
  if (smpl) {
    if (!smpl->is_object()) throw InputError(where, "smpl", "must be a JSON object");
    f.WarnUnknown(*smpl, kSmplKeys, "smpl.");
    SmplParams p;
    p.global_orient =
        f.Array<3>(f.Require(*smpl, "global_orient", "smpl.global_orient"), "smpl.global_orient");
    p.body_pose = f.Array<69>(f.Require(*smpl, "body_pose", "smpl.body_pose"), "smpl.body_pose");
    p.betas = f.Vector(f.Require(*smpl, "betas", "smpl.betas"), "smpl.betas", 10);
    p.transl = f.Array<3>(f.Require(*smpl, "transl", "smpl.transl"), "smpl.transl");
    h.smpl = p;
  } else if (mesh) {
    if (!mesh->is_string()) throw InputError(where, "mesh", "must be a file name");
    h.mesh_file = mesh->get<std::string>();
    CheckRelative(where, "mesh", *h.mesh_file);
  }
  if (const json* b = f.Find(j, "bbox")) {
    const auto bb = f.Array<4>(*b, "bbox");
    if (!(bb[2] > bb[0] && bb[3] > bb[1]))
      throw InputError(where, "bbox", "must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0");
    h.bbox = bb;
  }
  if (const json* s = f.Find(j, "score")) {
    const double score = f.Number(*s, "score");
    if (score < 0 || score > 1) throw InputError(where, "score", "must be in [0, 1]");
    h.score = score;
  }
  if (const json* parts = f.Find(j, "parts")) {
    if (!parts->is_array()) throw InputError(where, "parts", "must be an array of part names");
    for (const auto& p : *parts) {
      if (!p.is_string() || BodyPartIndex(p.get<std::string>()) < 0)
        throw InputError(where, "parts",
                         "unknown part " + p.dump() +
                             " (expected one of the 24 SMPL part names, "
                             "e.g. \"head\", \"leftForeArm\")");
      h.parts.push_back(p.get<std::string>());
    }
  }
  if (const json* cam = f.Find(j, "hmr_camera")) {
    if (!cam->is_object()) throw InputError(where, "hmr_camera", "must be an object with \"K\"");
    const auto K = f.Array<9>(f.Require(*cam, "K", "hmr_camera.K"), "hmr_camera.K");
    if (!(K[0] > 0 && K[4] > 0) || K[6] != 0 || K[7] != 0 || K[8] != 1)
      throw InputError(where, "hmr_camera.K", "must have fx, fy > 0 and last row [0, 0, 1]");
    h.hmr_camera_K = K;
  }
  if (const json* p = f.Find(j, "provider")) {
    if (!p->is_string()) throw InputError(where, "provider", "must be a string");
    h.provider = p->get<std::string>();
  }
  return h;
}

ojson HumanToJson(const HumanEstimate& h) {
  ojson j;
  j["frame"] = ToString(h.frame);
  if (h.smpl) {
    ojson s;
    s["global_orient"] = h.smpl->global_orient;
    s["body_pose"] = h.smpl->body_pose;
    s["betas"] = h.smpl->betas;
    s["transl"] = h.smpl->transl;
    j["smpl"] = s;
  }
  if (h.mesh_file) j["mesh"] = *h.mesh_file;
  if (h.bbox) j["bbox"] = *h.bbox;
  if (h.score) j["score"] = *h.score;
  j["parts"] = h.parts;
  if (h.hmr_camera_K) j["hmr_camera"] = ojson{{"K", *h.hmr_camera_K}};
  j["provider"] = h.provider;
  return j;
}

ElevationMap ParseElevationJson(const json& j, const std::string& where,
                                std::vector<std::string>* warnings) {
  Fields f{where, warnings};
  if (!j.is_object()) throw InputError(where, "", "must be a JSON object");
  f.WarnUnknown(j, kElevationKeys, "");
  ElevationMap e;
  e.resolution = f.Number(j, "resolution", "resolution");
  if (!(e.resolution > 0))
    throw InputError(where, "resolution", "must be > 0 m (got " + Num(e.resolution) + ")");
  e.width = f.Integer(j, "width", "width");
  e.height = f.Integer(j, "height", "height");
  if (e.width <= 0 || e.height <= 0 || e.width > 100000 || e.height > 100000)
    throw InputError(where, "width", "width and height must be positive cell counts");
  const auto origin = f.Array<2>(f.Require(j, "origin", "origin"), "origin");
  e.origin = Eigen::Vector2d(origin[0], origin[1]);
  const json& data = f.Require(j, "data", "data");
  if (!data.is_array()) throw InputError(where, "data", "must be an array of heights or null");
  const size_t n = static_cast<size_t>(e.width) * e.height;
  if (data.size() != n)
    throw InputError(
        where, "data",
        "length " + std::to_string(data.size()) + " != width x height = " + std::to_string(n));
  e.data.resize(n);
  for (size_t i = 0; i < n; ++i) {
    if (data[i].is_null())
      e.data[i] = std::nan("");
    else
      e.data[i] = f.Number(data[i], "data[" + std::to_string(i) + "]");
  }
  return e;
}

ojson ElevationToJson(const ElevationMap& e) {
  ojson j;
  j["resolution"] = e.resolution;
  j["width"] = e.width;
  j["height"] = e.height;
  j["origin"] = {e.origin.x(), e.origin.y()};
  ojson data = ojson::array();
  for (double h : e.data) data.push_back(std::isfinite(h) ? ojson(h) : ojson(nullptr));
  j["data"] = std::move(data);
  return j;
}

// ------------------------------------------------------------- validation --

void CheckCapture(const Capture& c, const std::string& where) {
  std::string err, field;
  if (c.source != "sim" && c.source != "robot" && c.source != "import")
    throw InputError(where, "source",
                     "must be \"sim\", \"robot\" or \"import\" (got \"" + c.source + "\")");
  if (!std::isfinite(c.stamp) || c.stamp < 0)
    throw InputError(where, "stamp", "must be a finite non-negative number of seconds");
  if (!c.camera.IsValid(&err)) throw InputError(where, "camera.K", err);
  if (!IsValidRigid(c.world_from_base.matrix(), &err))
    throw InputError(where, "frames.world_from_base", err);
  if (!IsValidRigid(c.base_from_camera.matrix(), &err))
    throw InputError(where, "frames.base_from_camera", err);
  if (!c.robot.IsValid(&field, &err)) throw InputError(where, field, err);
  const std::string cam_size = SizeStr(c.camera.width, c.camera.height);
  if (c.rgb.empty()) throw InputError(where, "files.rgb", "the rgb image is required");
  if (c.rgb.type() != CV_8UC3)
    throw InputError(where, "files.rgb", "must be an 8-bit 3-channel colour image");
  if (c.rgb.cols != c.camera.width || c.rgb.rows != c.camera.height)
    throw InputError(where, "files.rgb",
                     "size " + SizeStr(c.rgb.cols, c.rgb.rows) + " != camera size " + cam_size);
  if (c.depth.empty() && !c.cloud)
    throw InputError(where, "files", "at least one of \"depth\" and \"cloud\" is required");
  if (!c.depth.empty()) {
    if (c.depth.type() != CV_16UC1)
      throw InputError(where, "files.depth", "must be a 16-bit single-channel PNG of millimetres");
    if (c.depth.size() != c.rgb.size())
      throw InputError(where, "files.depth",
                       "depth size " + SizeStr(c.depth.cols, c.depth.rows) + " != rgb size " +
                           SizeStr(c.rgb.cols, c.rgb.rows));
  }
  if (c.cloud) {
    if (c.cloud->empty()) throw InputError(where, "files.cloud", "cloud holds no points");
    if (CountFinite(*c.cloud) != c.cloud->size())
      throw InputError(where, "files.cloud", "cloud holds NaN or Inf coordinates");
  }
  if (!c.mask.empty()) {
    if (c.mask.type() != CV_8UC1)
      throw InputError(where, "files.mask", "must be an 8-bit single-channel image (>0 = person)");
    if (c.mask.size() != c.rgb.size())
      throw InputError(where, "files.mask",
                       "mask size " + SizeStr(c.mask.cols, c.mask.rows) + " != rgb size " +
                           SizeStr(c.rgb.cols, c.rgb.rows));
  }
  if (c.elevation && !c.elevation->IsValid(&field, &err))
    throw InputError(where, "elevation." + field, err);
  if (c.human) {
    const HumanEstimate& h = *c.human;
    if (h.smpl && h.mesh_file)
      throw InputError(where, "human", "at most one of smpl and mesh may be set");
    if (!h.smpl && !h.mesh_file && !h.bbox)
      throw InputError(where, "human", "one of smpl and mesh, or a bbox alone, must be set");
    if (h.smpl && h.smpl->betas.size() > 10)
      throw InputError(where, "human.smpl.betas", "at most 10 shape coefficients");
  }
}

// ------------------------------------------------------------------ read --

Capture ReadCapture(const std::string& dir_str, const CaptureReadOptions& options) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("CaptureReadOptions", "", err);
  const fs::path dir(dir_str);
  if (!fs::is_directory(dir)) throw InputError(dir_str, "", "capture directory does not exist");
  std::error_code ec;
  const fs::path root = fs::canonical(dir, ec);
  if (ec) throw InputError(dir_str, "", "capture directory cannot be read: " + ec.message());
  const fs::path manifest_path = dir / kManifestName;
  const std::string mf = manifest_path.string();
  CheckInside(root, kManifestName, mf, "", options);
  if (!fs::is_regular_file(manifest_path))
    throw InputError(mf, "", "missing manifest (a capture directory needs capture.json)");
  const json m = ParseJsonFile(manifest_path, options.max_manifest_bytes,
                               "max_manifest_bytes, --max-manifest-bytes");
  Capture c;
  c.directory = dir_str;
  c.mesh_limits = options.mesh;
  Fields f{mf, &c.warnings};
  if (!m.is_object()) throw InputError(mf, "", "manifest must be a JSON object");
  f.WarnUnknown(m, kTopKeys, "");

  const std::string format = f.String(m, "format", "format");
  if (format != kCaptureFormatName)
    throw InputError(mf, "format", "must be \"oanbv-capture\" (got \"" + format + "\")");
  const int version = f.Integer(m, "version", "version");
  if (version != kCaptureFormatVersion)
    throw InputError(
        mf, "version",
        "unsupported version " + std::to_string(version) + " (this build reads version 1)");
  c.stamp = f.Number(m, "stamp", "stamp");
  c.source = f.String(m, "source", "source");
  if (m.contains("provenance")) c.provenance = f.Object(m, "provenance", "provenance");

  const json& cam = f.Object(m, "camera", "camera");
  f.WarnUnknown(cam, kCameraKeys, "camera.");
  const int width = f.Integer(cam, "width", "camera.width");
  const int height = f.Integer(cam, "height", "camera.height");
  if (width > 0 && height > 0 &&
      static_cast<uint64_t>(width) * static_cast<uint64_t>(height) > options.max_pixels)
    throw InputError(mf, "camera.width",
                     "camera declares " + SizeStr(width, height) +
                         " pixels, more than the limit of " + std::to_string(options.max_pixels) +
                         " (max_pixels, --max-pixels)");
  const auto K = f.Array<9>(f.Require(cam, "K", "camera.K"), "camera.K");
  if (K[1] != 0 || K[3] != 0 || K[6] != 0 || K[7] != 0 || K[8] != 1)
    throw InputError(mf, "camera.K", "must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)");
  c.camera = PinholeCamera::FromK(width, height, K);
  if (!c.camera.IsValid(&err)) throw InputError(mf, "camera.K", err);

  const json& frames = f.Object(m, "frames", "frames");
  f.WarnUnknown(frames, kFrameKeys, "frames.");
  c.world_from_base = ParseTransform(
      f, f.Require(frames, "world_from_base", "frames.world_from_base"), "frames.world_from_base");
  c.base_from_camera =
      ParseTransform(f, f.Require(frames, "base_from_camera", "frames.base_from_camera"),
                     "frames.base_from_camera");

  if (const json* robot = f.Find(m, "robot")) {
    if (!robot->is_object()) throw InputError(mf, "robot", "must be a JSON object");
    f.WarnUnknown(*robot, kRobotKeys, "robot.");
    if (f.Find(*robot, "standing_height"))
      c.robot.standing_height = f.Number(*robot, "standing_height", "robot.standing_height");
    if (f.Find(*robot, "step_height"))
      c.robot.step_height = f.Number(*robot, "step_height", "robot.step_height");
    if (const json* pr = f.Find(*robot, "pitch_range"))
      c.robot.pitch_range = f.Array<2>(*pr, "robot.pitch_range");
    if (f.Find(*robot, "footprint_radius"))
      c.robot.footprint_radius = f.Number(*robot, "footprint_radius", "robot.footprint_radius");
    std::string field;
    if (!c.robot.IsValid(&field, &err)) throw InputError(mf, field, err);
  } else {
    c.warnings.push_back(mf + ": no 'robot' block; using Go2 defaults");
  }

  const json& files = f.Object(m, "files", "files");
  f.WarnUnknown(files, kFileKeys, "files.");
  auto file_name = [&](const char* key, std::string* out) {
    const json* v = f.Find(files, key);
    if (!v) return false;
    if (!v->is_string()) throw InputError(mf, std::string("files.") + key, "must be a file name");
    *out = v->get<std::string>();
    CheckRelative(mf, std::string("files.") + key, *out);
    CheckInside(root, *out, (dir / *out).string(), std::string("files.") + key, options);
    return true;
  };
  if (!file_name("rgb", &c.files.rgb))
    throw InputError(mf, "files.rgb", "is missing (rgb is required)");
  const bool has_depth = file_name("depth", &c.files.depth);
  const bool has_cloud = file_name("cloud", &c.files.cloud);
  if (!has_depth && !has_cloud)
    throw InputError(mf, "files", "at least one of \"depth\" and \"cloud\" is required");
  const bool has_mask = file_name("mask", &c.files.mask);
  const bool has_elev = file_name("elevation", &c.files.elevation);
  const bool has_human = file_name("human", &c.files.human);

  const std::string size = SizeStr(width, height);
  cv::Mat rgb = LoadPng(dir / c.files.rgb, "files.rgb", options);
  if (rgb.depth() != CV_8U || (rgb.channels() != 3 && rgb.channels() != 4 && rgb.channels() != 1))
    throw InputError((dir / c.files.rgb).string(), "files.rgb", "must be an 8-bit colour PNG");
  if (rgb.channels() == 4) cv::cvtColor(rgb, rgb, cv::COLOR_BGRA2BGR);
  if (rgb.channels() == 1) cv::cvtColor(rgb, rgb, cv::COLOR_GRAY2BGR);
  if (rgb.cols != width || rgb.rows != height)
    throw InputError((dir / c.files.rgb).string(), "files.rgb",
                     "image is " + SizeStr(rgb.cols, rgb.rows) + " but camera says " + size);
  c.rgb = rgb;

  if (has_depth) {
    const std::string p = (dir / c.files.depth).string();
    cv::Mat depth = LoadPng(p, "files.depth", options);
    if (depth.type() != CV_16UC1)
      throw InputError(p, "files.depth", "must be a 16-bit single-channel PNG of millimetres");
    if (depth.size() != rgb.size())
      throw InputError(p, "files.depth",
                       "depth size " + SizeStr(depth.cols, depth.rows) + " != rgb size " +
                           SizeStr(rgb.cols, rgb.rows));
    c.depth = depth;
  }
  if (has_cloud) {
    size_t dropped = 0;
    c.cloud = LoadCloudFile((dir / c.files.cloud).string(), "files.cloud", &dropped, options.cloud);
    if (dropped)
      c.warnings.push_back((dir / c.files.cloud).string() + ": " + std::to_string(dropped) +
                           " non-finite points ignored");
  }
  if (has_mask) {
    const std::string p = (dir / c.files.mask).string();
    cv::Mat mask = LoadPng(p, "files.mask", options);
    if (mask.type() != CV_8UC1)
      throw InputError(p, "files.mask", "must be an 8-bit single-channel PNG (>0 = person)");
    if (mask.size() != rgb.size())
      throw InputError(p, "files.mask",
                       "mask size " + SizeStr(mask.cols, mask.rows) + " != rgb size " +
                           SizeStr(rgb.cols, rgb.rows));
    c.mask = mask;
  }
  if (has_elev) {
    const fs::path p = dir / c.files.elevation;
    c.elevation = ParseElevationJson(ParseJsonFile(p, options.max_json_bytes, kJsonLimitName),
                                     p.string(), &c.warnings);
  }
  if (has_human) {
    const fs::path p = dir / c.files.human;
    c.human = ParseHumanJson(ParseJsonFile(p, options.max_json_bytes, kJsonLimitName), p.string(),
                             &c.warnings);
    if (c.human->mesh_file) {
      const fs::path mp = dir / *c.human->mesh_file;
      CheckInside(root, *c.human->mesh_file, mp.string(), "human.mesh", options);
      CheckMeshFile(mp, p.string(), options.mesh);
      c.extra_files[*c.human->mesh_file] = ReadFileBytes(mp);
    }
  }
  if (const json* t = f.Find(m, "truth")) {
    if (!t->is_string()) throw InputError(mf, "truth", "must be a directory name");
    c.truth = t->get<std::string>();
    CheckRelative(mf, "truth", *c.truth);
    CheckInside(root, *c.truth, mf, "truth", options);
    if (!fs::is_directory(dir / *c.truth))
      throw InputError(mf, "truth", "directory '" + *c.truth + "' does not exist");
  }
  return c;
}

void CheckCaptureLink(const std::string& dir, const std::string& rel, const std::string& field,
                      const CaptureReadOptions& options) {
  if (options.allow_outside_links) return;
  CheckRelative(dir, field, rel);
  std::error_code ec;
  const fs::path root = fs::canonical(dir, ec);
  if (ec) throw InputError(dir, "", "capture directory cannot be read: " + ec.message());
  CheckInside(root, rel, (fs::path(dir) / rel).string(), field, options);
}

ValidationReport ValidateCapture(const std::string& dir, const CaptureReadOptions& options) {
  ValidationReport r;
  try {
    Capture c = ReadCapture(dir, options);
    r.warnings = c.warnings;
    r.ok = true;
  } catch (const InputError& e) {
    r.error = e.what();
  }
  return r;
}

// ----------------------------------------------------------------- write --

void WriteCapture(const Capture& c, const std::string& dir_str, const WriteOptions& options) {
  CheckCapture(c, dir_str);
  const fs::path dir = fs::absolute(dir_str).lexically_normal();
  const fs::path target = dir.filename().empty() ? dir.parent_path() : dir;
  if (fs::exists(target) && !options.overwrite)
    throw InputError(target.string(), "", "already exists (pass overwrite to replace it)");
  for (const auto& [rel, bytes] : c.extra_files) CheckRelative(target.string(), "extra_files", rel);
  fs::create_directories(target.parent_path());

  // Stage everything in a sibling directory, then swap it in.
  std::random_device rd;
  const fs::path staging =
      target.parent_path() / ("." + target.filename().string() + ".tmp-" + std::to_string(rd()));
  fs::create_directories(staging);
  try {
    ojson m;
    m["format"] = kCaptureFormatName;
    m["version"] = kCaptureFormatVersion;
    m["stamp"] = c.stamp;
    m["source"] = c.source;
    m["camera"] = {{"width", c.camera.width}, {"height", c.camera.height}, {"K", c.camera.K()}};
    m["frames"] = {{"world_from_base", ToRowMajor(c.world_from_base)},
                   {"base_from_camera", ToRowMajor(c.base_from_camera)}};
    m["robot"] = {{"standing_height", c.robot.standing_height},
                  {"step_height", c.robot.step_height},
                  {"pitch_range", c.robot.pitch_range},
                  {"footprint_radius", c.robot.footprint_radius}};
    if (!c.provenance.is_null()) {
      if (!c.provenance.is_object())
        throw InputError(target.string(), "provenance", "must be a JSON object");
      m["provenance"] = ojson::parse(c.provenance.dump());
    }
    ojson files;
    auto write_png = [&](const std::string& name, const cv::Mat& img) {
      CheckRelative(target.string(), "files", name);
      const fs::path p = staging / name;
      fs::create_directories(p.parent_path());
      if (!cv::imwrite(p.string(), img, {cv::IMWRITE_PNG_COMPRESSION, 3}))
        throw RuntimeError(p.string() + ": could not write PNG");
    };
    write_png(c.files.rgb, c.rgb);
    files["rgb"] = c.files.rgb;
    if (!c.depth.empty()) {
      write_png(c.files.depth, c.depth);
      files["depth"] = c.files.depth;
    }
    if (c.cloud) {
      CheckRelative(target.string(), "files.cloud", c.files.cloud);
      fs::create_directories((staging / c.files.cloud).parent_path());
      SaveCloudFile((staging / c.files.cloud).string(), *c.cloud);
      files["cloud"] = c.files.cloud;
    }
    if (!c.mask.empty()) {
      write_png(c.files.mask, c.mask);
      files["mask"] = c.files.mask;
    }
    if (c.elevation) {
      WriteFileBytes(staging / c.files.elevation, ElevationToJson(*c.elevation).dump());
      files["elevation"] = c.files.elevation;
    }
    if (c.human) {
      WriteFileBytes(staging / c.files.human, HumanToJson(*c.human).dump(1));
      files["human"] = c.files.human;
    }
    m["files"] = files;
    for (const auto& [rel, bytes] : c.extra_files) WriteFileBytes(staging / rel, bytes);
    if (c.truth) {
      fs::create_directories(staging / *c.truth);
      m["truth"] = *c.truth;
    }
    WriteFileBytes(staging / kManifestName, m.dump(2) + "\n");

    if (fs::exists(target)) {
      const fs::path old = target.parent_path() /
                           ("." + target.filename().string() + ".old-" + std::to_string(rd()));
      fs::rename(target, old);
      fs::rename(staging, target);
      fs::remove_all(old);
    } else {
      fs::rename(staging, target);
    }
  } catch (...) {
    std::error_code ec;
    fs::remove_all(staging, ec);
    throw;
  }
}

// ------------------------------------------------------------------ hash --

std::string CaptureHash(const std::string& dir_str, const CaptureReadOptions& options) {
  const fs::path dir(dir_str);
  Fnv1a h;
  auto feed = [&](const std::string& bytes) { h.Feed(bytes); };
  const fs::path manifest = dir / kManifestName;
  const json m = ParseJsonFile(manifest, options.max_manifest_bytes,
                               "max_manifest_bytes, --max-manifest-bytes");
  feed(ReadFileBytes(manifest));
  if (m.contains("files") && m["files"].is_object()) {
    for (auto it = m["files"].begin(); it != m["files"].end(); ++it) {
      if (!it->is_string()) continue;
      const fs::path p = dir / it->get<std::string>();
      if (fs::is_regular_file(p)) {
        feed(it.key());
        feed(ReadFileBytes(p));
      }
    }
  }
  return h.Hex();
}

// ------------------------------------------------------------------ info --

json CaptureInfoJson(const Capture& c) {
  json j;
  j["directory"] = c.directory;
  j["format"] = kCaptureFormatName;
  j["version"] = kCaptureFormatVersion;
  j["stamp"] = c.stamp;
  j["source"] = c.source;
  if (!c.provenance.is_null()) j["provenance"] = c.provenance;
  j["camera"] = {{"width", c.camera.width},
                 {"height", c.camera.height},
                 {"K", c.camera.K()},
                 {"hfov_deg", c.camera.HorizontalFov() * 180.0 / M_PI}};
  const Rigid3d wc = c.world_from_camera();
  j["camera_in_world"] = {wc.translation().x(), wc.translation().y(), wc.translation().z()};
  const Rigid3d& wb = c.world_from_base;
  j["base_in_world"] = {{"x", wb.translation().x()},
                        {"y", wb.translation().y()},
                        {"z", wb.translation().z()},
                        {"yaw", std::atan2(wb.linear()(1, 0), wb.linear()(0, 0))}};
  j["robot"] = {{"standing_height", c.robot.standing_height},
                {"step_height", c.robot.step_height},
                {"pitch_range", c.robot.pitch_range},
                {"footprint_radius", c.robot.footprint_radius}};
  json files = json::object();
  files["rgb"] = c.files.rgb;
  if (c.has_depth()) {
    const int valid = cv::countNonZero(c.depth);
    double lo = 0, hi = 0;
    cv::minMaxLoc(c.depth, &lo, &hi, nullptr, nullptr, c.depth > 0);
    files["depth"] = {{"file", c.files.depth},
                      {"valid_pixels", valid},
                      {"min_m", lo / 1000.0},
                      {"max_m", hi / 1000.0}};
  }
  if (c.has_cloud()) files["cloud"] = {{"file", c.files.cloud}, {"points", c.cloud->size()}};
  if (!c.mask.empty())
    files["mask"] = {{"file", c.files.mask}, {"person_pixels", cv::countNonZero(c.mask)}};
  if (c.elevation)
    files["elevation"] = {{"file", c.files.elevation},
                          {"width", c.elevation->width},
                          {"height", c.elevation->height},
                          {"resolution", c.elevation->resolution},
                          {"valid_cells", c.elevation->CountValid()}};
  if (c.human) {
    json h;
    h["file"] = c.files.human;
    h["frame"] = ToString(c.human->frame);
    h["kind"] = c.human->smpl ? "smpl" : c.human->mesh_file ? "mesh" : "box";
    if (c.human->mesh_file) h["mesh"] = *c.human->mesh_file;
    if (c.human->bbox) h["bbox"] = *c.human->bbox;
    if (c.human->score) h["score"] = *c.human->score;
    h["parts"] = c.human->parts;
    h["provider"] = c.human->provider;
    h["hmr_camera"] = c.human->hmr_camera_K.has_value();
    files["human"] = h;
  }
  j["files"] = files;
  j["truth"] = c.truth ? json(*c.truth) : json(nullptr);
  j["warnings"] = c.warnings;
  return j;
}

std::string CaptureInfoText(const Capture& c) {
  const json j = CaptureInfoJson(c);
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(3);
  s << "capture   " << c.directory << " (oanbv-capture v1, source " << c.source << ", stamp "
    << c.stamp << ")\n";
  s << "camera    " << c.camera.width << "x" << c.camera.height << "  fx " << c.camera.fx << "  fy "
    << c.camera.fy << "  cx " << c.camera.cx << "  cy " << c.camera.cy << "  hfov "
    << j["camera"]["hfov_deg"].get<double>() << " deg\n";
  const auto& b = j["base_in_world"];
  s << "base      x " << b["x"].get<double>() << "  y " << b["y"].get<double>() << "  z "
    << b["z"].get<double>() << "  yaw " << b["yaw"].get<double>() << " rad\n";
  const Eigen::Vector3d cam = c.world_from_camera().translation();
  s << "camera at (" << cam.x() << ", " << cam.y() << ", " << cam.z() << ") in world\n";
  s << "robot     standing " << c.robot.standing_height << " m, step " << c.robot.step_height
    << " m, pitch [" << c.robot.pitch_range[0] << ", " << c.robot.pitch_range[1]
    << "] rad, footprint " << c.robot.footprint_radius << " m\n";
  const auto& files = j["files"];
  s << "rgb       " << c.files.rgb << "\n";
  if (files.contains("depth"))
    s << "depth     " << c.files.depth << ": " << files["depth"]["valid_pixels"].get<int>()
      << " valid pixels, " << files["depth"]["min_m"].get<double>() << "-"
      << files["depth"]["max_m"].get<double>() << " m\n";
  else
    s << "depth     (none)\n";
  if (c.has_cloud())
    s << "cloud     " << c.files.cloud << ": " << c.cloud->size() << " points\n";
  else
    s << "cloud     (none; derived from depth when needed)\n";
  if (!c.mask.empty())
    s << "mask      " << c.files.mask << ": " << cv::countNonZero(c.mask) << " person pixels\n";
  else
    s << "mask      (none; a classical segmentation provider will be used)\n";
  if (c.elevation)
    s << "elevation " << c.elevation->width << "x" << c.elevation->height << " cells at "
      << c.elevation->resolution << " m, " << c.elevation->CountValid() << " valid\n";
  else
    s << "elevation (none)\n";
  if (c.human) {
    s << "human     "
      << (c.human->smpl        ? std::string("SMPL parameters")
          : c.human->mesh_file ? "mesh " + *c.human->mesh_file
                               : std::string("a box without a mesh"))
      << " in " << ToString(c.human->frame) << " frame, provider " << c.human->provider;
    if (c.human->score) s << ", score " << *c.human->score;
    s << ", " << c.human->parts.size() << " visible parts\n";
  } else {
    s << "human     (none)\n";
  }
  s << "truth     " << (c.truth ? *c.truth : std::string("(none)")) << "\n";
  for (const auto& w : c.warnings) s << "warning   " << w << "\n";
  return s.str();
}

}  // namespace oanbv
