// ROS 2 bag container benchmark (datasets/bag/mcap.h).
//
// Workload: a recording written by our McapWriter into a fresh directory
// under /tmp (removed at exit): a 30 Hz camera topic of 256 KiB images
// (sensor_msgs/msg/Image-sized payloads, about 2.5:1 compressible) and a
// 100 Hz /tf topic of 200-byte messages, 4 MiB chunks.
//   - indexed.mcap: zstd chunks with a summary, OANBV_BAG_BENCH_GB gigabytes
//     of messages (default 1; a developer can run 4);
//   - scan_zstd.mcap / scan_none.mcap: zstd and uncompressed chunks without a
//     summary, min(OANBV_BAG_BENCH_GB, 1) GB, so opening them scans them.
//
// BM_OpenAndFindOneMessage: open indexed.mcap (footer + summary only) and
//   read the one /tf message at a time taken from across the recording,
//   through the chunk index.
// BM_FindOneMessage: the same read on an open reader.
// BM_OpenWithoutSummary/{zstd,none}: the linear scan at open (every chunk
//   decompressed and CRC-checked, the data section CRC); bytes/s = file
//   bytes scanned per second.
// BM_ReadEverything: every message of indexed.mcap through Read.
//
//   build/bin/oanbv_bag_bench [--benchmark_filter=...]
//   OANBV_BAG_BENCH_GB=4 build/bin/oanbv_bag_bench
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "datasets/bag/bag.h"
#include "datasets/bag/mcap_writer.h"

