#include "datasets/bag/ros_messages.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"
#include "datasets/bag/cdr.h"

namespace oanbv::bag {
namespace {

constexpr int64_t kNsPerSec = 1000000000;
// The smallest serialized size of each struct that appears in a sequence
// (strings count 4 bytes, padding 0), so SequenceLength can refuse a count
// before anything is reserved.
constexpr size_t kMinHeaderBytes = 4 + 4 + 4;
constexpr size_t kMinTransformStampedBytes = kMinHeaderBytes + 4 + 7 * 8;
constexpr size_t kMinPointFieldBytes = 4 + 4 + 1 + 4;
constexpr size_t kMinDimensionBytes = 4 + 4 + 4;
constexpr size_t kMinFloat32MultiArrayBytes = 4 + 4 + 4;
constexpr size_t kMinHypothesisBytes = 4 + 8 + 7 * 8 + 36 * 8;
constexpr size_t kMinDetectionBytes = kMinHeaderBytes + 4 + 5 * 8 + 4;

std::string Sub(const std::string& prefix, const char* name) {
  return prefix.empty() ? std::string(name) : prefix + "." + name;
}
std::string Item(const std::string& prefix, size_t i) {
  return prefix + "[" + std::to_string(i) + "]";
}

// ---- shared sub-messages -------------------------------------------------

RosHeader ReadHeader(CdrReader& r, const std::string& p) {
  RosHeader h;
  const int32_t sec = r.I32(Sub(p, "stamp.sec"));
  const uint32_t nanosec = r.U32(Sub(p, "stamp.nanosec"));
  h.stamp_ns = static_cast<TimeNs>(sec) * kNsPerSec + nanosec;
  h.frame_id = r.String(Sub(p, "frame_id"));
  return h;
}
void WriteHeader(CdrWriter& w, const RosHeader& h) {
  // Floor division, so a negative stamp keeps 0 <= nanosec < 1e9.
  int64_t sec = h.stamp_ns / kNsPerSec;
  int64_t nanosec = h.stamp_ns % kNsPerSec;
  if (nanosec < 0) {
    nanosec += kNsPerSec;
    --sec;
  }
  if (sec < std::numeric_limits<int32_t>::min() || sec > std::numeric_limits<int32_t>::max())
    throw std::invalid_argument("header stamp " + std::to_string(h.stamp_ns) +
                                " ns is outside builtin_interfaces/Time (int32 seconds)");
  w.I32(static_cast<int32_t>(sec));
  w.U32(static_cast<uint32_t>(nanosec));
  w.String(h.frame_id);
}

Eigen::Vector3d ReadVector3(CdrReader& r, const std::string& p) {
  Eigen::Vector3d v;
  v.x() = r.F64(Sub(p, "x"));
  v.y() = r.F64(Sub(p, "y"));
  v.z() = r.F64(Sub(p, "z"));
  return v;
}
void WriteVector3(CdrWriter& w, const Eigen::Vector3d& v) {
  w.F64(v.x());
  w.F64(v.y());
  w.F64(v.z());
}
// geometry_msgs/Quaternion is (x, y, z, w) on the wire; Eigen's constructor
// takes w first.
Eigen::Quaterniond ReadQuaternion(CdrReader& r, const std::string& p) {
  const double x = r.F64(Sub(p, "x"));
  const double y = r.F64(Sub(p, "y"));
  const double z = r.F64(Sub(p, "z"));
  const double qw = r.F64(Sub(p, "w"));
  return Eigen::Quaterniond(qw, x, y, z);
}
void WriteQuaternion(CdrWriter& w, const Eigen::Quaterniond& q) {
  w.F64(q.x());
  w.F64(q.y());
  w.F64(q.z());
  w.F64(q.w());
}

template <size_t N>
void ReadFixed(CdrReader& r, const std::string& field, std::array<double, N>& out) {
  r.Array(field, out.data(), N);
}

// ---- Ros2MsgDefinition ---------------------------------------------------

// The .msg texts by package resource name as a field names them
// ("std_msgs/Header"); their dependencies are found the way rosbag2 finds
// them (the type of each field, the package prepended when it has none).
const std::map<std::string, std::string>& MsgTexts() {
  static const std::map<std::string, std::string> texts = {
      {"builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"},
      {"std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"},
      {"std_msgs/String", "string data\n"},
      {"std_msgs/MultiArrayDimension", "string label\nuint32 size\nuint32 stride\n"},
      {"std_msgs/MultiArrayLayout", "MultiArrayDimension[] dim\nuint32 data_offset\n"},
      {"std_msgs/Float32MultiArray", "MultiArrayLayout layout\nfloat32[] data\n"},
      {"sensor_msgs/Image",
       "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
       "uint8 is_bigendian\nuint32 step\nuint8[] data\n"},
      {"sensor_msgs/CompressedImage", "std_msgs/Header header\nstring format\nuint8[] data\n"},
      {"sensor_msgs/RegionOfInterest",
       "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"},
      {"sensor_msgs/CameraInfo",
       "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
       "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
       "uint32 binning_y\nRegionOfInterest roi\n"},
      {"sensor_msgs/PointField",
       "uint8 INT8 = 1\nuint8 UINT8 = 2\nuint8 INT16 = 3\nuint8 UINT16 = 4\nuint8 INT32 = 5\n"
       "uint8 UINT32 = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n"
       "string name\nuint32 offset\nuint8 datatype\nuint32 count\n"},
      {"sensor_msgs/PointCloud2",
       "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\n"
       "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"},
      {"geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"},
      {"geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"},
      {"geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"},
      {"geometry_msgs/Pose", "Point position\nQuaternion orientation\n"},
      {"geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance\n"},
      {"geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"},
      {"geometry_msgs/TransformStamped",
       "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"},
      {"tf2_msgs/TFMessage", "geometry_msgs/TransformStamped[] transforms\n"},
      {"grid_map_msgs/GridMapInfo",
       "float64 resolution\nfloat64 length_x\nfloat64 length_y\ngeometry_msgs/Pose pose\n"},
      {"grid_map_msgs/GridMap",
       "std_msgs/Header header\nGridMapInfo info\nstring[] layers\nstring[] basic_layers\n"
       "std_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n"},
      {"unitree_go/HeightMap",
       "float64 stamp\nstring frame_id\nfloat32 resolution\nuint32 width\nuint32 height\n"
       "float32[2] origin\nfloat32[] data\n"},
      {"vision_msgs/Point2D", "float64 x\nfloat64 y\n"},
      {"vision_msgs/Pose2D", "vision_msgs/Point2D position\nfloat64 theta\n"},
      {"vision_msgs/BoundingBox2D", "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n"},
      {"vision_msgs/ObjectHypothesis", "string class_id\nfloat64 score\n"},
      {"vision_msgs/ObjectHypothesisWithPose",
       "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"},
      {"vision_msgs/Detection2D",
       "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\n"
       "string id\n"},
      {"vision_msgs/Detection2DArray", "std_msgs/Header header\nDetection2D[] detections\n"},
  };
  return texts;
}

// "pkg/msg/Name" or "pkg/Name" -> "pkg/Name".
std::string ShortName(const std::string& type) {
  const size_t slash = type.find('/');
  if (slash != std::string::npos && type.compare(slash, 5, "/msg/") == 0)
    return type.substr(0, slash) + type.substr(slash + 4);
  return type;
}

std::set<std::string> Dependencies(const std::string& text, const std::string& package) {
  static const std::set<std::string> kPrimitives = {
      "bool",  "byte",   "char",  "float32", "float64", "int8",   "uint8",
      "int16", "uint16", "int32", "uint32",  "int64",   "uint64", "string"};
  std::set<std::string> deps;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream tokens(line);
    std::string type;
    if (!(tokens >> type) || type[0] == '#') continue;
    type = type.substr(0, type.find('['));
    if (kPrimitives.count(type)) continue;
    deps.insert(type.find('/') == std::string::npos ? package + "/" + type : type);
  }
  return deps;
}

// rosbag2's MessageDefinitionCache::get_full_text: depth first, each
// dependency once, in sorted order within a type.
std::string FullText(const std::string& root) {
  const auto& texts = MsgTexts();
  std::set<std::string> seen;
  std::function<std::string(const std::string&)> append = [&](const std::string& name) {
    const std::string& text = texts.at(name);
    std::string out = text;
    for (const std::string& dep : Dependencies(text, name.substr(0, name.find('/')))) {
      if (!seen.insert(dep).second) continue;
      out += "\n" + std::string(80, '=') + "\nMSG: " + dep + "\n" + append(dep);
    }
    return out;
  };
  return append(root);
}

// ---- conversions ---------------------------------------------------------

struct EncodingInfo {
  int cv_type;
  size_t bytes_per_pixel;
  size_t element_bytes;
};
bool LookUpEncoding(const std::string& encoding, EncodingInfo* info) {
  if (encoding == "rgb8" || encoding == "bgr8")
    *info = {CV_8UC3, 3, 1};
  else if (encoding == "mono8" || encoding == "8UC1")
    *info = {CV_8UC1, 1, 1};
  else if (encoding == "16UC1" || encoding == "mono16")
    *info = {CV_16UC1, 2, 2};
  else if (encoding == "32FC1")
    *info = {CV_32FC1, 4, 4};
  else
    return false;
  return true;
}

bool HostIsBigEndian() {
  const uint16_t probe = 1;
  uint8_t first;
  std::memcpy(&first, &probe, 1);
  return first == 0;
}

constexpr uint32_t kMaxImageSide = 1u << 16;

}  // namespace

