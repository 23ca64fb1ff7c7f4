#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {
namespace fs = std::filesystem;

std::string FixtureDir(bool with_human = true, bool with_mask = true) {
  FixtureOptions o;
  o.width = 320;
  o.height = 240;
  o.with_human = with_human;
  o.with_mask = with_mask;
  const std::string dir = test::TempDir("fixture") + "/cap";
  WriteCapture(MakeFixtureCapture(o), dir);
  return dir;
}

TEST(PlanCli, WritesPlanPreviewsAndReport) {
  const std::string cap = FixtureDir();
  const std::string out = test::TempDir("out") + "/plan";
  const auto r = test::RunCli("plan " + cap + " --positions 20 --pitches 4 --top-k 4 --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  for (const char* f :
       {"plan.json", "overlay.png", "contact_sheet.png", "report.html", "extraction.txt"})
    EXPECT_TRUE(fs::exists(out + "/" + f)) << f;
  const auto plan = nlohmann::json::parse(test::ReadText(out + "/plan.json"));
  EXPECT_EQ(plan["schema"], "oanbv-plan");
  EXPECT_EQ(plan["candidates"].size(), 80u);
  EXPECT_GE(plan["recommended_id"].get<int>(), 0);
  EXPECT_NE(r.out.find("recommended: candidate"), std::string::npos);
  const std::string html = test::ReadText(out + "/report.html");
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);  // self-contained
  EXPECT_EQ(html.find("http://"), std::string::npos);
  EXPECT_EQ(html.find("https://"), std::string::npos);
}

TEST(PlanCli, JsonIsThePlanAndSameSeedSamePlan) {
  const std::string cap = FixtureDir();
  const auto a = test::RunCli("plan " + cap + " --positions 10 --pitches 3 --json --seed 5");
  const auto b = test::RunCli("plan " + cap + " --positions 10 --pitches 3 --json --seed 5");
  ASSERT_EQ(a.exit_code, 0) << a.err;
  const auto ja = nlohmann::json::parse(a.out), jb = nlohmann::json::parse(b.out);
  EXPECT_EQ(ja["plan_id"], jb["plan_id"]);
  EXPECT_EQ(ja["candidates"], jb["candidates"]);
}

TEST(PlanCli, OcclusionFlagsReachThePlan) {
  const std::string cap = FixtureDir();
  const std::string common = "plan " + cap + " --positions 10 --pitches 3 --json --seed 5";
  const auto a = test::RunCli(common);
  const auto b = test::RunCli(common + " --occlusion-eye position --occluders all");
  ASSERT_EQ(a.exit_code, 0) << a.err;
  ASSERT_EQ(b.exit_code, 0) << b.err;
  const auto ja = nlohmann::json::parse(a.out), jb = nlohmann::json::parse(b.out);
  EXPECT_EQ(ja["options"]["occlusion_eye"], "camera");
  EXPECT_EQ(ja["options"]["occluders"], "background");
  EXPECT_EQ(jb["options"]["occlusion_eye"], "position");
  EXPECT_EQ(jb["options"]["occluders"], "all");
  EXPECT_NE(ja["plan_id"], jb["plan_id"]);
  // The person's own points now hide its far side: more occluded vertices in total.
  long occ_a = 0, occ_b = 0;
  for (const auto& c : ja["candidates"]) occ_a += c["n_occ"].get<long>();
  for (const auto& c : jb["candidates"]) occ_b += c["n_occ"].get<long>();
  EXPECT_GT(occ_b, occ_a);
  // The text output and the report say which test was used.
  const std::string out = test::TempDir("out") + "/plan";
  const auto c = test::RunCli("plan " + cap +
                              " --positions 10 --pitches 3 --seed 5 --no-previews "
                              "--occlusion-eye position --out " +
                              out);
  ASSERT_EQ(c.exit_code, 0) << c.err;
  EXPECT_NE(c.out.find("occlusion       position eye"), std::string::npos) << c.out;
  EXPECT_NE(test::ReadText(out + "/report.html").find("position eye (the pitch-0 camera centre"),
            std::string::npos);
  const auto bad = test::RunCli(common + " --occlusion-eye robot");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--occlusion-eye"), std::string::npos) << bad.err;
}

