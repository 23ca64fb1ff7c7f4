// Captures from ROS 2 bags (datasets/bag/bag_import.h). The bags are
// written by independent writers (tests/bag/write_import_fixture.mjs:
// @mcap/core and @foxglove/rosmsg2-serialization); the SQLite copy is
// written here with SQLite's C API. The round trip of a capture through
// our own bag writer (WriteCaptureBag) is tested last.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/bag_import.h"
#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv::bag {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::json;

std::string g_fixtures;  // directory of the fixture bags ("" when they could not be written)
std::string g_fixture_error;

bool InCi() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

class BagImportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!g_fixtures.empty() || !g_fixture_error.empty()) return;
    const std::string dir = test::TempDir("bag_import_fixtures");
    const std::string node = OANBV_NODE;
    const std::string script = test::SourceDir() + "/tests/bag/write_import_fixture.mjs";
    if (node.empty() || node.find("NOTFOUND") != std::string::npos) {
      g_fixture_error = "node was not found at configure time";
      return;
    }
    if (!fs::exists(test::SourceDir() + "/node_modules/@mcap/core")) {
      g_fixture_error = "node_modules/@mcap/core is missing (run scripts/setup.sh)";
      return;
    }
    const std::string cmd = "cd '" + test::SourceDir() + "' && '" + node + "' '" + script + "' '" +
                            dir + "' > '" + dir + "/writer.log' 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      g_fixture_error = "the fixture writer failed: " + test::ReadText(dir + "/writer.log");
      return;
    }
    g_fixtures = dir;
  }
  void SetUp() override {
    if (g_fixtures.empty()) {
      if (InCi()) FAIL() << "cannot write the bag fixtures: " << g_fixture_error;
      GTEST_SKIP() << "cannot write the bag fixtures: " << g_fixture_error;
    }
    expected_ = json::parse(test::ReadText(g_fixtures + "/expected.json"));
  }
  std::string Bag(const std::string& name) const { return g_fixtures + "/" + name; }
  json expected_;
};

ImportSelection At(double offset) {
  ImportSelection s;
  s.mode = ImportSelection::Mode::kAt;
  s.at = offset;
  return s;
}

double Yaw(const Rigid3d& x) { return std::atan2(x.linear()(1, 0), x.linear()(0, 0)); }