// ---- decoders -------------------------------------------------------------

RosImage DecodeImage(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosImage m;
  m.header = ReadHeader(r, "header");
  m.height = r.U32("height");
  m.width = r.U32("width");
  m.encoding = r.String("encoding");
  m.is_bigendian = r.U8("is_bigendian") != 0;
  m.step = r.U32("step");
  m.data = r.ByteSequence("data");
  return m;
}

RosCompressedImage DecodeCompressedImage(const uint8_t* data, size_t size,
                                         const std::string& where) {
  CdrReader r(data, size, where);
  RosCompressedImage m;
  m.header = ReadHeader(r, "header");
  m.format = r.String("format");
  m.data = r.ByteSequence("data");
  return m;
}

RosCameraInfo DecodeCameraInfo(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosCameraInfo m;
  m.header = ReadHeader(r, "header");
  m.height = r.U32("height");
  m.width = r.U32("width");
  m.distortion_model = r.String("distortion_model");
  m.d = r.Sequence<double>("d");
  ReadFixed(r, "k", m.k);
  ReadFixed(r, "r", m.r);
  ReadFixed(r, "p", m.p);
  m.binning_x = r.U32("binning_x");
  m.binning_y = r.U32("binning_y");
  m.roi_x_offset = r.U32("roi.x_offset");
  m.roi_y_offset = r.U32("roi.y_offset");
  m.roi_height = r.U32("roi.height");
  m.roi_width = r.U32("roi.width");
  m.roi_do_rectify = r.Bool("roi.do_rectify");
  return m;
}

