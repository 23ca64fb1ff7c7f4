// The ROS 2 messages a capture is imported from, decoded from their CDR
// bytes (datasets/bag/cdr.h) into plain structs, and the conversions from
// those structs into the capture's types (images as cv::Mat, K, points,
// elevation maps, boxes). Encoders for the same messages write the bags of
// `oanbv simulate --bag`.
//
// Every decoder takes the serialized message (CDR encapsulation header
// included) and `where` (the topic, for messages); a malformed message
// throws InputError naming `where` and the field. Conversions refuse, with
// a message naming the field, what they cannot represent faithfully (an
// unknown image encoding, a step that does not match width, a non-zero
// distortion, a point cloud without float32 x, y, z).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/camera.h"
#include "core/planning/elevation_map.h"
#include "datasets/bag/bag.h"

namespace oanbv::bag {

// std_msgs/msg/Header (builtin_interfaces/Time stamp: int32 sec, uint32 nanosec).
struct RosHeader {
  TimeNs stamp_ns = 0;
  std::string frame_id;
};

// sensor_msgs/msg/Image.
struct RosImage {
  RosHeader header;
  uint32_t height = 0, width = 0;
  std::string encoding;  // "rgb8", "bgr8", "mono8", "16UC1", "32FC1", ...
  bool is_bigendian = false;
  uint32_t step = 0;  // bytes per row
  std::vector<uint8_t> data;
};

// sensor_msgs/msg/CompressedImage.
struct RosCompressedImage {
  RosHeader header;
  std::string format;  // "jpeg", "png", "rgb8; jpeg compressed bgr8", "16UC1; compressedDepth png"
  std::vector<uint8_t> data;
};

// sensor_msgs/msg/CameraInfo.
struct RosCameraInfo {
  RosHeader header;
  uint32_t height = 0, width = 0;
  std::string distortion_model;  // "plumb_bob", "rational_polynomial", "equidistant", ""
  std::vector<double> d;
  std::array<double, 9> k{};   // row-major
  std::array<double, 9> r{};   // row-major
  std::array<double, 12> p{};  // row-major
  uint32_t binning_x = 0, binning_y = 0;
  uint32_t roi_x_offset = 0, roi_y_offset = 0, roi_height = 0, roi_width = 0;
  bool roi_do_rectify = false;
};

// sensor_msgs/msg/PointField and PointCloud2.
struct RosPointField {
  std::string name;
  uint32_t offset = 0;
  uint8_t datatype = 0;  // 1 INT8 ... 7 FLOAT32, 8 FLOAT64
  uint32_t count = 0;
};
struct RosPointCloud2 {
  RosHeader header;
  uint32_t height = 0, width = 0;  // height 1: unorganised
  std::vector<RosPointField> fields;
  bool is_bigendian = false;
  uint32_t point_step = 0, row_step = 0;
  std::vector<uint8_t> data;
  bool is_dense = false;
};

// geometry_msgs/msg/TransformStamped (parent = header.frame_id).
struct RosTransform {
  RosHeader header;
  std::string child_frame_id;
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // as stored (x, y, z, w)
};
// tf2_msgs/msg/TFMessage.
struct RosTfMessage {
  std::vector<RosTransform> transforms;
};

// grid_map_msgs/msg/GridMap (ROS 2): layers stored column-major in
// std_msgs/Float32MultiArray, index (0, 0) at the map's +x, +y corner,
// circular buffer starts outer_start_index / inner_start_index.
struct RosGridMap {
  RosHeader header;
  double resolution = 0, length_x = 0, length_y = 0;  // info
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // info.pose.position: map centre
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  std::vector<std::string> layers, basic_layers;
  struct Layer {
    std::vector<std::string> dim_labels;
    std::vector<uint32_t> dim_sizes, dim_strides;
    uint32_t data_offset = 0;
    std::vector<float> data;
  };
  std::vector<Layer> data;  // one per entry of `layers`
  uint16_t outer_start_index = 0, inner_start_index = 0;
};

// unitree_go/msg/HeightMap (the Go2's onboard height map); the cell
// convention and how unknown cells are marked: ElevationFromHeightMap.
struct RosHeightMap {
  double stamp = 0;  // seconds
  std::string frame_id;
  float resolution = 0;
  uint32_t width = 0, height = 0;
  std::array<float, 2> origin{};
  std::vector<float> data;
};

// vision_msgs/msg/Detection2DArray (vision_msgs 3.x and 4.x share the wire
// format: bbox centre x, y, theta as three float64).
struct RosDetection2D {
  RosHeader header;
  struct Hypothesis {
    std::string class_id;
    double score = 0;
  };
  std::vector<Hypothesis> results;
  double center_x = 0, center_y = 0, theta = 0, size_x = 0, size_y = 0;  // pixels, rad
  std::string id;
};
struct RosDetection2DArray {
  RosHeader header;
  std::vector<RosDetection2D> detections;
};

// ---- decoders (bytes = the serialized message, CDR header included) -----
RosImage DecodeImage(const uint8_t* data, size_t size, const std::string& where);
RosCompressedImage DecodeCompressedImage(const uint8_t* data, size_t size,
                                         const std::string& where);
RosCameraInfo DecodeCameraInfo(const uint8_t* data, size_t size, const std::string& where);
RosPointCloud2 DecodePointCloud2(const uint8_t* data, size_t size, const std::string& where);
RosTfMessage DecodeTfMessage(const uint8_t* data, size_t size, const std::string& where);
RosGridMap DecodeGridMap(const uint8_t* data, size_t size, const std::string& where);
RosHeightMap DecodeHeightMap(const uint8_t* data, size_t size, const std::string& where);
std::string DecodeString(const uint8_t* data, size_t size, const std::string& where);
RosDetection2DArray DecodeDetection2DArray(const uint8_t* data, size_t size,
                                           const std::string& where);

// ---- conversions into the capture's types --------------------------------
// rgb8 / bgr8 -> CV_8UC3 BGR; mono8 -> CV_8UC1; 16UC1 (mm) -> CV_16UC1;
// 32FC1 (m) -> CV_32FC1. Big-endian data is swapped. Refuses other
// encodings and a step < width * bytes per pixel or data < height * step.
cv::Mat ImageToMat(const RosImage& image, const std::string& where);
// jpeg / png -> CV_8UC3 BGR (or CV_8UC1 when the PNG is grey);
// "...compressedDepth png" -> CV_16UC1 mm (its 12-byte config header
// skipped; a 32FC1 compressedDepth is refused).
cv::Mat CompressedImageToMat(const RosCompressedImage& image, const std::string& where);
// Depth as the capture stores it: 16UC1 as is, 32FC1 metres -> mm (NaN,
// <= 0 and > 65.535 m -> 0).
cv::Mat DepthToMillimetres(const cv::Mat& depth, const std::string& where);
// K with the image size. Throws when any distortion coefficient is
// non-zero (the capture contract has no distortion; the message says to
// record the rectified topic) or K is not a valid pinhole.
PinholeCamera CameraFromInfo(const RosCameraInfo& info, const std::string& where);
// Finite x, y, z (float32 fields named x, y, z, count 1) of every point,
// in header.frame_id; throws when the fields are missing or not float32,
// or data is shorter than row_step * height.
std::vector<Eigen::Vector3f> PointCloudXyz(const RosPointCloud2& cloud, const std::string& where);
// The layer `layer` (default "elevation") as a grid in the map's frame
// (header.frame_id), axis-aligned (a rotated map is refused): NaN cells
// have no data.
ElevationMap ElevationFromGridMap(const RosGridMap& map, const std::string& layer,
                                  const std::string& where);
// The map in its frame_id: cell (ix, iy) centred at origin + (ix + 0.5,
// iy + 0.5) * resolution; cells that are non-finite or whose magnitude is
// >= 1e6 (Unitree marks unknown cells with a large value) have no data.
ElevationMap ElevationFromHeightMap(const RosHeightMap& map, const std::string& where);

// ---- encoders (little-endian CDR), for simulated bags --------------------
std::vector<uint8_t> EncodeImage(const RosImage& m);
std::vector<uint8_t> EncodeCompressedImage(const RosCompressedImage& m);
std::vector<uint8_t> EncodeCameraInfo(const RosCameraInfo& m);
std::vector<uint8_t> EncodePointCloud2(const RosPointCloud2& m);
std::vector<uint8_t> EncodeTfMessage(const RosTfMessage& m);
std::vector<uint8_t> EncodeGridMap(const RosGridMap& m);
std::vector<uint8_t> EncodeHeightMap(const RosHeightMap& m);
std::vector<uint8_t> EncodeString(const std::string& s);
std::vector<uint8_t> EncodeDetection2DArray(const RosDetection2DArray& m);
// A mat as an Image message (CV_8UC3 BGR -> "bgr8" unless rgb8 is asked,
// CV_8UC1 -> mono8, CV_16UC1 -> 16UC1, CV_32FC1 -> 32FC1).
RosImage MatToImage(const cv::Mat& mat, const RosHeader& header, bool as_rgb8 = true);

// The full ros2msg definition text (the type's fields, then each nested
// type after a line of '=' and "MSG: pkg/msg/Name", as rosbag2 stores it in
// MCAP schemas) of every type above, by name ("sensor_msgs/msg/Image").
// Throws std::out_of_range for another type.
const std::string& Ros2MsgDefinition(const std::string& type);

}  // namespace oanbv::bag
