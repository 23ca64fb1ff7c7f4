#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/geometry/error.h"
#include "datasets/capture.h"
#include "datasets/cloud_io.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

FixtureOptions SmallFixture() {
  FixtureOptions o;
  o.width = 64;
  o.height = 48;
  o.depth_noise = 0.002;
  return o;
}

std::string WriteFixture(const std::string& tag = "capture") {
  const std::string dir = test::TempDir(tag) + "/cap";
  WriteCapture(MakeFixtureCapture(SmallFixture()), dir);
  return dir;
}

json LoadManifest(const std::string& dir) {
  return json::parse(test::ReadText(dir + "/capture.json"));
}
void SaveManifest(const std::string& dir, const json& j) {
  test::WriteText(dir + "/capture.json", j.dump(2));
}

// Expects ReadCapture to throw an InputError whose message contains every needle.
void ExpectRejected(const std::string& dir, std::initializer_list<std::string> needles) {
  try {
    ReadCapture(dir);
    FAIL() << "capture was accepted";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "message must be one line: " << msg;
    for (const auto& n : needles)
      EXPECT_NE(msg.find(n), std::string::npos) << "'" << n << "' not in: " << msg;
  }
  EXPECT_FALSE(ValidateCapture(dir).ok);
}

TEST(Capture, WriteThenReadRoundTripsExactly) {
  const Capture a = MakeFixtureCapture(SmallFixture());
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(a, dir);
  const Capture b = ReadCapture(dir);
  EXPECT_EQ(b.stamp, a.stamp);
  EXPECT_EQ(b.source, a.source);
  EXPECT_EQ(b.camera.K(), a.camera.K());
  EXPECT_EQ(b.camera.width, a.camera.width);
  EXPECT_EQ(b.world_from_base.matrix(), a.world_from_base.matrix());
  EXPECT_EQ(b.base_from_camera.matrix(), a.base_from_camera.matrix());
  EXPECT_EQ(b.robot.pitch_range, a.robot.pitch_range);
  EXPECT_EQ(cv::countNonZero(cv::Mat(b.rgb != a.rgb).reshape(1)), 0);
  EXPECT_EQ(cv::countNonZero(b.depth != a.depth), 0);
  EXPECT_EQ(cv::countNonZero(b.mask != a.mask), 0);
  ASSERT_TRUE(b.cloud && a.cloud);
  ASSERT_EQ(b.cloud->size(), a.cloud->size());
  for (size_t i = 0; i < a.cloud->size(); i += 97) {
    EXPECT_EQ((*b.cloud)[i].x, (*a.cloud)[i].x);
    EXPECT_EQ((*b.cloud)[i].z, (*a.cloud)[i].z);
    EXPECT_EQ((*b.cloud)[i].rgba, (*a.cloud)[i].rgba);
  }
  ASSERT_TRUE(b.elevation && a.elevation);
  ASSERT_EQ(b.elevation->data.size(), a.elevation->data.size());
  for (size_t i = 0; i < a.elevation->data.size(); ++i) {
    if (std::isnan(a.elevation->data[i]))
      EXPECT_TRUE(std::isnan(b.elevation->data[i]));
    else
      EXPECT_EQ(b.elevation->data[i], a.elevation->data[i]);
  }
  EXPECT_EQ(b.elevation->origin, a.elevation->origin);
  ASSERT_TRUE(b.human && b.human->smpl);
  EXPECT_EQ(b.human->smpl->transl, a.human->smpl->transl);
  EXPECT_EQ(b.human->parts, a.human->parts);
  EXPECT_EQ(b.human->bbox, a.human->bbox);
  EXPECT_EQ(b.truth, a.truth);
  EXPECT_TRUE(b.warnings.empty());
  // Writing what was read produces the same bytes.
  const std::string dir2 = test::TempDir("again") + "/cap";
  WriteCapture(b, dir2);
  for (const char* f : {"capture.json", "rgb.png", "depth.png", "cloud.pcd", "mask.png",
                        "elevation.json", "human.json"})
    EXPECT_EQ(test::ReadText(dir + "/" + f), test::ReadText(dir2 + "/" + f)) << f;
}

