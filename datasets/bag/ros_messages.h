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

// grid_map_msgs/msg/GridMap (ROS 2), as grid_map_ros writes it:
// * The map is rows x cols cells: rows along the map frame's x, cols along
//   its y; length_x = rows * resolution, length_y = cols * resolution;
//   info.pose.position is the map's centre (its z is not used).
// * Each layer is a Float32MultiArray holding Eigen's column-major storage:
//   dim[0] = {"column_index", cols, rows * cols}, dim[1] = {"row_index",
//   rows, rows}, so buffer cell (row, col) is data[data_offset + col * rows
//   + row]. (A row-major layer labels dim[0] "row_index"; both are read.)
// * Index (0, 0) is the cell at the map's +x, +y corner; the row index grows
//   towards -x, the column index towards -y.
// * The storage is a circular buffer: the cell at unwrapped index (r, c)
//   (r = 0 at the +x edge) is stored at buffer cell
//   ((r + outer_start_index) mod rows, (c + inner_start_index) mod cols);
//   outer_start_index is the row start, inner_start_index the column start.
// * So unwrapped (r, c) is centred at position.xy + (length_x, length_y) / 2
//   - resolution * (r + 0.5, c + 0.5).
struct RosGridMap {
  RosHeader header;
  double resolution = 0, length_x = 0, length_y = 0;   // info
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
    // pose (geometry_msgs/PoseWithCovariance): the object's 3D pose when the
    // detector estimates one, in header.frame_id; covariance row-major 6x6.
    Eigen::Vector3d position = Eigen::Vector3d::Zero();
    Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
    std::array<double, 36> covariance{};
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
// rgb8 / bgr8 -> CV_8UC3 BGR; mono8, 8UC1 -> CV_8UC1; 16UC1 (mm), mono16
// -> CV_16UC1; 32FC1 (m) -> CV_32FC1. Big-endian data is swapped. Rows
// padded beyond width (step > width * bytes per pixel) are read. Refuses
// other encodings, an empty image, a side > 65536, a step < width * bytes
// per pixel and data < height * step.
cv::Mat ImageToMat(const RosImage& image, const std::string& where);
// jpeg / png (compressed_image_transport: format names jpeg or png) ->
// CV_8UC3 BGR, CV_8UC1 when grey, CV_16UC1 for a 16-bit grey PNG (an alpha
// channel is dropped); "16UC1; compressedDepth[ png]" -> CV_16UC1 mm (the
// 12-byte ConfigHeader {int32 format; float32 depthParam[2]} before the PNG
// skipped). Refused: a 32FC1 compressedDepth (quantised inverse depth), rvl
// compressedDepth, other formats, data OpenCV cannot decode.
cv::Mat CompressedImageToMat(const RosCompressedImage& image, const std::string& where);
// Depth as the capture stores it: 16UC1 as is, 32FC1 metres -> mm rounded
// to the nearest (NaN, <= 0 and beyond 65535 mm once rounded -> 0, "no
// data"). Refuses other types.
cv::Mat DepthToMillimetres(const cv::Mat& depth, const std::string& where);
// K with the image size (width, height). Throws when any distortion
// coefficient is non-zero (the capture contract has no distortion; the
// message says to record the rectified topic, e.g. image_rect_raw or
// aligned_depth_to_color), K is not [fx 0 cx; 0 fy cy; 0 0 1] with a valid
// pinhole (PinholeCamera::IsValid), or binning > 1 or a sub-image ROI
// (both change what K means).
PinholeCamera CameraFromInfo(const RosCameraInfo& info, const std::string& where);
// Finite x, y, z (float32 fields named x, y, z, count 1 or 0 as some
// drivers write it) of every point, organised (height > 1) or not, row by
// row, either endianness, in header.frame_id; points with a non-finite
// coordinate are skipped. Throws when a field is missing or not float32,
// does not fit in point_step, row_step < width * point_step, or data is
// shorter than row_step * height.
std::vector<Eigen::Vector3f> PointCloudXyz(const RosPointCloud2& cloud, const std::string& where);
// The layer `layer` (grid_map's usual name is "elevation") as a grid in
// the map's frame (header.frame_id): ElevationMap cell (ix, iy) is the
// unwrapped GridMap cell (rows - 1 - ix, cols - 1 - iy) (see RosGridMap),
// so ix grows along +x, iy along +y, width = rows, height = cols, and
// origin = position.xy - (length_x, length_y) / 2 + resolution / 2. Heights
// are the layer's values as stored (metres in the map frame); non-finite
// values have no data (NaN). Refused: a rotated map (info.pose.orientation
// not the identity), a missing layer, labels other than grid_map's,
// lengths that do not match the cell counts, too few values, a start index
// outside the map.
ElevationMap ElevationFromGridMap(const RosGridMap& map, const std::string& layer,
                                  const std::string& where);
// The map in its frame_id (the Go2 publishes it in "odom"): data[iy * width
// + ix] is the height (m) of the cell spanning origin + [ix, ix + 1) *
// resolution along x and origin + [iy, iy + 1) * resolution along y, so
// origin is the map's lower (-x, -y) corner and the ElevationMap's origin
// (cell (0, 0)'s centre) is origin + resolution / 2. Cells that are
// non-finite or whose magnitude is >= 1e6 (Unitree marks unknown cells with
// a large value such as 1e9) have no data (NaN). Refused: resolution <= 0,
// an empty map, data.size() != width * height.
ElevationMap ElevationFromHeightMap(const RosHeightMap& map, const std::string& where);

// ---- encoders (little-endian CDR), for simulated bags --------------------
// Byte for byte what rmw / Fast DDS writes (no trailing padding). Throw
// std::invalid_argument for a header stamp outside int32 seconds.
std::vector<uint8_t> EncodeImage(const RosImage& m);
std::vector<uint8_t> EncodeCompressedImage(const RosCompressedImage& m);
std::vector<uint8_t> EncodeCameraInfo(const RosCameraInfo& m);
std::vector<uint8_t> EncodePointCloud2(const RosPointCloud2& m);
std::vector<uint8_t> EncodeTfMessage(const RosTfMessage& m);
std::vector<uint8_t> EncodeGridMap(const RosGridMap& m);
std::vector<uint8_t> EncodeHeightMap(const RosHeightMap& m);
std::vector<uint8_t> EncodeString(const std::string& s);
std::vector<uint8_t> EncodeDetection2DArray(const RosDetection2DArray& m);
// A mat as an Image message (CV_8UC3 BGR -> "rgb8" when as_rgb8, else
// "bgr8"; CV_8UC1 -> mono8, CV_16UC1 -> 16UC1, CV_32FC1 -> 32FC1), rows
// packed (step = width * bytes per pixel), in the host's byte order.
// Throws InputError for an empty mat or another type.
RosImage MatToImage(const cv::Mat& mat, const RosHeader& header, bool as_rgb8 = true);

// The full ros2msg definition text of every type above and of the types
// they nest, by name ("sensor_msgs/msg/Image" or "sensor_msgs/Image"), as
// rosbag2 stores it in MCAP schemas: the type's fields, then each
// dependency once, depth first, sorted within a type, after a line of 80
// '=' and "MSG: <name as the field spells it>" ("MSG: std_msgs/Header",
// "MSG: sensor_msgs/RegionOfInterest": rosbag2 writes the field's type,
// without "/msg/", and @foxglove/rosmsg resolves references by that name).
// Comments are left out. Throws std::out_of_range for another type.
const std::string& Ros2MsgDefinition(const std::string& type);

}  // namespace oanbv::bag
