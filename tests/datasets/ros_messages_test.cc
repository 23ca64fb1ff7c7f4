// The ROS 2 messages of the bag importer. The decoders read bytes written by
// an independent serializer (@foxglove/rosmsg2-serialization, driven by
// tests/bag/write_message_fixtures.mjs from our own Ros2MsgDefinition texts
// parsed by @foxglove/rosmsg) and every field is compared with the values it
// was given; our encoder must then write the same bytes. The conversions
// are tested on messages built here with known answers.
#include "datasets/bag/ros_messages.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/geometry/error.h"
#include "datasets/bag/cdr.h"
#include "tests/test_util.h"

namespace oanbv::bag {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Bytes = std::vector<uint8_t>;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---- every field of a decoded message, in the shape of the ROS message ----

json TimeJson(TimeNs ns) {
  int64_t sec = ns / 1000000000, nanosec = ns % 1000000000;
  if (nanosec < 0) {
    nanosec += 1000000000;
    --sec;
  }
  return {{"sec", sec}, {"nanosec", nanosec}};
}
json HeaderJson(const RosHeader& h) {
  return {{"stamp", TimeJson(h.stamp_ns)}, {"frame_id", h.frame_id}};
}
json XyzJson(const Eigen::Vector3d& v) { return {{"x", v.x()}, {"y", v.y()}, {"z", v.z()}}; }
json QuaternionJson(const Eigen::Quaterniond& q) {
  return {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}};
}
json PoseJson(const Eigen::Vector3d& p, const Eigen::Quaterniond& q) {
  return {{"position", XyzJson(p)}, {"orientation", QuaternionJson(q)}};
}

json ToJson(const RosImage& m) {
  return {{"header", HeaderJson(m.header)},
          {"height", m.height},
          {"width", m.width},
          {"encoding", m.encoding},
          {"is_bigendian", m.is_bigendian ? 1 : 0},
          {"step", m.step},
          {"data", m.data}};
}
json ToJson(const RosCompressedImage& m) {
  return {{"header", HeaderJson(m.header)}, {"format", m.format}, {"data", m.data}};
}
json ToJson(const RosCameraInfo& m) {
  return {{"header", HeaderJson(m.header)},
          {"height", m.height},
          {"width", m.width},
          {"distortion_model", m.distortion_model},
          {"d", m.d},
          {"k", m.k},
          {"r", m.r},
          {"p", m.p},
          {"binning_x", m.binning_x},
          {"binning_y", m.binning_y},
          {"roi",
           {{"x_offset", m.roi_x_offset},
            {"y_offset", m.roi_y_offset},
            {"height", m.roi_height},
            {"width", m.roi_width},
            {"do_rectify", m.roi_do_rectify}}}};
}
json ToJson(const RosPointCloud2& m) {
  json fields = json::array();
  for (const RosPointField& f : m.fields)
    fields.push_back(
        {{"name", f.name}, {"offset", f.offset}, {"datatype", f.datatype}, {"count", f.count}});
  return {{"header", HeaderJson(m.header)},
          {"height", m.height},
          {"width", m.width},
          {"fields", fields},
          {"is_bigendian", m.is_bigendian},
          {"point_step", m.point_step},
          {"row_step", m.row_step},
          {"data", m.data},
          {"is_dense", m.is_dense}};
}
json ToJson(const RosTfMessage& m) {
  json transforms = json::array();
  for (const RosTransform& t : m.transforms)
    transforms.push_back(
        {{"header", HeaderJson(t.header)},
         {"child_frame_id", t.child_frame_id},
         {"transform",
          {{"translation", XyzJson(t.translation)}, {"rotation", QuaternionJson(t.rotation)}}}});
  return {{"transforms", transforms}};
}
json ToJson(const RosGridMap& m) {
  json data = json::array();
  for (const RosGridMap::Layer& l : m.data) {
    json dim = json::array();
    for (size_t d = 0; d < l.dim_labels.size(); ++d)
      dim.push_back(
          {{"label", l.dim_labels[d]}, {"size", l.dim_sizes[d]}, {"stride", l.dim_strides[d]}});
    data.push_back({{"layout", {{"dim", dim}, {"data_offset", l.data_offset}}}, {"data", l.data}});
  }
  return {{"header", HeaderJson(m.header)},
          {"info",
           {{"resolution", m.resolution},
            {"length_x", m.length_x},
            {"length_y", m.length_y},
            {"pose", PoseJson(m.position, m.orientation)}}},
          {"layers", m.layers},
          {"basic_layers", m.basic_layers},
          {"data", data},
          {"outer_start_index", m.outer_start_index},
          {"inner_start_index", m.inner_start_index}};
}
json ToJson(const RosHeightMap& m) {
  return {{"stamp", m.stamp}, {"frame_id", m.frame_id}, {"resolution", m.resolution},
          {"width", m.width}, {"height", m.height},     {"origin", m.origin},
          {"data", m.data}};
}
json StringJson(const std::string& s) { return {{"data", s}}; }
json ToJson(const RosDetection2DArray& m) {
  json detections = json::array();
  for (const RosDetection2D& d : m.detections) {
    json results = json::array();
    for (const RosDetection2D::Hypothesis& h : d.results)
      results.push_back(
          {{"hypothesis", {{"class_id", h.class_id}, {"score", h.score}}},
           {"pose",
            {{"pose", PoseJson(h.position, h.orientation)}, {"covariance", h.covariance}}}});
    detections.push_back(
        {{"header", HeaderJson(d.header)},
         {"results", results},
         {"bbox",
          {{"center", {{"position", {{"x", d.center_x}, {"y", d.center_y}}}, {"theta", d.theta}}},
           {"size_x", d.size_x},
           {"size_y", d.size_y}}},
         {"id", d.id}});
  }
  return {{"header", HeaderJson(m.header)}, {"detections", detections}};
}

