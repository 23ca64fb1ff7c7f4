// `oanbv bench` — the paper's simulation experiments.
//
//   oanbv bench --out DIR [--trials 20] [--families indoor,outdoor]
//               [--methods oanbv:shell,volumetric:shell,prednbv:shell]
//               [--shard i/n] [--iterations 5]          (resumable: rerun to continue)
//               [--initial-view hard|moderate] [--min-visible F] [--max-visible F]
//               [--max-visible-surface F]               (the initial view; hard by default)
//               [--detector model|hog|both] [--hog-upscale 1.5] [--person-preset NAME]
//               [--threads N]                           (N threads per process: scorers,
//                                                        llvmpipe, OpenCV; 0 = their defaults)
//   oanbv bench merge --out DIR SHARD_DIR_OR_CSV...      (shards -> one CSV + reports)
//   oanbv bench scenes --out DIR [--trials 20] [--seed 0]  (occluder densities of the scenes)
//   oanbv bench align --out DIR [--trials 100]           (part vs full mesh alignment, and
//                                                        the template fit without the estimate)
//
// Outputs in DIR: bench.csv (one row per trial x method x iteration, with
// each failing step's cause; docs/BENCH_CSV.md), summary.md / summary.json
// (Table I: peak over iterations 1..K, 95 % CI; failure causes),
// success.svg, area.svg, r_vis.svg.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>

#include "app/cli/command.h"
#include "app/cli/plan_flags.h"
#include "app/experiments/benchmark.h"
#include "app/experiments/scene_stats.h"
#include "app/pipeline/app_util.h"
#include "app/pipeline/version.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"
#include "render/gl_context.h"