// A detector's box alone (no mesh estimated): human.json with "bbox" and
// neither "smpl" nor "mesh" reads as such and round-trips.
TEST(Capture, AHumanJsonWithABoxAloneReadsAndRoundTrips) {
  Capture a = MakeFixtureCapture(SmallFixture());
  a.human->smpl.reset();
  a.human->mesh_file.reset();
  a.human->bbox = std::array<double, 4>{10, 12, 60, 80};
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(a, dir);
  const nlohmann::json h = nlohmann::json::parse(test::ReadText(dir + "/human.json"));
  EXPECT_FALSE(h.contains("smpl"));
  EXPECT_FALSE(h.contains("mesh"));
  const Capture b = ReadCapture(dir);
  ASSERT_TRUE(b.human.has_value());
  EXPECT_FALSE(b.human->smpl.has_value());
  EXPECT_FALSE(b.human->mesh_file.has_value());
  EXPECT_EQ(b.human->bbox, a.human->bbox);
  // Neither a mesh nor a box: refused, naming what is missing.
  test::WriteText(dir + "/human.json", R"({"frame": "camera", "score": 0.5})");
  ExpectRejected(dir, {"human.json", "a \"bbox\" alone"});
}

TEST(Capture, SameSeedSameBytes) {
  const std::string a = WriteFixture("a"), b = WriteFixture("b");
  EXPECT_EQ(CaptureHash(a), CaptureHash(b));
  FixtureOptions other = SmallFixture();
  other.seed = 2;
  const std::string c = test::TempDir("c") + "/cap";
  WriteCapture(MakeFixtureCapture(other), c);
  EXPECT_NE(CaptureHash(a), CaptureHash(c));
}

TEST(Capture, PlyCloudRoundTrips) {
  Capture a = MakeFixtureCapture(SmallFixture());
  a.files.cloud = "cloud.ply";
  a.depth = cv::Mat();  // cloud only
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(a, dir);
  const Capture b = ReadCapture(dir);
  ASSERT_EQ(b.cloud->size(), a.cloud->size());
  EXPECT_FALSE(b.has_depth());
  for (size_t i = 0; i < a.cloud->size(); i += 53) EXPECT_EQ((*b.cloud)[i].y, (*a.cloud)[i].y);
}

TEST(Capture, WriteRefusesToClobberAndFailedWriteKeepsOldCapture) {
  const std::string dir = WriteFixture();
  const std::string before = CaptureHash(dir);
  EXPECT_THROW(WriteCapture(MakeFixtureCapture(SmallFixture()), dir), InputError);
  Capture bad = MakeFixtureCapture(SmallFixture());
  bad.camera.fx = -3;
  EXPECT_THROW(WriteCapture(bad, dir, WriteOptions{true}), InputError);
  EXPECT_EQ(CaptureHash(dir), before);
  EXPECT_TRUE(ValidateCapture(dir).ok);
  // No staging directories are left behind.
  for (const auto& e : fs::directory_iterator(fs::path(dir).parent_path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
}

TEST(Capture, UnknownKeysAreWarningsNotErrors) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["operator_note"] = "hello";
  m["camera"]["distortion"] = {0, 0, 0, 0, 0};
  SaveManifest(dir, m);
  const ValidationReport r = ValidateCapture(dir);
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_EQ(r.warnings.size(), 2u);
  EXPECT_NE(r.warnings[0].find("operator_note"), std::string::npos);
  EXPECT_NE(r.warnings[1].find("camera.distortion"), std::string::npos);
}

TEST(CaptureBadInput, MissingManifest) {
  const std::string dir = WriteFixture();
  fs::remove(dir + "/capture.json");
  ExpectRejected(dir, {"capture.json", "missing manifest"});
}

TEST(CaptureBadInput, MalformedJson) {
  const std::string dir = WriteFixture();
  test::WriteText(dir + "/capture.json", "{\"format\": \"oanbv-capture\", ");
  ExpectRejected(dir, {"capture.json", "malformed JSON"});
}

TEST(CaptureBadInput, WrongFormat) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["format"] = "rosbag";
  SaveManifest(dir, m);
  ExpectRejected(dir, {"capture.json", "'format'", "oanbv-capture", "rosbag"});
}

