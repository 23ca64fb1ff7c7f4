// The paper's simulation experiments (Sec. IV):
// the iterative render-evaluate-move loop, its CSV / Table I summary / plots,
// and the two ablations (part vs full mesh alignment; elevation vs shell
// candidates). docs/RESULTS.md records the numbers; docs/BENCHMARKS.md
// ("Benchmark loop") the wall times.
//
// One trial (family f, trial t) of the loop, for every method:
//   0. the scene (env = t mod 15, seed from the base seed and t) and an
//      occluded initial view (by default InitialViewRule::kHard: 1-3 of 17
//      keypoints and at most 25 % of the body's surface visible);
//      iteration 0 is that view (identical for every method);
//   for k = 1..iterations:
//   1. Algorithm 1 on the current observation (the capture in memory:
//      mask, SMPL estimate, cloud) -> TargetState; when the person was not
//      detected in it, the last TargetState is kept (no new estimate).
//      With --estimator none every view is tried without the simulated
//      estimate (person finder, then the template fit), whether or not the
//      simulated estimator saw someone; a view where no one is found, or
//      there is no depth, keeps the last TargetState likewise;
//   2. candidates around the target centroid (elevation map or shell, the
//      method's generator; seed per trial and k);
//   3. the method's scores (core/baselines/baselines.h) -> i*;
//   4. the robot moves to i* (Move below) and the simulator observes again;
//   5. metrics of the new view (below).
//
// Moving: elevation candidates are robot poses (x, y, yaw, pitch). A shell
// candidate is a free camera pose. With shell_free (default, the paper's
// simulation protocol: Blender's camera flies to the shell viewpoint) it is
// observed as a free camera (Simulator::ObserveCamera). Without it (the
// real robot, --shell-map) it is executed as the robot pose whose camera
// sits above the candidate's ground point: base placed so the camera's xy
// is the candidate's, heading to the target, pitch = the candidate's
// depression angle clamped to the robot's pitch range; its camera height is
// then the robot's, not the shell's (docs/RESULTS.md).
//
// Metrics of a view (paper Sec. IV "Metrics"):
//   success   of the detector chosen by BenchOptions::success_detector:
//             model (default): the detector model: the simulator wrote a
//             person (enough mask pixels), at least `min_keypoints` COCO
//             keypoints are visible to the ground-truth oracle and
//             A >= min_area — a stand-in for "SAT-HMR returns a box with
//             confidence > 0.3";
//             hog: OpenCV's HOG people detector on the rendered RGB matched
//             against the ground-truth person mask's box
//             (app/pipeline/hog_detector.h has the rule);
//             both: runs both; `model` decides success, A and R_vis (so
//             Table I stays comparable) and HOG's verdict is recorded beside
//             it. Every row names its deciding detector (column `detector`)
//             and carries success_model and, when HOG ran, success_hog;
//   A         person pixels / image pixels (rendered instance ids); 0 when
//             the detector fails (paper: "If detection fails, we set A = 0");
//   R_vis     oracle-visible COCO keypoints / 17; 0 when detection fails;
//   MPVPE     of M_aligned (Algorithm 1 on that view) against the
//             ground-truth mesh, mm; empty when there was no estimate.
//
// Randomness: every seed derives from BenchOptions::seed, the trial and the
// iteration, so a trial's rows do not depend on sharding or resumption.
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/experiments/step_cause.h"
#include "app/pipeline/hog_detector.h"
#include "core/baselines/baselines.h"
#include "core/perception/extraction.h"
#include "core/planning/candidates.h"
#include "datasets/sim_scene.h"

