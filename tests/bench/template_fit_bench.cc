// Template fit benchmark (core/perception/template_fit.h): the fit of the
// body model's presets to P_tgt when the mesh estimator saw no one.
//
// Workload: simulated captures (datasets/simulator.h, as `oanbv simulate
// --family F --env E --seed S` makes them: 640x480, f = 615 px, a person
// lying, sitting against a wall or under a table, 10-60 % of the COCO
// keypoints visible). P_tgt is the capture's mask lifted from its cloud
// with the default LiftOptions, as extraction does; the depth image is the
// capture's. The simulated estimator's output is ignored.
//
// BM_FitTemplate/i: FitTemplate with the default options on capture i.
//   Counters: target_points (P_tgt), mpvpe_m (best hypothesis vs the
//   ground-truth mesh), best_of_kept_mpvpe_m (the best of the kept three),
//   preset_ok (1 when the best hypothesis is the placed person's preset).
//
//   build/bin/oanbv_template_fit_bench [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "core/perception/alignment.h"
#include "core/perception/mask_lifting.h"
#include "core/perception/template_fit.h"
#include "datasets/simulator.h"

namespace oanbv {
namespace {

struct SimCase {
  std::string name;  // family/env/seed
  std::string truth_pose;
  Capture capture;
  std::vector<Eigen::Vector3f> target;
  MeshVertices truth;
  const BodyModel* model = nullptr;
};

struct CaseSpec {
  SceneFamily family;
  int env;
  uint32_t seed;
};

const std::vector<SimCase>& Cases() {
  static const std::vector<SimCase> cases = [] {
    static std::vector<std::unique_ptr<Simulator>> sims;  // owners of the body models
    std::vector<SimCase> out;
    const CaseSpec specs[] = {
        {SceneFamily::kOutdoor, 3, 7}, {SceneFamily::kIndoor, 0, 1}, {SceneFamily::kIndoor, 5, 2},
        {SceneFamily::kOutdoor, 1, 3}, {SceneFamily::kIndoor, 9, 4}, {SceneFamily::kOutdoor, 8, 5},
    };
    for (const CaseSpec& spec : specs) {
      SimulatorOptions o;
      o.scene.family = spec.family;
      o.scene.env = spec.env;
      o.scene.seed = spec.seed;
      o.write_scene_meshes = false;
      auto sim = std::make_unique<Simulator>(o);
      const InitialView view = sim->SampleInitialView(spec.seed);
      if (!view.found) continue;
      SimObservation ob = sim->Observe(view.pose, 0, SubSeed(spec.seed, 7000));
      if (ob.capture.mask.empty() || !ob.capture.cloud) continue;
      SimCase c;
      c.name = std::string(ToString(spec.family)) + "/" + std::to_string(spec.env) + "/" +
               std::to_string(spec.seed);
      c.truth_pose = sim->human().pose_name;
      c.capture = std::move(ob.capture);
      const LiftResult lift =
          LiftMask(*c.capture.cloud, c.capture.camera, c.capture.world_from_camera().inverse(),
                   c.capture.mask, LiftOptions());
      c.target = lift.target_in_world;
      const auto& v = sim->human().mesh.vertices;
      c.truth.resize(static_cast<Eigen::Index>(v.size()), 3);
      for (size_t i = 0; i < v.size(); ++i)
        c.truth.row(static_cast<Eigen::Index>(i)) = v[i].cast<double>().transpose();
      c.model = &sim->body_model();
      sims.push_back(std::move(sim));
      out.push_back(std::move(c));
    }
    return out;
  }();
  return cases;
}

void BM_FitTemplate(benchmark::State& st) {
  const auto& cases = Cases();
  const size_t i = static_cast<size_t>(st.range(0));
  if (i >= cases.size()) {
    st.SkipWithError("no such simulated capture (initial view not found)");
    return;
  }
  const SimCase& c = cases[i];
  TemplateFitResult r;
  for (auto _ : st) {
    r = FitTemplate(*c.model, c.target, c.capture.depth, c.capture.camera,
                    c.capture.world_from_camera(), TemplateFitOptions());
    benchmark::DoNotOptimize(r.hypotheses.data());
  }
  st.SetLabel(c.name + " " + c.truth_pose + " -> " +
              (r.ok ? r.hypotheses.front().preset : std::string("no fit")));
  st.counters["target_points"] = static_cast<double>(c.target.size());
  if (r.ok) {
    st.counters["mpvpe_m"] = Mpvpe(r.hypotheses.front().vertices_in_world, c.truth);
    double best = 1e9;
    for (const auto& h : r.hypotheses) best = std::min(best, Mpvpe(h.vertices_in_world, c.truth));
    st.counters["best_of_kept_mpvpe_m"] = best;
    st.counters["preset_ok"] =
        c.truth_pose.find(r.hypotheses.front().preset) != std::string::npos ? 1 : 0;
  }
}
BENCHMARK(BM_FitTemplate)->DenseRange(0, 5)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace oanbv

BENCHMARK_MAIN();