TEST(PlanCli, ServeAndBenchCheckTheOcclusionFlagsToo) {
  const std::string out = test::TempDir("out") + "/bench";
  const auto bench = test::RunCli("bench --out " + out + " --trials 1 --occlusion-eye x");
  EXPECT_EQ(bench.exit_code, 2) << bench.err;
  EXPECT_NE(bench.err.find("--occlusion-eye"), std::string::npos) << bench.err;
  EXPECT_FALSE(fs::exists(out));
  const auto serve = test::RunCli("serve --port 0 --occluders none");
  EXPECT_EQ(serve.exit_code, 2) << serve.err;
  EXPECT_NE(serve.err.find("--occluders"), std::string::npos) << serve.err;
}

TEST(PlanCli, MapOccludersAreOnByDefaultAndSaySo) {
  const std::string cap = FixtureDir();
  const std::string common =
      "plan " + cap + " --positions 10 --pitches 3 --seed 5 --no-previews --json";
  const auto on = test::RunCli(common);
  const auto off = test::RunCli(common + " --no-map-occluders");
  ASSERT_EQ(on.exit_code, 0) << on.err;
  ASSERT_EQ(off.exit_code, 0) << off.err;
  const nlohmann::json a = nlohmann::json::parse(on.out), b = nlohmann::json::parse(off.out);
  EXPECT_EQ(a["options"]["map_occluders"], true);
  EXPECT_EQ(b["options"]["map_occluders"], false);
  EXPECT_NE(a["plan_id"], b["plan_id"]);
  auto providers = [](const nlohmann::json& j) {
    std::string all;
    for (const auto& p : j["providers"]) all += p.get<std::string>() + "\n";
    return all;
  };
  EXPECT_NE(providers(a).find("elevation map: "), std::string::npos) << providers(a);
  EXPECT_NE(providers(b).find("elevation map not used (--no-map-occluders)"), std::string::npos)
      << providers(b);
}

TEST(PlanCli, PaperFlagDropsBothExtensionsAndTheFloorIsChecked) {
  const std::string cap = FixtureDir();
  const std::string common = "plan " + cap + " --positions 10 --pitches 3 --seed 5 --no-previews";
  const auto paper = test::RunCli(common + " --json --paper");
  ASSERT_EQ(paper.exit_code, 0) << paper.err;
  const nlohmann::json j = nlohmann::json::parse(paper.out);
  EXPECT_EQ(j["options"]["map_occluders"], false);
  EXPECT_EQ(j["options"]["min_in_frame"], 0.0);
  EXPECT_EQ(j["options"]["max_unmapped"], 0.0);
  const auto def = test::RunCli(common + " --json");
  ASSERT_EQ(def.exit_code, 0) << def.err;
  EXPECT_EQ(nlohmann::json::parse(def.out)["options"]["min_in_frame"], 0.25);
  const std::string out = test::TempDir("out") + "/plan";
  for (const std::string flags :
       {"--min-in-frame 1.5", "--min-in-frame -0.1", "--min-in-frame nan",
        "--paper --min-in-frame 0.3", "--paper --no-map-occluders", "--max-unmapped 2",
        "--paper --max-unmapped 0.5", "--travel-weight 2", "--travel-weight -1",
        "--paper --travel-weight 0.1"}) {
    const auto r = test::RunCli(common + " " + flags + " --out " + out);
    EXPECT_EQ(r.exit_code, 2) << flags << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << flags;
  }
}