// Decode -> JSON, and decode -> encode, for each type by its ROS name.
struct Codec {
  std::function<json(const Bytes&, const std::string&)> decode;
  std::function<Bytes(const Bytes&)> reencode;
};
template <typename Decode, typename Encode, typename ToJsonFn>
Codec MakeCodec(Decode decode, Encode encode, ToJsonFn to_json) {
  return {[=](const Bytes& b, const std::string& where) {
            return to_json(decode(b.data(), b.size(), where));
          },
          [=](const Bytes& b) { return encode(decode(b.data(), b.size(), "reencode")); }};
}
const std::map<std::string, Codec>& Codecs() {
  static const std::map<std::string, Codec> codecs = {
      {"sensor_msgs/msg/Image",
       MakeCodec(DecodeImage, EncodeImage, [](const RosImage& m) { return ToJson(m); })},
      {"sensor_msgs/msg/CompressedImage",
       MakeCodec(DecodeCompressedImage, EncodeCompressedImage,
                 [](const RosCompressedImage& m) { return ToJson(m); })},
      {"sensor_msgs/msg/CameraInfo", MakeCodec(DecodeCameraInfo, EncodeCameraInfo,
                                               [](const RosCameraInfo& m) { return ToJson(m); })},
      {"sensor_msgs/msg/PointCloud2", MakeCodec(DecodePointCloud2, EncodePointCloud2,
                                                [](const RosPointCloud2& m) { return ToJson(m); })},
      {"tf2_msgs/msg/TFMessage", MakeCodec(DecodeTfMessage, EncodeTfMessage,
                                           [](const RosTfMessage& m) { return ToJson(m); })},
      {"grid_map_msgs/msg/GridMap",
       MakeCodec(DecodeGridMap, EncodeGridMap, [](const RosGridMap& m) { return ToJson(m); })},
      {"unitree_go/msg/HeightMap", MakeCodec(DecodeHeightMap, EncodeHeightMap,
                                             [](const RosHeightMap& m) { return ToJson(m); })},
      {"std_msgs/msg/String",
       MakeCodec(DecodeString, EncodeString, [](const std::string& s) { return StringJson(s); })},
      {"vision_msgs/msg/Detection2DArray",
       MakeCodec(DecodeDetection2DArray, EncodeDetection2DArray,
                 [](const RosDetection2DArray& m) { return ToJson(m); })},
  };
  return codecs;
}

Bytes ReadBytes(const std::string& path) {
  const std::string s = test::ReadText(path);
  return Bytes(s.begin(), s.end());
}

// ---- the fixtures written by the Foxglove serializer ----------------------

class RosMessagesFixtures : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    problem_.clear();
    missing_ = false;
    const std::string node = OANBV_NODE;
    const fs::path modules = fs::path(test::SourceDir()) / "node_modules" / "@foxglove";
    if (node.empty() || !fs::exists(node)) {
      missing_ = true;
      problem_ = "node was not found when CMake configured (OANBV_NODE='" + node + "')";
      return;
    }
    for (const char* package : {"rosmsg", "rosmsg2-serialization", "cdr"}) {
      if (!fs::exists(modules / package / "package.json")) {
        missing_ = true;
        problem_ = "npm package @foxglove/" + std::string(package) + " is not installed under " +
                   modules.string() + " (run npm ci in the source tree)";
        return;
      }
    }
    dir_ = test::TempDir("ros_message_fixtures");
    json definitions;
    for (const auto& [type, codec] : Codecs()) definitions[type] = Ros2MsgDefinition(type);
    test::WriteText(dir_ + "/definitions.json", definitions.dump(1));
    const std::string script = test::SourceDir() + "/tests/bag/write_message_fixtures.mjs";
    const std::string cmd = "'" + node + "' '" + script + "' '" + dir_ + "/definitions.json' '" +
                            dir_ + "' >'" + dir_ + "/node.log' 2>&1";
    const int status = std::system(cmd.c_str());
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      problem_ = "the fixture writer failed (" + cmd + "):\n" + test::ReadText(dir_ + "/node.log");
      return;
    }
    fixtures_ = json::parse(test::ReadText(dir_ + "/fixtures.json")).at("fixtures");
  }

  void SetUp() override {
    if (problem_.empty()) {
      // A test that loops over no fixture would pass without testing.
      ASSERT_GE(fixtures_.size(), 9u) << "the fixture writer wrote too few messages in " << dir_;
      return;
    }
    const char* ci = std::getenv("CI");
    if (missing_ && !(ci && std::string(ci) == "true"))
      GTEST_SKIP() << problem_ << "; CI=true makes this a failure";
    FAIL() << problem_;
  }

  static Bytes FixtureBytes(const json& f) {
    return ReadBytes(dir_ + "/" + f.at("file").get<std::string>());
  }
  static std::string Where(const json& f) {
    return f.at("name").get<std::string>() + " (" + f.at("endian").get<std::string>() + ")";
  }

  static inline std::string dir_, problem_;
  static inline bool missing_ = false;
  static inline json fixtures_;
};