TEST(CaptureBadInput, UnsupportedVersion) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["version"] = 2;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"'version'", "unsupported version 2"});
}

TEST(CaptureBadInput, RequiredFileMissing) {
  const std::string dir = WriteFixture();
  fs::remove(dir + "/rgb.png");
  ExpectRejected(dir, {"rgb.png", "files.rgb", "does not exist"});
}

TEST(CaptureBadInput, NeitherDepthNorCloud) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["files"].erase("depth");
  m["files"].erase("cloud");
  SaveManifest(dir, m);
  ExpectRejected(dir, {"'files'", "depth", "cloud"});
}

TEST(CaptureBadInput, CorruptPng) {
  const std::string dir = WriteFixture();
  std::string bytes = test::ReadText(dir + "/rgb.png");
  for (size_t i = 60; i < bytes.size() - 20; i += 7) bytes[i] = static_cast<char>(bytes[i] ^ 0x5a);
  test::WriteText(dir + "/rgb.png", bytes);
  ExpectRejected(dir, {"rgb.png", "files.rgb", "corrupt"});
}

TEST(CaptureBadInput, NotAPng) {
  const std::string dir = WriteFixture();
  test::WriteText(dir + "/mask.png", "this is text, not an image");
  ExpectRejected(dir, {"mask.png", "files.mask", "not a PNG"});
}

TEST(CaptureBadInput, TruncatedPng) {
  const std::string dir = WriteFixture();
  const std::string bytes = test::ReadText(dir + "/depth.png");
  test::WriteText(dir + "/depth.png", bytes.substr(0, bytes.size() / 2));
  ExpectRejected(dir, {"depth.png", "files.depth", "truncated"});
}

TEST(CaptureBadInput, CorruptPcd) {
  const std::string dir = WriteFixture();
  test::WriteText(dir + "/cloud.pcd", "# .PCD v0.7\nFIELDS x y z\nSIZE 4 4\nGARBAGE\n");
  ExpectRejected(dir, {"cloud.pcd", "files.cloud"});
}

TEST(CaptureBadInput, TruncatedPcd) {
  const std::string dir = WriteFixture();
  const std::string bytes = test::ReadText(dir + "/cloud.pcd");
  test::WriteText(dir + "/cloud.pcd", bytes.substr(0, bytes.size() - 1000));
  ExpectRejected(dir, {"cloud.pcd", "files.cloud", "truncated"});
}

TEST(CaptureBadInput, CorruptAndTruncatedPly) {
  Capture a = MakeFixtureCapture(SmallFixture());
  a.files.cloud = "cloud.ply";
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(a, dir);
  const std::string bytes = test::ReadText(dir + "/cloud.ply");
  test::WriteText(dir + "/cloud.ply", bytes.substr(0, bytes.size() / 3));
  ExpectRejected(dir, {"cloud.ply", "files.cloud"});
  test::WriteText(dir + "/cloud.ply", "ply\nformat nonsense\n");
  ExpectRejected(dir, {"cloud.ply", "files.cloud"});
}

TEST(CaptureBadInput, DepthSizeDiffersFromRgb) {
  const std::string dir = WriteFixture();
  cv::imwrite(dir + "/depth.png", cv::Mat(24, 32, CV_16UC1, cv::Scalar(1000)));
  ExpectRejected(dir, {"depth.png", "files.depth", "32x24", "64x48"});
}

TEST(CaptureBadInput, DepthNot16Bit) {
  const std::string dir = WriteFixture();
  cv::imwrite(dir + "/depth.png", cv::Mat(48, 64, CV_8UC1, cv::Scalar(10)));
  ExpectRejected(dir, {"depth.png", "16-bit"});
}

TEST(CaptureBadInput, MaskSizeDiffersFromRgb) {
  const std::string dir = WriteFixture();
  cv::imwrite(dir + "/mask.png", cv::Mat(48, 65, CV_8UC1, cv::Scalar(0)));
  ExpectRejected(dir, {"mask.png", "files.mask", "65x48", "64x48"});
}

TEST(CaptureBadInput, NonPositiveFx) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["camera"]["K"][0] = 0.0;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"camera.K", "fx and fy must be > 0"});
}