RosPointCloud2 DecodePointCloud2(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosPointCloud2 m;
  m.header = ReadHeader(r, "header");
  m.height = r.U32("height");
  m.width = r.U32("width");
  const uint32_t n = r.SequenceLength("fields", kMinPointFieldBytes);
  m.fields.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    const std::string p = Item("fields", i);
    RosPointField& f = m.fields[i];
    f.name = r.String(Sub(p, "name"));
    f.offset = r.U32(Sub(p, "offset"));
    f.datatype = r.U8(Sub(p, "datatype"));
    f.count = r.U32(Sub(p, "count"));
  }
  m.is_bigendian = r.Bool("is_bigendian");
  m.point_step = r.U32("point_step");
  m.row_step = r.U32("row_step");
  m.data = r.ByteSequence("data");
  m.is_dense = r.Bool("is_dense");
  return m;
}

RosTfMessage DecodeTfMessage(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosTfMessage m;
  const uint32_t n = r.SequenceLength("transforms", kMinTransformStampedBytes);
  m.transforms.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    const std::string p = Item("transforms", i);
    RosTransform& t = m.transforms[i];
    t.header = ReadHeader(r, Sub(p, "header"));
    t.child_frame_id = r.String(Sub(p, "child_frame_id"));
    t.translation = ReadVector3(r, Sub(p, "transform.translation"));
    t.rotation = ReadQuaternion(r, Sub(p, "transform.rotation"));
  }
  return m;
}

RosGridMap DecodeGridMap(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosGridMap m;
  m.header = ReadHeader(r, "header");
  m.resolution = r.F64("info.resolution");
  m.length_x = r.F64("info.length_x");
  m.length_y = r.F64("info.length_y");
  m.position = ReadVector3(r, "info.pose.position");
  m.orientation = ReadQuaternion(r, "info.pose.orientation");
  m.layers = r.StringSequence("layers");
  m.basic_layers = r.StringSequence("basic_layers");
  const uint32_t n = r.SequenceLength("data", kMinFloat32MultiArrayBytes);
  m.data.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    const std::string p = Item("data", i);
    RosGridMap::Layer& layer = m.data[i];
    const std::string dim = Sub(p, "layout.dim");
    const uint32_t dims = r.SequenceLength(dim, kMinDimensionBytes);
    layer.dim_labels.resize(dims);
    layer.dim_sizes.resize(dims);
    layer.dim_strides.resize(dims);
    for (uint32_t d = 0; d < dims; ++d) {
      const std::string q = Item(dim, d);
      layer.dim_labels[d] = r.String(Sub(q, "label"));
      layer.dim_sizes[d] = r.U32(Sub(q, "size"));
      layer.dim_strides[d] = r.U32(Sub(q, "stride"));
    }
    layer.data_offset = r.U32(Sub(p, "layout.data_offset"));
    layer.data = r.Sequence<float>(Sub(p, "data"));
  }
  m.outer_start_index = r.U16("outer_start_index");
  m.inner_start_index = r.U16("inner_start_index");
  return m;
}

RosHeightMap DecodeHeightMap(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  RosHeightMap m;
  m.stamp = r.F64("stamp");
  m.frame_id = r.String("frame_id");
  m.resolution = r.F32("resolution");
  m.width = r.U32("width");
  m.height = r.U32("height");
  r.Array("origin", m.origin.data(), 2);
  m.data = r.Sequence<float>("data");
  return m;
}

std::string DecodeString(const uint8_t* data, size_t size, const std::string& where) {
  CdrReader r(data, size, where);
  return r.String("data");
}

RosDetection2DArray DecodeDetection2DArray(const uint8_t* data, size_t size,
                                           const std::string& where) {
  CdrReader r(data, size, where);
  RosDetection2DArray m;
  m.header = ReadHeader(r, "header");
  const uint32_t n = r.SequenceLength("detections", kMinDetectionBytes);
  m.detections.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    const std::string p = Item("detections", i);
    RosDetection2D& d = m.detections[i];
    d.header = ReadHeader(r, Sub(p, "header"));
    const std::string results = Sub(p, "results");
    const uint32_t nr = r.SequenceLength(results, kMinHypothesisBytes);
    d.results.resize(nr);
    for (uint32_t j = 0; j < nr; ++j) {
      const std::string q = Item(results, j);
      RosDetection2D::Hypothesis& h = d.results[j];
      h.class_id = r.String(Sub(q, "hypothesis.class_id"));
      h.score = r.F64(Sub(q, "hypothesis.score"));
      h.position = ReadVector3(r, Sub(q, "pose.pose.position"));
      h.orientation = ReadQuaternion(r, Sub(q, "pose.pose.orientation"));
      ReadFixed(r, Sub(q, "pose.covariance"), h.covariance);
    }
    d.center_x = r.F64(Sub(p, "bbox.center.position.x"));
    d.center_y = r.F64(Sub(p, "bbox.center.position.y"));
    d.theta = r.F64(Sub(p, "bbox.center.theta"));
    d.size_x = r.F64(Sub(p, "bbox.size_x"));
    d.size_y = r.F64(Sub(p, "bbox.size_y"));
    d.id = r.String(Sub(p, "id"));
  }
  return m;
}

