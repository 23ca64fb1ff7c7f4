// The optional HOG people detector of `oanbv bench` (app/pipeline/hog_detector.h)
// on real simulator renders.
#include "app/pipeline/hog_detector.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>

#include <opencv2/imgproc.hpp>

#include "app/experiments/benchmark.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

// A camera at `distance` m (horizontal) from the person's centroid, at
// `height` m, looking at the centroid, from heading `azimuth` (rad).
Rigid3d LookAt(const Eigen::Vector3d& target, double azimuth, double distance, double height) {
  const Eigen::Vector3d eye =
      target + Eigen::Vector3d(distance * std::cos(azimuth), distance * std::sin(azimuth), 0);
  Eigen::Vector3d e = eye;
  e.z() = height;
  const Eigen::Vector3d z_cam = (target - e).normalized();                           // forward
  const Eigen::Vector3d x_cam = z_cam.cross(Eigen::Vector3d::UnitZ()).normalized();  // right
  const Eigen::Vector3d y_cam = z_cam.cross(x_cam);                                  // down
  Rigid3d world_from_camera = Rigid3d::Identity();
  Eigen::Matrix3d R;
  R.col(0) = x_cam;
  R.col(1) = y_cam;
  R.col(2) = z_cam;
  world_from_camera.linear() = R;
  world_from_camera.translation() = e;
  return world_from_camera;
}

std::unique_ptr<Simulator> StandingPerson(SceneFamily family, int env, uint32_t seed,
                                          int width = 320, int height = 240) {
  SimulatorOptions so;
  so.scene.family = family;
  so.scene.env = env;
  so.scene.seed = seed;
  so.sensor.camera.width = width;
  so.sensor.camera.height = height;
  so.human.preset = "standing";
  so.write_scene_meshes = false;
  return std::make_unique<Simulator>(so);
}

// The unoccluded view (most oracle-visible keypoints) among 12 headings.
SimObservation BestView(const Simulator& sim, double distance, int* visible) {
  const Eigen::Vector3d c = sim.human().centroid_in_world;
  SimObservation best;
  *visible = -1;
  for (int k = 0; k < 12; ++k) {
    SimObservation ob = sim.ObserveCamera(LookAt(c, k * M_PI / 6, distance, c.z()), 1, 11);
    if (ob.keypoints.n_visible > *visible) {
      *visible = ob.keypoints.n_visible;
      best = std::move(ob);
    }
  }
  return best;
}

TEST(HogDetector, FindsAStandingPersonCloseToTheCamera) {
  // The bench's own path (DetectHog on a simulator observation): an
  // unoccluded standing person 3 m away, ~180 px tall at 320 x 240.
  auto sim = StandingPerson(SceneFamily::kOutdoor, 0, 5);
  ASSERT_TRUE(sim->human().ok) << sim->human().message;
  int visible = 0;
  const SimObservation ob = BestView(*sim, 3.0, &visible);
  ASSERT_EQ(visible, kNumCocoKeypoints);
  const HogDetectionResult r = DetectHog(ob, HogDetectorOptions());
  ASSERT_TRUE(r.has_truth);
  EXPECT_GT(r.truth_box.height, 150);
  ASSERT_FALSE(r.boxes.empty());
  EXPECT_TRUE(r.success);
  EXPECT_GE(r.coverage, 0.9);
  // A tight person box fills well under the whole HOG window (why the rule is not IoU).
  EXPECT_LT(r.fill, 0.9);
  // Closer (~240 px, the person fills the image height): found only thanks to the border.
  const SimObservation near = BestView(*sim, 1.8, &visible);
  EXPECT_TRUE(DetectHog(near, HogDetectorOptions()).success);
  HogDetectorOptions no_border;
  no_border.border = 0;
  EXPECT_FALSE(DetectHog(near, no_border).success);
}