// Every candidate that sees the person carries its body prediction, and
// the table says what the views would show; the travel weight orders by
// S_total - lambda * walk_m and is recorded only when on.
TEST(PlanCli, ThePlanPredictsTheBodyPartsAndTheTravelWeightPrefersNearerViews) {
  const std::string cap = FixtureDir();
  const std::string common = "plan " + cap + " --positions 30 --pitches 3 --seed 5 --no-previews";
  const auto def = test::RunCli(common + " --json");
  ASSERT_EQ(def.exit_code, 0) << def.err;
  const nlohmann::json j = nlohmann::json::parse(def.out);
  EXPECT_FALSE(j["options"].contains("travel_weight"));
  int with_body = 0, seeing = 0;
  for (const auto& c : j["candidates"]) {
    if (c["n_in"].get<int>() == 0) {
      EXPECT_TRUE(c["body"].is_null());
      continue;
    }
    ++seeing;
    ASSERT_TRUE(c["body"].is_object()) << c.dump();
    ++with_body;
    for (const char* region : {"head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"}) {
      const double v = c["body"][region].get<double>();
      EXPECT_GE(v, 0);
      EXPECT_LE(v, 1);
    }
    EXPECT_NEAR(c["body"]["r_vis"].get<double>(), c["body"]["keypoints"].size() / 17.0, 1e-4);
  }
  EXPECT_GT(seeing, 0);
  EXPECT_EQ(with_body, seeing);
  const auto table = test::RunCli(common);
  ASSERT_EQ(table.exit_code, 0) << table.err;
  EXPECT_NE(table.out.find("walk  face  kp"), std::string::npos) << table.out;

  // The travel weight: i* is the best by S_total - lambda * walk_m.
  const auto far = test::RunCli(common + " --json --travel-weight 0.05");
  ASSERT_EQ(far.exit_code, 0) << far.err;
  const nlohmann::json t = nlohmann::json::parse(far.out);
  EXPECT_EQ(t["options"]["travel_weight"], 0.05);
  EXPECT_NE(t["plan_id"], j["plan_id"]);
  const auto key = [](const nlohmann::json& c) {
    const double walk = c["walk_m"].is_number() ? c["walk_m"].get<double>() : 0.0;
    return c["S_total"].get<double>() - 0.05 * walk;
  };
  // The rule's tiers (eligible and mapped, eligible, the rest); within the
  // first, the key never rises down the list, and i* heads it.
  const auto tier = [](const nlohmann::json& c) {
    const bool eligible =
        c["reachable"].get<bool>() && c["n_in"].get<int>() > 0 && c["S_v"].get<double>() >= 0.25;
    const bool mapped = c["unmapped_share"].is_number() && c["unmapped_share"].get<double>() < 0.25;
    return eligible ? (mapped ? 0 : 1) : 2;
  };
  const auto& list = t["candidates"];
  EXPECT_EQ(list[0]["id"], t["recommended_id"]);
  int compared = 0;
  for (size_t i = 1; i < list.size() && tier(list[i]) == tier(list[0]); ++i, ++compared)
    EXPECT_LE(key(list[i]), key(list[i - 1]) + 1e-12) << "rank " << list[i]["rank"];
  EXPECT_GT(compared, 5);
  const nlohmann::json* rec = &list[0];
  // Its walk is no longer than the paper's ranking's choice.
  const nlohmann::json* paper_rec = nullptr;
  for (const auto& c : j["candidates"])
    if (c["id"] == j["recommended_id"]) paper_rec = &c;
  ASSERT_NE(paper_rec, nullptr);
  if ((*paper_rec)["walk_m"].is_number() && (*rec)["walk_m"].is_number()) {
    EXPECT_LE((*rec)["walk_m"].get<double>(), (*paper_rec)["walk_m"].get<double>());
  }
}

TEST(PlanCli, BenchTakesWeightsLikePlan) {
  const std::string out = test::TempDir("out") + "/bench";
  for (const std::string flags :
       {"--weights 0.5,0.5", "--weights 0.5,0.6,-0.1", "--weights 0.2,0.3,0.5 --wv 0.2"}) {
    const auto r = test::RunCli("bench --out " + out + " --trials 1 " + flags);
    EXPECT_EQ(r.exit_code, 2) << flags << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << flags;
  }
}