namespace oanbv::app {
namespace {

namespace fs = std::filesystem;

struct BenchArgs {
  std::string out;
  int trials = 20;
  int iterations = 5;
  uint32_t seed = 0;
  std::string families = "indoor,outdoor";
  std::string methods = "oanbv:shell,volumetric:shell,prednbv:shell";
  std::string shard = "0/1";
  int width = 320, height = 240;
  int per_shell = 30;
  int positions = 100, pitches = 5;
  int volumetric_stride = 8;
  double voxel = 0.10;
  std::string prediction = "mesh";
  double w_v = kDefaultWv, w_a = kDefaultWa, w_o = kDefaultWo;
  std::string weights;  // --weights w_v,w_a,w_o (as plan and serve); overrides the defaults
  std::string occlusion_eye = "camera", occluders = "background";
  // The initial view: a named rule (datasets/simulator.h InitialViewRule),
  // and its bounds when given on their own (NaN = the rule's).
  std::string initial_view = "hard";
  double min_visible = std::nan(""), max_visible = std::nan(""), max_visible_surface = std::nan("");
  bool quiet = false;
  bool shell_map = false;
  std::string detector = "model";
  std::string estimator = "sim-noisy-gt";
  double hog_upscale = HogDetectorOptions().upscale;
  std::string person_preset;
  int threads = 0;                  // 0 = each component's default
  std::vector<std::string> inputs;  // merge
  bool partial = false;             // merge: allow missing shards
};

std::vector<std::string> SplitList(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

// The initial-view bounds of --initial-view, with --min-visible,
// --max-visible and --max-visible-surface given on their own replacing the
// rule's.
InitialViewOptions InitialViewOf(const BenchArgs& a) {
  InitialViewOptions v = InitialViewRuleFlag(a.initial_view);
  if (!std::isnan(a.min_visible)) v.min_visible = a.min_visible;
  if (!std::isnan(a.max_visible)) v.max_visible = a.max_visible;
  if (!std::isnan(a.max_visible_surface)) v.max_visible_surface = a.max_visible_surface;
  std::string error;
  if (!v.IsValid(&error)) throw InputError("--initial-view", "", error);
  return v;
}

BenchOptions ToOptions(const BenchArgs& a) {
  BenchOptions o;
  o.families.clear();
  for (const auto& f : SplitList(a.families)) {
    SceneFamily fam;
    if (!SceneFamilyFromString(f, &fam))
      throw InputError("--families", "", "unknown family \"" + f + "\"");
    o.families.push_back(fam);
  }
  o.methods.clear();
  for (const auto& m : SplitList(a.methods)) {
    BenchMethod bm;
    if (!FromString(m, &bm))
      throw InputError(
          "--methods", "",
          "unknown method \"" + m +
              "\" (SCORER[:GENERATOR], scorer oanbv|volumetric|prednbv|random, generator "
              "shell|elevation; OA-NBV alone takes the modifiers +map, +frame, +mapped, each "
              "once)");
    o.methods.push_back(bm);
  }
  ParseShard(a.shard, &o.shard_index, &o.shard_count);
  o.trials = a.trials;
  o.iterations = a.iterations;
  o.seed = a.seed;
  o.width = a.width;
  o.height = a.height;
  o.shell.per_shell = a.per_shell;
  o.elevation.num_positions = a.positions;
  o.elevation.num_pitches = a.pitches;
  o.scorers.volumetric.pixel_stride = a.volumetric_stride;
  o.scorers.volumetric.resolution = a.voxel;
  if (!FromString(a.prediction, &o.scorers.prednbv.prediction))
    throw InputError("--prediction", "", "must be \"mesh\" or \"symmetric\"");
  o.scorers.oanbv.w_v = a.w_v;
  o.scorers.oanbv.w_a = a.w_a;
  o.scorers.oanbv.w_o = a.w_o;
  if (!a.weights.empty()) {
    const auto w = ParseNumberList(a.weights, "--weights", 3);
    o.scorers.oanbv.w_v = w[0];
    o.scorers.oanbv.w_a = w[1];
    o.scorers.oanbv.w_o = w[2];
  }
  ApplyOcclusionFlags(a.occlusion_eye, a.occluders, &o.scorers.oanbv);
  const InitialViewOptions view = InitialViewOf(a);
  o.min_visible = view.min_visible;
  o.max_visible = view.max_visible;
  o.max_visible_surface = view.max_visible_surface;
  o.shell_free = !a.shell_map;
  if (a.estimator != "sim-noisy-gt" && a.estimator != "none")
    throw InputError("--estimator", "",
                     "must be \"sim-noisy-gt\" or \"none\", got \"" + a.estimator + "\"");
  o.estimator = a.estimator == "sim-noisy-gt";
  if (!FromString(a.detector, &o.success_detector))
    throw InputError("--detector", "",
                     "must be \"model\", \"hog\" or \"both\", got \"" + a.detector + "\"");
  o.hog.upscale = a.hog_upscale;
  o.person_preset = a.person_preset;
  if (a.threads < 0 || a.threads > 64)
    throw InputError("--threads", "", "must be in 0..64 (0 = defaults)");
  if (a.threads > 0) {
    o.scorers.oanbv.num_threads = a.threads;
    o.scorers.volumetric.num_threads = a.threads;
  }
  std::string error;
  if (!o.IsValid(&error)) throw InputError("bench", "", error);
  return o;
}

int RunBench(const BenchArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  const BenchOptions o = ToOptions(a);
  if (a.threads > 0) {
    // The whole process on N threads: OpenCV's pool (TBB on Debian) and
    // llvmpipe's rasteriser (LP_NUM_THREADS, read when the context is made,
    // so it is created here, before the first render).
    cv::setNumThreads(a.threads);
    render::GlContextOptions gl = render::GlContextOptions::FromEnvironment();
    gl.lp_num_threads = a.threads;
    render::GlContext::Instance(gl);
  }
  fs::create_directories(a.out);
  const std::string csv = (fs::path(a.out) / "bench.csv").string();
  // The shard record: a resumed run must be the same run (same options and
  // code), so its rows can be merged with the other shards'.
  ShardRecord record;
  record.version = CodeVersion();
  record.options = BenchOptionsJson(o);
  record.index = o.shard_index;
  record.count = o.shard_count;
  WriteOrCheckShardRecord(a.out, "bench.csv", record);
  const auto t0 = std::chrono::steady_clock::now();
  std::unique_ptr<Progress> bar;
  size_t first_done = 0;
  bool first = true;
  const int ran = RunBenchmark(o, csv, [&](const BenchProgress& p) {
    if (first) {
      first_done = p.done;
      first = false;
      if (!a.quiet) bar = std::make_unique<Progress>("bench", p.total);
    }
    if (bar) bar->Update(p.done);
  });
  if (bar) bar->Finish();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  int skipped = 0;
  const auto rows = ReadBenchCsv(csv, &skipped);
  WriteBenchReports(rows, a.out);
  std::cout << "ran " << ran << " trial x method units (" << first_done << " already done) in "
            << std::fixed << std::setprecision(1) << seconds << " s; " << rows.size() << " rows in "
            << csv << "\n"
            << "reports: " << a.out
            << "/summary.md, summary.json, success.svg, area.svg, r_vis.svg\n";
  const std::string md = SummaryMarkdown(Summarize(rows));
  std::cout << md.substr(0, md.find("\nPer iteration")) << "\n";
  return kExitOk;
}

int RunMerge(const BenchArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  if (a.inputs.empty())
    throw InputError("merge", "", "give the shard directories or CSVs to merge");
  std::vector<BenchRow> rows;
  std::vector<std::string> csvs;
  for (const auto& in : a.inputs) {
    const std::string csv = fs::is_directory(in) ? (fs::path(in) / "bench.csv").string() : in;
    if (!fs::exists(csv)) throw InputError(csv, "", "no such bench CSV");
    csvs.push_back(csv);
  }
  // Shards of one run only (same code version, options, shard count; all there).
  std::vector<int> indices;
  const std::optional<ShardRecord> first = CheckShardSet(csvs, a.partial, &indices);
  for (const auto& csv : csvs) {
    const auto r = ReadBenchCsv(csv);
    rows.insert(rows.end(), r.begin(), r.end());
  }
  rows = Deduplicated(rows);
  fs::create_directories(a.out);
  std::string text = BenchCsvHeader() + "\n";
  for (const auto& r : rows) text += ToCsvLine(r) + "\n";
  WriteFileAtomically((fs::path(a.out) / "bench.csv").string(), text);
  if (first) {
    nlohmann::json merged = first->ToJson();
    merged["shard"] = nullptr;
    merged["merged_shards"] = indices;
    WriteFileAtomically((fs::path(a.out) / "merge.json").string(), merged.dump(1) + "\n");
  }
  WriteBenchReports(rows, a.out);
  std::cout << "merged " << rows.size() << " rows from " << a.inputs.size() << " inputs into "
            << a.out << "\n";
  return kExitOk;
}

int RunAlign(const BenchArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<AlignmentAblationRow> rows;
  if (!a.inputs.empty()) {
    // Merge the shards of one run (--from), in trial order.
    std::vector<std::string> csvs;
    for (const auto& in : a.inputs)
      csvs.push_back(fs::is_directory(in) ? (fs::path(in) / "alignment.csv").string() : in);
    CheckShardSet(csvs, a.partial);
    for (const auto& csv : csvs) {
      const auto r = ReadAlignmentAblationCsv(csv);
      rows.insert(rows.end(), r.begin(), r.end());
    }
    std::stable_sort(rows.begin(), rows.end(),
                     [](const AlignmentAblationRow& x, const AlignmentAblationRow& y) {
                       return x.trial < y.trial;
                     });
  } else {
    AlignmentAblationOptions o;
    o.trials = a.trials;
    o.seed = a.seed;
    const InitialViewOptions view = InitialViewOf(a);  // "moderate" with max 0.4 (preparse)
    o.min_visible = view.min_visible;
    o.max_visible = view.max_visible;
    o.width = a.width;
    o.height = a.height;
    ParseShard(a.shard, &o.shard_index, &o.shard_count);
    const auto fams = SplitList(a.families);
    if (fams.size() != 1 || !SceneFamilyFromString(fams[0], &o.family))
      throw InputError("--families", "", "bench align takes one family (e.g. outdoor)");
    std::string error;
    if (!o.IsValid(&error)) throw InputError("bench align", "", error);
    ShardRecord record;
    record.version = CodeVersion();
    record.options = AlignmentAblationOptionsJson(o);
    record.index = o.shard_index;
    record.count = o.shard_count;
    WriteOrCheckShardRecord(a.out, "alignment.csv", record);
    std::unique_ptr<Progress> bar;
    if (!a.quiet) bar = std::make_unique<Progress>("align", o.trials);
    rows = RunAlignmentAblation(o, [&](const BenchProgress& p) {
      if (bar) bar->Update(p.done);
    });
    if (bar) bar->Finish();
  }
  fs::create_directories(a.out);
  WriteFileAtomically((fs::path(a.out) / "alignment.csv").string(), AlignmentAblationCsv(rows));
  const std::string md = AlignmentAblationMarkdown(rows);
  WriteFileAtomically((fs::path(a.out) / "alignment.md").string(), md);
  std::cout << md << "wall time " << std::fixed << std::setprecision(1)
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()
            << " s\n";
  return kExitOk;
}

int RunScenes(const BenchArgs& a) {
  if (a.out.empty()) throw InputError("--out", "", "is required");
  std::vector<SceneFamily> families;
  for (const auto& f : SplitList(a.families)) {
    SceneFamily fam;
    if (!SceneFamilyFromString(f, &fam))
      throw InputError("--families", "", "unknown family \"" + f + "\"");
    families.push_back(fam);
  }
  const SceneDensityOptions o;
  const auto rows = MeasureBenchScenes(families, a.trials, a.seed, o);
  fs::create_directories(a.out);
  WriteFileAtomically((fs::path(a.out) / "scenes.csv").string(), SceneDensityCsv(rows));
  const std::string md = SceneDensityMarkdown(rows, o);
  WriteFileAtomically((fs::path(a.out) / "scenes.md").string(), md);
  std::cout << md;
  return kExitOk;
}

void Setup(CLI::App& parent, Action* action) {
  auto* cmd =
      parent.add_subcommand("bench", "Run the paper's simulation benchmark (resumable, shardable)");
  auto a = std::make_shared<BenchArgs>();
  auto common = [a](CLI::App* c, bool loop) {
    c->add_option("--out", a->out, "Output directory (required)");
    c->add_option("--trials", a->trials, "Trials per family")->capture_default_str();
    c->add_option("--seed", a->seed, "Base seed")->capture_default_str();
    c->add_option("--families", a->families, "Scene families, comma-separated")
        ->capture_default_str();
    c->add_option("--width", a->width, "Simulated image width, px")->capture_default_str();
    c->add_option("--height", a->height, "Simulated image height, px")->capture_default_str();
    if (loop)
      c->add_option("--initial-view", a->initial_view,
                    "Initial-view rule: hard (1-3 of 17 keypoints and at most 25 % of the body's "
                    "surface visible, the paper-like protocol) | moderate (10-60 % of the "
                    "keypoints)")
          ->capture_default_str();
    c->add_option("--min-visible", a->min_visible,
                  loop ? "Initial view: lowest keypoint share (default: the rule's)"
                       : "Initial view: lowest keypoint share (default 0.1)");
    c->add_option("--max-visible", a->max_visible,
                  loop ? "Initial view: highest keypoint share (default: the rule's)"
                       : "Initial view: highest keypoint share (default 0.4)");
    if (loop)
      c->add_option("--max-visible-surface", a->max_visible_surface,
                    "Initial view: highest share of the body's surface visible (default: the "
                    "rule's)");
    c->add_flag("--quiet", a->quiet, "No progress bar");
    if (!loop) return;
    c->add_option("--iterations", a->iterations, "NBV steps after the initial view")
        ->capture_default_str();
    c->add_option("--methods", a->methods,
                  "SCORER[:GENERATOR] list (oanbv|volumetric|prednbv|random : shell|elevation). "
                  "OA-NBV takes "
                  "modifiers, in any combination, as `plan` uses them: +map (the elevation map's "
                  "occluders), +frame "
                  "(recommend only views with 25 % of the body in frame), +mapped (prefer views "
                  "across mapped "
                  "ground); e.g. oanbv+map+frame+mapped:elevation")
        ->capture_default_str();
    c->add_option("--shard", a->shard, "Run shard i of n (trials g with g mod n == i)")
        ->capture_default_str();
    c->add_option("--per-shell", a->per_shell, "Shell candidates per radius (paper: 100)")
        ->capture_default_str();
    c->add_option("--positions", a->positions, "Elevation candidates: base positions M")
        ->capture_default_str();
    c->add_option("--pitches", a->pitches, "Elevation candidates: pitches per position (paper: 10)")
        ->capture_default_str();
    c->add_option("--volumetric-stride", a->volumetric_stride, "Volumetric-NBV ray grid step, px")
        ->capture_default_str();
    c->add_option("--voxel", a->voxel, "Volumetric-NBV OctoMap resolution, m")
        ->capture_default_str();
    c->add_option("--prediction", a->prediction, "Pred-NBV completion: mesh | symmetric")
        ->capture_default_str();
    c->add_flag("--shell-map-reachability", a->shell_map,
                "Shell candidates must project onto reachable map cells (default: free cameras, as "
                "the paper's simulation)");
    c->add_option("--estimator", a->estimator,
                  "What OA-NBV's target comes from: sim-noisy-gt (the simulated mesh estimator) | "
                  "none (no estimator: the person's mask and a fit of the body model to their "
                  "points; docs/EXTRACTION.md)")
        ->capture_default_str();
    c->add_option("--detector", a->detector,
                  "Success detector: model (visibility-based detector model) | hog (OpenCV HOG "
                  "people detector "
                  "on the rendered RGB) | both (model decides, HOG recorded beside it)")
        ->capture_default_str();
    c->add_option("--hog-upscale", a->hog_upscale,
                  "HOG: image scale before detection (64x128 window)")
        ->capture_default_str();
    c->add_option(
        "--person-preset", a->person_preset,
        "Force the person's pose preset (e.g. standing); default: lying / sitting by placement");
    c->add_option(
         "--threads", a->threads,
         "Threads per process for scorers, llvmpipe (sets LP_NUM_THREADS) and OpenCV; 0 = defaults "
         "(scorers 2, llvmpipe = cores). --threads 1 gives one core per shard")
        ->capture_default_str();
    auto* weights = c->add_option("--weights", a->weights,
                                  "OA-NBV w_v,w_a,w_o (Eq. 2; >= 0, sum 1; default " +
                                      DefaultWeightsText() + "), as in plan and serve");
    for (auto [flag, value, name] :
         {std::tuple{"--wv", &a->w_v, "w_v"}, std::tuple{"--wa", &a->w_a, "w_a"},
          std::tuple{"--wo", &a->w_o, "w_o"}})
      c->add_option(flag, *value,
                    std::string("OA-NBV ") + name + " alone (older spelling of --weights)")
          ->capture_default_str()
          ->excludes(weights);
    AddOcclusionFlags(c, &a->occlusion_eye, &a->occluders);
  };
  common(cmd, true);
  auto* merge = cmd->add_subcommand("merge", "Merge shard outputs into one CSV and reports");
  merge->add_option("--out", a->out, "Output directory (required)");
  merge->add_option("inputs", a->inputs, "Shard directories or bench.csv files")->required();
  merge->add_flag("--partial", a->partial,
                  "Merge the shards that are there even when some of the run's shards are missing");
  auto* align = cmd->add_subcommand(
      "align",
      "Ablation: MPVPE of part-mesh vs full-mesh alignment, and of the template fit on the same "
      "capture with its estimate removed (alignment.csv, alignment.md). Defaults here: --trials "
      "100 --families outdoor --width 640 --height 480 --max-visible 0.4");
  {
    // Defaults of the alignment ablation differ from the loop's.
    align->preparse_callback([a](size_t) {
      a->trials = 100;
      a->families = "outdoor";
      a->width = 640;
      a->height = 480;
      a->initial_view = "moderate";
      a->max_visible = 0.40;
    });
    common(align, false);
    align->add_option("--shard", a->shard, "Run shard i of n (trials t with t mod n == i)")
        ->capture_default_str();
    align->add_option("--from", a->inputs,
                      "Merge the alignment.csv of these shard directories instead of running");
    align->add_flag("--partial", a->partial,
                    "With --from: merge even when some shards are missing");
  }
  auto* scenes = cmd->add_subcommand(
      "scenes",
      "Occluder densities of the bench's scenes (scenes.md, scenes.csv): objects by kind and the "
      "share of the area covered at step and camera height, whole scene and near the person");
  scenes->add_option("--out", a->out, "Output directory (required)");
  scenes->add_option("--trials", a->trials, "Trials (scenes) per family")->capture_default_str();
  scenes->add_option("--seed", a->seed, "Base seed (the bench's trial scenes)")
      ->capture_default_str();
  scenes->add_option("--families", a->families, "Scene families, comma-separated")
      ->capture_default_str();
  cmd->require_subcommand(0, 1);
  scenes->callback([a, action] { *action = [a] { return RunScenes(*a); }; });
  merge->callback([a, action] { *action = [a] { return RunMerge(*a); }; });
  align->callback([a, action] { *action = [a] { return RunAlign(*a); }; });
  cmd->callback([a, action, cmd] {
    if (cmd->get_subcommands().empty()) *action = [a] { return RunBench(*a); };
  });
}

}  // namespace
OANBV_REGISTER_COMMAND(bench, Setup);
}  // namespace oanbv::app