// ---- encoders -------------------------------------------------------------

std::vector<uint8_t> EncodeImage(const RosImage& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.U32(m.height);
  w.U32(m.width);
  w.String(m.encoding);
  w.U8(m.is_bigendian ? 1 : 0);
  w.U32(m.step);
  w.ByteSequence(m.data);
  return w.Take();
}

std::vector<uint8_t> EncodeCompressedImage(const RosCompressedImage& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.String(m.format);
  w.ByteSequence(m.data);
  return w.Take();
}

std::vector<uint8_t> EncodeCameraInfo(const RosCameraInfo& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.U32(m.height);
  w.U32(m.width);
  w.String(m.distortion_model);
  w.Sequence(m.d);
  w.Array(m.k.data(), m.k.size());
  w.Array(m.r.data(), m.r.size());
  w.Array(m.p.data(), m.p.size());
  w.U32(m.binning_x);
  w.U32(m.binning_y);
  w.U32(m.roi_x_offset);
  w.U32(m.roi_y_offset);
  w.U32(m.roi_height);
  w.U32(m.roi_width);
  w.Bool(m.roi_do_rectify);
  return w.Take();
}

std::vector<uint8_t> EncodePointCloud2(const RosPointCloud2& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.U32(m.height);
  w.U32(m.width);
  w.SequenceLength(m.fields.size());
  for (const RosPointField& f : m.fields) {
    w.String(f.name);
    w.U32(f.offset);
    w.U8(f.datatype);
    w.U32(f.count);
  }
  w.Bool(m.is_bigendian);
  w.U32(m.point_step);
  w.U32(m.row_step);
  w.ByteSequence(m.data);
  w.Bool(m.is_dense);
  return w.Take();
}

std::vector<uint8_t> EncodeTfMessage(const RosTfMessage& m) {
  CdrWriter w;
  w.SequenceLength(m.transforms.size());
  for (const RosTransform& t : m.transforms) {
    WriteHeader(w, t.header);
    w.String(t.child_frame_id);
    WriteVector3(w, t.translation);
    WriteQuaternion(w, t.rotation);
  }
  return w.Take();
}

std::vector<uint8_t> EncodeGridMap(const RosGridMap& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.F64(m.resolution);
  w.F64(m.length_x);
  w.F64(m.length_y);
  WriteVector3(w, m.position);
  WriteQuaternion(w, m.orientation);
  w.StringSequence(m.layers);
  w.StringSequence(m.basic_layers);
  w.SequenceLength(m.data.size());
  for (const RosGridMap::Layer& layer : m.data) {
    const size_t dims = layer.dim_labels.size();
    if (layer.dim_sizes.size() != dims || layer.dim_strides.size() != dims)
      throw std::invalid_argument(
          "GridMap layer: dim_labels, dim_sizes and dim_strides differ in length");
    w.SequenceLength(dims);
    for (size_t d = 0; d < dims; ++d) {
      w.String(layer.dim_labels[d]);
      w.U32(layer.dim_sizes[d]);
      w.U32(layer.dim_strides[d]);
    }
    w.U32(layer.data_offset);
    w.Sequence(layer.data);
  }
  w.U16(m.outer_start_index);
  w.U16(m.inner_start_index);
  return w.Take();
}

std::vector<uint8_t> EncodeHeightMap(const RosHeightMap& m) {
  CdrWriter w;
  w.F64(m.stamp);
  w.String(m.frame_id);
  w.F32(m.resolution);
  w.U32(m.width);
  w.U32(m.height);
  w.Array(m.origin.data(), m.origin.size());
  w.Sequence(m.data);
  return w.Take();
}

std::vector<uint8_t> EncodeString(const std::string& s) {
  CdrWriter w;
  w.String(s);
  return w.Take();
}

std::vector<uint8_t> EncodeDetection2DArray(const RosDetection2DArray& m) {
  CdrWriter w;
  WriteHeader(w, m.header);
  w.SequenceLength(m.detections.size());
  for (const RosDetection2D& d : m.detections) {
    WriteHeader(w, d.header);
    w.SequenceLength(d.results.size());
    for (const RosDetection2D::Hypothesis& h : d.results) {
      w.String(h.class_id);
      w.F64(h.score);
      WriteVector3(w, h.position);
      WriteQuaternion(w, h.orientation);
      w.Array(h.covariance.data(), h.covariance.size());
    }
    w.F64(d.center_x);
    w.F64(d.center_y);
    w.F64(d.theta);
    w.F64(d.size_x);
    w.F64(d.size_y);
    w.String(d.id);
  }
  return w.Take();
}