TEST(HogDetector, NoPersonInViewIsNoSuccess) {
  auto sim = StandingPerson(SceneFamily::kOutdoor, 0, 5);
  ASSERT_TRUE(sim->human().ok);
  const Eigen::Vector3d c = sim->human().centroid_in_world;
  // Standing 3 m from the person, looking away from it.
  const Rigid3d looking_at = LookAt(c, 0, 3.0, c.z());
  const Eigen::Vector3d eye = looking_at.translation();
  const Eigen::Vector3d away = eye + (eye - c);
  const SimObservation ob = sim->ObserveCamera(LookAt(away, M_PI, 3.0, c.z()), 1, 11);
  EXPECT_EQ(cv::countNonZero(TruthPersonMask(ob)), 0);
  const HogDetectionResult r = DetectHog(ob, HogDetectorOptions());
  EXPECT_FALSE(r.has_truth);
  EXPECT_FALSE(r.success);
}

TEST(HogDetector, MatchingRuleAndOptions) {
  // A featureless image has no detections; no person pixels -> never a success.
  const cv::Mat grey(240, 320, CV_8UC3, cv::Scalar(128, 128, 128));
  const HogDetectionResult empty = DetectPersonHog(grey, cv::Mat());
  EXPECT_TRUE(empty.boxes.empty());
  EXPECT_FALSE(empty.success);
  HogDetectorOptions o;
  std::string e;
  EXPECT_TRUE(o.IsValid(&e)) << e;
  o.upscale = 0.5;
  EXPECT_FALSE(o.IsValid(&e));
  EXPECT_THROW(DetectPersonHog(grey, cv::Mat(), o), InputError);
  EXPECT_THROW(DetectPersonHog(cv::Mat(240, 320, CV_8UC1), cv::Mat()), InputError);
  EXPECT_THROW(DetectPersonHog(grey, cv::Mat(10, 10, CV_8UC1)), InputError);
}

BenchOptions TinyHog(SuccessDetector d) {
  BenchOptions o;
  o.families = {SceneFamily::kOutdoor};
  o.trials = 1;
  o.iterations = 1;
  o.shell.per_shell = 6;
  o.methods = {{NbvMethod::kRandom, GeneratorKind::kShell}};
  o.success_detector = d;
  o.person_preset = "standing";
  return o;
}

TEST(BenchDetector, NamesAndValidation) {
  SuccessDetector d;
  for (const char* name : {"model", "hog", "both"}) {
    ASSERT_TRUE(FromString(name, &d));
    EXPECT_STREQ(ToString(d), name);
  }
  EXPECT_FALSE(FromString("yolo", &d));
  BenchOptions o = TinyHog(SuccessDetector::kHog);
  std::string e;
  EXPECT_TRUE(o.IsValid(&e)) << e;
  o.person_preset = "flying";
  EXPECT_FALSE(o.IsValid(&e));
  o = TinyHog(SuccessDetector::kHog);
  o.hog.scale_step = 1.0;
  EXPECT_FALSE(o.IsValid(&e));
}

TEST(BenchDetector, CsvCarriesEachDetectorsVerdict) {
  // both: the model decides, HOG is recorded beside it.
  const std::string dir = test::TempDir("both");
  ASSERT_EQ(RunBenchmark(TinyHog(SuccessDetector::kBoth), dir + "/bench.csv"), 1);
  {
    std::ifstream in(dir + "/bench.csv");
    std::string header;
    std::getline(in, header);
    EXPECT_EQ(header, BenchCsvHeader());
    for (const char* column : {",detector,", ",success_model,", ",success_hog,", ",hog_boxes,"})
      EXPECT_NE(header.find(column), std::string::npos) << column;
  }
  const auto rows = ReadBenchCsv(dir + "/bench.csv");
  ASSERT_EQ(rows.size(), 2u);
  for (const auto& r : rows) {
    EXPECT_EQ(r.detector, "model");
    EXPECT_EQ(r.success, r.success_model);
    EXPECT_TRUE(r.success_hog == 0 || r.success_hog == 1);
    EXPECT_GE(r.hog_boxes, 0);
  }
  const std::string md = SummaryMarkdown(Summarize(rows));
  EXPECT_NE(md.find("Success detector: model"), std::string::npos) << md;
  EXPECT_NE(md.find("HOG people detector vs the detector model"), std::string::npos) << md;
  // Resuming the same directory with another setting is refused.
  EXPECT_THROW(RunBenchmark(TinyHog(SuccessDetector::kModel), dir + "/bench.csv"), InputError);
  EXPECT_EQ(RunBenchmark(TinyHog(SuccessDetector::kBoth), dir + "/bench.csv"), 0);

  // hog: HOG decides success and gates A and R_vis.
  const std::string dir2 = test::TempDir("hog");
  ASSERT_EQ(RunBenchmark(TinyHog(SuccessDetector::kHog), dir2 + "/bench.csv"), 1);
  for (const auto& r : ReadBenchCsv(dir2 + "/bench.csv")) {
    EXPECT_EQ(r.detector, "hog");
    EXPECT_EQ(r.success, r.success_hog == 1);
    if (!r.success) {
      EXPECT_EQ(r.r_vis, 0);
      EXPECT_EQ(r.area, 0);
    }
  }
  EXPECT_NE(
      SummaryMarkdown(Summarize(ReadBenchCsv(dir2 + "/bench.csv"))).find("Success detector: hog"),
      std::string::npos);
}