// Every field of the imported capture against what the writer wrote.
void ExpectImage(const Capture& c, const json& e, const json& all) {
  EXPECT_EQ(c.source, "import");
  EXPECT_NEAR(c.stamp, e["stamp"].get<double>(), 1e-6);
  EXPECT_EQ(c.camera.width, all["width"].get<int>());
  EXPECT_EQ(c.camera.height, all["height"].get<int>());
  const auto K = all["K"].get<std::vector<double>>();
  EXPECT_DOUBLE_EQ(c.camera.fx, K[0]);
  EXPECT_DOUBLE_EQ(c.camera.cx, K[2]);
  EXPECT_DOUBLE_EQ(c.camera.fy, K[4]);
  EXPECT_DOUBLE_EQ(c.camera.cy, K[5]);
  // The colour image: RGB on the wire, BGR in the capture.
  const cv::Vec3b px = c.rgb.at<cv::Vec3b>(7, 5);
  const auto rgb = e["rgb_pixel_5_7"].get<std::vector<int>>();
  EXPECT_EQ(px[2], rgb[0]);
  EXPECT_EQ(px[1], rgb[1]);
  EXPECT_EQ(px[0], rgb[2]);
  ASSERT_TRUE(c.has_depth());
  EXPECT_EQ(c.depth.at<uint16_t>(7, 5), e["depth_pixel_5_7"].get<int>());
  EXPECT_EQ(c.depth.at<uint16_t>(7, 0), 0);
  // The base pose, interpolated between the /tf samples 0.1 s apart.
  const json& b = e["base"];
  EXPECT_NEAR(c.world_from_base.translation().x(), b["x"].get<double>(), 1e-9);
  EXPECT_NEAR(c.world_from_base.translation().y(), b["y"].get<double>(), 1e-9);
  EXPECT_NEAR(c.world_from_base.translation().z(), b["z"].get<double>(), 1e-9);
  EXPECT_NEAR(Yaw(c.world_from_base), b["yaw"].get<double>(), 1e-9);
  // base <- camera_link <- optical: the optical z axis looks along base x.
  EXPECT_NEAR(c.base_from_camera.translation().x(), 0.3, 1e-12);
  EXPECT_NEAR(c.base_from_camera.translation().z(), 0.1, 1e-12);
  const Eigen::Vector3d z_in_base = c.base_from_camera.linear() * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d x_in_base = c.base_from_camera.linear() * Eigen::Vector3d::UnitX();
  EXPECT_NEAR((z_in_base - Eigen::Vector3d::UnitX()).norm(), 0, 1e-12);
  EXPECT_NEAR((x_in_base + Eigen::Vector3d::UnitY()).norm(), 0, 1e-12);  // right = -y (left)
  // The newest height map before the image, in the world frame.
  ASSERT_TRUE(c.elevation.has_value());
  const json& m = all["map"];
  const int map_index = e["map_index"].get<int>();
  EXPECT_EQ(c.elevation->width, m["width"].get<int>());
  EXPECT_EQ(c.elevation->height, m["height"].get<int>());
  EXPECT_NEAR(c.elevation->resolution, m["resolution"].get<double>(), 1e-7);
  const double res = m["resolution"].get<double>();
  EXPECT_NEAR(c.elevation->origin.x(), m["origin_corner"][0].get<double>() + res / 2, 1e-6);
  EXPECT_NEAR(c.elevation->origin.y(), m["origin_corner"][1].get<double>() + res / 2, 1e-6);
  EXPECT_FALSE(c.elevation->Valid(3, 2)) << "a cell of 1e9 has no data";
  EXPECT_NEAR(c.elevation->At(7, 5), 0.01 * 7 - 0.02 * 5 + 0.1 * map_index, 1e-6);
  // The estimator's output, the mask and the boxes.
  ASSERT_TRUE(c.human.has_value());
  ASSERT_TRUE(c.human->smpl.has_value());
  EXPECT_EQ(c.human->provider, "sat-hmr");
  EXPECT_NEAR(c.human->smpl->transl[2], e["human"]["smpl"]["transl"][2].get<double>(), 1e-12);
  EXPECT_NEAR(c.human->smpl->global_orient[0], e["human"]["smpl"]["global_orient"][0].get<double>(),
              1e-12);
  ASSERT_FALSE(c.mask.empty());
  EXPECT_EQ(c.mask.at<uint8_t>(25, 30), 255);
  EXPECT_EQ(c.mask.at<uint8_t>(5, 5), 0);
  const json& boxes = c.provenance["inputs"]["detections"]["boxes"];
  ASSERT_EQ(boxes.size(), 1u);
  EXPECT_EQ(boxes[0]["bbox"], all["detection_bbox"]);
  EXPECT_EQ(boxes[0]["results"][0]["class_id"], "person");
  // Provenance names the bag, each topic and its stamp.
  EXPECT_EQ(c.provenance["inputs"]["rgb"]["topic"], "/camera/camera/color/image_raw");
  EXPECT_NEAR(c.provenance["inputs"]["depth"]["stamp"].get<double>(),
              e["depth_stamp"].get<double>(), 1e-6);
  EXPECT_EQ(c.provenance["inputs"]["elevation"]["topic"], "/utlidar/height_map_array");
}

