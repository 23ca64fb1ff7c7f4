#include "app/experiments/step_cause.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <string>

#include <opencv2/core.hpp>

#include "app/experiments/benchmark.h"
#include "datasets/simulator.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

// ------------------------------------------------------------ the rule --

// A moved, framed, occluded step with an estimate close to the truth.
StepEvidence Occluded() {
  StepEvidence e;
  e.moved = true;
  e.person_mask = true;
  e.n_in_view = 17;
  e.n_visible = 1;
  e.area = 0.01;
  e.has_estimate = true;
  e.centroid_error_m = 0.1;
  e.mpvpe_mm = 120;
  e.n_occluded = 16;
  e.n_occluded_unseen = 0;
  return e;
}

StepCause Cause(const StepEvidence& e) { return ClassifyStep(e, StepCauseOptions()).cause; }

TEST(StepCause, NamesRoundTrip) {
  for (StepCause c : AllStepCauses()) {
    StepCause back = StepCause::kNone;
    ASSERT_TRUE(FromString(ToString(c), &back)) << ToString(c);
    EXPECT_EQ(back, c);
  }
  StepCause none = StepCause::kOther;
  ASSERT_TRUE(FromString("", &none));
  EXPECT_EQ(none, StepCause::kNone);
  EXPECT_FALSE(FromString("occluded", &none));
  EXPECT_EQ(AllStepCauses().size(), 11u);
}

TEST(StepCause, OptionsAreValidated) {
  StepCauseOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.seen_radius_m = 0;
  EXPECT_FALSE(o.IsValid(&error));
  o = StepCauseOptions();
  o.pitch_step_rad = -1;
  EXPECT_FALSE(o.IsValid(&error));
  BenchOptions b;
  b.causes.max_mpvpe_mm = std::nan("");
  EXPECT_FALSE(b.IsValid(&error));
}

TEST(StepCause, EachCauseFromConstructedEvidence) {
  StepEvidence e = Occluded();
  EXPECT_EQ(Cause(e), StepCause::kOccludedSeen);  // every occluded line passes a seen point
  e.n_occluded_unseen = 8;                        // half unseen
  EXPECT_EQ(Cause(e), StepCause::kOccludedUnseen);
  e.border_applicable = true;
  e.unmapped_distance_m = 0.40;  // <= 0.35 + 0.12
  EXPECT_EQ(Cause(e), StepCause::kBorder);
  e.unmapped_distance_m = 0.60;
  EXPECT_EQ(Cause(e), StepCause::kOccludedUnseen);
  e.n_occluded_unseen = 7;  // fewer than half unseen: the occluder was seen
  e.unmapped_distance_m = 0.10;
  EXPECT_EQ(Cause(e), StepCause::kOccludedSeen);

  // Not framed: cropped, or pitch sampling missed.
  e = Occluded();
  e.n_in_view = 2;
  EXPECT_EQ(Cause(e), StepCause::kCropped);
  e.pitch_applicable = true;
  e.sampled_pitches = 5;
  e.sampled_framing = 0;
  e.range_pitches = 31;
  e.range_framing = 4;
  EXPECT_EQ(Cause(e), StepCause::kPitchMissed);
  e.sampled_framing = 1;  // a sampled pitch framed it; the scorer chose another
  EXPECT_EQ(Cause(e), StepCause::kCropped);
  e.sampled_framing = 0;
  e.range_framing = 0;  // no pitch frames the person from this base
  EXPECT_EQ(Cause(e), StepCause::kCropped);

  // The estimate, above either threshold, comes before the symptom.
  e = Occluded();
  e.centroid_error_m = 0.5;
  EXPECT_EQ(Cause(e), StepCause::kEstimateWrong);
  e.centroid_error_m = 0.1;
  e.mpvpe_mm = 650;
  EXPECT_EQ(Cause(e), StepCause::kEstimateWrong);
  e.has_estimate = false;
  EXPECT_EQ(Cause(e), StepCause::kOccludedSeen);

  // A good view the deciding detector rejected.
  e = Occluded();
  e.n_visible = 9;
  EXPECT_EQ(Cause(e), StepCause::kDetectorFailed);
  e.mpvpe_mm = 900;  // a good view is not the estimate's fault
  EXPECT_EQ(Cause(e), StepCause::kDetectorFailed);

  // Enough keypoints but too few pixels.
  e = Occluded();
  e.n_visible = 5;
  e.area = 0.001;
  EXPECT_EQ(Cause(e), StepCause::kTooSmall);

  // No move, collision, success.
  e = Occluded();
  e.moved = false;
  EXPECT_EQ(Cause(e), StepCause::kNoMove);
  e.in_collision = true;
  EXPECT_EQ(Cause(e), StepCause::kCollision);
  e = Occluded();
  e.success = true;
  EXPECT_EQ(Cause(e), StepCause::kNone);
  e.in_collision = true;  // detected, but in collision
  EXPECT_EQ(Cause(e), StepCause::kCollision);
}

