#include "app/experiments/benchmark.h"

#include <gtest/gtest.h>

#include <map>

#include <filesystem>
#include <fstream>
#include <set>

#include "app/experiments/sweep.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

BenchOptions Tiny() {
  BenchOptions o;
  o.families = {SceneFamily::kIndoor};
  o.trials = 2;
  o.iterations = 1;
  o.width = 160;
  o.height = 120;
  o.shell.per_shell = 6;
  o.methods = {{NbvMethod::kOaNbv, GeneratorKind::kShell},
               {NbvMethod::kRandom, GeneratorKind::kShell}};
  o.scorers.prednbv.max_predicted_points = 300;
  return o;
}

TEST(BenchMethod, LabelsRoundTrip) {
  BenchMethod m;
  ASSERT_TRUE(FromString("prednbv:elevation", &m));
  EXPECT_EQ(m.scorer, NbvMethod::kPredNbv);
  EXPECT_EQ(m.generator, GeneratorKind::kElevation);
  EXPECT_EQ(m.Label(), "prednbv:elevation");
  ASSERT_TRUE(FromString("volumetric", &m));
  EXPECT_EQ(m.Label(), "volumetric:shell");
  EXPECT_FALSE(FromString("octomap:shell", &m));
  EXPECT_FALSE(FromString("oanbv:sphere", &m));
  ASSERT_TRUE(FromString("oanbv+map:elevation", &m));
  EXPECT_EQ(m.scorer, NbvMethod::kOaNbv);
  EXPECT_TRUE(m.map_occluders);
  EXPECT_EQ(m.Label(), "oanbv+map:elevation");
  ASSERT_TRUE(FromString("oanbv:elevation", &m));
  EXPECT_FALSE(m.map_occluders);
  EXPECT_FALSE(FromString("volumetric+map:shell", &m));  // only OA-NBV scores occlusion
  EXPECT_FALSE(FromString("+map:shell", &m));
  ASSERT_TRUE(FromString("oanbv+frame+map:elevation", &m));
  EXPECT_TRUE(m.map_occluders && m.in_frame_floor);
  EXPECT_EQ(m.Label(), "oanbv+map+frame:elevation");  // one spelling per method
  ASSERT_TRUE(FromString("oanbv+frame", &m));
  EXPECT_EQ(m.Label(), "oanbv+frame:shell");
  EXPECT_FALSE(FromString("oanbv+map+map:shell", &m));
  EXPECT_FALSE(FromString("oanbv+fast:shell", &m));
  EXPECT_FALSE(FromString("oanbv+:shell", &m));
  EXPECT_FALSE(FromString("prednbv+frame:shell", &m));
  ASSERT_TRUE(FromString("oanbv+mapped+map+frame:elevation", &m));
  EXPECT_EQ(m.Label(), "oanbv+map+frame+mapped:elevation");
}

// OA-NBV with the map's occluders runs as its own method: own rows, and the
// same trial's initial view.
TEST(Benchmark, MapOccludersAreAMethodOfTheirOwn) {
  BenchOptions o = Tiny();
  o.families = {SceneFamily::kOutdoor};
  o.trials = 1;
  o.elevation.num_positions = 20;
  o.elevation.num_pitches = 3;
  o.methods = {{NbvMethod::kOaNbv, GeneratorKind::kElevation, false},
               {NbvMethod::kOaNbv, GeneratorKind::kElevation, true}};
  std::string e;
  ASSERT_TRUE(o.IsValid(&e)) << e;
  const std::string csv = test::TempDir("bench_map") + "/b.csv";
  RunBenchmark(o, csv);
  const auto rows = ReadBenchCsv(csv);
  std::map<std::string, std::vector<BenchRow>> by;
  for (const auto& r : rows) by[r.method].push_back(r);
  ASSERT_EQ(by.size(), 2u);
  ASSERT_EQ(by["oanbv:elevation"].size(), by["oanbv+map:elevation"].size());
  EXPECT_EQ(by["oanbv:elevation"][0].n_visible,
            by["oanbv+map:elevation"][0].n_visible);  // iteration 0
  // Every move records the plan's predicted R_vis and the walk there.
  int moves = 0;
  for (const auto& r : rows) {
    if (r.iteration == 0 || r.chosen < 0) {
      EXPECT_EQ(r.predicted_r_vis, -1);
      continue;
    }
    ++moves;
    EXPECT_GE(r.predicted_r_vis, 0) << r.method << " trial " << r.trial;
    EXPECT_LE(r.predicted_r_vis, 1);
    EXPECT_GT(r.walk_m, 0) << r.method << " trial " << r.trial;
  }
  EXPECT_GT(moves, 0);
}