// ---- conversions ----------------------------------------------------------

cv::Mat ImageToMat(const RosImage& image, const std::string& where) {
  EncodingInfo info;
  if (!LookUpEncoding(image.encoding, &info))
    throw InputError(where, "encoding",
                     "image encoding '" + image.encoding +
                         "' is not supported (expected rgb8, bgr8, mono8, 8UC1, 16UC1, mono16 "
                         "or 32FC1)");
  if (image.width == 0 || image.height == 0)
    throw InputError(where, "width",
                     "image is empty (" + std::to_string(image.width) + "x" +
                         std::to_string(image.height) + ")");
  if (image.width > kMaxImageSide || image.height > kMaxImageSide)
    throw InputError(where, "width",
                     "image of " + std::to_string(image.width) + "x" +
                         std::to_string(image.height) + " pixels is larger than " +
                         std::to_string(kMaxImageSide) + " on a side");
  const uint64_t row_bytes = uint64_t{image.width} * info.bytes_per_pixel;
  if (image.step < row_bytes)
    throw InputError(where, "step",
                     "step " + std::to_string(image.step) + " is less than width " +
                         std::to_string(image.width) + " x " +
                         std::to_string(info.bytes_per_pixel) + " bytes per pixel of " +
                         image.encoding);
  if (image.data.size() < uint64_t{image.height} * image.step)
    throw InputError(where, "data",
                     std::to_string(image.data.size()) + " bytes are fewer than height " +
                         std::to_string(image.height) + " x step " + std::to_string(image.step));
  cv::Mat mat(static_cast<int>(image.height), static_cast<int>(image.width), info.cv_type);
  for (uint32_t row = 0; row < image.height; ++row)
    std::memcpy(mat.ptr(static_cast<int>(row)), image.data.data() + uint64_t{row} * image.step,
                row_bytes);
  if (info.element_bytes > 1 && image.is_bigendian != HostIsBigEndian()) {
    for (int row = 0; row < mat.rows; ++row) {
      uint8_t* p = mat.ptr(row);
      for (uint64_t i = 0; i < row_bytes; i += info.element_bytes)
        std::reverse(p + i, p + i + info.element_bytes);
    }
  }
  if (image.encoding == "rgb8") cv::cvtColor(mat, mat, cv::COLOR_RGB2BGR);
  return mat;
}

cv::Mat CompressedImageToMat(const RosCompressedImage& image, const std::string& where) {
  const std::string& format = image.format;
  if (format.find("compressedDepth") != std::string::npos) {
    // compressed_depth_image_transport: "<encoding>; compressedDepth [png|rvl]", the image
    // behind a ConfigHeader {int32 format; float32 depthParam[2]}.
    const std::string encoding = format.substr(0, format.find(';'));
    if (encoding != "16UC1")
      throw InputError(where, "format",
                       "compressedDepth of encoding '" + encoding +
                           "' is not supported (only 16UC1 millimetres; a 32FC1 compressedDepth "
                           "is quantised inverse depth: record the raw or 16UC1 depth topic)");
    if (format.find("rvl") != std::string::npos)
      throw InputError(where, "format",
                       "compressedDepth rvl is not supported (only png); record the png "
                       "compressedDepth or the raw depth topic");
    constexpr size_t kConfigHeaderBytes = 12;
    if (image.data.size() <= kConfigHeaderBytes)
      throw InputError(where, "data",
                       "compressedDepth data of " + std::to_string(image.data.size()) +
                           " bytes is too short for its 12-byte config header and a PNG");
    const cv::Mat bytes(1, static_cast<int>(image.data.size() - kConfigHeaderBytes), CV_8UC1,
                        const_cast<uint8_t*>(image.data.data() + kConfigHeaderBytes));
    cv::Mat depth = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
    if (depth.empty())
      throw InputError(where, "data", "compressedDepth data is not a PNG OpenCV can decode");
    if (depth.type() != CV_16UC1)
      throw InputError(where, "data",
                       "compressedDepth PNG decodes to " + std::to_string(depth.channels()) +
                           " channel(s) of depth " + std::to_string(depth.depth()) +
                           ", not one 16-bit channel");
    return depth;
  }
  if (format.find("jpeg") == std::string::npos && format.find("jpg") == std::string::npos &&
      format.find("png") == std::string::npos)
    throw InputError(where, "format",
                     "compressed image format '" + format +
                         "' is not supported (expected jpeg, png or 16UC1 compressedDepth png)");
  if (image.data.empty()) throw InputError(where, "data", "compressed image is empty");
  const cv::Mat bytes(1, static_cast<int>(image.data.size()), CV_8UC1,
                      const_cast<uint8_t*>(image.data.data()));
  cv::Mat mat = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  if (mat.empty())
    throw InputError(where, "data", "data is not a " + format + " image OpenCV can decode");
  switch (mat.type()) {
    case CV_8UC1:
    case CV_8UC3:
    case CV_16UC1:
      return mat;
    case CV_8UC4:
      cv::cvtColor(mat, mat, cv::COLOR_BGRA2BGR);
      return mat;
    default:
      throw InputError(where, "data",
                       "compressed image decodes to " + std::to_string(mat.channels()) +
                           " channel(s) of OpenCV depth " + std::to_string(mat.depth()) +
                           " (expected 8-bit grey or colour, or 16-bit grey)");
  }
}