TEST_F(RosMessagesFixtures, EveryTypeInBothEndiannesses) {
  std::map<std::string, std::set<std::string>> endians;
  for (const json& f : fixtures_) endians[f.at("type")].insert(f.at("endian").get<std::string>());
  for (const auto& [type, codec] : Codecs())
    EXPECT_EQ(endians[type], (std::set<std::string>{"le", "be"})) << type;
  for (const json& f : fixtures_) {
    const Bytes bytes = FixtureBytes(f);
    ASSERT_GE(bytes.size(), 4u);
    EXPECT_EQ(bytes[1], f.at("endian") == "le" ? 0x01 : 0x00) << Where(f);
  }
}

TEST_F(RosMessagesFixtures, DecodersReadEveryFieldFoxgloveWrote) {
  for (const json& f : fixtures_) {
    const Bytes bytes = FixtureBytes(f);
    const json decoded = Codecs().at(f.at("type")).decode(bytes, Where(f));
    EXPECT_EQ(decoded, f.at("message"))
        << Where(f) << "\ndecoded:  " << decoded.dump() << "\nexpected: " << f.at("message").dump();
  }
}

TEST_F(RosMessagesFixtures, EncodersWriteFoxglovesBytes) {
  for (const json& f : fixtures_) {
    if (f.at("endian") != "le") continue;  // our encoders write little-endian
    const Bytes bytes = FixtureBytes(f);
    EXPECT_EQ(Codecs().at(f.at("type")).reencode(bytes), bytes) << Where(f);
  }
}

TEST_F(RosMessagesFixtures, EncoderThenDecoderRoundTrips) {
  for (const json& f : fixtures_) {
    const Codec& codec = Codecs().at(f.at("type"));
    const Bytes ours = codec.reencode(FixtureBytes(f));
    EXPECT_EQ(codec.decode(ours, Where(f)), f.at("message")) << Where(f);
  }
}

TEST_F(RosMessagesFixtures, EveryTruncationThrowsInputError) {
  for (const json& f : fixtures_) {
    const Bytes bytes = FixtureBytes(f);
    const Codec& codec = Codecs().at(f.at("type"));
    for (size_t n = 0; n < bytes.size(); ++n) {
      const Bytes prefix(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(n));
      EXPECT_THROW(codec.decode(prefix, Where(f)), InputError)
          << Where(f) << ": " << n << " of " << bytes.size() << " bytes";
    }
  }
}

// ---- hand-made malformed messages -------------------------------------------

TEST(RosMessagesDecode, ErrorsNameTheTopicAndTheField) {
  RosCameraInfo info;
  info.header.frame_id = "cam";
  info.d = {0, 0, 0, 0, 0};
  Bytes bytes = EncodeCameraInfo(info);
  bytes.resize(bytes.size() - 100);  // inside p
  try {
    DecodeCameraInfo(bytes.data(), bytes.size(), "/camera/camera_info");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "/camera/camera_info");
    EXPECT_EQ(e.field(), "p");
  }
}

TEST(RosMessagesDecode, AHugeCountIsRefused) {
  CdrWriter w;
  w.SequenceLength(0xffffffffu);  // transforms
  w.U32(0);
  const Bytes bytes = w.Take();
  try {
    DecodeTfMessage(bytes.data(), bytes.size(), "/tf");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "transforms");
  }
}

TEST(RosMessagesDecode, NestedFieldNamesCarryTheIndex) {
  RosTfMessage tf;
  tf.transforms.resize(3);
  tf.transforms[2].child_frame_id = "camera";
  Bytes bytes = EncodeTfMessage(tf);
  bytes.resize(bytes.size() - 10);
  try {
    DecodeTfMessage(bytes.data(), bytes.size(), "/tf");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "transforms[2].transform.rotation.z");
  }
}

// ---- definitions -------------------------------------------------------------

TEST(RosMessagesDefinition, IsRosbag2sConcatenation) {
  const std::string bar(80, '=');
  EXPECT_EQ(Ros2MsgDefinition("sensor_msgs/msg/Image"),
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
            "uint8 is_bigendian\nuint32 step\nuint8[] data\n\n" +
                bar + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\n" +
                bar + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n");
  EXPECT_EQ(&Ros2MsgDefinition("sensor_msgs/Image"), &Ros2MsgDefinition("sensor_msgs/msg/Image"));
  // Each dependency once, even when two fields need it.
  const std::string& detections = Ros2MsgDefinition("vision_msgs/msg/Detection2DArray");
  size_t headers = 0;
  for (size_t at = 0; (at = detections.find("MSG: std_msgs/Header\n", at)) != std::string::npos;
       ++at)
    ++headers;
  EXPECT_EQ(headers, 1u);
  for (const char* dep :
       {"MSG: vision_msgs/Detection2D\n", "MSG: geometry_msgs/PoseWithCovariance\n",
        "MSG: vision_msgs/Point2D\n", "MSG: geometry_msgs/Quaternion\n"})
    EXPECT_NE(detections.find(dep), std::string::npos) << dep;
  EXPECT_THROW(Ros2MsgDefinition("sensor_msgs/msg/Imu"), std::out_of_range);
}

// ---- conversions: images ----------------------------------------------------

RosImage Image(uint32_t width, uint32_t height, const std::string& encoding, uint32_t step,
               Bytes data, bool big_endian = false) {
  RosImage m;
  m.width = width;
  m.height = height;
  m.encoding = encoding;
  m.step = step;
  m.data = std::move(data);
  m.is_bigendian = big_endian;
  return m;
}

TEST(RosMessagesImage, Rgb8AndBgr8BecomeBgr) {
  const Bytes px = {10, 20, 30, 40, 50, 60, 1, 2, 3, 4, 5, 6};
  const cv::Mat rgb = ImageToMat(Image(2, 2, "rgb8", 6, px), "t");
  ASSERT_EQ(rgb.type(), CV_8UC3);
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(30, 20, 10));
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 1), cv::Vec3b(60, 50, 40));
  EXPECT_EQ(rgb.at<cv::Vec3b>(1, 0), cv::Vec3b(3, 2, 1));
  EXPECT_EQ(rgb.at<cv::Vec3b>(1, 1), cv::Vec3b(6, 5, 4));
  const cv::Mat bgr = ImageToMat(Image(2, 2, "bgr8", 6, px), "t");
  EXPECT_EQ(bgr.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(bgr.at<cv::Vec3b>(1, 1), cv::Vec3b(4, 5, 6));
}