namespace oanbv::bag {
namespace {
namespace fs = std::filesystem;

constexpr TimeNs kStart = 1'700'000'000'000'000'000;
constexpr size_t kImageBytes = 256 << 10;
constexpr size_t kTfBytes = 200;

struct Recording {
  std::string dir;
  std::string indexed, scan_zstd, scan_none;
  std::vector<TimeNs> tf_times;  // of indexed.mcap
  uint64_t indexed_messages = 0;
};

double Gigabytes() {
  const char* env = std::getenv("OANBV_BAG_BENCH_GB");
  const double gb = env && *env ? std::atof(env) : 1.0;
  return gb > 0 ? gb : 1.0;
}

// Image-like payloads: smooth gradients with one bit of noise per byte.
std::vector<std::vector<uint8_t>> ImagePayloads() {
  std::vector<std::vector<uint8_t>> out(8, std::vector<uint8_t>(kImageBytes));
  uint32_t lcg = 12345;
  for (size_t k = 0; k < out.size(); ++k) {
    auto& p = out[k];
    p[0] = 0, p[1] = 1, p[2] = 0, p[3] = 0;  // CDR header
    for (size_t i = 4; i < p.size(); ++i) {
      lcg = lcg * 1664525u + 1013904223u;
      p[i] = static_cast<uint8_t>(((i % 1920) / 8 + (i / 1920) / 4 + k * 9) + (lcg >> 31));
    }
  }
  return out;
}

// Writes `bytes` of messages; returns the /tf log times.
std::vector<TimeNs> Write(const std::string& path, const McapWriteOptions& o, uint64_t bytes,
                          uint64_t* messages) {
  static const auto images = ImagePayloads();
  std::vector<uint8_t> tf(kTfBytes, 7);
  tf[0] = 0, tf[1] = 1, tf[2] = 0, tf[3] = 0;
  McapWriter w(path, o);
  const uint16_t image_schema = w.AddSchema("sensor_msgs/msg/Image", "ros2msg", "");
  const uint16_t tf_schema = w.AddSchema("tf2_msgs/msg/TFMessage", "ros2msg", "");
  const uint16_t image = w.AddChannel("/camera/color/image_raw", image_schema);
  const uint16_t tf_channel = w.AddChannel("/tf", tf_schema);
  std::vector<TimeNs> tf_times;
  uint64_t written = 0, n = 0;
  // 10 ms steps: /tf every step, an image every third (33 Hz).
  for (int64_t step = 0; written < bytes; ++step) {
    const TimeNs t = kStart + step * 10'000'000;
    w.Write(tf_channel, t, t, tf.data(), tf.size());
    tf_times.push_back(t);
    written += tf.size();
    ++n;
    if (step % 3 == 0) {
      const auto& img = images[static_cast<size_t>(step / 3) % images.size()];
      w.Write(image, t + 1, t + 1, img.data(), img.size());
      written += img.size();
      ++n;
    }
  }
  w.Close();
  *messages = n;
  return tf_times;
}

const Recording& GetRecording() {
  static const Recording* r = [] {
    auto* rec = new Recording;
    char tmpl[] = "/tmp/oanbv-bag-bench-XXXXXX";
    rec->dir = ::mkdtemp(tmpl);
    std::atexit([] { fs::remove_all(GetRecording().dir); });
    const double gb = Gigabytes();
    const uint64_t big = static_cast<uint64_t>(gb * 1e9);
    const uint64_t small = static_cast<uint64_t>(std::min(gb, 1.0) * 1e9);
    rec->indexed = rec->dir + "/indexed.mcap";
    rec->scan_zstd = rec->dir + "/scan_zstd.mcap";
    rec->scan_none = rec->dir + "/scan_none.mcap";
    McapWriteOptions o;
    rec->tf_times = Write(rec->indexed, o, big, &rec->indexed_messages);
    o.summary = false;
    uint64_t unused;
    Write(rec->scan_zstd, o, small, &unused);
    o.compression = "";
    Write(rec->scan_none, o, small, &unused);
    return rec;
  }();
  return *r;
}

// A deterministic walk over the /tf times.
TimeNs NextTime(const Recording& r, uint64_t* state) {
  *state = *state * 6364136223846793005ull + 1442695040888963407ull;
  return r.tf_times[(*state >> 33) % r.tf_times.size()];
}

uint64_t ReadOne(BagReader& reader, TimeNs t) {
  ReadFilter f;
  f.topics = {"/tf"};
  f.start_ns = f.end_ns = t;
  uint64_t n = 0;
  reader.Read(f, [&](const BagMessage&) { return ++n, true; });
  return n;
}

void BM_OpenAndFindOneMessage(benchmark::State& state) {
  const Recording& r = GetRecording();
  uint64_t walk = 1;
  for (auto _ : state) {
    auto reader = OpenBag(r.indexed);
    if (ReadOne(*reader, NextTime(r, &walk)) != 1) state.SkipWithError("not exactly one message");
  }
  state.counters["file_GB"] = static_cast<double>(fs::file_size(r.indexed)) / 1e9;
}
BENCHMARK(BM_OpenAndFindOneMessage)->Unit(benchmark::kMicrosecond);

void BM_FindOneMessage(benchmark::State& state) {
  const Recording& r = GetRecording();
  auto reader = OpenBag(r.indexed);
  uint64_t walk = 2;
  for (auto _ : state)
    if (ReadOne(*reader, NextTime(r, &walk)) != 1) state.SkipWithError("not exactly one message");
  state.counters["file_GB"] = static_cast<double>(fs::file_size(r.indexed)) / 1e9;
}
BENCHMARK(BM_FindOneMessage)->Unit(benchmark::kMicrosecond);

void BM_OpenWithoutSummary(benchmark::State& state) {
  const Recording& r = GetRecording();
  const std::string& path = state.range(0) ? r.scan_zstd : r.scan_none;
  state.SetLabel(state.range(0) ? "zstd" : "none");
  const uint64_t bytes = fs::file_size(path);
  for (auto _ : state) {
    auto reader = OpenBag(path);
    benchmark::DoNotOptimize(reader->Summary().message_count);
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes * state.iterations()));
}
BENCHMARK(BM_OpenWithoutSummary)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ReadEverything(benchmark::State& state) {
  const Recording& r = GetRecording();
  auto reader = OpenBag(r.indexed);
  const uint64_t bytes = fs::file_size(r.indexed);
  for (auto _ : state) {
    uint64_t n = 0, sum = 0;
    reader->Read({}, [&](const BagMessage& m) { return ++n, sum += m.data[m.size - 1], true; });
    if (n != r.indexed_messages) state.SkipWithError("message count differs");
    benchmark::DoNotOptimize(sum);
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes * state.iterations()));
}
BENCHMARK(BM_ReadEverything)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace oanbv::bag

BENCHMARK_MAIN();
