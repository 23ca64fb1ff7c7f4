// Files whose headers claim far more than they hold: each must be refused
// from its header, with a one-line error naming the file, the field, the
// declared value and the limit, before anything the size of the claim is
// allocated (the peak RSS of the process is checked around each read).
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstring>
#include <filesystem>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "datasets/capture.h"
#include "datasets/cloud_io.h"
#include "datasets/fixture_scene.h"
#include "datasets/mesh_io.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

// Peak resident set of this process so far, MB.
double PeakRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

// Runs `read`, which must throw an InputError whose one-line message holds
// every needle, while the process peak grows by less than 256 MB (the
// claims below are 4 to 12 GB).
void ExpectRefused(const std::function<void()>& read, std::initializer_list<std::string> needles) {
  const double before = PeakRssMb();
  try {
    read();
    FAIL() << "accepted";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    for (const auto& n : needles)
      EXPECT_NE(msg.find(n), std::string::npos) << n << " not in: " << msg;
  }
  EXPECT_LT(PeakRssMb() - before, 256.0) << "the reader allocated what the header claimed";
}

const std::string kPcdFields =
    "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n";

std::string PcdHeader(const std::string& points, const std::string& data) {
  return kPcdFields + "WIDTH " + points + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + points +
         "\nDATA " + data + "\n";
}

void LoadCloud(const std::string& path, uint64_t max_points = CloudReadOptions().max_points) {
  CloudReadOptions o;
  o.max_points = max_points;
  size_t dropped = 0;
  LoadCloudFile(path, "files.cloud", &dropped, o);
}

TEST(HostileFiles, PcdClaimingABillionPointsIsRefusedByTheLimit) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  test::WriteText(path, PcdHeader("1000000000", "binary") + std::string(3 << 20, '\0'));
  ExpectRefused([&] { LoadCloud(path); },
                {path, "files.cloud", "WIDTH", "1000000000", "20000000", "max_points"});
}

// fuzz_cloud found this header: a TYPE entry PCL cannot size made
// PCDReader::read ask for a ~100 TB string. Types are I, U or F, one per field.
TEST(HostileFiles, PcdWithAnUnknownFieldTypeIsRefusedBeforePclReadsIt) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  test::WriteText(path, "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F " +
                            std::string(120, 'r') +
                            "F F U\nCOUNT 1 1 1 1\nWIDTH 98\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
                            "POINTS 98\nDATA binary\n" +
                            std::string(98 * 16, '\x11'));
  ExpectRefused([&] { LoadCloud(path); }, {path, "TYPE", "is not I, U or F"});
  test::WriteText(path,
                  "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F\n"
                  "COUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n" +
                      std::string(16, '\0'));
  ExpectRefused([&] { LoadCloud(path); }, {path, "TYPE", "3 entries for 4 fields"});
}

TEST(HostileFiles, PcdFieldsPclWouldMisreadAreRefused) {
  // fuzz_cloud: without TYPE, or with a 1-byte rgb, PCL read and converted
  // past the end of the data.
  const std::string path = test::TempDir() + "/cloud.pcd";
  const std::string tail = "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n" + std::string(64, '\0');
  test::WriteText(path, "FIELDS x y z rgb\nSIZE 4 4 4 1\n" + tail);
  ExpectRefused([&] { LoadCloud(path); }, {path, "no TYPE line"});
  test::WriteText(path, "FIELDS x y z rgb\nSIZE 4 4 4 1\nTYPE F F F U\n" + tail);
  ExpectRefused([&] { LoadCloud(path); }, {path, "'rgb' must be SIZE 4, COUNT 1"});
  test::WriteText(path, "FIELDS x y z\nSIZE 8 8 8\nTYPE F F F\n" + tail);
  ExpectRefused([&] { LoadCloud(path); }, {path, "'x' must be TYPE F, SIZE 4, COUNT 1"});
  test::WriteText(path, "FIELDS x y z w\nSIZE 4 4 4 2\nTYPE F F F F\n" + tail);
  ExpectRefused([&] { LoadCloud(path); }, {path, "float field 'w' is not 4 or 8 bytes"});
  test::WriteText(path, "FIELDS x y z i\nSIZE 4 4 4 1\nTYPE F F F U\n" + tail);
  size_t dropped = 0;
  EXPECT_EQ(LoadCloudFile(path, "files.cloud", &dropped)->size(),
            2u);  // a 1-byte extra field is fine
}