TEST(RosMessagesImage, Mono8AndPaddedRows) {
  // step 4 for 3 pixels: the padding byte (99) is not a pixel.
  const cv::Mat m = ImageToMat(Image(3, 2, "mono8", 4, {1, 2, 3, 99, 4, 5, 6, 99}), "t");
  ASSERT_EQ(m.type(), CV_8UC1);
  EXPECT_EQ(m.at<uint8_t>(0, 2), 3);
  EXPECT_EQ(m.at<uint8_t>(1, 0), 4);
  EXPECT_EQ(m.at<uint8_t>(1, 2), 6);
}

TEST(RosMessagesImage, Depth16BothEndiannesses) {
  const cv::Mat le = ImageToMat(Image(2, 1, "16UC1", 4, {0x34, 0x12, 0xe8, 0x03}), "t");
  ASSERT_EQ(le.type(), CV_16UC1);
  EXPECT_EQ(le.at<uint16_t>(0, 0), 0x1234);
  EXPECT_EQ(le.at<uint16_t>(0, 1), 1000);
  const cv::Mat be = ImageToMat(Image(2, 1, "16UC1", 4, {0x12, 0x34, 0x03, 0xe8}, true), "t");
  EXPECT_EQ(be.at<uint16_t>(0, 0), 0x1234);
  EXPECT_EQ(be.at<uint16_t>(0, 1), 1000);
}

TEST(RosMessagesImage, Float32BothEndiannesses) {
  Bytes le(8), be(8);
  const float values[2] = {1.25f, -0.5f};
  std::memcpy(le.data(), values, 8);
  for (int i = 0; i < 2; ++i)
    for (int b = 0; b < 4; ++b) be[i * 4 + b] = le[i * 4 + 3 - b];
  for (const auto& [data, big] : {std::pair{le, false}, std::pair{be, true}}) {
    const cv::Mat m = ImageToMat(Image(1, 2, "32FC1", 4, data, big), "t");
    ASSERT_EQ(m.type(), CV_32FC1);
    EXPECT_EQ(m.at<float>(0, 0), 1.25f);
    EXPECT_EQ(m.at<float>(1, 0), -0.5f);
  }
}

TEST(RosMessagesImage, RefusesWhatItCannotRepresent) {
  auto field_of = [](const RosImage& image) {
    try {
      ImageToMat(image, "/camera/image_raw");
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), "/camera/image_raw");
      return e.field();
    }
    return std::string("accepted");
  };
  EXPECT_EQ(field_of(Image(3, 1, "rgb8", 8, Bytes(8))), "step");  // 3 px need 9 bytes
  EXPECT_EQ(field_of(Image(2, 2, "16UC1", 4, Bytes(7))), "data");
  EXPECT_EQ(field_of(Image(1, 1, "yuv422", 2, Bytes(2))), "encoding");
  EXPECT_EQ(field_of(Image(0, 0, "mono8", 0, Bytes())), "width");
}

TEST(RosMessagesImage, MatToImageRoundTrips) {
  cv::Mat bgr(2, 3, CV_8UC3);
  for (int i = 0; i < 18; ++i) bgr.data[i] = static_cast<uint8_t>(i * 11);
  const RosImage rgb8 = MatToImage(bgr, RosHeader{42, "cam"});
  EXPECT_EQ(rgb8.encoding, "rgb8");
  EXPECT_EQ(rgb8.step, 9u);
  EXPECT_EQ(rgb8.data[0], bgr.data[2]);  // R first
  EXPECT_EQ(rgb8.header.frame_id, "cam");
  EXPECT_EQ(cv::norm(ImageToMat(rgb8, "t"), bgr, cv::NORM_INF), 0);
  EXPECT_EQ(MatToImage(bgr, {}, false).encoding, "bgr8");
  EXPECT_EQ(cv::norm(ImageToMat(MatToImage(bgr, {}, false), "t"), bgr, cv::NORM_INF), 0);

  cv::Mat depth(2, 2, CV_16UC1);
  depth.at<uint16_t>(0, 0) = 1;
  depth.at<uint16_t>(0, 1) = 65535;
  depth.at<uint16_t>(1, 0) = 300;
  depth.at<uint16_t>(1, 1) = 0;
  const RosImage d = MatToImage(depth, {});
  EXPECT_EQ(d.encoding, "16UC1");
  // Through the wire as well.
  const Bytes wire = EncodeImage(d);
  const cv::Mat back = ImageToMat(DecodeImage(wire.data(), wire.size(), "t"), "t");
  EXPECT_EQ(cv::norm(back, depth, cv::NORM_INF), 0);

  cv::Mat metres(1, 2, CV_32FC1);
  metres.at<float>(0, 0) = 2.5f;
  metres.at<float>(0, 1) = NAN;
  const cv::Mat f = ImageToMat(MatToImage(metres, {}), "t");
  EXPECT_EQ(f.at<float>(0, 0), 2.5f);
  EXPECT_TRUE(std::isnan(f.at<float>(0, 1)));
  EXPECT_EQ(MatToImage(cv::Mat(1, 1, CV_8UC1, cv::Scalar(7)), {}).encoding, "mono8");
  EXPECT_THROW(MatToImage(cv::Mat(1, 1, CV_64FC1), {}), InputError);
}

