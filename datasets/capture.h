// Capture format v1 (DESIGN.md, "Capture format v1"): the contract every
// producer and consumer follows. A capture is a directory with a manifest
// `capture.json` and the files it names.
//
// Reading validates every field and either returns a complete Capture or
// throws InputError naming the file and field; it never half-loads. Writing
// goes to a temporary sibling directory that is renamed into place, so a
// failed write leaves whatever was stored before untouched. Writing then
// reading round-trips exactly (images, clouds, numbers).
#pragma once

#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/body/human_estimate.h"
#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"
#include "core/planning/elevation_map.h"
#include "datasets/cloud_io.h"
#include "datasets/mesh_io.h"

namespace oanbv {

inline constexpr int kCaptureFormatVersion = 1;
inline constexpr const char* kCaptureFormatName = "oanbv-capture";
inline constexpr const char* kManifestName = "capture.json";

// The robot as it stood (Go2 defaults). All lengths in metres, angles in rad.
struct RobotParams {
  double standing_height = 0.30;                   // base height above terrain
  double step_height = 0.15;                       // h_step: largest traversable step
  std::array<double, 2> pitch_range{-0.75, 0.75};  // camera pitch working range
  double footprint_radius = 0.35;                  // radius that must fit on traversable cells
  // Fills field/error on failure: all finite, heights and radius in (0, 5],
  // pitch_range[0] < pitch_range[1] within [-pi/2, pi/2].
  bool IsValid(std::string* field, std::string* error) const;
};

struct CaptureFiles {
  std::string rgb = "rgb.png";
  std::string depth = "depth.png";
  std::string cloud = "cloud.pcd";  // .pcd or .ply
  std::string mask = "mask.png";
  std::string elevation = "elevation.json";
  std::string human = "human.json";
};

struct Capture {
  double stamp = 0;            // seconds (UNIX time for robot captures)
  std::string source = "sim";  // "sim" | "robot" | "import"
  PinholeCamera camera;
  Rigid3d world_from_base = Rigid3d::Identity();
  Rigid3d base_from_camera = Rigid3d::Identity();
  RobotParams robot;
  CaptureFiles files;  // file names used when writing; as found when reading

  cv::Mat rgb;       // required, CV_8UC3 (BGR, as OpenCV holds it), camera size
  cv::Mat depth;     // optional (empty), CV_16UC1 mm, 0 = no data, camera size
  Cloud::Ptr cloud;  // optional (null), points in the world frame
  cv::Mat mask;      // optional (empty), CV_8UC1, > 0 = person, camera size
  std::optional<ElevationMap> elevation;
  std::optional<HumanEstimate> human;
  std::optional<std::string> truth;  // relative directory, e.g. "truth/"
  // Where the inputs came from, when a producer says (a JSON object, or
  // null): an imported capture names the bag, and each input's topic and
  // stamp (datasets/bag/bag_import.h). Round-trips as is; never read by
  // the planner.
  nlohmann::json provenance;

  // Extra files carried with the capture, by path relative to the capture
  // directory: the human mesh file and everything under truth/. The reader
  // loads the mesh file here but never reads truth/ (the planner must not).
  std::map<std::string, std::string> extra_files;

  // Filled by the reader.
  std::string directory;  // where it was read from
  // The limits it was read with; what reads its files later (the human
  // mesh, by the plan path) applies the same ones.
  MeshReadOptions mesh_limits;
  std::vector<std::string> warnings;  // unknown keys, dropped non-finite points

