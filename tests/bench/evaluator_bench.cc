// OA-NBV evaluator benchmark (results in docs/BENCHMARKS.md).
//
// Workload: 1,000 candidates (elevation generator, M = 100 positions x 10
// pitches, seed 1, Go2-like mount 0.28 m ahead / 0.07 m up, tilted 0.2 rad),
// a 300,000-point scene (20k P_tgt on the person's visible side, ground,
// two boxes between robot and person, a wall behind), a 6,890-vertex
// person-shaped mesh, 640x480 camera with f = 615 px.
//
// BM_ScoreDemoCapture: the demo scene's capture instead (what
// `oanbv simulate --family outdoor --env 3 --seed 7` writes: a person lying
// in rubble, 183k scene points), extracted with Algorithm 1 and scored with
// its own 1,000 elevation candidates, as `oanbv plan` does.
#include <benchmark/benchmark.h>

#include <unistd.h>
#include <chrono>
#include <filesystem>
#include <random>

#include "app/pipeline/plan_path.h"
#include "core/perception/extraction.h"
#include "core/planning/candidates.h"
#include "core/planning/evaluator.h"
#include "datasets/capture.h"
#include "datasets/sim_scene.h"
#include "datasets/simulator.h"
#include "tests/core/planning_fixtures.h"