TEST(RosMessagesImage, CompressedPngAndJpeg) {
  cv::Mat bgr(4, 5, CV_8UC3);
  for (int i = 0; i < bgr.rows * bgr.cols * 3; ++i) bgr.data[i] = static_cast<uint8_t>(i * 7);
  RosCompressedImage png;
  png.format = "bgr8; png compressed bgr8";
  cv::imencode(".png", bgr, png.data);
  EXPECT_EQ(cv::norm(CompressedImageToMat(png, "t"), bgr, cv::NORM_INF), 0);

  cv::Mat grey(3, 3, CV_8UC1, cv::Scalar(77));
  grey.at<uint8_t>(1, 1) = 200;
  RosCompressedImage grey_png;
  grey_png.format = "png";
  cv::imencode(".png", grey, grey_png.data);
  const cv::Mat g = CompressedImageToMat(grey_png, "t");
  ASSERT_EQ(g.type(), CV_8UC1);
  EXPECT_EQ(cv::norm(g, grey, cv::NORM_INF), 0);

  // A flat colour survives JPEG to within a grey level or two.
  const cv::Mat flat(16, 16, CV_8UC3, cv::Scalar(40, 120, 200));
  RosCompressedImage jpeg;
  jpeg.format = "jpeg";
  cv::imencode(".jpg", flat, jpeg.data, {cv::IMWRITE_JPEG_QUALITY, 95});
  const cv::Mat j = CompressedImageToMat(jpeg, "t");
  ASSERT_EQ(j.type(), CV_8UC3);
  EXPECT_LE(cv::norm(j, flat, cv::NORM_INF), 3);

  RosCompressedImage junk;
  junk.format = "jpeg";
  junk.data = {1, 2, 3, 4};
  EXPECT_THROW(CompressedImageToMat(junk, "t"), InputError);
  junk.format = "tiff";
  EXPECT_THROW(CompressedImageToMat(junk, "t"), InputError);
}

TEST(RosMessagesImage, CompressedDepthSkipsItsConfigHeader) {
  cv::Mat depth(3, 4, CV_16UC1);
  for (int i = 0; i < 12; ++i) depth.at<uint16_t>(i / 4, i % 4) = static_cast<uint16_t>(i * 5000);
  RosCompressedImage m;
  m.format = "16UC1; compressedDepth png";
  // ConfigHeader {int32 format; float32 depthParam[2]}: values a 16UC1
  // depth does not use, which must not leak into the image.
  m.data.resize(12, 0xab);
  Bytes png;
  cv::imencode(".png", depth, png);
  m.data.insert(m.data.end(), png.begin(), png.end());
  const cv::Mat out = CompressedImageToMat(m, "t");
  ASSERT_EQ(out.type(), CV_16UC1);
  EXPECT_EQ(cv::norm(out, depth, cv::NORM_INF), 0);
  m.format = "16UC1; compressedDepth";  // the older format string
  EXPECT_EQ(cv::norm(CompressedImageToMat(m, "t"), depth, cv::NORM_INF), 0);

  m.format = "32FC1; compressedDepth png";
  EXPECT_THROW(CompressedImageToMat(m, "t"), InputError);
  m.format = "16UC1; compressedDepth rvl";
  EXPECT_THROW(CompressedImageToMat(m, "t"), InputError);
  m.format = "16UC1; compressedDepth png";
  m.data.resize(12);
  EXPECT_THROW(CompressedImageToMat(m, "t"), InputError);
}

TEST(RosMessagesImage, DepthToMillimetres) {
  cv::Mat m(1, 6, CV_32FC1);
  const float values[6] = {1.2345f, NAN, -1.0f, 0.0f, 70.0f, 65.535f};
  for (int i = 0; i < 6; ++i) m.at<float>(0, i) = values[i];
  const cv::Mat mm = DepthToMillimetres(m, "t");
  ASSERT_EQ(mm.type(), CV_16UC1);
  const uint16_t expected[6] = {1235, 0, 0, 0, 0, 65535};
  for (int i = 0; i < 6; ++i) EXPECT_EQ(mm.at<uint16_t>(0, i), expected[i]) << i;
  cv::Mat u16(1, 1, CV_16UC1, cv::Scalar(1234));
  EXPECT_EQ(DepthToMillimetres(u16, "t").at<uint16_t>(0, 0), 1234);
  EXPECT_THROW(DepthToMillimetres(cv::Mat(1, 1, CV_8UC3), "t"), InputError);
}