TEST(StepCause, ThresholdsComeFromTheOptions) {
  StepEvidence e = Occluded();
  e.centroid_error_m = 0.3;
  StepCauseOptions o;
  EXPECT_EQ(ClassifyStep(e, o).cause, StepCause::kOccludedSeen);
  o.max_centroid_error_m = 0.25;
  EXPECT_EQ(ClassifyStep(e, o).cause, StepCause::kEstimateWrong);
  e = Occluded();
  e.n_occluded_unseen = 16;
  e.border_applicable = true;
  e.unmapped_distance_m = 0.5;
  o = StepCauseOptions();
  EXPECT_EQ(ClassifyStep(e, o).cause, StepCause::kOccludedUnseen);
  o.border_margin_m = 0.2;
  EXPECT_EQ(ClassifyStep(e, o).cause, StepCause::kBorder);
}

TEST(StepCause, UnmappedDistanceCountsHolesAndTheMapEdge) {
  ElevationMap map;
  map.resolution = 0.1;
  map.width = 41;
  map.height = 41;
  map.origin = Eigen::Vector2d(-2, -2);
  map.data.assign(41 * 41, 0.0);
  // Centre (0, 0) is cell (20, 20): the edge is 2.1 m away (cell -1).
  EXPECT_NEAR(UnmappedDistance(map, Eigen::Vector2d(0, 0), 3.0), 2.1, 1e-9);
  EXPECT_NEAR(UnmappedDistance(map, Eigen::Vector2d(0, 0), 1.0), 1.1, 1e-9);  // none that near
  map.At(25, 20) = std::nan("");                                              // 0.5 m along +x
  EXPECT_NEAR(UnmappedDistance(map, Eigen::Vector2d(0, 0), 1.0), 0.5, 1e-9);
}

TEST(StepCause, ALineOfSightIsSeenWhenAPointLiesOnIt) {
  const Eigen::Vector3d camera(0, 0, 1);
  const std::vector<Eigen::Vector3d> kps = {Eigen::Vector3d(4, 0, 1), Eigen::Vector3d(0, 4, 1)};
  std::vector<Eigen::Vector3f> seen;
  EXPECT_EQ(CountUnseenLinesOfSight(camera, kps, seen, 0.05, 0.15), 2);
  seen.emplace_back(2.0f, 0.03f, 1.0f);  // on the first line, 3 cm off
  EXPECT_EQ(CountUnseenLinesOfSight(camera, kps, seen, 0.05, 0.15), 1);
  seen.back() = Eigen::Vector3f(0.0f, 3.9f, 1.0f);  // within the clearance at the keypoint
  EXPECT_EQ(CountUnseenLinesOfSight(camera, kps, seen, 0.05, 0.15), 2);
  seen.back() = Eigen::Vector3f(0.0f, -1.0f, 1.0f);  // behind the camera
  EXPECT_EQ(CountUnseenLinesOfSight(camera, kps, seen, 0.05, 0.15), 2);
}

// ------------------------------------------------------ simulated views --