TEST(HostileFiles, PcdDataThatPclWouldReadAsMoreHeaderIsRefused) {
  // fuzz_cloud: PCL's header reader reads on after DATA while lines are
  // empty, comments or keys; "COLUMNS" at the start of a binary body
  // redefined the fields and PCL then asked for ~100 TB.
  const std::string path = test::TempDir() + "/cloud.pcd";
  const std::string header =
      "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 98\nHEIGHT 1\nPOINTS 98\nDATA binary\n";
  for (const std::string body : {"COLUMNS \xbf\xe8\x04i?JCC\n", "\n\n# x\nFIELDS a\n", "  SIZE 4\n",
                                 "VERSION .7\n\nDATA ascii\n"}) {
    test::WriteText(path, header + body + std::string(98 * 16, '\x11'));
    ExpectRefused([&] { LoadCloud(path); }, {path, "which PCL would read as more header"});
  }
  // Data whose first line is anything else reads as data.
  test::WriteText(path, header + "\nCOLUMNX" + std::string(98 * 16, '\0'));
  size_t dropped = 0;
  EXPECT_EQ(LoadCloudFile(path, "files.cloud", &dropped)->size(), 98u);
}

TEST(HostileFiles, CloudsOfNoPointsAreRefusedBeforePclConvertsThem) {
  // PCL's conversion takes the address of the first point, which an empty
  // cloud does not have (fuzz_cloud, UBSan): refuse it before converting.
  const std::string pcd = test::TempDir() + "/cloud.pcd";
  test::WriteText(pcd,
                  "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\n"
                  "COUNT 1 1 1 1\nWIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n");
  ExpectRefused([&] { LoadCloud(pcd); }, {pcd, "holds no points"});
  test::WriteText(pcd,
                  "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
                  "COUNT 1 1 1\nWIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA binary\n");
  ExpectRefused([&] { LoadCloud(pcd); }, {pcd, "holds no points"});
  const std::string ply = test::TempDir() + "/cloud.ply";
  test::WriteText(ply,
                  "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
                  "property float z\nproperty uchar red\nproperty uchar green\n"
                  "property uchar blue\nend_header\n");
  ExpectRefused([&] { LoadCloud(ply); }, {ply, "holds no points"});
}