// ---- conversions: camera info ---------------------------------------------

RosCameraInfo Info() {
  RosCameraInfo info;
  info.width = 640;
  info.height = 480;
  info.distortion_model = "plumb_bob";
  info.d = {0, 0, 0, 0, 0};
  info.k = {615, 0, 320.5, 0, 616, 240.25, 0, 0, 1};
  return info;
}

TEST(RosMessagesCamera, FromInfo) {
  const PinholeCamera c = CameraFromInfo(Info(), "t");
  EXPECT_EQ(c.width, 640);
  EXPECT_EQ(c.height, 480);
  EXPECT_EQ(c.fx, 615);
  EXPECT_EQ(c.fy, 616);
  EXPECT_EQ(c.cx, 320.5);
  EXPECT_EQ(c.cy, 240.25);
  RosCameraInfo no_d = Info();
  no_d.d.clear();
  no_d.distortion_model.clear();
  EXPECT_NO_THROW(CameraFromInfo(no_d, "t"));
}

TEST(RosMessagesCamera, DistortionIsRefusedWithTheFix) {
  RosCameraInfo info = Info();
  info.d[0] = 0.12;
  try {
    CameraFromInfo(info, "/camera/color/camera_info");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "d");
    const std::string what = e.what();
    EXPECT_NE(what.find("image_rect_raw"), std::string::npos) << what;
    EXPECT_NE(what.find("aligned_depth_to_color"), std::string::npos) << what;
  }
}

TEST(RosMessagesCamera, RefusesAnInvalidPinhole) {
  auto field_of = [](const RosCameraInfo& info) {
    try {
      CameraFromInfo(info, "t");
    } catch (const InputError& e) {
      return e.field();
    }
    return std::string("accepted");
  };
  RosCameraInfo skew = Info();
  skew.k[1] = 0.5;
  EXPECT_EQ(field_of(skew), "k");
  RosCameraInfo negative = Info();
  negative.k[0] = -615;
  EXPECT_EQ(field_of(negative), "k");
  RosCameraInfo zero = Info();
  zero.k = {};
  EXPECT_EQ(field_of(zero), "k");
  RosCameraInfo outside = Info();
  outside.k[2] = 900;
  EXPECT_EQ(field_of(outside), "k");
  RosCameraInfo no_size = Info();
  no_size.width = 0;
  EXPECT_EQ(field_of(no_size), "width");
  RosCameraInfo binned = Info();
  binned.binning_x = 2;
  EXPECT_EQ(field_of(binned), "binning_x");
  RosCameraInfo roi = Info();
  roi.roi_width = 100;
  roi.roi_height = 100;
  EXPECT_EQ(field_of(roi), "roi");
}

// ---- conversions: point clouds --------------------------------------------

// A cloud of (x, y, z, intensity) float32 points, or with `fields`
// replaced; rows padded by `row_padding` bytes.
RosPointCloud2 Cloud(const std::vector<std::array<float, 4>>& points, uint32_t width,
                     uint32_t height, bool big_endian, uint32_t row_padding = 0) {
  RosPointCloud2 c;
  c.width = width;
  c.height = height;
  c.fields = {{"x", 0, 7, 1}, {"y", 4, 7, 1}, {"z", 8, 7, 1}, {"intensity", 12, 7, 1}};
  c.point_step = 16;
  c.row_step = width * 16 + row_padding;
  c.is_bigendian = big_endian;
  c.data.assign(static_cast<size_t>(c.row_step) * height, 0xee);
  for (size_t i = 0; i < points.size(); ++i) {
    uint8_t* p = c.data.data() + (i / width) * c.row_step + (i % width) * 16;
    for (int j = 0; j < 4; ++j) {
      uint8_t b[4];
      std::memcpy(b, &points[i][j], 4);
      if (big_endian) std::reverse(b, b + 4);
      std::memcpy(p + 4 * j, b, 4);
    }
  }
  return c;
}

TEST(RosMessagesPointCloud, UnorganisedSkipsNonFinitePoints) {
  for (const bool big : {false, true}) {
    const RosPointCloud2 c =
        Cloud({{1, 2, 3, 9}, {NAN, 0, 0, 9}, {0, INFINITY, 0, 9}, {-4.5f, 0.25f, 6, 9}}, 4, 1, big);
    const auto xyz = PointCloudXyz(c, "t");
    ASSERT_EQ(xyz.size(), 2u) << (big ? "big" : "little");
    EXPECT_EQ(xyz[0], Eigen::Vector3f(1, 2, 3));
    EXPECT_EQ(xyz[1], Eigen::Vector3f(-4.5f, 0.25f, 6));
  }
}

TEST(RosMessagesPointCloud, OrganisedWithPaddedRows) {
  const RosPointCloud2 c =
      Cloud({{1, 0, 0, 0}, {2, 0, 0, 0}, {NAN, NAN, NAN, 0}, {4, 0, 0, 0}}, 2, 2, true, 5);
  const auto xyz = PointCloudXyz(c, "t");
  ASSERT_EQ(xyz.size(), 3u);
  EXPECT_EQ(xyz[0].x(), 1);
  EXPECT_EQ(xyz[1].x(), 2);
  EXPECT_EQ(xyz[2].x(), 4);
  // Through the wire.
  const Bytes wire = EncodePointCloud2(c);
  EXPECT_EQ(PointCloudXyz(DecodePointCloud2(wire.data(), wire.size(), "t"), "t"), xyz);
}