namespace oanbv {
namespace {

struct Workload {
  TargetState state;
  ElevationMap map;
  std::vector<Candidate> candidates;
  PinholeCamera camera = PinholeCamera::FromK(640, 480, {615, 0, 319.5, 0, 615, 239.5, 0, 0, 1});
};

const Workload& GetWorkload() {
  static const Workload w = [] {
    Workload w;
    const Eigen::Vector3d centre(3.0, 0.3, 0.95), radii(0.18, 0.25, 0.85);
    const RobotModel robot = test::Go2Robot();
    const Rigid3d world_from_base = BasePose(0, 0, robot.standing_height, 0);
    const Eigen::Vector3d eye = (world_from_base * robot.base_from_camera).translation();
    w.state.target_centroid_in_world = centre;
    w.state.mesh_vertices_in_world = test::EllipsoidMesh(centre, radii, 6890);
    w.state.target_points_in_world = test::VisibleEllipsoidPoints(centre, radii, eye, 20000, 11);
    std::mt19937 rng(12);
    auto& bg = w.state.background_points_in_world;
    test::AddGroundPoints(-3.8, 7.0, -4.0, 4.0, 0.0, 180000, &rng, &bg);
    test::AddBoxPoints({1.6, -0.2, 0.0}, {2.0, 1.0, 0.9}, 30000, &rng, &bg);
    test::AddBoxPoints({2.0, -1.5, 0.0}, {2.6, -1.0, 1.4}, 20000, &rng, &bg);
    test::AddBoxPoints({6.0, -4.0, 0.0}, {6.2, 4.0, 2.5}, 50000, &rng, &bg);

    w.map = test::FlatMap(128, 128, 0.06, Eigen::Vector2d::Zero(), 0.0);
    test::RaiseBox(&w.map, 1.6, 2.0, -0.2, 1.0, 0.9);
    test::RaiseBox(&w.map, 2.0, 2.6, -1.5, -1.0, 1.4);
    test::RaiseBox(&w.map, centre.x() - 0.18, centre.x() + 0.18, centre.y() - 0.25,
                   centre.y() + 0.25, 1.8);
    GeneratorInput in;
    in.target_centroid_in_world = centre;
    in.world_from_base = world_from_base;
    in.robot = robot;
    in.elevation = &w.map;
    GeneratorOptions o;
    o.seed = 1;
    w.candidates = GenerateCandidates(in, o).candidates;
    return w;
  }();
  return w;
}

// eye: 0 camera (default), 1 position; occluders: 0 background (default), 1 all.
EvaluatorOptions Options(int eye, int threads, int occluders = 0) {
  EvaluatorOptions o;
  o.eye = eye == 0 ? OcclusionEye::kCamera : OcclusionEye::kPosition;
  o.num_threads = threads;
  o.occluders = occluders == 0 ? OccluderSet::kBackground : OccluderSet::kAll;
  return o;
}

void AddCounters(benchmark::State& state, const EvaluationResult& r) {
  size_t n_in = 0, n_occ = 0;
  for (const auto& s : r.scores) {
    n_in += s.n_in;
    n_occ += s.n_occ;
  }
  state.counters["candidates"] = static_cast<double>(r.scores.size());
  state.counters["eyes"] = static_cast<double>(r.n_eyes);
  state.counters["sum_n_in"] = static_cast<double>(n_in);
  state.counters["sum_n_occ"] = static_cast<double>(n_occ);
}

// Whole call: scene index + scoring. Args: eye (0 camera, 1 position),
// threads, occluders (0 background = default, 1 all = P_tgt too).
void BM_ScoreCandidates(benchmark::State& state) {
  const Workload& w = GetWorkload();
  const EvaluatorOptions o =
      Options(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)),
              static_cast<int>(state.range(2)));
  EvaluationResult r;
  for (auto _ : state) {
    r = ScoreCandidates(w.state, w.candidates, w.camera, o);
    benchmark::DoNotOptimize(r.best);
  }
  AddCounters(state, r);
}
BENCHMARK(BM_ScoreCandidates)
    ->ArgNames({"eye", "threads", "all"})
    ->Args({0, 2, 0})
    ->Args({1, 2, 0})
    ->Args({0, 1, 0})
    ->Args({1, 1, 0})
    ->Args({0, 2, 1})
    ->Args({1, 2, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Scoring only, the scene index built once (re-scoring after a weight change).
void BM_ScoreOnly(benchmark::State& state) {
  const Workload& w = GetWorkload();
  const OaNbvScorer scorer(w.state, w.camera, Options(static_cast<int>(state.range(0)), 2));
  EvaluationResult r;
  for (auto _ : state) {
    r = scorer.Score(w.candidates);
    benchmark::DoNotOptimize(r.best);
  }
  AddCounters(state, r);
}
BENCHMARK(BM_ScoreOnly)
    ->ArgName("eye")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_BuildIndex(benchmark::State& state) {
  const Workload& w = GetWorkload();
  for (auto _ : state) {
    OaNbvScorer scorer(w.state, w.camera, Options(0, 2));
    benchmark::DoNotOptimize(&scorer);
  }
}
BENCHMARK(BM_BuildIndex)->Unit(benchmark::kMillisecond)->UseRealTime();

// The reference scorer on the first N candidates (the first N / 10
// positions), checked against the fast scorer on the same candidates. Its
// time scales linearly with the candidate count. Arg: eye.
void BM_ReferenceScore(benchmark::State& state) {
  const Workload& w = GetWorkload();
  const EvaluatorOptions o = Options(static_cast<int>(state.range(0)), 1);
  const std::vector<Candidate> subset(w.candidates.begin(), w.candidates.begin() + 20);
  EvaluationResult ref;
  double seconds = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    ref = ReferenceScore(w.state, subset, w.camera, o);
    benchmark::DoNotOptimize(ref.best);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  const EvaluationResult fast = ScoreCandidates(w.state, subset, w.camera, o);
  double mismatches = 0;
  for (size_t i = 0; i < subset.size(); ++i)
    mismatches +=
        fast.scores[i].n_in != ref.scores[i].n_in || fast.scores[i].n_occ != ref.scores[i].n_occ;
  AddCounters(state, ref);
  state.counters["mismatches"] = mismatches;
  // Extrapolated to the 1,000-candidate workload (linear in candidates).
  state.counters["s_per_1000"] = seconds / state.iterations() * 1000.0 / subset.size();
}
BENCHMARK(BM_ReferenceScore)
    ->ArgName("eye")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace
}  // namespace oanbv

namespace oanbv {
namespace {

struct DemoWorkload {
  TargetState state;
  PinholeCamera camera;
  std::vector<Candidate> candidates;
};

// Simulated, written and read back like a capture on disk, then extracted.
const DemoWorkload& GetDemoWorkload() {
  static const DemoWorkload w = [] {
    SimulatorOptions o;
    SceneFamilyFromString("outdoor", &o.scene.family);
    SubEnvironmentFromString(o.scene.family, "3", &o.scene.env);
    o.scene.seed = 7;
    o.write_scene_meshes = false;
    const SimulateResult r = SimulateCapture(o);
    if (!r.ok) throw std::runtime_error("demo scene: " + r.message);
    const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                      ("oanbv-evaluator-bench-" + std::to_string(::getpid()));
    WriteCapture(r.observation.capture, dir.string(), WriteOptions{true});
    const Capture c = ReadCapture(dir.string());
    std::string cloud_source;
    const ExtractionInput in = ExtractionInputFromCapture(c, SelectBodyModel(""), &cloud_source);
    const PipelineOptions options;
    DemoWorkload w;
    w.state = ExtractTarget(in, options.extraction).state;
    w.camera = c.camera;
    GeneratorInput gi;
    gi.target_centroid_in_world = w.state.target_centroid_in_world;
    gi.world_from_base = c.world_from_base;
    gi.robot = RobotFromCapture(c);
    gi.elevation = c.elevation ? &*c.elevation : nullptr;
    w.candidates = GenerateCandidates(gi, options.plan.generator).candidates;
    std::filesystem::remove_all(dir);
    return w;
  }();
  return w;
}

// Whole call on the demo capture (index + scoring). Args: eye, threads.
void BM_ScoreDemoCapture(benchmark::State& state) {
  const DemoWorkload& w = GetDemoWorkload();
  EvaluatorOptions o;
  o.eye = state.range(0) == 0 ? OcclusionEye::kCamera : OcclusionEye::kPosition;
  o.num_threads = static_cast<int>(state.range(1));
  EvaluationResult r;
  for (auto _ : state) {
    r = ScoreCandidates(w.state, w.candidates, w.camera, o);
    benchmark::DoNotOptimize(r.best);
  }
  AddCounters(state, r);
  state.counters["scene_points"] = static_cast<double>(r.n_scene);
}
BENCHMARK(BM_ScoreDemoCapture)
    ->ArgNames({"eye", "threads"})
    ->Args({0, 2})
    ->Args({1, 2})
    ->Args({0, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace oanbv

BENCHMARK_MAIN();