TEST_F(BagImportTest, EachImageOfAChunkedZstdBagWithASummary) {
  auto bag = OpenBag(Bag("go2.mcap"));
  EXPECT_TRUE(bag->Summary().indexed);
  for (size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE("image " + std::to_string(i));
    const json& e = expected_["images"][i];
    auto frames = ImportFrames(*bag, ImportTopics(), At(e["offset"].get<double>()));
    ASSERT_EQ(frames.size(), 1u);
    ExpectImage(frames[0].capture, e, expected_);
    EXPECT_EQ(frames[0].capture.provenance["bag"], "go2.mcap");
  }
}

TEST_F(BagImportTest, ALz4BagWithoutASummaryGivesTheSameCaptures) {
  auto bag = OpenBag(Bag("go2_lz4_nosummary.mcap"));
  EXPECT_FALSE(bag->Summary().indexed);
  ImportSelection every;
  every.mode = ImportSelection::Mode::kEvery;
  every.every = 0.3;
  auto frames = ImportFrames(*bag, ImportTopics(), every);
  ASSERT_EQ(frames.size(), 3u);
  for (size_t i = 0; i < 3; ++i) ExpectImage(frames[i].capture, expected_["images"][i], expected_);
}

TEST_F(BagImportTest, NewestIndexAndAtChooseTheImage) {
  auto bag = OpenBag(Bag("go2.mcap"));
  const auto stamp = [&](size_t i) { return expected_["images"][i]["stamp"].get<double>(); };
  EXPECT_NEAR(ImportFrames(*bag, ImportTopics(), ImportSelection())[0].capture.stamp, stamp(2),
              1e-6);
  ImportSelection index;
  index.mode = ImportSelection::Mode::kIndex;
  index.index = 1;
  EXPECT_NEAR(ImportFrames(*bag, ImportTopics(), index)[0].capture.stamp, stamp(1), 1e-6);
  ImportSelection unix_at = SelectionAt("@" + std::to_string(stamp(0) + 0.1));
  EXPECT_NEAR(ImportFrames(*bag, ImportTopics(), unix_at)[0].capture.stamp, stamp(0), 1e-6);
}

// The bag as a rosbag2 SQLite directory (metadata.yaml + .db3) written
// with SQLite's C API: the same captures.
TEST_F(BagImportTest, ASqliteBagGivesTheSameCaptureAsTheMcap) {
  auto mcap = OpenBag(Bag("go2.mcap"));
  const std::string dir = test::TempDir("sqlite_bag") + "/go2";
  fs::create_directories(dir);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir + "/go2_0.db3").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(
      sqlite3_exec(db,
                   "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT "
                   "NOT NULL, serialization_format TEXT NOT NULL, offered_qos_profiles TEXT "
                   "NOT NULL);"
                   "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
                   "timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
                   "CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
                   nullptr, nullptr, nullptr),
      SQLITE_OK);
  std::map<std::string, int> ids;
  sqlite3_stmt* topic = nullptr;
  sqlite3_stmt* msg = nullptr;
  sqlite3_prepare_v2(db, "INSERT INTO topics VALUES(?, ?, ?, 'cdr', '')", -1, &topic, nullptr);
  sqlite3_prepare_v2(db, "INSERT INTO messages(topic_id, timestamp, data) VALUES(?, ?, ?)", -1,
                     &msg, nullptr);
  for (const BagTopic& t : mcap->Summary().topics) {
    ids[t.name] = static_cast<int>(ids.size()) + 1;
    sqlite3_bind_int(topic, 1, ids[t.name]);
    sqlite3_bind_text(topic, 2, t.name.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(topic, 3, t.type.c_str(), -1, SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(topic), SQLITE_DONE);
    sqlite3_reset(topic);
  }
  sqlite3_exec(db, "BEGIN", nullptr, nullptr, nullptr);
  size_t count = 0;
  mcap->Read(ReadFilter(), [&](const BagMessage& m) {
    sqlite3_bind_int(msg, 1, ids[m.topic->name]);
    sqlite3_bind_int64(msg, 2, m.log_time_ns);
    sqlite3_bind_blob(msg, 3, m.data, static_cast<int>(m.size), SQLITE_TRANSIENT);
    EXPECT_EQ(sqlite3_step(msg), SQLITE_DONE);
    sqlite3_reset(msg);
    ++count;
    return true;
  });
  sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr);
  sqlite3_finalize(topic);
  sqlite3_finalize(msg);
  sqlite3_close(db);
  test::WriteText(dir + "/metadata.yaml",
                  "rosbag2_bagfile_information:\n"
                  "  version: 5\n"
                  "  storage_identifier: sqlite3\n"
                  "  relative_file_paths:\n"
                  "    - go2_0.db3\n"
                  "  duration:\n"
                  "    nanoseconds: 1550000000\n"
                  "  starting_time:\n"
                  "    nanoseconds_since_epoch: " +
                      expected_["t0_ns"].get<std::string>() +
                      "\n"
                      "  message_count: " +
                      std::to_string(count) +
                      "\n"
                      "  topics_with_message_count: []\n"
                      "  compression_format: \"\"\n"
                      "  compression_mode: \"\"\n");
  auto sqlite = OpenBag(dir);
  EXPECT_EQ(sqlite->Summary().storage, "sqlite3");
  for (size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE("image " + std::to_string(i));
    const json& e = expected_["images"][i];
    auto frames = ImportFrames(*sqlite, ImportTopics(), At(e["offset"].get<double>()));
    ASSERT_EQ(frames.size(), 1u);
    ExpectImage(frames[0].capture, e, expected_);
  }
}