  Rigid3d world_from_camera() const { return world_from_base * base_from_camera; }
  bool has_depth() const { return !depth.empty(); }
  bool has_cloud() const { return cloud != nullptr; }
};

// What a capture's files may declare before the reader allocates for them.
// Every size a file states (JSON bytes, PNG width x height, cloud points,
// mesh vertices and faces) is checked against these and against the file's
// own size first, so a hostile header costs an error, not gigabytes.
// Each limit's error message names the option and the `oanbv` flag that
// sets it (docs/CAPTURE_FORMAT.md, "Limits").
struct CaptureReadOptions {
  uint64_t max_manifest_bytes =
      1 << 20;                         // capture.json (real ones are ~2 KB); --max-manifest-bytes
  uint64_t max_json_bytes = 64 << 20;  // elevation.json, human.json (a 1000 x 1000 map is
                                       // ~10 MB); --max-json-bytes
  uint64_t max_pixels = 50'000'000;    // per image: camera and PNG width x height (8K is 33 M);
                                       // --max-pixels
  CloudReadOptions cloud;              // files.cloud: max_points (--max-points)
  MeshReadOptions mesh;                // human.json's mesh: vertices, faces, bytes (--max-mesh-*)
  // Every path the reader opens (capture.json, each file the manifest
  // names, the human mesh) and the truth/ directory must resolve, symbolic
  // links followed, inside the capture directory: a link that leads out
  // (or dangles) is refused naming the field, so a capture cannot make its
  // reader read, or a server serve, a file from elsewhere on the machine.
  // true follows such links (the CLI's --allow-outside-links; the server
  // never sets it).
  bool allow_outside_links = false;
  // Every limit in [1, kMaxReadLimit]; else false with *error naming it.
  bool IsValid(std::string* error) const;
};

// The largest value any reader limit may take (10^12): far above any real
// file, and small enough that the readers' size arithmetic cannot overflow.
inline constexpr uint64_t kMaxReadLimit = 1'000'000'000'000;

// Reads and validates a capture directory. Throws InputError (file + field +
// what was expected) on any violation of the contract or of `options`.
Capture ReadCapture(const std::string& dir,
                    const CaptureReadOptions& options = CaptureReadOptions());

// Throws InputError naming (dir / rel) and `field` when `rel`, a path inside
// the capture directory `dir`, passes through a symbolic link that leads
// outside `dir` or to nothing, unless options.allow_outside_links.
// ReadCapture applies it to every path it opens; a caller that opens other
// files of a capture (truth/ meshes) applies it too.
void CheckCaptureLink(const std::string& dir, const std::string& rel, const std::string& field,
                      const CaptureReadOptions& options);

struct ValidationReport {
  bool ok = false;
  std::string error;                  // the first violation, when !ok
  std::vector<std::string> warnings;  // unknown keys and other soft issues
};
ValidationReport ValidateCapture(const std::string& dir,
                                 const CaptureReadOptions& options = CaptureReadOptions());

struct WriteOptions {
  bool overwrite = false;  // replace an existing capture directory atomically
};
// Writes the capture. Throws InputError if the capture itself is invalid or
// `dir` exists and !overwrite; RuntimeError on I/O failure. Nothing is left
// half-written: the previous contents of `dir` survive any failure.
void WriteCapture(const Capture& capture, const std::string& dir,
                  const WriteOptions& options = WriteOptions());

// Checks the in-memory capture against the contract (sizes, types,
// intrinsics, transforms, robot, elevation, human). Throws InputError.
void CheckCapture(const Capture& capture, const std::string& where = "capture");

// A stable 64-bit FNV-1a hash (hex) of the manifest and every file it names:
// identifies "the same capture" for plans and sessions. The manifest is
// read under `options.max_manifest_bytes`, the limit the capture was read
// with (ReadCapture has checked the other files).
std::string CaptureHash(const std::string& dir,
                        const CaptureReadOptions& options = CaptureReadOptions());

// Summaries for `oanbv capture info`.
nlohmann::json CaptureInfoJson(const Capture& capture);
std::string CaptureInfoText(const Capture& capture);

// JSON <-> human estimate / elevation map, exposed for importers and tests.
HumanEstimate ParseHumanJson(const nlohmann::json& j, const std::string& where,
                             std::vector<std::string>* warnings);
nlohmann::ordered_json HumanToJson(const HumanEstimate& h);
ElevationMap ParseElevationJson(const nlohmann::json& j, const std::string& where,
                                std::vector<std::string>* warnings);
nlohmann::ordered_json ElevationToJson(const ElevationMap& e);

}  // namespace oanbv
