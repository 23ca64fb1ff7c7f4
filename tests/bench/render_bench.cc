// Renderer benchmarks (docs/BENCHMARKS.md, "Rendering").
//
//   build/bin/oanbv_render_bench                       # all
//   build/bin/oanbv_render_bench --benchmark_filter=Preview
//
// Scene: a 640x480 preview of a ~14k-triangle body-sized mesh
// and a ~300k-point scene cloud, uploaded once, rendered from moving poses.
#include <benchmark/benchmark.h>

#include <cmath>
#include <fstream>
#include <string>

#include "render/preview.h"
#include "render/renderer.h"
#include "tests/render/render_fixtures.h"

namespace oanbv::render {
namespace {

long RssKb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

// 300,304 points: a 548 x 548 ground grid over 16 x 16 m (2.9 cm spacing)
// plus nothing else, so every point is inside some view.
Cloud::Ptr SceneCloud() {
  return test::MakeGridCloud({-6, -8, 0}, {16, 0, 0}, {0, 16, 0}, 548, 548);
}

// 14,400 triangles: a person-sized ellipsoid-ish UV sphere (60 x 120).
TriangleMesh BodyMesh() {
  TriangleMesh mesh = test::MakeSphere({2.5f, 0, 0.5f}, 0.5f, 60, 120);
  for (auto& v : mesh.vertices) v.z() = 0.5f + (v.z() - 0.5f) * 1.7f;
  return mesh;
}

const PinholeCamera& Camera640() {
  static const PinholeCamera camera =
      PinholeCamera::FromK(640, 480, {615.0, 0, 319.5, 0, 615.0, 239.5, 0, 0, 1});
  return camera;
}

// Candidate poses on a ring around the person at standing height.
Rigid3d CandidateCamFromWorld(int i) {
  const double a = 0.1 * (i % 63);
  const Eigen::Vector3d target(2.5, 0, 0.5);
  const Eigen::Vector3d eye = target + Eigen::Vector3d(-2.5 * std::cos(a), 2.5 * std::sin(a), 0.6);
  return LookAt(eye, target).inverse();
}

CloudStyle SceneStyle() {
  CloudStyle style;
  style.point_radius = 0.015;  // half the 2.9 cm grid spacing: closed surface
  return style;
}

void BM_Preview640x480(benchmark::State& state) {
  const bool all_outputs = state.range(0) != 0;
  PreviewOptions options;
  options.cloud = SceneStyle();
  PreviewRenderer previews(*SceneCloud(), BodyMesh(), options);
  std::vector<uint8_t> occluded(61 * 120, 0);
  for (size_t i = 0; i < occluded.size(); i += 3) occluded[i] = 1;
  int i = 0;
  for (auto _ : state) {
    if (all_outputs) {
      RenderResult r = previews.RenderAll(Camera640(), CandidateCamFromWorld(i++), occluded);
      benchmark::DoNotOptimize(r.rgb.data);
    } else {
      cv::Mat rgb = previews.Render(Camera640(), CandidateCamFromWorld(i++), occluded);
      benchmark::DoNotOptimize(rgb.data);
    }
  }
  state.counters["fps"] = benchmark::Counter(state.iterations(), benchmark::Counter::kIsRate);
}
// CPU column = whole-process CPU (main thread + llvmpipe rasteriser
// threads), so it shows the work per frame even when other jobs share the
// cores; wall time / fps is what an operator sees.
BENCHMARK(BM_Preview640x480)
    ->Arg(0)
    ->Arg(1)
    ->ArgName("rgb_depth_ids")
    ->Unit(benchmark::kMillisecond)
    ->MeasureProcessCPUTime()
    ->UseRealTime();

// Uploading the scene (the one-off cost the scene handle pays).
void BM_SceneUpload(benchmark::State& state) {
  const Cloud::Ptr cloud = SceneCloud();
  const TriangleMesh mesh = BodyMesh();
  for (auto _ : state) {
    RenderScene scene;
    scene.AddCloud(*cloud, SceneStyle());
    scene.AddMesh(mesh);
  }
}
BENCHMARK(BM_SceneUpload)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ContactSheet12(benchmark::State& state) {
  PreviewOptions options;
  options.cloud = SceneStyle();
  PreviewRenderer previews(*SceneCloud(), BodyMesh(), options);
  std::vector<PreviewRequest> requests(12);
  for (int k = 0; k < 12; ++k) {
    requests[k].cam_from_world = CandidateCamFromWorld(5 * k);
    requests[k].caption = {k + 1, 0.9 - 0.05 * k, 0.5, 0.3, 0.1, ""};
  }
  for (auto _ : state) {
    cv::Mat sheet = RenderContactSheet(previews, Camera640(), requests);
    benchmark::DoNotOptimize(sheet.data);
  }
}
BENCHMARK(BM_ContactSheet12)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->UseRealTime();

// Robustness: 10,000 renders in one process (160x120 with
// all outputs, scene uploaded once, plus a fresh scene every 100 renders).
// Reports RSS before/after and the number of blank frames.
void BM_RenderLoopRss(benchmark::State& state) {
  const PinholeCamera camera = Camera640().Scaled(160, 120);
  Renderer renderer;
  RenderScene scene;
  scene.AddMesh(BodyMesh());
  scene.AddCloud(*test::MakeGridCloud({-6, -8, 0}, {16, 0, 0}, {0, 16, 0}, 200, 200), SceneStyle());
  RenderResult r;
  for (int i = 0; i < 50; ++i) renderer.Render(scene, camera, CandidateCamFromWorld(i), {}, &r);
  const long before = RssKb();
  long blank = 0;
  int i = 0;
  for (auto _ : state) {
    renderer.Render(scene, camera, CandidateCamFromWorld(i), {}, &r);
    if (cv::countNonZero(r.ids) < 500) ++blank;
    if (++i % 100 == 0) {  // scene churn: upload and free a mesh
      RenderScene s;
      s.AddMesh(test::MakeSphere({2.5f, 0, 0.5f}, 0.5f, 16, 32));
    }
  }
  const long after = RssKb();
  state.counters["rss_before_kB"] = before;
  state.counters["rss_after_kB"] = after;
  state.counters["rss_growth_kB"] = after - before;
  state.counters["blank_frames"] = blank;
}
BENCHMARK(BM_RenderLoopRss)->Iterations(10000)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace oanbv::render

BENCHMARK_MAIN();
