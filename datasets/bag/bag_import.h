// Captures from a ROS 2 bag (`oanbv bag info`, `oanbv import`, a bag
// uploaded to `oanbv serve`): which topic feeds each capture input, how
// the inputs are matched in time to a colour image, and where the frames
// come from.
//
// One capture per colour image. For the image at header stamp t:
//   1. camera: the CameraInfo nearest t within `sync_tolerance` (K, size;
//      a non-zero distortion is refused: record the rectified topic);
//   2. depth: the depth image nearest t within `sync_tolerance`, the same
//      size as the colour image (registered to it, as RealSense's
//      aligned_depth_to_color is);
//   3. cloud, elevation map, human estimate, person mask, detections: the
//      newest with a stamp at or before t + sync_tolerance and no older
//      than t - max_age; optional, left out when the topic is absent;
//   4. frames from TF: world_from_base = world_frame <- base_frame and
//      base_from_camera = base_frame <- the image's frame_id, both at t
//      (dynamic transforms interpolated between their stamps, /tf_static
//      at any time); the cloud and the elevation map are moved into the
//      world frame with the transforms at their own stamps.
// Errors name the topic or frame and exit 2 through the CLI: a required
// topic that is missing, no TF path between two frames, a time outside
// the bag, an image whose size does not match its step.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/geometry/rigid.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/ros_messages.h"
#include "datasets/capture.h"

namespace oanbv::bag {

// Which topic feeds each capture input: the first name in each list that
// the bag holds is used. The defaults follow a Unitree Go2 with a RealSense
// D435i (realsense2_camera 4.x names first, then 3.x) and the estimator
// topics of an `oanbv`-aware robot. `--topics FILE` (JSON with the same
// keys; a string is a one-name list, [] leaves an optional input out)
// overrides any of them.
struct ImportTopics {
  std::vector<std::string> rgb = {"/camera/camera/color/image_raw", "/camera/color/image_raw",
                                  "/camera/camera/color/image_raw/compressed",
                                  "/camera/color/image_raw/compressed"};
  std::vector<std::string> camera_info = {"/camera/camera/color/camera_info",
                                          "/camera/color/camera_info"};
  std::vector<std::string> depth = {
      "/camera/camera/aligned_depth_to_color/image_raw", "/camera/aligned_depth_to_color/image_raw",
      "/camera/camera/aligned_depth_to_color/image_raw/compressedDepth",
      "/camera/aligned_depth_to_color/image_raw/compressedDepth"};
  std::vector<std::string> cloud = {"/camera/camera/depth/color/points",
                                    "/camera/depth/color/points"};
  // unitree_go/msg/HeightMap or grid_map_msgs/msg/GridMap.
  std::vector<std::string> elevation = {"/utlidar/height_map_array", "/elevation_map"};
  std::string elevation_layer = "elevation";                    // GridMap layer
  std::vector<std::string> human = {"/oanbv/human"};            // std_msgs/msg/String: human.json
  std::vector<std::string> mask = {"/oanbv/person_mask"};       // mono8 Image
  std::vector<std::string> detections = {"/oanbv/detections"};  // vision_msgs/msg/Detection2DArray
  std::string tf = "/tf";
  std::string tf_static = "/tf_static";
  std::string world_frame = "odom";      // the fixed frame that is the capture's world
  std::string base_frame = "base_link";  // the robot base
  double sync_tolerance = 0.05;          // s: |t_depth - t_image|, camera info likewise
  double max_age = 2.0;                  // s: oldest cloud, map or estimate used for an image
  RobotParams robot;                     // the capture's robot block (Go2 defaults)