TEST(HostileFiles, PcdClaimingMoreThanTheFileHoldsIsRefusedBySize) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  test::WriteText(path, PcdHeader("1000000000", "binary") + std::string(3 << 20, '\0'));
  ExpectRefused([&] { LoadCloud(path, 2'000'000'000); }, {path, "truncated", "16000000"});
}

TEST(HostileFiles, AsciiPcdClaimingABillionPointsIsRefused) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  std::string body;
  for (int i = 0; i < 100000; ++i) body += "0.1 0.2 0.3 0\n";
  test::WriteText(path, PcdHeader("1000000000", "ascii") + body);
  ExpectRefused([&] { LoadCloud(path); }, {path, "1000000000", "max_points"});
  ExpectRefused([&] { LoadCloud(path, 2'000'000'000); },
                {path, "POINTS", "1000000000", "bytes after the header"});
}

TEST(HostileFiles, BinaryCompressedPcdClaimingFourGigabytesIsRefused) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  std::string sizes(8, '\0');
  const uint32_t compressed = 1000, uncompressed = 4'000'000'000u;
  std::memcpy(&sizes[0], &compressed, 4);
  std::memcpy(&sizes[4], &uncompressed, 4);
  // 250 million points of 16 bytes would be consistent with the claim.
  test::WriteText(
      path, PcdHeader("250000000", "binary_compressed") + sizes + std::string(compressed, '\0'));
  ExpectRefused([&] { LoadCloud(path); }, {path, "250000000", "max_points"});
  ExpectRefused([&] { LoadCloud(path, 300'000'000); },
                {path, "binary_compressed", "4000000000", "more than LZF can make of 1000"});
  // A claim that does not match POINTS x point size.
  test::WriteText(path,
                  PcdHeader("3", "binary_compressed") + sizes + std::string(compressed, '\0'));
  ExpectRefused([&] { LoadCloud(path); }, {path, "4000000000", "3 points of 16 bytes are 48"});
}

// Found by fuzz_cloud: "POINTS\x853" is no POINTS line to a whitespace
// tokenizer but is one to PCL, which matches keys by prefix; PCL then read
// three ASCII points into a cloud it had sized for none (a null write).
TEST(HostileFiles, PcdLinesPclReadsDifferentlyAreRefused) {
  const std::string path = test::TempDir() + "/cloud.pcd";
  const std::string head =
      "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
      "COUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n";
  const std::string body = "DATA ascii\n0.1 0.2 0.3\n1 2 3\n-1 nan 2\n";
  test::WriteText(path, head +
                            "POINTS\x85"
                            "3\n" +
                            body);
  ExpectRefused([&] { LoadCloud(path); }, {path, "files.cloud", "unknown line 'POINTS"});
  test::WriteText(path, head + body);
  ExpectRefused([&] { LoadCloud(path); }, {path, "no POINTS line"});
  test::WriteText(path, head + "POINTS 2\n" + body);
  ExpectRefused([&] { LoadCloud(path); }, {path, "POINTS 2 != WIDTH x HEIGHT = 3"});
  test::WriteText(path, head + "POINTS\v3\n" + body);
  ExpectRefused([&] { LoadCloud(path); }, {path, "unknown line"});
  // The same file with a proper POINTS line reads.
  test::WriteText(path, head + "POINTS 3\n" + body);
  size_t dropped = 0;
  EXPECT_EQ(LoadCloudFile(path, "files.cloud", &dropped)->size(), 2u);
  EXPECT_EQ(dropped, 1u);
}

std::string PlyHeader(const std::string& format, const std::string& vertices,
                      const std::string& faces) {
  return "ply\nformat " + format + " 1.0\nelement vertex " + vertices +
         "\nproperty float x\nproperty float y\nproperty float z\nelement face " + faces +
         "\nproperty list uchar int vertex_indices\nend_header\n";
}

TEST(HostileFiles, PlyCloudClaimingABillionVerticesIsRefused) {
  const std::string path = test::TempDir() + "/cloud.ply";
  test::WriteText(
      path, PlyHeader("binary_little_endian", "1000000000", "0") + std::string(3 << 20, '\0'));
  ExpectRefused([&] { LoadCloud(path); },
                {path, "files.cloud", "element vertex", "1000000000", "20000000", "max_points"});
  ExpectRefused([&] { LoadCloud(path, 2'000'000'000); },
                {path, "element vertex", "12000000000", "bytes after the header"});
}

TEST(HostileFiles, PlyMeshClaimingABillionFacesIsRefused) {
  const std::string path = test::TempDir() + "/mesh.ply";
  std::string body;
  for (int i = 0; i < 3; ++i) body += "0 0 0\n";
  test::WriteText(path, PlyHeader("ascii", "3", "1000000000") + body + "3 0 1 2\n");
  ExpectRefused([&] { LoadMesh(path, "human.mesh"); },
                {path, "human.mesh", "element face", "1000000000", "10000000", "max_faces"});
  MeshReadOptions wide;
  wide.max_faces = 2'000'000'000;
  ExpectRefused([&] { LoadMesh(path, "human.mesh", wide); },
                {path, "element face", "1000000000", "bytes after the header"});
}

TEST(HostileFiles, PlyHeadersThatAreNotPlyAreRefused) {
  const std::string path = test::TempDir() + "/cloud.ply";
  for (const std::string& text :
       {std::string("ply\nformat ascii 1.0\nelement vertex 99999999999999999999\nend_header\n"),
        std::string("ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n"),
        std::string("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"),
        std::string("ply\nelement vertex 1\nproperty float x\nend_header\n0\n")}) {
    test::WriteText(path, text);
    ExpectRefused([&] { LoadCloud(path); }, {path, "PLY header"});
  }
}

// Found by fuzz_cloud: PCL's PLY reader asserts (aborting the process)
// when blue arrives without a red before it.
TEST(HostileFiles, PlyColoursOutOfOrderAreRefused) {
  const std::string path = test::TempDir() + "/cloud.ply";
  const std::string head =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
      "property float y\nproperty float z\n";
  const std::string body = "end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n";
  for (const std::string& colours :
       {std::string("property uchar dif\nproperty uchar green\nproperty uchar blue\n"),
        std::string("property uchar blue\nproperty uchar green\nproperty uchar red\n"),
        std::string("property uchar red\nproperty uchar red\nproperty uchar blue\n")}) {
    test::WriteText(path, head + colours + body);
    ExpectRefused([&] { LoadCloud(path); }, {path, "files.cloud", "red, green, blue"});
  }
  test::WriteText(path,
                  head + "property uchar red\nproperty uchar green\nproperty uchar blue\n" + body);
  size_t dropped = 0;
  EXPECT_EQ(LoadCloudFile(path, "files.cloud", &dropped)->size(), 3u);
}

// A capture with one of its files replaced.
std::string SmallCapture() {
  FixtureOptions o;
  o.width = 32;
  o.height = 24;
  const std::string dir = test::TempDir("hostile") + "/cap";
  WriteCapture(MakeFixtureCapture(o), dir);
  return dir;
}

TEST(HostileFiles, PngClaimingTenGigapixelsIsRefusedBeforeDecoding) {
  const std::string dir = SmallCapture();
  std::string png = test::ReadText(dir + "/rgb.png");
  // IHDR width and height (big-endian) at bytes 16 and 20: 100000 x 100000.
  for (const int at : {16, 20}) {
    png[at] = 0;
    png[at + 1] = 0x01;
    png[at + 2] = static_cast<char>(0x86);
    png[at + 3] = static_cast<char>(0xA0);
  }
  test::WriteText(dir + "/rgb.png", png);
  ExpectRefused([&] { ReadCapture(dir); },
                {"rgb.png", "files.rgb", "100000x100000", "50000000", "max_pixels"});
}

TEST(HostileFiles, CameraClaimingMoreThanThePixelLimitIsRefused) {
  const std::string dir = SmallCapture();
  auto m = nlohmann::json::parse(test::ReadText(dir + "/capture.json"));
  m["camera"]["width"] = 100000;
  m["camera"]["height"] = 100000;
  test::WriteText(dir + "/capture.json", m.dump());
  ExpectRefused([&] { ReadCapture(dir); }, {"capture.json", "camera.width", "max_pixels"});
}

TEST(HostileFiles, OversizedCaptureJsonIsRefusedBeforeParsing) {
  const std::string dir = SmallCapture();
  auto m = nlohmann::json::parse(test::ReadText(dir + "/capture.json"));
  m["padding"] = std::string(2 << 20, 'x');
  test::WriteText(dir + "/capture.json", m.dump());
  ExpectRefused([&] { ReadCapture(dir); }, {"capture.json", "1048576", "max_manifest_bytes"});
  CaptureReadOptions wide;
  wide.max_manifest_bytes = 4 << 20;
  EXPECT_NO_THROW(ReadCapture(dir, wide));
}

TEST(HostileFiles, CloudLimitComesFromTheCaptureOptions) {
  const std::string dir = SmallCapture();
  CaptureReadOptions o;
  o.cloud.max_points = 10;
  ExpectRefused([&] { ReadCapture(dir, o); }, {"cloud.pcd", "files.cloud", "limit of 10"});
  EXPECT_FALSE(ValidateCapture(dir, o).ok);
  EXPECT_TRUE(ValidateCapture(dir).ok);
}

}  // namespace
}  // namespace oanbv