TEST(CaptureBadInput, NonPositiveFy) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["camera"]["K"][4] = -615.0;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"camera.K", "fy=-615"});
}

TEST(CaptureBadInput, PrincipalPointOutsideImage) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["camera"]["K"][2] = 900.0;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"camera.K", "principal point", "outside"});
}

TEST(CaptureBadInput, RgbSizeDiffersFromCamera) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["camera"]["width"] = 80;
  m["camera"]["K"][2] = 40.0;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"rgb.png", "64x48", "80x48"});
}

TEST(CaptureBadInput, TransformNotOrthonormal) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["frames"]["world_from_base"][0] = 2.0;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"frames.world_from_base", "orthonormal"});
}

TEST(CaptureBadInput, TransformHoldsInf) {
  const std::string dir = WriteFixture();
  std::string text = test::ReadText(dir + "/capture.json");
  json m = json::parse(text);
  m["frames"]["base_from_camera"][3] = 12345.5;
  text = m.dump(2);
  text.replace(text.find("12345.5"), 7, "1e999");  // JSON's only way to spell a huge value: Inf
  test::WriteText(dir + "/capture.json", text);
  ExpectRejected(dir, {"capture.json", "finite", "1e999"});
}

TEST(CaptureBadInput, TransformHoldsNaN) {
  const std::string dir = WriteFixture();
  std::string text = test::ReadText(dir + "/capture.json");
  json m = json::parse(text);
  m["frames"]["base_from_camera"][3] = 12345.5;
  text = m.dump(2);
  text.replace(text.find("12345.5"), 7, "NaN");  // what Python's json.dumps writes
  test::WriteText(dir + "/capture.json", text);
  ExpectRejected(dir, {"capture.json", "NaN"});
  m["frames"]["base_from_camera"][3] = nullptr;
  SaveManifest(dir, m);
  ExpectRejected(dir, {"frames.base_from_camera[3]", "must be a number"});
}

TEST(CaptureBadInput, ElevationDataLengthMismatch) {
  const std::string dir = WriteFixture();
  json e = json::parse(test::ReadText(dir + "/elevation.json"));
  e["data"].erase(e["data"].size() - 1);
  test::WriteText(dir + "/elevation.json", e.dump());
  ExpectRejected(dir, {"elevation.json", "'data'", "16383", "16384"});
}

TEST(CaptureBadInput, NegativeElevationResolution) {
  const std::string dir = WriteFixture();
  json e = json::parse(test::ReadText(dir + "/elevation.json"));
  e["resolution"] = -0.06;
  test::WriteText(dir + "/elevation.json", e.dump());
  ExpectRejected(dir, {"elevation.json", "'resolution'", "> 0"});
}

TEST(CaptureBadInput, UnknownBodyPart) {
  const std::string dir = WriteFixture();
  json h = json::parse(test::ReadText(dir + "/human.json"));
  h["parts"] = {"head", "tail"};
  test::WriteText(dir + "/human.json", h.dump());
  ExpectRejected(dir, {"human.json", "'parts'", "tail"});
}

TEST(CaptureBadInput, PathEscapingTheCapture) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["files"]["rgb"] = "../../etc/passwd";
  SaveManifest(dir, m);
  ExpectRejected(dir, {"files.rgb", "must not leave"});
}

TEST(CaptureBadInput, AbsurdRobotParameter) {
  const std::string dir = WriteFixture();
  json m = LoadManifest(dir);
  m["robot"]["pitch_range"] = {0.5, -0.5};
  SaveManifest(dir, m);
  ExpectRejected(dir, {"robot.pitch_range"});
}

TEST(CaptureBadInput, CloudWithOnlyNaNPoints) {
  Capture a = MakeFixtureCapture(SmallFixture());
  a.depth = cv::Mat();
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(a, dir);
  Cloud nan_cloud;
  PointT p;
  p.x = p.y = p.z = std::nanf("");
  nan_cloud.push_back(p);
  nan_cloud.push_back(p);
  SaveCloudFile(dir + "/cloud.pcd", nan_cloud);
  ExpectRejected(dir, {"cloud.pcd", "no finite points"});
}

}  // namespace
}  // namespace oanbv