// --estimator none: the target at every view is the body model fitted to
// the person's points (the estimate is dropped before extraction); the
// rows record that target's MPVPE, which differs from the estimator's.
TEST(Benchmark, WithoutAnEstimatorOaNbvPlansOnTheTemplateFit) {
  BenchOptions o = Tiny();
  o.families = {SceneFamily::kOutdoor};
  o.trials = 2;
  o.width = 320;  // at 160 x 120 the hidden person's mask is a few pixels
  o.height = 240;
  o.methods = {{NbvMethod::kOaNbv, GeneratorKind::kShell}};
  const std::string dir = test::TempDir("bench_no_estimator");
  RunBenchmark(o, dir + "/with.csv");
  o.estimator = false;
  RunBenchmark(o, dir + "/without.csv");
  const auto with = ReadBenchCsv(dir + "/with.csv");
  const auto without = ReadBenchCsv(dir + "/without.csv");
  ASSERT_EQ(with.size(), without.size());
  bool fitted = false;
  for (size_t i = 0; i < with.size(); ++i) {
    ASSERT_EQ(with[i].method, without[i].method);
    EXPECT_EQ(with[i].iteration, without[i].iteration);
    if (without[i].mpvpe_mm >= 0 && with[i].mpvpe_mm >= 0) {
      fitted = true;
      EXPECT_NE(with[i].mpvpe_mm, without[i].mpvpe_mm) << "row " << i;
    }
  }
  EXPECT_TRUE(fitted) << "no OA-NBV row had a template-fit target";
}

// --estimator none tries every view with the template fit, also one where
// the simulated estimator saw no one: here the estimator missed (no
// human estimate) while the capture's person mask stays, as when SAM 2
// segments a person SAT-HMR did not return. sim-noisy-gt keeps that view
// without an estimate.
TEST(Benchmark, WithoutAnEstimatorAViewTheEstimatorMissedIsFitted) {
  SimulatorOptions so;
  so.scene.family = SceneFamily::kOutdoor;
  so.scene.env = 3;
  so.scene.seed = 7;
  so.sensor.camera.width = 320;
  so.sensor.camera.height = 240;
  so.write_scene_meshes = false;
  const Simulator sim(so);
  ASSERT_TRUE(sim.human().ok);
  const InitialView view = sim.SampleInitialView(7);
  ASSERT_TRUE(view.found);
  const SimObservation seen = sim.Observe(view.pose, 0, 11);
  ASSERT_TRUE(seen.capture.human.has_value());
  ASSERT_FALSE(seen.capture.mask.empty());
  SimObservation missed = seen;
  missed.capture.human.reset();

  BenchOptions o;
  o.estimator = true;
  const BenchViewTarget with_seen = EstimateBenchView(seen, sim, o);
  EXPECT_TRUE(with_seen.has_state);
  EXPECT_EQ(with_seen.estimate_source.rfind("smpl:", 0), 0u) << with_seen.estimate_source;
  EXPECT_FALSE(EstimateBenchView(missed, sim, o).has_state);  // sim-noisy-gt: unchanged

  o.estimator = false;
  const BenchViewTarget fit_missed = EstimateBenchView(missed, sim, o);
  ASSERT_TRUE(fit_missed.has_state) << "the view the estimator missed got no fit";
  EXPECT_EQ(fit_missed.estimate_source.rfind("template-fit:", 0), 0u) << fit_missed.estimate_source;
  EXPECT_GE(fit_missed.mpvpe_mm, 0);
  // The estimate, when there is one, is not used: the same fit either way.
  const BenchViewTarget fit_seen = EstimateBenchView(seen, sim, o);
  ASSERT_TRUE(fit_seen.has_state);
  EXPECT_EQ(fit_seen.estimate_source, fit_missed.estimate_source);
  EXPECT_EQ(fit_seen.mpvpe_mm, fit_missed.mpvpe_mm);
}