TEST_F(BagImportTest, InfoNamesTopicsFramesAndTheInputs) {
  auto bag = OpenBag(Bag("go2.mcap"));
  const BagInfo info = InspectBag(*bag, ImportTopics());
  EXPECT_TRUE(info.problems.empty()) << info.ToText();
  EXPECT_EQ(info.frames.at("base_link"), "odom");
  EXPECT_EQ(info.frames.at("camera_link"), "base_link");
  EXPECT_EQ(info.frames.at("camera_color_optical_frame"), "camera_link");
  const json j = info.ToJson();
  EXPECT_EQ(j["inputs"]["rgb"]["topic"], "/camera/camera/color/image_raw");
  EXPECT_EQ(j["inputs"]["rgb"]["messages"], 3);
  EXPECT_EQ(j["inputs"]["cloud"]["topic"], nullptr);
  EXPECT_EQ(j["inputs"]["tf"]["messages"], 21);
  EXPECT_NEAR(j["duration"].get<double>(), 2.0, 1e-9);  // /tf runs from 0 to 2 s
  EXPECT_NE(info.ToText().find("camera_color_optical_frame <- camera_link"), std::string::npos);
}

// Each bad input is an InputError naming the topic, frame or time.
void ExpectImportError(BagReader& bag, const ImportTopics& topics, const ImportSelection& sel,
                       const std::string& needle) {
  try {
    ImportFrames(bag, topics, sel);
    ADD_FAILURE() << "no error; expected one mentioning '" << needle << "'";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST_F(BagImportTest, BadInputsAreErrorsThatSayWhat) {
  auto go2 = OpenBag(Bag("go2.mcap"));
  ExpectImportError(*OpenBag(Bag("no_tf_static.mcap")), ImportTopics(), ImportSelection(),
                    "no TF path from 'camera_color_optical_frame' to 'base_link'");
  ExpectImportError(*OpenBag(Bag("bad_step.mcap")), ImportTopics(), ImportSelection(), "step");
  ExpectImportError(*OpenBag(Bag("distorted.mcap")), ImportTopics(), ImportSelection(),
                    "distortion");
  ExpectImportError(*go2, ImportTopics(), At(60), "outside the bag");
  ImportTopics missing;
  missing.rgb = {"/no/such/image"};
  ExpectImportError(*go2, missing, ImportSelection(), "no rgb topic: looked for /no/such/image");
  ImportTopics world;
  world.world_frame = "map";
  ExpectImportError(*go2, world, ImportSelection(), "frame 'map' is not in the TF tree");
  ImportTopics wrong_type;
  wrong_type.rgb = {"/tf"};
  ExpectImportError(*go2, wrong_type, ImportSelection(), "has type tf2_msgs/msg/TFMessage");
  ImportTopics tight;
  tight.sync_tolerance = 0.001;  // depth is 10 ms after the image
  ExpectImportError(*go2, tight, ImportSelection(), "no message within 0.001 s");
  ImportSelection index;
  index.mode = ImportSelection::Mode::kIndex;
  index.index = 3;
  ExpectImportError(*go2, ImportTopics(), index, "has 3 images");
  EXPECT_THROW(SelectionAt("soon"), InputError);
  EXPECT_THROW(ImportTopics::FromJson(json{{"rgbb", "/x"}}, "topics.json"), InputError);
}

TEST_F(BagImportTest, TopicsFileOverridesTheDefaults) {
  const ImportTopics t = ImportTopics::FromJson(json{{"rgb", "/front/image"},
                                                     {"cloud", json::array()},
                                                     {"world_frame", "map"},
                                                     {"robot", {{"footprint_radius", 0.4}}}},
                                                "topics.json");
  EXPECT_EQ(t.rgb, std::vector<std::string>{"/front/image"});
  EXPECT_TRUE(t.cloud.empty());
  EXPECT_EQ(t.world_frame, "map");
  EXPECT_DOUBLE_EQ(t.robot.footprint_radius, 0.4);
  EXPECT_EQ(t.depth, ImportTopics().depth);
  const ImportTopics back = ImportTopics::FromJson(t.ToJson(), "again");
  EXPECT_EQ(back.ToJson(), t.ToJson());
}

// A capture written as a bag by WriteCaptureBag and imported again is the
// same capture (images exact; poses, K, map within float precision).
TEST_F(BagImportTest, ACaptureWrittenAsABagImportsBackTheSame) {
  FixtureOptions fo;
  fo.width = 64;
  fo.height = 48;
  const Capture c = MakeFixtureCapture(fo);
  const std::string path = test::TempDir("capture_bag") + "/c.mcap";
  WriteCaptureBag(c, path);
  auto bag = OpenBag(path);
  auto frames = ImportFrames(*bag, ImportTopics(), ImportSelection());
  ASSERT_EQ(frames.size(), 1u);
  const Capture& d = frames[0].capture;
  EXPECT_EQ(cv::norm(c.rgb, d.rgb, cv::NORM_INF), 0);
  ASSERT_EQ(c.has_depth(), d.has_depth());
  if (c.has_depth()) {
    EXPECT_EQ(cv::norm(c.depth, d.depth, cv::NORM_INF), 0);
  }
  EXPECT_EQ(c.camera.K(), d.camera.K());
  EXPECT_TRUE(c.world_from_base.isApprox(d.world_from_base, 1e-12));
  EXPECT_TRUE(c.base_from_camera.isApprox(d.base_from_camera, 1e-12));
  EXPECT_NEAR(c.stamp, d.stamp, 1e-9);
  ASSERT_EQ(c.elevation.has_value(), d.elevation.has_value());
  if (c.elevation) {
    EXPECT_EQ(c.elevation->width, d.elevation->width);
    EXPECT_NEAR((c.elevation->origin - d.elevation->origin).norm(), 0, 1e-6);
    for (size_t i = 0; i < c.elevation->data.size(); ++i) {
      const double a = c.elevation->data[i], b = d.elevation->data[i];
      ASSERT_EQ(std::isfinite(a), std::isfinite(b)) << i;
      if (std::isfinite(a)) {
        ASSERT_NEAR(a, b, 1e-6) << i;
      }
    }
  }
  ASSERT_EQ(c.human.has_value() && c.human->smpl, d.human.has_value());
  EXPECT_EQ(c.mask.empty(), d.mask.empty());
}

}  // namespace
}  // namespace oanbv::bag