  // Reads a --topics file's JSON; unknown keys are refused naming them.
  static ImportTopics FromJson(const nlohmann::json& j, const std::string& where);
  nlohmann::json ToJson() const;
  bool IsValid(std::string* error) const;
};

// The topic the importer uses for one input ("" = none present), with its
// type and message count.
struct TopicChoice {
  std::string input;  // "rgb", "camera_info", "depth", ...
  std::string topic;
  std::string type;
  uint64_t count = 0;
  bool required = false;
  std::vector<std::string> tried;  // the names looked for
};

// What `oanbv bag info` prints: the bag's topics and time range, the frames
// of its TF tree (with each frame's parent) and the topic each capture
// input would come from.
struct BagInfo {
  BagSummary summary;
  std::map<std::string, std::string> frames;  // child -> parent, from /tf and /tf_static
  std::vector<TopicChoice> inputs;
  std::vector<std::string> problems;  // what would stop an import (a required topic missing)
  nlohmann::json ToJson() const;
  std::string ToText() const;
};
BagInfo InspectBag(BagReader& bag, const ImportTopics& topics);

// The transforms of a bag, as a tree (one parent per frame) with a time
// series per dynamic edge.
class TfBuffer {
 public:
  // Dynamic transforms older than `max_gap` from both neighbours are not
  // interpolated across: a lookup needs a stamp within max_gap of t on
  // each dynamic edge (or one on each side no further apart than max_gap).
  explicit TfBuffer(double max_gap = 0.5) : max_gap_ns_(static_cast<TimeNs>(max_gap * 1e9)) {}
  void Add(const RosTransform& t, bool is_static);
  // target_from_source at `t` (ns): along the tree through the common
  // ancestor, each dynamic edge interpolated (translation linearly,
  // rotation by slerp). Throws InputError naming both frames when there is
  // no path, or the edge and the nearest stamps when `t` is not covered.
  Rigid3d Lookup(const std::string& target, const std::string& source, TimeNs t) const;
  std::map<std::string, std::string> Parents() const;
  bool Empty() const { return edges_.empty(); }

 private:
  struct Sample {
    TimeNs stamp;
    Eigen::Vector3d translation;
    Eigen::Quaterniond rotation;
  };
  struct Edge {
    std::string parent;
    bool is_static = false;
    std::vector<Sample> samples;  // by stamp
  };
  Rigid3d ParentFromChild(const std::string& child, const Edge& e, TimeNs t) const;
  std::map<std::string, Edge> edges_;  // by child frame
  TimeNs max_gap_ns_;
};

// Which images to import.
struct ImportSelection {
  enum class Mode { kNewest, kAt, kIndex, kEvery };
  Mode mode = Mode::kNewest;
  double at = 0;  // kAt: seconds from the bag's first message, or UNIX time if at_unix
  bool at_unix = false;
  uint64_t index = 0;  // kIndex: 0 = the first colour image
  double every = 0;    // kEvery: seconds between imported images (> 0)
};

// Parses --at: "12.5" (seconds from the bag's start) or "@1765580000.25"
// (UNIX time). Throws InputError.
ImportSelection SelectionAt(const std::string& text);

struct ImportedFrame {
  Capture capture;  // checked (CheckCapture), not yet written
  TimeNs image_stamp = 0;
};

// Reads the images `selection` names and builds their captures. Throws
// InputError (topic, frame or time named) and builds nothing partially.
// `progress` reports the bag bytes read.
std::vector<ImportedFrame> ImportFrames(BagReader& bag, const ImportTopics& topics,
                                        const ImportSelection& selection,
                                        const ProgressCallback& progress = {});

// A capture written as a bag with the default topics (the first name of
// each list in ImportTopics()): colour (rgb8), camera info, depth (16UC1),
// the cloud (PointCloud2 in world_frame) when the capture has one and no
// depth, the elevation map (HeightMap in world_frame), the human estimate
// (String, when it has SMPL parameters; a mesh file cannot travel in a
// topic), the mask (mono8), and TF (world <- base on /tf, base <- camera
// optical frame on /tf_static). Importing it gives the capture back.
void WriteCaptureBag(const Capture& capture, const std::string& path,
                     const std::string& compression = "zstd");

}  // namespace oanbv::bag