cv::Mat DepthToMillimetres(const cv::Mat& depth, const std::string& where) {
  if (depth.type() == CV_16UC1) return depth.clone();
  if (depth.type() != CV_32FC1)
    throw InputError(where, "encoding",
                     "depth must be 16UC1 millimetres or 32FC1 metres (OpenCV type " +
                         std::to_string(depth.type()) + ")");
  cv::Mat mm(depth.rows, depth.cols, CV_16UC1);
  for (int row = 0; row < depth.rows; ++row) {
    const float* in = depth.ptr<float>(row);
    uint16_t* out = mm.ptr<uint16_t>(row);
    for (int col = 0; col < depth.cols; ++col) {
      const double metres = in[col];
      // 0 is "no data" in the capture: NaN, non-positive depths and depths
      // beyond 65535 mm once rounded have none.
      const double mm_value = metres * 1000.0;
      out[col] = (std::isfinite(mm_value) && mm_value > 0 && mm_value < 65535.5)
                     ? static_cast<uint16_t>(std::lround(mm_value))
                     : 0;
    }
  }
  return mm;
}

PinholeCamera CameraFromInfo(const RosCameraInfo& info, const std::string& where) {
  for (size_t i = 0; i < info.d.size(); ++i) {
    if (info.d[i] != 0.0) {
      std::ostringstream s;
      s << "distortion model '" << info.distortion_model << "' has non-zero coefficient d[" << i
        << "] = " << info.d[i]
        << "; the capture format has no distortion: record the rectified topic and its "
           "camera_info (e.g. image_rect_raw, or aligned_depth_to_color for depth)";
      throw InputError(where, "d", s.str());
    }
  }
  if (info.binning_x > 1 || info.binning_y > 1)
    throw InputError(where, "binning_x",
                     "binning " + std::to_string(info.binning_x) + "x" +
                         std::to_string(info.binning_y) +
                         " is not supported: K describes the unbinned sensor");
  const bool full_roi = (info.roi_width == 0 && info.roi_height == 0) ||
                        (info.roi_x_offset == 0 && info.roi_y_offset == 0 &&
                         info.roi_width == info.width && info.roi_height == info.height);
  if (!full_roi)
    throw InputError(where, "roi",
                     "a region of interest smaller than the image is not supported: K "
                     "describes the full image");
  const auto& k = info.k;
  if (k[1] != 0 || k[3] != 0 || k[6] != 0 || k[7] != 0 || k[8] != 1) {
    std::ostringstream s;
    s << "K = [" << k[0] << " " << k[1] << " " << k[2] << "; " << k[3] << " " << k[4] << " " << k[5]
      << "; " << k[6] << " " << k[7] << " " << k[8]
      << "] is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1]";
    throw InputError(where, "k", s.str());
  }
  if (info.width > 16384 || info.height > 16384 || info.width == 0 || info.height == 0)
    throw InputError(where, "width",
                     "image size must be in 1..16384 pixels (got " + std::to_string(info.width) +
                         "x" + std::to_string(info.height) + ")");
  const PinholeCamera camera =
      PinholeCamera::FromK(static_cast<int>(info.width), static_cast<int>(info.height), k);
  std::string error;
  if (!camera.IsValid(&error)) throw InputError(where, "k", error);
  return camera;
}

std::vector<Eigen::Vector3f> PointCloudXyz(const RosPointCloud2& cloud, const std::string& where) {
  uint32_t offsets[3];
  const char* names[3] = {"x", "y", "z"};
  for (int axis = 0; axis < 3; ++axis) {
    const auto it = std::find_if(cloud.fields.begin(), cloud.fields.end(),
                                 [&](const RosPointField& f) { return f.name == names[axis]; });
    if (it == cloud.fields.end())
      throw InputError(where, "fields",
                       std::string("point cloud has no field '") + names[axis] +
                           "' (x, y and z float32 are required)");
    if (it->datatype != 7 || it->count > 1)
      throw InputError(where, "fields",
                       std::string("field '") + names[axis] + "' has datatype " +
                           std::to_string(it->datatype) + " and count " +
                           std::to_string(it->count) + "; expected FLOAT32 (7) with count 1");
    if (uint64_t{it->offset} + 4 > cloud.point_step)
      throw InputError(where, "point_step",
                       std::string("field '") + names[axis] + "' at offset " +
                           std::to_string(it->offset) + " does not fit in point_step " +
                           std::to_string(cloud.point_step));
    offsets[axis] = it->offset;
  }
  std::vector<Eigen::Vector3f> points;
  if (cloud.width == 0 || cloud.height == 0) return points;
  if (uint64_t{cloud.width} * cloud.point_step > cloud.row_step)
    throw InputError(where, "row_step",
                     "row_step " + std::to_string(cloud.row_step) + " is less than width " +
                         std::to_string(cloud.width) + " x point_step " +
                         std::to_string(cloud.point_step));
  if (cloud.data.size() < uint64_t{cloud.row_step} * cloud.height)
    throw InputError(where, "data",
                     std::to_string(cloud.data.size()) + " bytes are fewer than row_step " +
                         std::to_string(cloud.row_step) + " x height " +
                         std::to_string(cloud.height));
  const bool swap = cloud.is_bigendian != HostIsBigEndian();
  points.reserve(uint64_t{cloud.width} * cloud.height);
  for (uint32_t row = 0; row < cloud.height; ++row) {
    for (uint32_t col = 0; col < cloud.width; ++col) {
      const uint8_t* point =
          cloud.data.data() + uint64_t{row} * cloud.row_step + uint64_t{col} * cloud.point_step;
      Eigen::Vector3f xyz;
      for (int axis = 0; axis < 3; ++axis) {
        uint8_t b[4];
        std::memcpy(b, point + offsets[axis], 4);
        if (swap) std::reverse(b, b + 4);
        std::memcpy(&xyz[axis], b, 4);
      }
      if (xyz.allFinite()) points.push_back(xyz);
    }
  }
  return points;
}