TEST(RosMessagesPointCloud, RefusesWhatItCannotRead) {
  auto field_of = [](const RosPointCloud2& c) {
    try {
      PointCloudXyz(c, "/points");
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), "/points");
      return std::string(e.field()) + ": " + e.what();
    }
    return std::string("accepted");
  };
  RosPointCloud2 no_z = Cloud({{1, 2, 3, 4}}, 1, 1, false);
  no_z.fields.erase(no_z.fields.begin() + 2);
  EXPECT_NE(field_of(no_z).find("no field 'z'"), std::string::npos) << field_of(no_z);
  RosPointCloud2 doubles = Cloud({{1, 2, 3, 4}}, 1, 1, false);
  doubles.fields[0].datatype = 8;
  EXPECT_EQ(field_of(doubles).rfind("fields", 0), 0u) << field_of(doubles);
  RosPointCloud2 short_data = Cloud({{1, 2, 3, 4}, {1, 2, 3, 4}}, 2, 1, false);
  short_data.data.resize(20);
  EXPECT_EQ(field_of(short_data).rfind("data", 0), 0u) << field_of(short_data);
  RosPointCloud2 short_row = Cloud({{1, 2, 3, 4}, {1, 2, 3, 4}}, 2, 1, false);
  short_row.row_step = 16;
  EXPECT_EQ(field_of(short_row).rfind("row_step", 0), 0u) << field_of(short_row);
  RosPointCloud2 outside = Cloud({{1, 2, 3, 4}}, 1, 1, false);
  outside.fields[2].offset = 14;
  EXPECT_EQ(field_of(outside).rfind("point_step", 0), 0u) << field_of(outside);
}

// ---- conversions: elevation ---------------------------------------------------

// 3 rows (x) x 2 columns (y), 1 m cells, centred at (cx, cy), one layer
// "elevation" in grid_map's column-major layout.
RosGridMap GridMap(const std::vector<float>& column_major, double cx = 0, double cy = 0) {
  RosGridMap m;
  m.header.frame_id = "odom";
  m.resolution = 1.0;
  m.length_x = 3;
  m.length_y = 2;
  m.position = Eigen::Vector3d(cx, cy, 0);
  m.layers = {"elevation"};
  RosGridMap::Layer layer;
  layer.dim_labels = {"column_index", "row_index"};
  layer.dim_sizes = {2, 3};
  layer.dim_strides = {6, 3};
  layer.data = column_major;
  m.data = {layer};
  return m;
}

TEST(RosMessagesGridMap, IndexZeroIsThePlusXPlusYCorner) {
  // Buffer cell (row, col) holds 10 * row + col; row grows towards -x, col
  // towards -y, so (0, 0) sits at the +x, +y corner.
  const RosGridMap m = GridMap({0, 10, 20, 1, 11, 21}, 5, -2);
  const ElevationMap e = ElevationFromGridMap(m, "elevation", "t");
  EXPECT_EQ(e.width, 3);
  EXPECT_EQ(e.height, 2);
  EXPECT_EQ(e.resolution, 1.0);
  // Cell centres x in {4, 5, 6}, y in {-2.5, -1.5}.
  EXPECT_EQ(e.origin, Eigen::Vector2d(4, -2.5));
  EXPECT_EQ(e.At(2, 1), 0);   // (6, -1.5): +x, +y corner = row 0, col 0
  EXPECT_EQ(e.At(0, 1), 20);  // (4, -1.5): row 2, col 0
  EXPECT_EQ(e.At(2, 0), 1);   // (6, -2.5): row 0, col 1
  EXPECT_EQ(e.At(0, 0), 21);  // (4, -2.5): the -x, -y corner
  EXPECT_EQ(e.At(1, 0), 11);
  std::string field, error;
  EXPECT_TRUE(e.IsValid(&field, &error)) << field << ": " << error;
}

TEST(RosMessagesGridMap, CircularBufferStartMapsCellsRight) {
  // Start index (2, 1) on 3 x 2 cells centred at the origin (grid_map:
  // unwrapped = buffer - start, wrapped). Unwrapped row 0, 1, 2 lies at x =
  // 1, 0, -1 and is buffer row 2, 0, 1; unwrapped column 0, 1 lies at y =
  // 0.5, -0.5 and is buffer column 1, 0. So buffer row 0, 1, 2 is x = 0, -1,
  // 1 and buffer column 0, 1 is y = -0.5, 0.5. Each buffer cell holds
  // 10 x + 2 y of where it lies, stored column-major (data[col * 3 + row]):
  //   col 0: -1 -11 9    col 1: 1 -9 11
  // Different outer and inner starts, so swapping them fails, and a start
  // of 2 on 3 rows, so wrapping the wrong way fails.
  RosGridMap m = GridMap({-1, -11, 9, 1, -9, 11});
  m.outer_start_index = 2;
  m.inner_start_index = 1;
  const ElevationMap e = ElevationFromGridMap(m, "elevation", "t");
  EXPECT_EQ(e.origin, Eigen::Vector2d(-1, -0.5));
  for (int ix = 0; ix < e.width; ++ix)
    for (int iy = 0; iy < e.height; ++iy) {
      const Eigen::Vector2d xy = e.CellCentre(ix, iy);
      EXPECT_EQ(e.At(ix, iy), 10 * xy.x() + 2 * xy.y()) << ix << ", " << iy;
    }
  // Through the wire.
  const Bytes wire = EncodeGridMap(m);
  const ElevationMap again =
      ElevationFromGridMap(DecodeGridMap(wire.data(), wire.size(), "t"), "elevation", "t");
  EXPECT_EQ(again.data, e.data);
}