TEST(PlanCli, BadInputExitsTwoAndWritesNothing) {
  const std::string cap = FixtureDir();
  const std::string out = test::TempDir("out") + "/plan";
  for (const std::string flags :
       {"--weights 0.5,0.6,-0.1", "--weights 0.2,0.2,0.2", "--weights a,b,c", "--generator sphere",
        "--positions 0", "--segmentation sam2", "--alignment icp", "--occlusion-eye robot",
        "--occluders none"}) {
    const auto r = test::RunCli("plan " + cap + " " + flags + " --out " + out);
    EXPECT_EQ(r.exit_code, 2) << flags << ": " << r.err;
    EXPECT_FALSE(r.err.empty()) << flags;
    EXPECT_FALSE(fs::exists(out)) << flags;
  }
  // Without a mesh estimate: a person box off the image, or over a region
  // with no depth (the sky above the 6 m range), is refused.
  const std::string no_human = FixtureDir(false, false);
  for (const auto& [box, says] : std::vector<std::pair<std::string, std::string>>{
           {"400,10,450,60", "lies outside the 320x240 camera image"},
           {"0,0,60,12", "found no person"},
           {"10,10,5,20", "x1 > x0"},
           {"1,2,3", "must be 4 comma-separated numbers"}}) {
    const auto r = test::RunCli("plan " + no_human + " --person-box " + box + " --out " + out);
    EXPECT_EQ(r.exit_code, 2) << box << ": " << r.err;
    EXPECT_NE(r.err.find(says), std::string::npos) << box << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << box;
  }
}

// A capture whose estimator saw no one still plans: the person is found
// (here: the capture's mask), the body model is fitted to their points,
// and the plan says so.
TEST(PlanCli, ACaptureWithoutAMeshEstimatePlansOnATemplateFit) {
  const auto r = test::RunCli("plan " + FixtureDir(false) +
                              " --positions 20 --pitches 4 --json --no-previews");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_GE(j["recommended_id"].get<int>(), 0);
  std::string providers;
  for (const auto& p : j["providers"]) providers += p.get<std::string>() + "\n";
  EXPECT_NE(providers.find("human estimate: template fit (capture mask)"), std::string::npos)
      << providers;
  EXPECT_NE(providers.find("template fit of the body model to"), std::string::npos) << providers;
  std::string notes;
  for (const auto& n : j["notes"]) notes += n.get<std::string>() + "\n";
  EXPECT_NE(notes.find("no mesh estimate in the capture"), std::string::npos) << notes;
  // Whether the recommendation holds under the other body hypotheses.
  EXPECT_NE(notes.find("choice under the template fit's other hypotheses: the recommendation "
                       "(candidate " +
                       std::to_string(j["recommended_id"].get<int>())),
            std::string::npos)
      << notes;
  EXPECT_TRUE(notes.find("does not depend on the guess") != std::string::npos ||
              notes.find("depends on the guess") != std::string::npos)
      << notes;
  // The hypotheses, in plan.json and as images next to it.
  ASSERT_TRUE(j["template_fit"].is_object()) << r.out.substr(0, 400);
  const size_t n_hyp = j["template_fit"]["hypotheses"].size();
  ASSERT_GE(n_hyp, 2u);
  const std::string out = test::TempDir() + "/hyp1";
  const auto picked = test::RunCli("plan " + FixtureDir(false) +
                                   " --positions 20 --pitches 4 --hypothesis 1 --out " + out);
  ASSERT_EQ(picked.exit_code, 0) << picked.err;
  const auto pj = nlohmann::json::parse(test::ReadText(out + "/plan.json"));
  EXPECT_EQ(pj["template_fit"]["chosen"], 1);
  for (size_t k = 0; k < n_hyp; ++k)
    EXPECT_GT(fs::file_size(out + "/hypothesis_" + std::to_string(k) + ".png"), 1000u) << k;
  const std::string report = test::ReadText(out + "/report.html");
  EXPECT_NE(report.find("Hypothesis 1 (the plan&#39;s target)"), std::string::npos)
      << report.substr(0, 300);
  const auto none = test::RunCli("plan " + FixtureDir(false) +
                                 " --positions 20 --pitches 4 --hypothesis 3 --out " + out + "x");
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("hypothesis must be in 0..2"), std::string::npos) << none.err;
  EXPECT_FALSE(fs::exists(out + "x"));
  // The operator's box is recorded with the plan (a reload re-makes it).
  // A click on the person's middle (from the fixture's true mask).
  const cv::Mat mask = cv::imread(FixtureDir() + "/mask.png", cv::IMREAD_GRAYSCALE);
  const cv::Rect person = cv::boundingRect(mask);
  const int u = person.x + person.width / 2, v = person.y + person.height / 2;
  const auto boxed = test::RunCli("plan " + FixtureDir(false, false) +
                                  " --positions 20 --pitches 4 --json --no-previews "
                                  "--person-click " +
                                  std::to_string(u) + "," + std::to_string(v));
  ASSERT_EQ(boxed.exit_code, 0) << boxed.err;
  const auto k = nlohmann::json::parse(boxed.out);
  EXPECT_EQ(k["extraction_options"]["person_hint"]["points"][0][0], u) << boxed.out.substr(0, 500);
  EXPECT_NE(k.dump().find("template fit (operator clicks)"), std::string::npos);
}