ElevationMap ElevationFromGridMap(const RosGridMap& map, const std::string& layer,
                                  const std::string& where) {
  const auto it = std::find(map.layers.begin(), map.layers.end(), layer);
  if (it == map.layers.end()) {
    std::string names;
    for (const std::string& l : map.layers) names += (names.empty() ? "" : ", ") + l;
    throw InputError(where, "layers",
                     "grid map has no layer '" + layer + "' (it has: " + names + ")");
  }
  if (map.data.size() != map.layers.size())
    throw InputError(where, "data",
                     std::to_string(map.data.size()) + " data arrays for " +
                         std::to_string(map.layers.size()) + " layers");
  if (!(map.resolution > 0) || !std::isfinite(map.resolution))
    throw InputError(
        where, "info.resolution",
        "must be a positive number of metres (got " + std::to_string(map.resolution) + ")");
  if (!map.position.allFinite()) throw InputError(where, "info.pose.position", "must be finite");
  const Eigen::Quaterniond q = map.orientation;
  if (!q.coeffs().allFinite() || q.norm() < 1e-9 ||
      q.normalized().angularDistance(Eigen::Quaterniond::Identity()) > 1e-6)
    throw InputError(
        where, "info.pose.orientation",
        "grid map is rotated in its frame (quaternion x, y, z, w = " + std::to_string(q.x()) +
            ", " + std::to_string(q.y()) + ", " + std::to_string(q.z()) + ", " +
            std::to_string(q.w()) + "); only axis-aligned maps are supported");

  const size_t index = static_cast<size_t>(it - map.layers.begin());
  const RosGridMap::Layer& data = map.data[index];
  const std::string field = "data[" + std::to_string(index) + "]";
  if (data.dim_labels.size() != 2 || data.dim_sizes.size() != 2 || data.dim_strides.size() != 2)
    throw InputError(where, field + ".layout.dim",
                     "layer '" + layer + "' has " + std::to_string(data.dim_labels.size()) +
                         " dimensions; a grid map layer has 2");
  // grid_map_ros writes Eigen's column-major storage: dim[0] "column_index"
  // (outer), dim[1] "row_index" (inner). A row-major layer names them the
  // other way round.
  bool column_major;
  if (data.dim_labels[0] == "column_index" && data.dim_labels[1] == "row_index")
    column_major = true;
  else if (data.dim_labels[0] == "row_index" && data.dim_labels[1] == "column_index")
    column_major = false;
  else
    throw InputError(where, field + ".layout.dim",
                     "labels '" + data.dim_labels[0] + "', '" + data.dim_labels[1] +
                         "' are not grid_map's 'column_index' / 'row_index'");
  const uint64_t outer = data.dim_sizes[0], inner = data.dim_sizes[1];
  const uint64_t stride = data.dim_strides[1];
  const uint64_t rows = column_major ? inner : outer;  // along the map's x
  const uint64_t cols = column_major ? outer : inner;  // along the map's y
  if (rows == 0 || cols == 0 || rows > 100000 || cols > 100000)
    throw InputError(where, field + ".layout.dim",
                     "layer size " + std::to_string(rows) + " x " + std::to_string(cols) +
                         " cells is empty or too large");
  if (stride < inner)
    throw InputError(where, field + ".layout.dim",
                     "dim[1].stride " + std::to_string(stride) + " is less than dim[1].size " +
                         std::to_string(inner));
  if (data.data.size() < data.data_offset + (outer - 1) * stride + inner)
    throw InputError(where, field + ".data",
                     std::to_string(data.data.size()) + " values are too few for " +
                         std::to_string(rows) + " x " + std::to_string(cols) + " cells at offset " +
                         std::to_string(data.data_offset));
  const auto length_mismatch = [&](double length, uint64_t n) {
    return !(std::abs(length - static_cast<double>(n) * map.resolution) <= 1e-3 * map.resolution);
  };
  if (length_mismatch(map.length_x, rows) || length_mismatch(map.length_y, cols))
    throw InputError(where, "info.length_x",
                     "lengths " + std::to_string(map.length_x) + " x " +
                         std::to_string(map.length_y) + " m do not match " + std::to_string(rows) +
                         " x " + std::to_string(cols) + " cells of " +
                         std::to_string(map.resolution) + " m");
  if (map.outer_start_index >= rows || map.inner_start_index >= cols)
    throw InputError(where, "outer_start_index",
                     "circular buffer start (" + std::to_string(map.outer_start_index) + ", " +
                         std::to_string(map.inner_start_index) + ") lies outside the " +
                         std::to_string(rows) + " x " + std::to_string(cols) + " cells");

  ElevationMap out;
  out.resolution = map.resolution;
  out.width = static_cast<int>(rows);
  out.height = static_cast<int>(cols);
  // Cell (r, c) of the unwrapped map is centred at
  // position + length / 2 - resolution * (r + 1/2, c + 1/2); ix = rows-1-r, iy = cols-1-c.
  out.origin = map.position.head<2>() + 0.5 * Eigen::Vector2d(map.length_x, map.length_y) -
               map.resolution * Eigen::Vector2d(static_cast<double>(rows) - 0.5,
                                                static_cast<double>(cols) - 0.5);
  out.data.assign(rows * cols, std::numeric_limits<double>::quiet_NaN());
  for (uint64_t r = 0; r < rows; ++r) {
    const uint64_t buffer_r = (r + map.outer_start_index) % rows;
    for (uint64_t c = 0; c < cols; ++c) {
      const uint64_t buffer_c = (c + map.inner_start_index) % cols;
      const uint64_t o = column_major ? buffer_c : buffer_r;
      const uint64_t i = column_major ? buffer_r : buffer_c;
      const double h = data.data[data.data_offset + o * stride + i];
      const int ix = static_cast<int>(rows - 1 - r), iy = static_cast<int>(cols - 1 - c);
      if (std::isfinite(h)) out.At(ix, iy) = h;
    }
  }
  return out;
}