class StepCauseSim : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SimulatorOptions so;
    so.scene.family = SceneFamily::kIndoor;
    so.scene.env = 2;
    so.scene.seed = 11;
    so.sensor.camera.width = 320;
    so.sensor.camera.height = 240;
    // A heavily occluded view: at most 2 keypoints visible, all 17 in view.
    so.initial_view.min_visible = 0.0;
    so.initial_view.max_visible = 2.0 / 17;
    so.write_scene_meshes = false;
    for (uint32_t seed = 11; seed < 40 && !view_.found; ++seed) {
      so.scene.seed = seed;
      sim_ = new Simulator(so);
      if (sim_->human().ok) view_ = sim_->SampleInitialView(seed);
      if (!view_.found) {
        delete sim_;
        sim_ = nullptr;
      }
    }
  }
  static void TearDownTestSuite() {
    delete sim_;
    sim_ = nullptr;
  }

  // A robot step to `pose` as an elevation candidate with these sampled pitches.
  static StepPlanInfo RobotStep(const RobotPose& pose, std::vector<double> pitches) {
    StepPlanInfo p;
    p.moved = true;
    p.chosen.generator = GeneratorKind::kElevation;
    p.chosen.x = pose.x;
    p.chosen.y = pose.y;
    p.chosen.yaw = pose.yaw;
    p.chosen.pitch = pose.pitch;
    p.sampled_pitches = std::move(pitches);
    p.robot = sim_->options().sensor.robot.ToRobotModel();
    return p;
  }

  // The observation's scene points that are not the person (what a capture
  // of this view would give as P_bg), from its depth and truth mask.
  static std::vector<Eigen::Vector3f> BackgroundPoints(const SimObservation& ob) {
    const cv::Mat person = TruthPersonMask(ob);
    const PinholeCamera& cam = ob.capture.camera;
    const Rigid3d world_from_camera = ob.capture.world_from_camera();
    std::vector<Eigen::Vector3f> out;
    for (int v = 0; v < ob.capture.depth.rows; ++v)
      for (int u = 0; u < ob.capture.depth.cols; ++u) {
        const uint16_t mm = ob.capture.depth.at<uint16_t>(v, u);
        if (mm == 0 || person.at<uchar>(v, u)) continue;
        const double z = mm / 1000.0;
        const Eigen::Vector3d x_in_cam((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z);
        out.push_back((world_from_camera * x_in_cam).cast<float>());
      }
    return out;
  }

  static StepCauseResult Classify(const SimObservation& ob, const StepPlanInfo& plan) {
    const StepCauseOptions o;
    return ClassifyStep(GatherStepEvidence(*sim_, ob, plan, false, 3, 0.002, o), o);
  }

  static Simulator* sim_;
  static InitialView view_;
};
Simulator* StepCauseSim::sim_ = nullptr;
InitialView StepCauseSim::view_;

TEST_F(StepCauseSim, AViewPointedAwayFromThePersonIsCropped) {
  ASSERT_NE(sim_, nullptr) << "no heavily occluded initial view found";
  RobotPose away = view_.pose;
  away.yaw += M_PI;
  const SimObservation ob = sim_->Observe(away, 1, 5);
  ASSERT_FALSE(ob.pose_in_collision);
  ASSERT_LT(ob.keypoints.n_in_view, 3);
  // Every pitch of the range looks away too: the base crops, not the pitches.
  const StepCauseResult r = Classify(ob, RobotStep(away, {away.pitch}));
  EXPECT_EQ(r.cause, StepCause::kCropped) << r.detail;
}

TEST_F(StepCauseSim, AViewAboveThePersonIsAMissedPitchWhenOnlyThatPitchWasSampled) {
  ASSERT_NE(sim_, nullptr);
  RobotPose up = view_.pose;
  up.pitch = -0.75;  // nose up: the person on the ground is below the image
  const SimObservation ob = sim_->Observe(up, 1, 5);
  ASSERT_LT(ob.keypoints.n_in_view, 3);
  const StepCauseResult missed = Classify(ob, RobotStep(up, {-0.75}));
  EXPECT_EQ(missed.cause, StepCause::kPitchMissed) << missed.detail;
  // With the initial view's pitch among the sampled ones, the scorer chose
  // the cropped pitch although a framing one was there.
  const StepCauseResult chosen = Classify(ob, RobotStep(up, {-0.75, view_.pose.pitch}));
  EXPECT_EQ(chosen.cause, StepCause::kCropped) << chosen.detail;
}

TEST_F(StepCauseSim, ABaseInsideAnObjectIsACollision) {
  ASSERT_NE(sim_, nullptr);
  const SolidBox* box = nullptr;
  for (size_t i = 1; i < sim_->scene().objects.size() && !box; ++i)
    for (const SolidBox& b : sim_->scene().objects[i].boxes)
      if (b.half.z() > 0.2 && b.half.x() > 0.2 && b.half.y() > 0.2) {
        box = &b;
        break;
      }
  ASSERT_NE(box, nullptr) << "no box in the scene";
  RobotPose inside = view_.pose;
  inside.x = box->world_from_box.translation().x();
  inside.y = box->world_from_box.translation().y();
  const SimObservation ob = sim_->Observe(inside, 1, 5);
  ASSERT_TRUE(ob.pose_in_collision);
  const StepCauseResult r = Classify(ob, RobotStep(inside, {inside.pitch}));
  EXPECT_EQ(r.cause, StepCause::kCollision) << r.detail;
}