// A capture whose human.json holds a detector's box alone (no mesh) plans
// on a template fit of the person GrabCut finds in that box.
TEST(PlanCli, ACaptureWithABoxAlonePlansFromTheCaptureBox) {
  FixtureOptions o;
  o.width = 320;
  o.height = 240;
  o.with_mask = false;
  Capture c = MakeFixtureCapture(o);
  c.human->smpl.reset();
  c.human->mesh_file.reset();
  FixtureOptions with_mask = o;
  with_mask.with_mask = true;
  const cv::Rect person = cv::boundingRect(MakeFixtureCapture(with_mask).mask);
  c.human->bbox =
      std::array<double, 4>{double(person.x), double(person.y), double(person.x + person.width),
                            double(person.y + person.height)};
  const std::string dir = test::TempDir("boxonly") + "/cap";
  WriteCapture(c, dir);
  const auto r2 = test::RunCli("plan " + dir + " --positions 20 --pitches 4 --json --no-previews");
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  const auto j = nlohmann::json::parse(r2.out);
  EXPECT_EQ(j["template_fit"]["person"]["provider"], "capture box") << r2.out.substr(0, 600);
  EXPECT_EQ(j["template_fit"]["person"]["box"][0], person.x);
}

// Without a mesh estimate, a person the camera cannot see at all: the
// capture's mask is empty and nobody is in the image. The error lists each
// provider tried and nothing is written; `extract` says the same.
TEST(PlanCli, APersonEntirelyHiddenWithAnEmptyMaskIsAClearErrorAndWritesNothing) {
  FixtureOptions o;
  o.width = 320;
  o.height = 240;
  o.with_human = false;
  Capture c = MakeFixtureCapture(o);
  ASSERT_FALSE(c.mask.empty());
  c.mask.setTo(0);
  c.rgb.setTo(cv::Scalar(90, 90, 90));
  const std::string dir = test::TempDir("hidden") + "/cap";
  WriteCapture(c, dir);
  const std::string out = test::TempDir("hidden-out") + "/plan";
  const auto r = test::RunCli("plan " + dir + " --positions 20 --pitches 4 --out " + out);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  for (const char* says :
       {"no person found", "capture mask: 0 person pixels (fewer than",
        "operator box or clicks: none given", "HOG people detector: no upright person"})
    EXPECT_NE(r.err.find(says), std::string::npos) << says << ": " << r.err;
  EXPECT_FALSE(fs::exists(out));
  const auto e = test::RunCli("extract " + dir + " --json");
  EXPECT_EQ(e.exit_code, 2);
  EXPECT_NE(e.err.find("capture mask: 0 person pixels"), std::string::npos) << e.err;
}

TEST(ExtractCli, JsonNamesProvidersAndAlignment) {
  const auto r = test::RunCli("extract " + FixtureDir() + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["human_provider"], "fixture");
  EXPECT_EQ(j["segmentation"]["provider"], "capture");
  EXPECT_GT(j["lifting"]["target_points"].get<int>(), 100);
  EXPECT_TRUE(j["alignment"].contains("inlier_rmse"));
}

}  // namespace
}  // namespace oanbv