TEST(BenchOptions, RejectsBadShardsAndDuplicates) {
  BenchOptions o = Tiny();
  std::string e;
  EXPECT_TRUE(o.IsValid(&e)) << e;
  o.shard_index = 2;
  o.shard_count = 2;
  EXPECT_FALSE(o.IsValid(&e));
  o = Tiny();
  o.methods.push_back(o.methods[0]);
  EXPECT_FALSE(o.IsValid(&e));
  EXPECT_THROW(RunBenchmark(o, test::TempDir("bad") + "/b.csv"), InputError);
}

TEST(Benchmark, ShardsPartitionTheTrials) {
  BenchOptions o = Tiny();
  o.families = {SceneFamily::kIndoor, SceneFamily::kOutdoor};
  o.trials = 5;
  std::set<int> seen;
  for (int i = 0; i < 3; ++i) {
    o.shard_index = i;
    o.shard_count = 3;
    for (const auto& t : ShardTrials(o)) EXPECT_TRUE(seen.insert(t.global_index).second);
  }
  EXPECT_EQ(seen.size(), 10u);
}

TEST(Benchmark, CsvRoundTripsAndToleratesATornLine) {
  BenchRow r;
  r.family = "outdoor";
  r.trial = 3;
  r.method = "oanbv:shell";
  r.iteration = 2;
  r.success = true;
  r.area = 0.0123;
  r.r_vis = 0.5;
  r.mpvpe_mm = 234.5;
  const std::string path = test::TempDir("csv") + "/b.csv";
  {
    std::ofstream out(path);
    out << BenchCsvHeader() << "\n" << ToCsvLine(r) << "\n" << ToCsvLine(r).substr(0, 20);
  }
  int skipped = 0;
  const auto rows = ReadBenchCsv(path, &skipped);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(skipped, 1);
  EXPECT_EQ(rows[0].method, "oanbv:shell");
  EXPECT_DOUBLE_EQ(rows[0].area, 0.0123);
  EXPECT_DOUBLE_EQ(rows[0].mpvpe_mm, 234.5);
  EXPECT_EQ(rows[0].predicted_r_vis, -1);
  EXPECT_EQ(rows[0].walk_m, -1);
  // The prediction and the walk round-trip; the header before them still reads.
  r.predicted_r_vis = 12.0 / 17;
  r.walk_m = 2.375;
  {
    std::ofstream out(path);
    out << BenchCsvHeader() << "\n" << ToCsvLine(r) << "\n";
  }
  const auto back = ReadBenchCsv(path);
  ASSERT_EQ(back.size(), 1u);
  EXPECT_NEAR(back[0].predicted_r_vis, 12.0 / 17, 1e-6);
  EXPECT_DOUBLE_EQ(back[0].walk_m, 2.375);
  {
    std::string line = ToCsvLine(r);  // the 23 columns of the older header
    for (int cut = 0; cut < 4; ++cut) line = line.substr(0, line.rfind(','));
    std::ofstream out(path);
    out << "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
           "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,"
           "seconds_observe,detector,success_model,success_hog,hog_boxes,end\n"
        << line << ",1\n";
  }
  const auto older = ReadBenchCsv(path);
  ASSERT_EQ(older.size(), 1u);
  EXPECT_EQ(older[0].predicted_r_vis, -1);
  EXPECT_DOUBLE_EQ(older[0].area, 0.0123);
}