TEST_F(StepCauseSim, AnOccluderTheCaptureDidNotSeeAgainstOneItSaw) {
  ASSERT_NE(sim_, nullptr);
  const SimObservation ob = sim_->Observe(view_.pose, 1, 5);
  ASSERT_EQ(ob.keypoints.n_in_view, 17);
  ASSERT_LT(ob.keypoints.n_visible, 3);
  // A step that planned on a capture with no points at all: the occluder was not seen.
  std::vector<Eigen::Vector3f> nothing;
  StepPlanInfo plan = RobotStep(view_.pose, {view_.pose.pitch});
  plan.seen_points = &nothing;
  const StepCauseResult unseen = Classify(ob, plan);
  EXPECT_EQ(unseen.cause, StepCause::kOccludedUnseen) << unseen.detail;
  // The same view planned on a capture from here: its P_bg holds the occluder.
  const std::vector<Eigen::Vector3f> seen = BackgroundPoints(ob);
  ASSERT_FALSE(seen.empty());
  plan.seen_points = &seen;
  const StepCauseResult saw = Classify(ob, plan);
  EXPECT_EQ(saw.cause, StepCause::kOccludedSeen) << saw.detail;
  // Unseen, and the step's map has no data around the base: the border.
  ElevationMap holes = sim_->GroundTruthMap();
  for (double& h : holes.data) h = std::nan("");
  plan.seen_points = &nothing;
  plan.step_map = &holes;
  const StepCauseResult border = Classify(ob, plan);
  EXPECT_EQ(border.cause, StepCause::kBorder) << border.detail;
  // A free camera has no base: the border does not apply.
  plan.free_camera = true;
  EXPECT_EQ(Classify(ob, plan).cause, StepCause::kOccludedUnseen);
}

TEST_F(StepCauseSim, AnEstimateFarFromThePersonIsWrong) {
  ASSERT_NE(sim_, nullptr);
  const SimObservation ob = sim_->Observe(view_.pose, 1, 5);
  TargetState state;
  for (const auto& v : sim_->human().mesh.vertices)
    state.mesh_vertices_in_world.push_back(v.cast<float>());
  state.target_centroid_in_world = sim_->human().centroid_in_world;
  std::vector<Eigen::Vector3f> nothing;
  StepPlanInfo plan = RobotStep(view_.pose, {view_.pose.pitch});
  plan.seen_points = &nothing;
  plan.state = &state;
  const StepEvidence exact =
      GatherStepEvidence(*sim_, ob, plan, false, 3, 0.002, StepCauseOptions());
  EXPECT_NEAR(exact.centroid_error_m, 0, 1e-6);
  EXPECT_NEAR(exact.mpvpe_mm, 0, 1e-3);
  EXPECT_EQ(Classify(ob, plan).cause, StepCause::kOccludedUnseen);
  for (auto& v : state.mesh_vertices_in_world) v.x() += 0.8f;
  state.target_centroid_in_world.x() += 0.8;
  const StepCauseResult r = Classify(ob, plan);
  EXPECT_EQ(r.cause, StepCause::kEstimateWrong) << r.detail;
}

// ------------------------------------------------------------ bench rows --

TEST(BenchCause, TheCsvCarriesTheCauseAndReadsTheHeaderBeforeIt) {
  BenchRow r;
  r.family = "indoor";
  r.method = "oanbv:elevation";
  r.iteration = 1;
  r.cause = "occluded_unseen";
  const std::string path = test::TempDir("cause_csv") + "/b.csv";
  {
    std::ofstream out(path);
    out << BenchCsvHeader() << "\n" << ToCsvLine(r) << "\n";
    BenchRow bad = r;
    bad.cause = "gremlins";  // not a cause: the row is skipped
    out << ToCsvLine(bad) << "\n";
  }
  EXPECT_NE(BenchCsvHeader().find(",walk_m,cause,end"), std::string::npos);
  int skipped = 0;
  auto rows = ReadBenchCsv(path, &skipped);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(skipped, 1);
  EXPECT_EQ(rows[0].cause, "occluded_unseen");
  // The header before the column.
  {
    std::string line = ToCsvLine(r);
    line = line.substr(0, line.rfind(','));  // drop "end"
    line = line.substr(0, line.rfind(','));  // drop the cause
    std::ofstream out(path);
    out << "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,"
           "n_candidates,n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,"
           "seconds_observe,detector,success_model,success_hog,hog_boxes,predicted_r_vis,"
           "walk_m,end\n"
        << line << ",1\n";
  }
  rows = ReadBenchCsv(path, &skipped);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(skipped, 0);
  EXPECT_EQ(rows[0].cause, "");
  EXPECT_EQ(rows[0].method, "oanbv:elevation");
}

