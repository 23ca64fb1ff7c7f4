// One capture from a large MCAP recording: `oanbv import BAG --at T` on a
// bag of RealSense-sized frames (640 x 480 rgb8 + 16UC1 depth at 30 Hz,
// /tf at 100 Hz, a height map at 10 Hz) with a summary, so the importer
// seeks with the chunk index instead of reading the file.
//
//   OANBV_BAG_BENCH_GB=4 build/bin/oanbv_bag_import_bench
//
// The bag is written once under $TMPDIR (default /tmp) by our own writer
// and kept between runs (its name holds its size); delete it to rebuild.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <random>

#include <opencv2/core.hpp>

#include "datasets/bag/bag.h"
#include "datasets/bag/bag_import.h"
#include "datasets/bag/mcap_writer.h"
#include "datasets/bag/ros_messages.h"

namespace oanbv::bag {
namespace {
namespace fs = std::filesystem;

constexpr TimeNs kT0 = 1765580000LL * 1'000'000'000LL;

double GigabytesWanted() {
  const char* v = std::getenv("OANBV_BAG_BENCH_GB");
  const double gb = v ? std::atof(v) : 1.0;
  return gb > 0 ? gb : 1.0;
}

std::string BagPath() {
  const char* tmp = std::getenv("TMPDIR");
  const double gb = GigabytesWanted();
  return std::string(tmp ? tmp : "/tmp") + "/oanbv_import_bench_" + std::to_string(gb) + "GB.mcap";
}

// Writes frames until the file holds about `gb` gigabytes. Images carry
// noise so that zstd cannot shrink them to nothing (as real ones).
void WriteBenchBag(const std::string& path, double gb) {
  McapWriteOptions o;
  o.compression = "zstd";
  McapWriter w(path, o);
  auto schema = [&](const std::string& type) {
    return w.AddSchema(type, "ros2msg", Ros2MsgDefinition(type));
  };
  const uint16_t s_image = schema("sensor_msgs/msg/Image");
  const uint16_t s_info = schema("sensor_msgs/msg/CameraInfo");
  const uint16_t s_tf = schema("tf2_msgs/msg/TFMessage");
  const uint16_t s_map = schema("unitree_go/msg/HeightMap");
  const ImportTopics d;
  const uint16_t c_rgb = w.AddChannel(d.rgb.front(), s_image);
  const uint16_t c_info = w.AddChannel(d.camera_info.front(), s_info);
  const uint16_t c_depth = w.AddChannel(d.depth.front(), s_image);
  const uint16_t c_tf = w.AddChannel(d.tf, s_tf);
  const uint16_t c_tf_static = w.AddChannel(d.tf_static, s_tf);
  const uint16_t c_map = w.AddChannel(d.elevation.front(), s_map);
  auto put = [&](uint16_t ch, TimeNs t, const std::vector<uint8_t>& b) {
    w.Write(ch, t, t, b.data(), b.size());
  };
  const std::string optical = "camera_color_optical_frame";
  RosTransform cam;
  cam.header = {kT0, d.base_frame};
  cam.child_frame_id = optical;
  cam.translation = {0.3, 0, 0.1};
  cam.rotation = Eigen::Quaterniond(0.5, -0.5, 0.5, -0.5);  // (w, x, y, z): optical axes
  put(c_tf_static, kT0, EncodeTfMessage({{cam}}));
  std::mt19937 rng(7);
  cv::Mat rgb(480, 640, CV_8UC3), depth(480, 640, CV_16UC1);
  const uint64_t target = static_cast<uint64_t>(gb * 1e9);
  uint64_t written = 0;
  for (int64_t frame = 0; written < target; ++frame) {
    const TimeNs t = kT0 + frame * 1'000'000'000LL / 30;
    cv::randu(rgb, 0, 255);
    cv::randu(depth, 500, 4000);
    const RosHeader h{t, optical};
    for (int k = 0; k < 3; ++k) {
      RosTransform b;
      b.header = {t + k * 10'000'000LL, d.world_frame};
      b.child_frame_id = d.base_frame;
      b.translation = {0.01 * frame, 0, 0.3};
      put(c_tf, b.header.stamp_ns, EncodeTfMessage({{b}}));
    }
    if (frame % 3 == 0) {
      RosHeightMap m;
      m.stamp = static_cast<double>(t) * 1e-9;
      m.frame_id = d.world_frame;
      m.resolution = 0.06f;
      m.width = m.height = 128;
      m.origin = {-3.84f + 0.01f * frame, -3.84f};
      m.data.assign(128 * 128, 0.0f);
      put(c_map, t, EncodeHeightMap(m));
    }
    RosCameraInfo info;
    info.header = h;
    info.width = 640;
    info.height = 480;
    info.distortion_model = "plumb_bob";
    info.d = {0, 0, 0, 0, 0};
    info.k = {615, 0, 320, 0, 615, 240, 0, 0, 1};
    put(c_info, t, EncodeCameraInfo(info));
    const auto depth_bytes = EncodeImage(MatToImage(depth, h));
    const auto rgb_bytes = EncodeImage(MatToImage(rgb, h, true));
    put(c_depth, t, depth_bytes);
    put(c_rgb, t, rgb_bytes);
    written += depth_bytes.size() + rgb_bytes.size();
  }
  w.Close();
}

const std::string& EnsureBag() {
  static const std::string path = [] {
    const std::string p = BagPath();
    if (!fs::exists(p)) WriteBenchBag(p, GigabytesWanted());
    return p;
  }();
  return path;
}

// Open (footer + summary) and import the image nearest the middle.
void BM_ImportOneFrameFromALargeBag(benchmark::State& state) {
  const std::string& path = EnsureBag();
  for (auto _ : state) {
    auto bag = OpenBag(path);
    const double mid =
        static_cast<double>(bag->Summary().end_ns - bag->Summary().start_ns) * 0.5e-9;
    ImportSelection at;
    at.mode = ImportSelection::Mode::kAt;
    at.at = mid;
    auto frames = ImportFrames(*bag, ImportTopics(), at);
    benchmark::DoNotOptimize(frames);
  }
  state.counters["bag_GB"] = static_cast<double>(fs::file_size(path)) / 1e9;
}
BENCHMARK(BM_ImportOneFrameFromALargeBag)->Unit(benchmark::kMillisecond)->Iterations(5);

}  // namespace
}  // namespace oanbv::bag

BENCHMARK_MAIN();