namespace oanbv {

struct SimObservation;  // datasets/simulator.h
class Simulator;        // datasets/simulator.h

// Scene seed of trial `trial` of `family`, attempt 0..7 (a trial whose
// scene has no initial view in the band tries the next): independent
// streams per base seed, family and trial. Trial t's sub-environment is
// t mod 15.
uint32_t TrialSeed(uint32_t base, SceneFamily family, int trial, int attempt);

// A method of the benchmark: a scorer and the candidate generator it uses.
struct BenchMethod {
  NbvMethod scorer = NbvMethod::kOaNbv;
  GeneratorKind generator = GeneratorKind::kShell;
  // OA-NBV only: the step's elevation map adds occluders (core/planning/map_occluders.h),
  // as `oanbv plan` does by default. Label "oanbv+map:elevation".
  bool map_occluders = false;
  // OA-NBV only: recommend only views with min_in_frame (0.25) of the body
  // in frame, as `oanbv plan` does by default. Label "oanbv+frame:...".
  bool in_frame_floor = false;
  // OA-NBV only, an experiment: recommend the best view whose lines of sight
  // are mostly mapped (unmapped share < 0.25) when there is one
  // (BestPreferringMappedViews). Label "oanbv+mapped:...".
  bool prefer_mapped = false;
  std::string Label() const;  // "oanbv:shell", "oanbv+map+frame:elevation"
};
// "oanbv:shell", "volumetric" (= :shell), "oanbv:elevation", "oanbv+map:elevation",
// "oanbv+map+frame:elevation" (modifiers in any order). False if unknown,
// and for a modifier on another scorer.
bool FromString(const std::string& text, BenchMethod* method);

struct DetectorModelOptions {
  int min_keypoints = 3;    // oracle-visible COCO keypoints for a detection
  double min_area = 0.002;  // A floor (share of the image)
  bool IsValid(std::string* error) const;
};

// Which detector decides success (see "Metrics of a view" above).
enum class SuccessDetector { kModel, kHog, kBoth };
const char* ToString(SuccessDetector detector);  // "model" | "hog" | "both"
bool FromString(const std::string& text, SuccessDetector* detector);

struct BenchOptions {
  std::vector<SceneFamily> families = {SceneFamily::kIndoor, SceneFamily::kOutdoor};
  int trials = 20;         // per family; trial t uses env t mod 15
  int iterations = 5;      // NBV steps after the initial view; 1..20
  std::uint32_t seed = 0;  // base seed
  std::vector<BenchMethod> methods = {{NbvMethod::kOaNbv, GeneratorKind::kShell},
                                      {NbvMethod::kVolumetric, GeneratorKind::kShell},
                                      {NbvMethod::kPredNbv, GeneratorKind::kShell}};
  int width = 320, height = 240;  // px, simulated camera in the loop (fx scales)
  // The initial view (datasets/simulator.h InitialViewOptions): keypoint
  // share band and surface bound; the defaults are InitialViewRule::kHard.
  double min_visible = 0.05, max_visible = 0.20;
  double max_visible_surface = 0.25;
  ShellGeneratorOptions shell = [] {
    ShellGeneratorOptions s;
    s.per_shell = 30;  // the paper uses 100; 30 x 7 shells = 210 (time)
    return s;
  }();
  ElevationGeneratorOptions elevation = [] {
    ElevationGeneratorOptions e;
    e.num_pitches = 5;  // the paper uses 10 (time)
    return e;
  }();
  // Shell candidates are free cameras (the paper's simulation): selectable
  // regardless of the elevation map and observed from the shell pose itself.
  // false = only those whose ground projection is a reachable cell of the
  // current map, executed as a robot pose under them (see "Moving").
  bool shell_free = true;
  ScorerOptions scorers = [] {
    ScorerOptions s;
    s.prednbv.max_predicted_points = 1500;  // HPR per candidate (time)
    return s;
  }();  // weights, volumetric and Pred-NBV settings
  ExtractionOptions extraction;
  // What OA-NBV's target comes from at each view: the simulated mesh
  // estimator (its noisy ground truth, "sim-noisy-gt"), or none, as on a
  // robot whose estimator saw no one: the person is located (the capture's
  // mask) and the body model fitted to their points (app/pipeline/
  // person_finder.h, core/perception/template_fit.h).
  bool estimator = true;  // --estimator sim-noisy-gt | none
  DetectorModelOptions detector;
  SuccessDetector success_detector = SuccessDetector::kModel;
  HogDetectorOptions hog;
  // Thresholds of the failure causes (app/experiments/step_cause.h).
  StepCauseOptions causes;
  // Forces the person's pose preset (core/body/body_presets.h, e.g. "standing");
  // empty = the placement mode's own (lying / sitting, datasets/sim_human.h).
  std::string person_preset;
  int shard_index = 0, shard_count = 1;  // this process runs trials g with g mod count == index
  bool IsValid(std::string* error) const;
};

// One CSV row: one trial x method x iteration (columns: docs/BENCH_CSV.md).
struct BenchRow {
  std::string family;
  int env = 0;
  std::uint32_t seed = 0;
  int trial = 0;
  std::string method;  // BenchMethod::Label()
  int iteration = 0;
  bool success = false;            // of the deciding detector (`detector`)
  std::string detector = "model";  // "model" | "hog": which detector `success` is
  bool success_model = false;      // the detector model's verdict (always computed)
  int success_hog = -1;            // HOG's verdict: 1 / 0, -1 = not run (empty in the CSV)
  int hog_boxes = -1;              // HOG detections anywhere in the image, -1 = not run
  double area = 0;                 // A (0 when not detected)
  double r_vis = 0;                // R_vis (0 when not detected)
  int n_visible = 0;               // oracle keypoints visible (regardless of detection)
  double mpvpe_mm = -1;            // < 0: no estimate
  int n_candidates = 0, n_reachable = 0, n_in_obstacle = 0;  // of the step that led here
  int chosen = -1;            // candidate index chosen (-1: iteration 0 or no move)
  bool in_collision = false;  // the simulator found the robot pose in collision
  double seconds_plan = 0, seconds_observe = 0;
  // R_vis the plan predicted for the view chosen (its body prediction,
  // core/planning/body_visibility.h), compared with n_visible / 17 after
  // the move; -1: no prediction (iteration 0, no move, a baseline).
  double predicted_r_vis = -1;
  // Length of the walk to the chosen base (core/planning/walk.h), m; -1:
  // no walk (no move, a free camera, no map).
  double walk_m = -1;
  // Why the step failed or collided (app/experiments/step_cause.h, ToString
  // of StepCause); empty for a detected, collision-free step and iteration 0.
  std::string cause;
};

std::string BenchCsvHeader();
std::string ToCsvLine(const BenchRow& row);
// Reads a bench CSV; malformed or torn (incomplete last) lines are skipped
// and counted in *skipped. Also reads the older headers: without the cause
// (rows get an empty cause), without predicted_r_vis and walk_m, and without
// the detector columns (rows get detector "model", success_model = success,
// no HOG).
// Throws InputError when the header is neither.
std::vector<BenchRow> ReadBenchCsv(const std::string& path, int* skipped = nullptr);
// Later rows with the same (family, trial, method, iteration) replace earlier ones.
std::vector<BenchRow> Deduplicated(const std::vector<BenchRow>& rows);

// What a shard ran with. `oanbv bench` writes it as shard.json in its
// output directory before the first trial; a resumed run and the merge
// compare it, so rows made by different options or code are never mixed.
struct ShardRecord {
  std::string version;     // the code version (app::CodeVersion())
  nlohmann::json options;  // BenchOptionsJson: everything that changes a row
  int index = 0, count = 1;
  nlohmann::json ToJson() const;
  // Throws InputError naming `where` on a malformed record.
  static ShardRecord FromJson(const nlohmann::json& j, const std::string& where);
};

// The output directory `dir` holds one run: writes dir/shard.json when the
// directory has none (and no `data_file` from before records existed), else
// checks that it is `record` (same run, same shard). Throws InputError.
void WriteOrCheckShardRecord(const std::string& dir, const std::string& data_file,
                             const ShardRecord& record);

// The shard records next to `data_files` (each file's directory's
// shard.json) are of one run: same version, options and shard count, no
// shard twice, and all present unless `allow_partial`. Inputs without any
// record pass with a warning on stderr (older outputs). Throws InputError
// naming the file and the first difference. Returns the common record.
std::optional<ShardRecord> CheckShardSet(const std::vector<std::string>& data_files,
                                         bool allow_partial, std::vector<int>* indices = nullptr);

// Every option that changes a row (thread counts and the shard do not).
nlohmann::json BenchOptionsJson(const BenchOptions& options);

// Empty when `a` and `b` are shards of one run (same version, options and
// shard count); else the first difference, e.g. "options.trials: 8 vs 10".
std::string ShardDifference(const ShardRecord& a, const ShardRecord& b);

// The trial list of the options (after sharding): (family, trial) pairs.
struct TrialId {
  SceneFamily family = SceneFamily::kIndoor;
  int trial = 0;
  int global_index = 0;
};
std::vector<TrialId> ShardTrials(const BenchOptions& options);

struct BenchProgress {
  size_t done = 0, total = 0;  // trial x method units
  std::string label;
};

// Runs every trial x method of this shard not already complete in
// `csv_path` (resumable: rows are appended, each unit's rows in one write
// and flush; a torn last line from an interrupted run is cut off first).
// Returns the number of units run. Throws InputError on invalid options.
int RunBenchmark(const BenchOptions& options, const std::string& csv_path,
                 const std::function<void(const BenchProgress&)>& progress = nullptr);

// Runs one trial for every method (no files); for tests.
std::vector<BenchRow> RunTrial(const BenchOptions& options, const TrialId& trial);

// The ground-truth person mask of an observation (CV_8UC1, 255 = person;
// from the rendered instance ids in truth/instance_mask.png), and HOG on the
// observation's rendered RGB against it: exactly what the loop records.
cv::Mat TruthPersonMask(const SimObservation& observation);
HogDetectionResult DetectHog(const SimObservation& observation, const HogDetectorOptions& options);

// Step 1 of the loop on one observation, as RunTrial runs it with
// `options.estimator` and `options.extraction`: whether the view gives a
// target state for the next step, where its mesh came from
// (TargetExtraction::estimate_source: "smpl:<model>" for the simulated
// estimate, "template-fit:<preset>" for the fit) and its MPVPE against the
// simulator's true mesh (mm; -1 without a state).
struct BenchViewTarget {
  bool has_state = false;
  std::string estimate_source;
  double mpvpe_mm = -1;
};
BenchViewTarget EstimateBenchView(const SimObservation& observation, const Simulator& sim,
                                  const BenchOptions& options);

// ---- summary (Table I) ----

struct MetricStat {
  int n = 0;
  double mean = 0, lo = 0, hi = 0;  // 95 % CI (Wilson for success, normal for the others)
};
struct IterationStat {
  MetricStat success, area, r_vis, mpvpe_mm;
  MetricStat success_model, success_hog;  // success_hog.n = 0 when HOG did not run
  // Rows with a HOG verdict, by (model, HOG) verdicts; agreement = steps - model_only - hog_only.
  int hog_steps = 0, hog_both = 0, hog_model_only = 0, hog_only = 0;
  double candidates = 0, reachable_share = 0, in_obstacle_share = 0;
};
struct MethodSummary {
  std::string family, method;
  std::vector<IterationStat> iterations;  // index = iteration
  // Table I: the peak over iterations 1..K of the mean, and where it was.
  MetricStat peak_success, peak_area, peak_r_vis;
  int peak_success_it = 0, peak_area_it = 0, peak_r_vis_it = 0;
  int trials = 0;
  std::string detector;         // the rows' deciding detector ("model" | "hog" | "mixed")
  MetricStat peak_success_hog;  // peak over 1..K of the HOG success (n = 0: not run)
  int peak_success_hog_it = 0;
  // Failure causes over iterations 1..K (app/experiments/step_cause.h):
  // steps, steps with a cause, the count per cause (ToString key), and the
  // failing or colliding steps without one (rows from a CSV before the
  // column).
  int cause_steps = 0, caused_steps = 0, cause_unrecorded = 0;
  std::map<std::string, int> causes;
};
// Whether a cause can be assigned in the rows of a method (label) decided by
// `detector`: pitch_missed needs elevation candidates, border a robot base
// (not a free shell camera: n/a for ":shell" unless some row has it),
// detector_failed a detector other than the model.
bool CauseApplies(StepCause cause, const MethodSummary& summary);
std::vector<MethodSummary> Summarize(const std::vector<BenchRow>& rows);
std::string SummaryMarkdown(const std::vector<MethodSummary>& summary);
nlohmann::ordered_json SummaryJson(const std::vector<MethodSummary>& summary);
// How well the plan's predicted R_vis of the chosen view (BenchRow::
// predicted_r_vis) matches the oracle's after the move (n_visible / 17,
// detected or not), per family and method, over the steps with a
// prediction; and the walk to the chosen bases.
struct CalibrationBin {
  double lo = 0, hi = 0;  // predicted R_vis in [lo, hi)
  int n = 0;
  double mean_predicted = 0, mean_observed = 0;
};
struct PredictionCalibration {
  std::string family, method;
  int n = 0;            // steps with a prediction
  double spearman = 0;  // rank correlation of predicted and observed
  double mean_predicted = 0, mean_observed = 0;
  double mean_abs_error = 0;         // |predicted - observed|
  double share_within_2 = 0;         // steps whose keypoint count is within 2 of the prediction
  std::vector<CalibrationBin> bins;  // 5 bins of width 0.2
  int walks = 0;                     // steps with a walk (any method)
  double walk_mean_m = 0, walk_median_m = 0;
};
std::vector<PredictionCalibration> CalibratePredictions(const std::vector<BenchRow>& rows);
std::string CalibrationMarkdown(const std::vector<PredictionCalibration>& calibration);
// Observed against predicted R_vis, one panel per family, the diagonal and
// each method's binned means.
std::string CalibrationPlotSvg(const std::vector<PredictionCalibration>& calibration);

// Spearman's rank correlation (average ranks for ties); 0 when either
// sample is constant or there are fewer than 2 pairs.
double SpearmanCorrelation(const std::vector<double>& a, const std::vector<double>& b);

// success.svg, area.svg, r_vis.svg: metric against iteration, one panel per family.
std::string MetricPlotSvg(const std::vector<MethodSummary>& summary, const std::string& metric);
// Writes summary.md, summary.json, the three SVGs, calibration.md and
// calibration.svg into `dir`, each by
// atomic rename of a temporary file.
void WriteBenchReports(const std::vector<BenchRow>& rows, const std::string& dir);
// Writes `text` to `path` via a temporary sibling and rename.
void WriteFileAtomically(const std::string& path, const std::string& text);

// ---- ablation: part-mesh vs full-mesh alignment, and the template fit ----
//
// Per trial: the scene's occluded initial view (min_visible..max_visible
// keypoints visible), observed once with the simulated mesh estimator.
//   1. Algorithm 1 on it (part-aware): P_tgt, m* and the part labels; then
//      AlignMesh on exactly those inputs in part, full and none mode.
//   2. The same capture with the estimate removed (capture.human.reset();
//      the person mask stays, so the plan path locates the person by it),
//      through the plan path's step 1 (ExtractFromCapture): the body model
//      fitted to the person's points (TemplateFitReport), then aligned as
//      the plan path aligns it.
// Every MPVPE is against the simulator's true mesh, mm.

struct AlignmentAblationOptions {
  int trials = 100;
  std::uint32_t seed = 0;
  SceneFamily family = SceneFamily::kOutdoor;
  double min_visible = 0.10, max_visible = 0.40;  // "heavily occluded"
  int width = 640, height = 480;
  ExtractionOptions extraction;
  int shard_index = 0, shard_count = 1;  // this process runs trials t with t mod count == index
  bool IsValid(std::string* error) const;
};
// Every option that changes a row (the shard does not), for the shard record.
nlohmann::json AlignmentAblationOptionsJson(const AlignmentAblationOptions& options);
struct AlignmentAblationRow {
  int trial = 0, env = 0;
  std::uint32_t seed = 0;
  double keypoint_visibility = 0;
  int n_parts = 0, n_target_points = 0;
  double mpvpe_unaligned_mm = 0, mpvpe_full_mm = 0, mpvpe_part_mm = 0;
  double mpvpe_guess_mm = 0;                  // the initial guess alone (AlignmentMode::kNone)
  double seconds_full = 0, seconds_part = 0;  // AlignMesh wall time
  bool part_fell_back = false;                // no parts reported: part = full
  std::string preset;  // the simulated person's true pose (PlacedHuman::pose_name)
  // Step 2, the template fit; NaN (empty preset) when the plan path found
  // no one or no points there (InputError), see template_failed.
  static constexpr double kNone = std::numeric_limits<double>::quiet_NaN();
  double mpvpe_template_mm = kNone;      // the plan path's aligned mesh (fit, then ICP)
  double mpvpe_template_fit_mm = kNone;  // the fit's best hypothesis before ICP
  // The lowest before-ICP MPVPE among the hypotheses the fit kept (an
  // oracle: whether the operator's choice of hypothesis could reach it).
  double mpvpe_template_kept_min_mm = kNone;
  std::string template_preset;      // the best hypothesis' preset
  double seconds_template = kNone;  // FitTemplate wall time (TemplateFitResult::seconds)
  bool template_failed() const { return std::isnan(mpvpe_template_mm); }
};
struct Distribution {
  int n = 0;
  double mean = 0, q25 = 0, median = 0, q75 = 0, min = 0, max = 0;
};
Distribution Describe(std::vector<double> values);
std::vector<AlignmentAblationRow> RunAlignmentAblation(
    const AlignmentAblationOptions& options,
    const std::function<void(const BenchProgress&)>& progress = nullptr);
std::string AlignmentAblationCsv(const std::vector<AlignmentAblationRow>& rows);
// Reads what AlignmentAblationCsv writes, and the older 13-column layout
// without the preset and template columns (those stay NaN / empty); throws
// InputError naming the file and line on a malformed row.
std::vector<AlignmentAblationRow> ReadAlignmentAblationCsv(const std::string& path);
// The MPVPE distributions of every estimate, the template fit against
// part-aware ICP paired per capture (mean difference, 95 % CI), and the
// means by true pose preset and by visible-keypoint band (0.1 wide).
std::string AlignmentAblationMarkdown(const std::vector<AlignmentAblationRow>& rows);
// The visible-keypoint band of a share, "0.10-0.20" (0.1 wide, lower bound inclusive).
std::string VisibleShareBand(double keypoint_visibility);

}  // namespace oanbv