ElevationMap ElevationFromHeightMap(const RosHeightMap& map, const std::string& where) {
  if (!(map.resolution > 0) || !std::isfinite(map.resolution))
    throw InputError(
        where, "resolution",
        "must be a positive number of metres (got " + std::to_string(map.resolution) + ")");
  if (map.width == 0 || map.height == 0 || map.width > 100000 || map.height > 100000)
    throw InputError(where, "width",
                     "map size " + std::to_string(map.width) + " x " + std::to_string(map.height) +
                         " cells is empty or too large");
  if (map.data.size() != uint64_t{map.width} * map.height)
    throw InputError(where, "data",
                     "length " + std::to_string(map.data.size()) + " != width x height = " +
                         std::to_string(uint64_t{map.width} * map.height));
  if (!std::isfinite(map.origin[0]) || !std::isfinite(map.origin[1]))
    throw InputError(where, "origin", "must be two finite numbers");
  ElevationMap out;
  out.resolution = map.resolution;
  out.width = static_cast<int>(map.width);
  out.height = static_cast<int>(map.height);
  out.origin = Eigen::Vector2d(map.origin[0], map.origin[1]) +
               Eigen::Vector2d::Constant(0.5 * static_cast<double>(map.resolution));
  out.data.resize(map.data.size());
  for (size_t i = 0; i < map.data.size(); ++i) {
    const float h = map.data[i];
    out.data[i] = std::isfinite(h) && std::abs(h) < 1e6f ? static_cast<double>(h)
                                                         : std::numeric_limits<double>::quiet_NaN();
  }
  return out;
}

RosImage MatToImage(const cv::Mat& mat, const RosHeader& header, bool as_rgb8) {
  if (mat.empty()) throw InputError("image", "size", "image is empty");
  RosImage image;
  image.header = header;
  // `src` must not share `mat`'s pixels: cvtColor would write into them.
  cv::Mat src = mat;
  switch (mat.type()) {
    case CV_8UC3:
      image.encoding = as_rgb8 ? "rgb8" : "bgr8";
      if (as_rgb8) {
        src = cv::Mat();
        cv::cvtColor(mat, src, cv::COLOR_BGR2RGB);
      }
      break;
    case CV_8UC1:
      image.encoding = "mono8";
      break;
    case CV_16UC1:
      image.encoding = "16UC1";
      break;
    case CV_32FC1:
      image.encoding = "32FC1";
      break;
    default:
      throw InputError("image", "type",
                       "OpenCV type " + std::to_string(mat.type()) +
                           " has no ROS image encoding here (CV_8UC3, CV_8UC1, CV_16UC1, "
                           "CV_32FC1)");
  }
  image.height = static_cast<uint32_t>(src.rows);
  image.width = static_cast<uint32_t>(src.cols);
  image.is_bigendian = HostIsBigEndian();
  const size_t row_bytes = static_cast<size_t>(src.cols) * src.elemSize();
  image.step = static_cast<uint32_t>(row_bytes);
  image.data.resize(row_bytes * static_cast<size_t>(src.rows));
  for (int row = 0; row < src.rows; ++row)
    std::memcpy(image.data.data() + static_cast<size_t>(row) * row_bytes, src.ptr(row), row_bytes);
  return image;
}

const std::string& Ros2MsgDefinition(const std::string& type) {
  static const std::map<std::string, std::string> full = [] {
    std::map<std::string, std::string> m;
    for (const auto& [name, text] : MsgTexts()) m[name] = FullText(name);
    return m;
  }();
  const auto it = full.find(ShortName(type));
  if (it == full.end())
    throw std::out_of_range("no ROS 2 message definition for type '" + type + "'");
  return it->second;
}

}  // namespace oanbv::bag