TEST(Benchmark, SpearmanCorrelationOfKnownSamples) {
  EXPECT_DOUBLE_EQ(SpearmanCorrelation({1, 2, 3, 4}, {10, 20, 30, 40}), 1.0);
  EXPECT_DOUBLE_EQ(SpearmanCorrelation({1, 2, 3, 4}, {4, 3, 2, 1}), -1.0);
  // Monotone but not linear: still 1.
  EXPECT_DOUBLE_EQ(SpearmanCorrelation({1, 2, 3, 4, 5}, {1, 4, 9, 16, 1000}), 1.0);
  // Ties take average ranks: a = (1, 2.5, 2.5, 4), b = (1, 2, 3, 4) -> 0.9487.
  EXPECT_NEAR(SpearmanCorrelation({0.1, 0.5, 0.5, 0.9}, {1, 2, 3, 4}), 0.948683, 1e-6);
  EXPECT_EQ(SpearmanCorrelation({1, 1, 1}, {1, 2, 3}), 0.0);
  EXPECT_EQ(SpearmanCorrelation({1}, {2}), 0.0);
}

TEST(Benchmark, CalibrationComparesThePredictionWithTheOracleAfterTheMove) {
  std::vector<BenchRow> rows;
  // Predicted 17/17 -> observed 15; 10/17 -> 11; 3/17 -> 0 (a bad miss);
  // iteration 0 and rows without a prediction do not count.
  const int predicted[] = {17, 10, 3, -1};
  const int observed[] = {15, 11, 0, 9};
  for (int i = 0; i < 4; ++i) {
    BenchRow r;
    r.family = "indoor";
    r.method = "oanbv:elevation";
    r.trial = i;
    r.iteration = 1;
    r.predicted_r_vis = predicted[i] < 0 ? -1 : predicted[i] / 17.0;
    r.n_visible = observed[i];
    r.walk_m = 1.0 + i;
    rows.push_back(r);
    r.iteration = 0;
    r.predicted_r_vis = 0.5;
    rows.push_back(r);
  }
  const auto c = CalibratePredictions(rows);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].n, 3);
  EXPECT_DOUBLE_EQ(c[0].spearman, 1.0);
  EXPECT_NEAR(c[0].mean_predicted, 30.0 / 51, 1e-12);
  EXPECT_NEAR(c[0].mean_observed, 26.0 / 51, 1e-12);
  EXPECT_NEAR(c[0].mean_abs_error, (2 + 1 + 3) / 51.0, 1e-12);
  EXPECT_NEAR(c[0].share_within_2, 2.0 / 3, 1e-12);
  EXPECT_EQ(c[0].walks, 4);
  EXPECT_DOUBLE_EQ(c[0].walk_mean_m, 2.5);
  EXPECT_DOUBLE_EQ(c[0].walk_median_m, 2.5);
  EXPECT_EQ(c[0].bins[0].n, 1);  // 3/17 = 0.18
  EXPECT_EQ(c[0].bins[2].n, 1);  // 10/17 = 0.59
  EXPECT_EQ(c[0].bins[4].n, 1);  // 17/17 = 1, the last bin includes 1
  const std::string md = CalibrationMarkdown(c);
  EXPECT_NE(md.find("| indoor | oanbv:elevation | 3 | 1.000 |"), std::string::npos) << md;
  EXPECT_NE(CalibrationPlotSvg(c).find("<circle"), std::string::npos);
}

TEST(Benchmark, SummaryTakesThePeakOverIterations) {
  std::vector<BenchRow> rows;
  for (int t = 0; t < 4; ++t)
    for (int it = 0; it <= 3; ++it) {
      BenchRow r;
      r.family = "indoor";
      r.trial = t;
      r.method = "m";
      r.iteration = it;
      r.success = it == 2 || (it == 3 && t < 2);
      r.r_vis = r.success ? 0.5 : 0;
      rows.push_back(r);
    }
  const auto s = Summarize(rows);
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].peak_success_it, 2);
  EXPECT_DOUBLE_EQ(s[0].peak_success.mean, 1.0);
  EXPECT_LE(s[0].peak_success.lo, 1.0);
  EXPECT_DOUBLE_EQ(s[0].iterations[3].success.mean, 0.5);
  const std::string svg = MetricPlotSvg(s, "success");
  EXPECT_NE(svg.find("<svg"), std::string::npos);
  EXPECT_NE(svg.find("polyline"), std::string::npos);
}