TEST(BenchDetector, ReadsTheOlderCsvWithoutDetectorColumns) {
  const std::string path = test::TempDir("v1") + "/bench.csv";
  test::WriteText(
      path,
      "family,env,seed,trial,method,iteration,success,area,r_vis,n_visible,mpvpe_mm,n_candidates,"
      "n_reachable,n_in_obstacle,chosen,in_collision,seconds_plan,seconds_observe,end\n"
      "indoor,0,4084805779,0,oanbv:shell,0,1,0.00763021,0.294118,5,626.016,0,0,0,-1,0,0,0.1244,"
      "1\n");
  const auto rows = ReadBenchCsv(path);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].detector, "model");
  EXPECT_TRUE(rows[0].success_model);
  EXPECT_EQ(rows[0].success_hog, -1);
  // Round trip through the current format keeps "not run" empty, and the
  // prediction, walk and cause it did not record.
  const std::string line = ToCsvLine(rows[0]);
  EXPECT_NE(line.find(",model,1,,,,,,1"), std::string::npos) << line;
}

TEST(BenchDetector, BadFlagValueIsAUsageError) {
  const std::string out = test::TempDir("cli");
  const auto r = test::RunCli("bench --quiet --trials 1 --out " + out + " --detector yolo");
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("--detector"), std::string::npos) << r.err;
  const auto p = test::RunCli("bench --quiet --trials 1 --out " + out + " --person-preset flying");
  EXPECT_EQ(p.exit_code, 2) << p.err;
  const auto t = test::RunCli("bench --quiet --trials 1 --out " + out + " --threads -1");
  EXPECT_EQ(t.exit_code, 2) << t.err;
}

// The measurement behind the defaults (docs/RESULTS.md, "HOG people
// detector"): detection and time by distance, upscale and border. Run with
// --gtest_also_run_disabled_tests --gtest_filter='HogMeasure.*'.
TEST(HogMeasure, DISABLED_DistanceUpscaleBorder) {
  for (int env = 0; env < 3; ++env) {
    auto sim = StandingPerson(SceneFamily::kOutdoor, env, 5 + env);
    if (!sim->human().ok) continue;
    for (double d : {1.8, 2.5, 3.0, 6.0}) {
      int vis = 0;
      const SimObservation ob = BestView(*sim, d, &vis);
      const cv::Mat mask = TruthPersonMask(ob);
      const cv::Rect g = cv::boundingRect(mask);
      for (double up : {1.0, 1.5, 2.0})
        for (double border : {0.0, 0.25}) {
          HogDetectorOptions o;
          o.upscale = up;
          o.border = border;
          const auto r = DetectPersonHog(ob.capture.rgb, mask, o);
          std::printf(
              "env %d d %.1f vis %d box h %d w %d up %.1f b %.2f: boxes %zu success %d cov %.2f "
              "fill %.2f %.1f ms\n",
              env, d, vis, g.height, g.width, up, border, r.boxes.size(), r.success, r.coverage,
              r.fill, 1000 * r.seconds);
        }
    }
  }
}

}  // namespace
}  // namespace oanbv