TEST(BenchCause, TheSummaryCountsCausesPerMethodAndFamily) {
  std::vector<BenchRow> rows;
  const char* causes[] = {"", "cropped", "occluded_unseen", "occluded_unseen", "collision"};
  for (const char* method : {"oanbv:elevation", "volumetric:shell"})
    for (int t = 0; t < 5; ++t)
      for (int it = 0; it <= 1; ++it) {
        BenchRow r;
        r.family = "outdoor";
        r.method = method;
        r.trial = t;
        r.iteration = it;
        r.success = it == 0 || t == 0 || t == 4;
        r.in_collision = it == 1 && t == 4;
        if (it == 1) r.cause = causes[t];
        rows.push_back(r);
      }
  rows.push_back(rows.back());  // a duplicate counts once
  BenchRow old;                 // a failing row from before the column
  old.family = "indoor";
  old.method = "oanbv:elevation";
  old.iteration = 1;
  rows.push_back(old);
  const auto summary = Summarize(rows);
  std::map<std::string, const MethodSummary*> by;
  for (const auto& m : summary) by[m.family + " " + m.method] = &m;
  const MethodSummary& e = *by.at("outdoor oanbv:elevation");
  EXPECT_EQ(e.cause_steps, 5);
  EXPECT_EQ(e.caused_steps, 4);
  EXPECT_EQ(e.causes.at("occluded_unseen"), 2);
  EXPECT_EQ(e.causes.at("collision"), 1);
  EXPECT_EQ(by.at("indoor oanbv:elevation")->cause_unrecorded, 1);
  EXPECT_TRUE(CauseApplies(StepCause::kPitchMissed, e));
  EXPECT_FALSE(CauseApplies(StepCause::kPitchMissed, *by.at("outdoor volumetric:shell")));
  EXPECT_FALSE(CauseApplies(StepCause::kBorder, *by.at("outdoor volumetric:shell")));
  EXPECT_FALSE(CauseApplies(StepCause::kDetectorFailed, e));  // the model decides
  const std::string md = SummaryMarkdown(summary);
  EXPECT_NE(md.find("Why steps fail"), std::string::npos) << md;
  EXPECT_NE(md.find("| outdoor | oanbv:elevation | 5 | 4 | 1 (25 %) | 0 (0 %) | n/a |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("1 failing or colliding steps have no cause"), std::string::npos) << md;
  const auto j = SummaryJson(summary);
  bool found = false;
  for (const auto& m : j)
    if (m["family"] == "outdoor" && m["method"] == "volumetric:shell") {
      found = true;
      EXPECT_TRUE(m["causes"]["counts"]["pitch_missed"].is_null());
      EXPECT_EQ(m["causes"]["counts"]["occluded_unseen"], 2);
    }
  EXPECT_TRUE(found);
}

// A small simulated bench: every failing or colliding step k >= 1 gets a
// cause, every other row none.
TEST(BenchCause, EveryFailingStepOfASmallBenchHasACause) {
  BenchOptions o;
  o.families = {SceneFamily::kOutdoor};
  o.trials = 2;
  o.iterations = 2;
  o.elevation.num_positions = 20;
  o.elevation.num_pitches = 3;
  o.methods = {{NbvMethod::kOaNbv, GeneratorKind::kElevation},
               {NbvMethod::kVolumetric, GeneratorKind::kShell}};
  const std::string dir = test::TempDir("bench_causes");
  RunBenchmark(o, dir + "/bench.csv");
  const auto rows = ReadBenchCsv(dir + "/bench.csv");
  ASSERT_EQ(rows.size(), 2u * 2u * 3u);
  int caused = 0;
  for (const auto& r : rows) {
    const bool failed = r.iteration > 0 && (!r.success || r.in_collision);
    EXPECT_EQ(r.cause.empty(), !failed)
        << r.method << " trial " << r.trial << " it " << r.iteration << " cause " << r.cause;
    StepCause c;
    EXPECT_TRUE(FromString(r.cause, &c)) << r.cause;
    if (r.in_collision && r.iteration > 0) {
      EXPECT_EQ(r.cause, "collision");
    }
    if (r.method == "volumetric:shell") {
      EXPECT_NE(r.cause, "pitch_missed");
      EXPECT_NE(r.cause, "border");
    }
    caused += !r.cause.empty();
  }
  WriteBenchReports(rows, dir);
  std::ifstream md(dir + "/summary.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  if (caused > 0) {
    EXPECT_NE(text.find("Why steps fail"), std::string::npos);
  }
}

}  // namespace
}  // namespace oanbv