TEST(Benchmark, ConfidenceIntervalsStayInsideTheMetricsRange) {
  // Three trials, one success with a tiny area and full visibility: the
  // normal approximation gives a negative lower bound for A and an upper
  // bound above 1 for R_vis; the summary clips both.
  std::vector<BenchRow> rows;
  for (int t = 0; t < 3; ++t)
    for (int it = 0; it <= 1; ++it) {
      BenchRow r;
      r.family = "outdoor";
      r.trial = t;
      r.method = "m";
      r.iteration = it;
      r.success = it == 1;
      r.area = (it == 1 && t == 0) ? 0.3 : 0.0;
      r.r_vis = it == 1 ? (t == 2 ? 0.7 : 1.0) : 0.0;
      r.mpvpe_mm = t == 0 ? 5 : 400;
      rows.push_back(r);
    }
  const auto s = Summarize(rows);
  ASSERT_EQ(s.size(), 1u);
  const IterationStat& i1 = s[0].iterations[1];
  EXPECT_NEAR(i1.area.mean, 0.1, 1e-12);
  EXPECT_DOUBLE_EQ(i1.area.lo, 0.0);  // unclipped: 0.1 - 1.96 * 0.173 / sqrt(3) < 0
  EXPECT_GT(i1.area.hi, i1.area.mean);
  EXPECT_DOUBLE_EQ(i1.r_vis.hi, 1.0);  // unclipped: 0.9 + 0.196 > 1
  EXPECT_LT(i1.r_vis.lo, i1.r_vis.mean);
  EXPECT_GE(i1.mpvpe_mm.lo, 0.0);
}

TEST(Benchmark, ResumesWithoutRedoingCompleteUnits) {
  const BenchOptions o = Tiny();
  const std::string path = test::TempDir("resume") + "/bench.csv";
  const int first = RunBenchmark(o, path);
  EXPECT_EQ(first, 4);  // 2 trials x 2 methods
  const auto rows = ReadBenchCsv(path);
  EXPECT_EQ(rows.size(), 4u * (o.iterations + 1));
  for (const auto& r : rows) {
    EXPECT_GE(r.area, 0);
    EXPECT_LE(r.r_vis, 1);
    if (!r.success) {
      EXPECT_EQ(r.r_vis, 0);
    }
  }
  EXPECT_EQ(RunBenchmark(o, path), 0);
  EXPECT_EQ(ReadBenchCsv(path).size(), rows.size());
}

TEST(Sweep, GridCoversTheSimplexAndFindsAPlantedOptimum) {
  // Two candidates per trial: one best by S_o with high R_vis, one by S_a.
  std::vector<SweepCandidate> c;
  for (int t = 0; t < 6; ++t) {
    c.push_back({t, "indoor", 0, 0.5, 0.01, 0.9, 0.8 + 0.02 * t});
    c.push_back({t, "indoor", 1, 0.9, 0.05, 0.2, 0.1});
  }
  const SweepResult r = SweepWeights(c, 0.02);
  EXPECT_EQ(r.cells.size(), 51u * 52u / 2u);
  EXPECT_GT(r.best.w_o, 0.05);
  EXPECT_NEAR(r.paper.w_o, 0.82, 0.011);
  EXPECT_THROW(SweepWeights(c, 0.03), InputError);
}

}  // namespace
}  // namespace oanbv

namespace oanbv {
namespace {

TEST(Benchmark, AViewWithoutDepthIsDataNotAnAbort) {
  // Outdoor trial 5 at the defaults: an elevation-map step moves the robot
  // to a pose whose camera sees the person but returns no depth (closer than
  // the sensor's minimum range everywhere). Before the fix the whole run
  // stopped with "extraction: the scene cloud is empty"; now that step has
  // no estimate and the loop goes on from the last one.
  BenchOptions o;
  o.families = {SceneFamily::kOutdoor};
  o.trials = 6;
  o.methods = {{NbvMethod::kOaNbv, GeneratorKind::kElevation}};
  std::vector<BenchRow> rows;
  ASSERT_NO_THROW(rows = RunTrial(o, TrialId{SceneFamily::kOutdoor, 5}));
  ASSERT_EQ(rows.size(), static_cast<size_t>(o.iterations + 1));
  for (const auto& r : rows) {
    EXPECT_EQ(r.trial, 5);
    EXPECT_GE(r.area, 0);
  }
}

}  // namespace
}  // namespace oanbv