TEST(RosMessagesGridMap, RowMajorLayersAndNaNCells) {
  // The same map as IndexZeroIsThePlusXPlusYCorner stored row-major, a NaN cell.
  RosGridMap m = GridMap({0, 1, 10, 11, 20, NAN});
  m.data[0].dim_labels = {"row_index", "column_index"};
  m.data[0].dim_sizes = {3, 2};
  m.data[0].dim_strides = {6, 2};
  const ElevationMap e = ElevationFromGridMap(m, "elevation", "t");
  EXPECT_EQ(e.At(2, 1), 0);
  EXPECT_EQ(e.At(0, 1), 20);
  EXPECT_EQ(e.At(2, 0), 1);
  EXPECT_TRUE(std::isnan(e.At(0, 0)));
  EXPECT_EQ(e.CountValid(), 5u);
}

TEST(RosMessagesGridMap, PicksTheLayerByName) {
  RosGridMap m = GridMap({1, 1, 1, 1, 1, 1});
  m.layers = {"variance", "elevation"};
  m.data.insert(m.data.begin(), m.data[0]);
  m.data[1].data = {5, 5, 5, 5, 5, 5};
  EXPECT_EQ(ElevationFromGridMap(m, "elevation", "t").At(0, 0), 5);
  EXPECT_EQ(ElevationFromGridMap(m, "variance", "t").At(0, 0), 1);
  try {
    ElevationFromGridMap(m, "traversability", "t");
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "layers");
    EXPECT_NE(std::string(e.what()).find("variance, elevation"), std::string::npos) << e.what();
  }
}

TEST(RosMessagesGridMap, RefusesARotatedOrInconsistentMap) {
  auto field_of = [](const RosGridMap& m) {
    try {
      ElevationFromGridMap(m, "elevation", "/elevation_map");
    } catch (const InputError& e) {
      return e.field();
    }
    return std::string("accepted");
  };
  RosGridMap rotated = GridMap({0, 0, 0, 0, 0, 0});
  rotated.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  EXPECT_EQ(field_of(rotated), "info.pose.orientation");
  RosGridMap flipped = GridMap({0, 0, 0, 0, 0, 0});
  flipped.orientation = Eigen::Quaterniond(-1, 0, 0, 0);  // the identity, as -q
  EXPECT_EQ(field_of(flipped), "accepted");
  RosGridMap few = GridMap({0, 0, 0, 0, 0});
  EXPECT_EQ(field_of(few), "data[0].data");
  RosGridMap length = GridMap({0, 0, 0, 0, 0, 0});
  length.length_x = 4;
  EXPECT_EQ(field_of(length), "info.length_x");
  RosGridMap start = GridMap({0, 0, 0, 0, 0, 0});
  start.outer_start_index = 3;
  EXPECT_EQ(field_of(start), "outer_start_index");
  RosGridMap labels = GridMap({0, 0, 0, 0, 0, 0});
  labels.data[0].dim_labels = {"x", "y"};
  EXPECT_EQ(field_of(labels), "data[0].layout.dim");
  RosGridMap resolution = GridMap({0, 0, 0, 0, 0, 0});
  resolution.resolution = 0;
  EXPECT_EQ(field_of(resolution), "info.resolution");
}

TEST(RosMessagesHeightMap, CellsAndInvalidValues) {
  RosHeightMap m;
  m.frame_id = "odom";
  m.resolution = 0.5f;
  m.width = 3;
  m.height = 2;
  m.origin = {-1.0f, 2.0f};
  const float inf = std::numeric_limits<float>::infinity();
  m.data = {0.25f, 1e9f, -0.5f, std::nanf(""), -1e9f, inf};
  const ElevationMap e = ElevationFromHeightMap(m, "/utlidar/height_map_array");
  EXPECT_EQ(e.width, 3);
  EXPECT_EQ(e.height, 2);
  EXPECT_EQ(e.resolution, 0.5);
  // origin is the lower corner; cell (0, 0)'s centre is half a cell inside.
  EXPECT_EQ(e.origin, Eigen::Vector2d(-0.75, 2.25));
  EXPECT_EQ(e.At(0, 0), 0.25);
  EXPECT_TRUE(std::isnan(e.At(1, 0)));  // 1e9: unknown
  EXPECT_EQ(e.At(2, 0), -0.5);
  EXPECT_TRUE(std::isnan(e.At(0, 1)));
  EXPECT_TRUE(std::isnan(e.At(1, 1)));
  EXPECT_TRUE(std::isnan(e.At(2, 1)));
  EXPECT_EQ(e.CountValid(), 2u);
  std::string field, error;
  EXPECT_TRUE(e.IsValid(&field, &error)) << field << ": " << error;

  RosHeightMap wrong = m;
  wrong.data.pop_back();
  EXPECT_THROW(ElevationFromHeightMap(wrong, "t"), InputError);
  RosHeightMap zero = m;
  zero.resolution = 0;
  EXPECT_THROW(ElevationFromHeightMap(zero, "t"), InputError);
}

}  // namespace
}  // namespace oanbv::bag
