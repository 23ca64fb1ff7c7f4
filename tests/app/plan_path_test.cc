// The one plan path on captures: extraction on a simulated capture, the
// fixture through PlanCapture, plan JSON round trip, re-weighting, a
// stored plan re-made from its own options, and bad inputs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>

#include "app/pipeline/plan_path.h"
#include "core/body/body_template.h"
#include "core/geometry/error.h"
#include "core/planning/plan.h"
#include "datasets/fixture_scene.h"
#include "datasets/mesh_io.h"
#include "datasets/simulator.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

Capture Fixture(int w = 320, int h = 240) {
  FixtureOptions o;
  o.width = w;
  o.height = h;
  return MakeFixtureCapture(o);
}

PipelineOptions SmallPlan() {
  PipelineOptions o;
  o.plan.generator.elevation.num_positions = 30;
  o.plan.generator.elevation.num_pitches = 5;
  return o;
}

TEST(Pipeline, FixtureEstimateIsLyingOnTheGround) {
  // The fixture's SMPL estimate (camera frame) lies along world +y at z ~ 0.14.
  const Capture c = Fixture();
  const EstimatedMesh m = EstimateFromCapture(c, OpenBodyModel());
  Eigen::Vector3d lo(1e9, 1e9, 1e9), hi(-1e9, -1e9, -1e9);
  for (Eigen::Index i = 0; i < m.vertices_in_camera.rows(); ++i) {
    const Eigen::Vector3d w = c.world_from_camera() * Eigen::Vector3d(m.vertices_in_camera.row(i));
    lo = lo.cwiseMin(w);
    hi = hi.cwiseMax(w);
  }
  EXPECT_GT(hi.y() - lo.y(), 1.4);  // length along +y
  EXPECT_LT(hi.z() - lo.z(), 0.6);  // flat, not standing
  EXPECT_NEAR(0.5 * (lo.x() + hi.x()), 3.05, 0.3);
}

TEST(Pipeline, PlanOnTheFixtureRanksReachableCandidates) {
  const Capture c = Fixture();
  const PlanRun run = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  ASSERT_EQ(run.plan.ranked.size(), 150u);
  ASSERT_GE(run.plan.recommended_id, 0) << (run.plan.notes.empty() ? "" : run.plan.notes[0]);
  const RankedCandidate* best = run.plan.Recommended();
  ASSERT_NE(best, nullptr);
  EXPECT_EQ(best->rank, 1);
  EXPECT_TRUE(best->candidate.reachable);
  EXPECT_GT(best->score.n_in, 0u);
  // Eligible first: reachable, sees the target, at least min_in_frame (0.25
  // by default) of the body in frame; those below carry the reason.
  const double floor = run.plan.options.evaluator.min_in_frame;
  EXPECT_DOUBLE_EQ(floor, 0.25);
  EXPECT_GE(best->score.S_v, floor);
  int below = 0;
  for (size_t i = 1; i < run.plan.ranked.size(); ++i) {
    const auto& a = run.plan.ranked[i - 1];
    const auto& b = run.plan.ranked[i];
    auto eligible = [&](const RankedCandidate& r) {
      return r.candidate.reachable && r.score.n_in > 0 && r.score.S_v >= floor;
    };
    const bool ea = eligible(a), eb = eligible(b);
    if (ea == eb)
      EXPECT_GE(a.score.S_total, b.score.S_total);
    else
      EXPECT_TRUE(ea);
    if (b.candidate.reachable && b.score.n_in > 0 && b.score.S_v < floor) {
      ++below;
      // The in-frame reason, unless an earlier one ("target fully occluded") stands.
      EXPECT_FALSE(b.score.reason.empty());
      if (b.score.n_occ < b.score.n_in) {
        EXPECT_NE(b.score.reason.find("of the body in frame"), std::string::npos) << b.score.reason;
      }
    }
  }
  EXPECT_GT(below, 0);  // the fixture has cropped views
  // The paper's rule (floor 0) recommends the best S_total among all visible views.
  PipelineOptions paper = SmallPlan();
  paper.plan.evaluator.min_in_frame = 0;
  const PlanRun p0 = PlanCapture(c, "hash", OpenBodyModel(), paper);
  double top = -1;
  for (const auto& r : p0.plan.ranked)
    if (r.candidate.reachable && r.score.n_in > 0) top = std::max(top, r.score.S_total);
  EXPECT_DOUBLE_EQ(p0.plan.Recommended()->score.S_total, top);
  EXPECT_NE(p0.plan.plan_id, run.plan.plan_id);
  // Providers are named.
  bool mask = false, human = false;
  for (const auto& p : run.plan.providers) {
    mask |= p.rfind("mask: capture", 0) == 0;
    human |= p.find("fixture") != std::string::npos;
  }
  EXPECT_TRUE(mask && human);
  // Same inputs, same plan.
  const PlanRun again = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  EXPECT_EQ(again.plan.plan_id, run.plan.plan_id);
  EXPECT_EQ(again.plan.recommended_id, run.plan.recommended_id);
  PipelineOptions other = SmallPlan();
  other.plan.generator.seed = 99;
  EXPECT_NE(PlanCapture(c, "hash", OpenBodyModel(), other).plan.plan_id, run.plan.plan_id);
}

TEST(Pipeline, PlanJsonRoundTripsAndReweights) {
  const PlanRun run = PlanCapture(Fixture(), "hash", OpenBodyModel(), SmallPlan());
  const Plan back = Plan::FromJson(run.plan.ToJson());
  EXPECT_EQ(back.plan_id, run.plan.plan_id);
  EXPECT_EQ(back.recommended_id, run.plan.recommended_id);
  ASSERT_EQ(back.ranked.size(), run.plan.ranked.size());
  for (size_t i = 0; i < back.ranked.size(); ++i) {
    EXPECT_EQ(back.ranked[i].candidate.id, run.plan.ranked[i].candidate.id);
    EXPECT_EQ(back.ranked[i].score.n_occ, run.plan.ranked[i].score.n_occ);
    EXPECT_DOUBLE_EQ(back.ranked[i].score.S_total, run.plan.ranked[i].score.S_total);
    EXPECT_TRUE(back.ranked[i].candidate.world_from_camera.isApprox(
        run.plan.ranked[i].candidate.world_from_camera, 0));
  }
  // Same weights: same ranking. All weight on S_v: the top candidate has the largest S_v.
  const Plan same = Reweighted(run.plan, 0.03, 0.14, 0.83);
  EXPECT_EQ(same.recommended_id, run.plan.recommended_id);
  const Plan sv = Reweighted(run.plan, 1.0, 0.0, 0.0);
  double best_sv = 0;
  for (const auto& r : run.plan.ranked)
    if (r.candidate.reachable && r.score.n_in > 0) best_sv = std::max(best_sv, r.score.S_v);
  EXPECT_DOUBLE_EQ(sv.Recommended()->score.S_v, best_sv);
  EXPECT_THROW(Reweighted(run.plan, 0.5, 0.6, -0.1), InputError);
  EXPECT_THROW(Reweighted(run.plan, 0.5, 0.6, 0.1), InputError);
  nlohmann::json broken = run.plan.ToJson();
  broken.erase("candidates");
  EXPECT_THROW(Plan::FromJson(broken), InputError);
}

// Non-default options everywhere a caller can set them: generator, seed,
// weights, floors, and Alg. 1's segmentation and alignment.
PipelineOptions NonDefaultPlan() {
  PipelineOptions o = SmallPlan();
  o.plan.generator.seed = 5;
  o.plan.evaluator.w_v = 0.2, o.plan.evaluator.w_a = 0.3, o.plan.evaluator.w_o = 0.5;
  o.plan.evaluator.min_in_frame = 0.1;
  o.plan.max_unmapped = 0.5;
  o.plan.top_k = 7;
  o.extraction.segmentation.provider = SegmentationProvider::kGrabCut;
  o.extraction.alignment.mode = AlignmentMode::kFull;
  return o;
}

TEST(Pipeline, AStoredPlanIsReMadeFromItsOwnOptions) {
  const Capture c = Fixture();
  const PipelineOptions options = NonDefaultPlan();
  const PlanRun made = PlanCapture(c, "hash", OpenBodyModel(), options);
  ASSERT_GT(made.n_map_occluders, 0u);  // the fixture's map adds occluders
  const Plan stored = Plan::FromJson(nlohmann::json::parse(made.plan.ToJson().dump()));

  // The recorded options are the ones the plan was made with.
  const PipelineOptions back = PipelineOptionsOf(stored);
  EXPECT_EQ(back.extraction.segmentation.provider, SegmentationProvider::kGrabCut);
  EXPECT_EQ(back.extraction.alignment.mode, AlignmentMode::kFull);
  EXPECT_EQ(ExtractionOptionsToJson(back.extraction), ExtractionOptionsToJson(options.extraction));
  EXPECT_EQ(back.plan.generator.seed, 5u);
  EXPECT_DOUBLE_EQ(back.plan.evaluator.min_in_frame, 0.1);
  EXPECT_DOUBLE_EQ(back.plan.max_unmapped, 0.5);

  const PlanRun again = ReloadPlan(c, stored, OpenBodyModel());
  EXPECT_EQ(again.plan.plan_id, made.plan.plan_id);
  EXPECT_EQ(again.n_map_occluders, made.n_map_occluders);
  EXPECT_EQ(again.extraction.state.background_points_in_world.size(),
            made.extraction.state.background_points_in_world.size());
  ASSERT_EQ(again.scene_cloud->size(), made.scene_cloud->size());
  // The scorer the reloaded context builds gives every stored candidate its
  // stored counts (what custom viewpoints and preview marks rest on).
  std::vector<Candidate> cands;
  for (const auto& r : stored.ranked) cands.push_back(r.candidate);
  const EvaluationResult ev =
      ScoreCandidates(again.extraction.state, cands, c.camera, stored.options.evaluator);
  for (size_t i = 0; i < cands.size(); ++i) {
    EXPECT_EQ(ev.scores[i].n_in, stored.ranked[i].score.n_in) << "candidate " << cands[i].id;
    EXPECT_EQ(ev.scores[i].n_occ, stored.ranked[i].score.n_occ) << "candidate " << cands[i].id;
  }

  // What the reload did before it went through the plan path: Alg. 1 with
  // default options and no map occluders. Its P_bg differs.
  const TargetExtraction plain = ExtractFromCapture(c, OpenBodyModel(), ExtractionOptions());
  EXPECT_NE(plain.extraction.state.background_points_in_world.size(),
            again.extraction.state.background_points_in_world.size());
}

TEST(Pipeline, APlanThisBuildCannotReproduceIsRefused) {
  const Capture c = Fixture();
  const PlanRun made = PlanCapture(c, "hash", OpenBodyModel(), NonDefaultPlan());
  Plan tampered = made.plan;
  tampered.ranked.at(3).score.n_occ += 1;
  try {
    ReloadPlan(c, tampered, OpenBodyModel());
    FAIL() << "a changed n_occ was not noticed";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot reproduce"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(std::to_string(tampered.ranked[3].candidate.id)),
              std::string::npos)
        << e.what();
  }
  Plan other = made.plan;
  other.plan_id = "0123456789abcdef";
  EXPECT_THROW(ReloadPlan(c, other, OpenBodyModel()), InputError);
  // A malformed recorded option names the field.
  Plan bad = made.plan;
  bad.extraction_options["alignment"]["mode"] = "sideways";
  try {
    PipelineOptionsOf(bad);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("extraction.alignment.mode"), std::string::npos)
        << e.what();
  }
}

TEST(Pipeline, OcclusionOptionsAreRecordedHashedAndRestored) {
  const Capture c = Fixture();
  const PlanRun base = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  PipelineOptions o = SmallPlan();
  o.plan.evaluator.eye = OcclusionEye::kPosition;
  o.plan.evaluator.occluders = OccluderSet::kAll;
  o.plan.evaluator.tau_abs = 0.04;
  const PlanRun run = PlanCapture(c, "hash", OpenBodyModel(), o);
  // Different occlusion test, different inputs: a different plan id.
  EXPECT_NE(run.plan.plan_id, base.plan.plan_id);
  const nlohmann::json j = run.plan.ToJson();
  EXPECT_EQ(j["options"]["occlusion_eye"], "position");
  EXPECT_EQ(j["options"]["occluders"], "all");
  const Plan back = Plan::FromJson(j);
  EXPECT_EQ(back.options.evaluator.eye, OcclusionEye::kPosition);
  EXPECT_EQ(back.options.evaluator.occluders, OccluderSet::kAll);
  EXPECT_DOUBLE_EQ(back.options.evaluator.tau_abs, 0.04);
  // A plan written before the fields existed reads with the defaults.
  nlohmann::json old = j;
  old["options"].erase("occluders");
  old["options"].erase("occlusion_eye");
  EXPECT_EQ(Plan::FromJson(old).options.evaluator.occluders, OccluderSet::kBackground);
  EXPECT_EQ(Plan::FromJson(old).options.evaluator.eye, OcclusionEye::kCamera);
  nlohmann::json bad = j;
  bad["options"]["occluders"] = "everything";
  EXPECT_THROW(Plan::FromJson(bad), InputError);
}

// A wall only the LiDAR saw: in the elevation map, not in the camera cloud.
// With map occluders (the default) every candidate behind it is occluded;
// the paper's camera-cloud-only test (--no-map-occluders) sees through it.
TEST(Pipeline, AWallOnlyTheMapKnowsHidesThePersonWithMapOccluders) {
  Capture c = Fixture();
  ASSERT_TRUE(c.elevation.has_value());
  // A 1.5 m ring wall, 0.5 m outside the estimate's bounding box; the robot
  // (at the origin) and every reachable cell are outside it.
  const PlanRun probe = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  Eigen::Vector2f lo(1e9f, 1e9f), hi(-1e9f, -1e9f);
  for (const auto& v : probe.extraction.state.mesh_vertices_in_world) {
    lo = lo.cwiseMin(v.head<2>());
    hi = hi.cwiseMax(v.head<2>());
  }
  // The fixture's map leaves the LiDAR's shadows and the far field unknown;
  // faces towards unknown cells are not sampled, so fill them with ground.
  ElevationMap& m = *c.elevation;
  for (double& h : m.data)
    if (!std::isfinite(h)) h = 0.0;
  for (int iy = 0; iy < m.height; ++iy)
    for (int ix = 0; ix < m.width; ++ix) {
      const Eigen::Vector2d q = m.CellCentre(ix, iy);
      const double dx = std::max({lo.x() - q.x(), q.x() - hi.x(), 0.0});
      const double dy = std::max({lo.y() - q.y(), q.y() - hi.y(), 0.0});
      const double d = std::max(dx, dy);
      if (d >= 0.5 && d < 0.62) m.At(ix, iy) = 1.5;
    }
  PipelineOptions off = SmallPlan();
  off.plan.map_occluders = false;
  const PlanRun with = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  // 8 mm samples: the discs overlap even at the 8 px footprint clamp
  // (radius 0.013 r at f = 615 px), so nothing shows through.
  PipelineOptions fine = SmallPlan();
  fine.plan.map.spacing = 0.008;
  const PlanRun dense = PlanCapture(c, "hash", OpenBodyModel(), fine);
  const PlanRun without = PlanCapture(c, "hash", OpenBodyModel(), off);
  EXPECT_GT(with.n_map_occluders, 1000u);
  EXPECT_EQ(without.n_map_occluders, 0u);
  EXPECT_NE(with.plan.plan_id, without.plan.plan_id);
  ASSERT_EQ(with.plan.ranked.size(), without.plan.ranked.size());
  std::map<int, CandidateScore> plain;
  for (const auto& r : without.plan.ranked) plain[r.candidate.id] = r.score;
  std::map<int, CandidateScore> fine_scores;
  for (const auto& r : dense.plan.ranked) fine_scores[r.candidate.id] = r.score;
  int seen_without = 0, compared = 0;
  size_t n_in = 0, n_occ = 0;
  for (const auto& r : with.plan.ranked) {
    const CandidateScore& p = plain.at(r.candidate.id);
    // Same candidates, same n_in; more occluders never hide less.
    EXPECT_EQ(r.score.n_in, p.n_in);
    EXPECT_GE(r.score.n_occ, p.n_occ);
    if (!r.candidate.reachable || r.score.n_in == 0) continue;
    ++compared;
    // 2 cm samples: a wall nearer than ~1.1 m to the eye has gaps between
    // the footprint discs; almost nothing shows through them.
    EXPECT_GE(r.score.n_occ, 0.99 * r.score.n_in) << "candidate " << r.candidate.id;
    n_in += r.score.n_in;
    n_occ += r.score.n_occ;
    EXPECT_EQ(fine_scores.at(r.candidate.id).n_occ, r.score.n_in)
        << "candidate " << r.candidate.id << " sees over a 1.5 m wall";
    seen_without += p.S_o > 0.5 ? 1 : 0;
  }
  std::printf("ring wall: %d candidates, %zu of %zu in-image vertices occluded at 2 cm spacing\n",
              compared, n_occ, n_in);
  EXPECT_GT(compared, 10);
  EXPECT_GT(seen_without, 10);  // without the map the wall is invisible
  // Recorded, described and restored.
  const nlohmann::json j = with.plan.ToJson();
  EXPECT_EQ(j["options"]["map_occluders"], true);
  EXPECT_EQ(without.plan.ToJson()["options"]["map_occluders"], false);
  EXPECT_TRUE(Plan::FromJson(j).options.map_occluders);
  nlohmann::json old = j;
  old["options"].erase("map_occluders");
  EXPECT_FALSE(Plan::FromJson(old).options.map_occluders);  // older plans did not use the map
  bool described = false;
  for (const auto& p : with.plan.providers)
    described |= p.find("elevation map: ") != std::string::npos;
  EXPECT_TRUE(described);
  // Every candidate says how much of its view crosses unmapped ground; the
  // filled map has none. Restored from JSON; plans without it read -1.
  for (const auto& r : with.plan.ranked) EXPECT_DOUBLE_EQ(r.unmapped_share, 0.0);
  EXPECT_TRUE(j["candidates"][0]["unmapped_share"].is_number());
  EXPECT_DOUBLE_EQ(Plan::FromJson(j).ranked[0].unmapped_share, 0.0);
  nlohmann::json no_share = j;
  for (auto& cj : no_share["candidates"]) cj.erase("unmapped_share");
  EXPECT_DOUBLE_EQ(Plan::FromJson(no_share).ranked[0].unmapped_share, -1.0);
  // The fixture's own map has LiDAR shadows behind its boxes.
  double most = 0;
  for (const auto& r : probe.plan.ranked) most = std::max(most, r.unmapped_share);
  EXPECT_GT(most, 0.0);
  // The previews' scene shows the map's wall (grey points after the cloud).
  EXPECT_EQ(with.scene_cloud->size(), without.scene_cloud->size() + with.n_map_occluders);
}

// The fixture's map has LiDAR shadows behind its boxes: the plan prefers
// the best view whose lines of sight are mapped, ranks those first among the
// eligible views, and with max_unmapped 0 (the paper) ignores the shares.
TEST(Pipeline, PlansPreferViewsWhoseLinesOfSightAreMapped) {
  // A known map with one LiDAR shadow south-west of the person: views from
  // the south look across it, views from the north do not.
  Capture c = Fixture();
  ElevationMap& m = *c.elevation;
  for (int iy = 0; iy < m.height; ++iy)
    for (int ix = 0; ix < m.width; ++ix) {
      const Eigen::Vector2d q = m.CellCentre(ix, iy);
      double& h = m.At(ix, iy);
      if (!std::isfinite(h)) h = 0.0;
      if (q.x() > 1.5 && q.x() < 2.5 && q.y() < -0.3) h = std::nan("");
    }
  const PlanRun run = PlanCapture(c, "hash", OpenBodyModel(), SmallPlan());
  PipelineOptions off = SmallPlan();
  off.plan.max_unmapped = 0;
  const PlanRun plain = PlanCapture(c, "hash", OpenBodyModel(), off);
  const double floor = run.plan.options.evaluator.min_in_frame, cut = run.plan.options.max_unmapped;
  ASSERT_DOUBLE_EQ(cut, 0.25);
  auto eligible = [&](const RankedCandidate& r) {
    return r.candidate.reachable && r.score.n_in > 0 && r.score.S_v >= floor;
  };
  int mapped = 0, unmapped = 0;
  bool seen_unmapped = false;
  for (const auto& r : run.plan.ranked) {
    if (!eligible(r)) break;
    const bool is_mapped = r.unmapped_share < cut;
    if (is_mapped) {
      EXPECT_FALSE(seen_unmapped) << "a mapped view ranks after an unmapped one";
    }
    seen_unmapped |= !is_mapped;
    (is_mapped ? mapped : unmapped)++;
  }
  ASSERT_GT(mapped, 0);
  ASSERT_GT(unmapped, 0);  // the test needs both kinds
  EXPECT_LT(run.plan.Recommended()->unmapped_share, cut);
  // The same as the bench's choice.
  std::vector<Candidate> cands;
  EvaluationResult ev;
  std::vector<double> shares;
  for (const auto& r : plain.plan.ranked) {
    cands.push_back(r.candidate);
    ev.scores.push_back(r.score);
    shares.push_back(r.unmapped_share);
  }
  EXPECT_EQ(cands[BestPreferringMappedViews(cands, ev, shares, floor, cut)].id,
            run.plan.recommended_id);
  // Without the preference: the best eligible S_total, mapped or not.
  double top = -1;
  for (const auto& r : plain.plan.ranked)
    if (eligible(r)) top = std::max(top, r.score.S_total);
  EXPECT_DOUBLE_EQ(plain.plan.Recommended()->score.S_total, top);
  // Recorded and restored; re-weighting keeps the preference.
  const nlohmann::json j = run.plan.ToJson();
  EXPECT_DOUBLE_EQ(j["options"]["max_unmapped"].get<double>(), 0.25);
  const Plan back = Plan::FromJson(j);
  EXPECT_DOUBLE_EQ(back.options.max_unmapped, 0.25);
  EXPECT_EQ(Reweighted(back, 0.03, 0.14, 0.83).recommended_id, run.plan.recommended_id);
  nlohmann::json old = j;
  old["options"].erase("max_unmapped");
  EXPECT_DOUBLE_EQ(Plan::FromJson(old).options.max_unmapped, 0.0);
}

// A map too rough for the point budget does not stop the plan: it is
// scored with the camera cloud alone, and the plan says so.
TEST(Pipeline, AMapTooRoughForTheBudgetPlansWithoutItAndSaysSo) {
  const Capture c = Fixture();
  PipelineOptions o = SmallPlan();
  o.plan.map.max_points = 100;  // the fixture's boxes give thousands
  const PlanRun run = PlanCapture(c, "hash", OpenBodyModel(), o);
  EXPECT_EQ(run.n_map_occluders, 0u);
  EXPECT_FALSE(run.plan.options.map_occluders);
  EXPECT_GE(run.plan.recommended_id, 0);
  bool noted = false;
  for (const auto& n : run.plan.notes)
    noted |= n.find("more than 100 occluder points") != std::string::npos;
  EXPECT_TRUE(noted);
  PipelineOptions off = SmallPlan();
  off.plan.map_occluders = false;
  // The same scores as without the map.
  const PlanRun plain = PlanCapture(c, "hash", OpenBodyModel(), off);
  ASSERT_EQ(plain.plan.ranked.size(), run.plan.ranked.size());
  for (size_t i = 0; i < run.plan.ranked.size(); ++i)
    EXPECT_EQ(plain.plan.ranked[i].score.n_occ, run.plan.ranked[i].score.n_occ);
}

TEST(Pipeline, RankPlanPutsMappedEligibleViewsFirst) {
  Plan p;
  p.options.evaluator.min_in_frame = 0.25;
  p.options.max_unmapped = 0.25;
  // id: S_total, S_v, unmapped share, reachable
  const struct {
    int id;
    double total, sv, share;
    bool reachable;
  } rows[] = {
      {0, 0.90, 1.0, 0.80, true},   // best score, across unmapped ground
      {1, 0.85, 1.0, 0.10, true},   // best mapped view: i*
      {2, 0.95, 0.1, 0.00, true},   // below the in-frame floor
      {3, 0.99, 1.0, 0.00, false},  // unreachable
      {4, 0.70, 1.0, -1.0, true},   // no map for it: counts as mapped
  };
  for (const auto& r : rows) {
    RankedCandidate rc;
    rc.candidate.id = r.id;
    rc.candidate.reachable = r.reachable;
    rc.score.n_in = 100;
    rc.score.S_total = r.total;
    rc.score.S_v = r.sv;
    rc.unmapped_share = r.share;
    p.ranked.push_back(rc);
  }
  RankPlan(&p);
  std::vector<int> order;
  for (const auto& r : p.ranked) order.push_back(r.candidate.id);
  EXPECT_EQ(order, (std::vector<int>{1, 4, 0, 3, 2}));
  EXPECT_EQ(p.recommended_id, 1);
  EXPECT_EQ(p.ranked[0].rank, 1);
  EXPECT_EQ(p.ranked[4].rank, 5);
  p.options.max_unmapped = 0;  // the paper: scores alone
  RankPlan(&p);
  EXPECT_EQ(p.recommended_id, 0);
  p.options.evaluator.min_in_frame = 0;
  RankPlan(&p);
  EXPECT_EQ(p.recommended_id, 2);  // the sliver wins under the paper's rule
}

TEST(Pipeline, PreferringMappedViewsPicksTheBestMappedEligibleOne) {
  std::vector<Candidate> c(4);
  EvaluationResult ev;
  ev.scores.resize(4);
  const double total[4] = {0.9, 0.8, 0.7, 0.95}, sv[4] = {1.0, 1.0, 1.0, 0.1};
  for (int i = 0; i < 4; ++i) {
    c[i].id = i;
    ev.scores[i].n_in = 100;
    ev.scores[i].S_total = total[i];
    ev.scores[i].S_v = sv[i];
  }
  // 3 is below the floor; 0 looks across unmapped ground; 1 is the best mapped view.
  EXPECT_EQ(BestPreferringMappedViews(c, ev, {0.9, 0.1, 0.0, 0.0}, 0.25, 0.25), 1);
  // No mapped view: the best eligible one.
  EXPECT_EQ(BestPreferringMappedViews(c, ev, {0.9, 0.5, 0.3, 0.0}, 0.25, 0.25), 0);
  // Unreachable candidates never win.
  c[1].reachable = false;
  EXPECT_EQ(BestPreferringMappedViews(c, ev, {0.9, 0.1, 0.0, 0.0}, 0.25, 0.25), 2);
  EXPECT_THROW(BestPreferringMappedViews(c, ev, {0.1}, 0.25, 0.25), InputError);
}

TEST(Pipeline, BadInputGetsClearErrors) {
  // No estimate, no mask, and an image in which nobody can be found.
  Capture no_human = Fixture();
  no_human.human.reset();
  no_human.mask.release();
  no_human.rgb.setTo(cv::Scalar(90, 90, 90));
  try {
    PlanCapture(no_human, "h", OpenBodyModel(), SmallPlan());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no person found"), std::string::npos) << e.what();
  }
  // No estimate, and the person's mask covers no valid depth (no cloud
  // file; the depth under the mask is 0): nothing to fit a body to.
  Capture no_depth = Fixture();
  no_depth.human.reset();
  no_depth.cloud.reset();
  no_depth.depth.setTo(0, no_depth.mask);
  try {
    PlanCapture(no_depth, "h", OpenBodyModel(), SmallPlan());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("covers no valid depth"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("capture mask"), std::string::npos) << e.what();
  }
  Capture no_map = Fixture();
  no_map.elevation.reset();
  try {
    PlanCapture(no_map, "h", OpenBodyModel(), SmallPlan());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--generator shell"), std::string::npos) << e.what();
  }
  PipelineOptions shell = SmallPlan();
  shell.plan.generator.kind = GeneratorKind::kShell;
  shell.plan.generator.shell.per_shell = 10;
  EXPECT_GT(PlanCapture(no_map, "h", OpenBodyModel(), shell).plan.ranked.size(), 0u);
  PipelineOptions bad = SmallPlan();
  bad.plan.evaluator.w_v = -0.1;
  bad.plan.evaluator.w_o = 0.96;
  EXPECT_THROW(PlanCapture(Fixture(), "h", OpenBodyModel(), bad), InputError);
  bad = SmallPlan();
  bad.plan.evaluator.w_o = 0.5;  // sums to 0.67
  EXPECT_THROW(PlanCapture(Fixture(), "h", OpenBodyModel(), bad), InputError);
  Capture no_geometry = Fixture();
  no_geometry.cloud.reset();
  no_geometry.depth = cv::Mat();
  EXPECT_THROW(PlanCapture(no_geometry, "h", OpenBodyModel(), SmallPlan()), InputError);
}

// Without a mesh estimate the plan records the template fit: every
// hypothesis with the recommendation's S_total under it; the operator's
// pick of another hypothesis makes it m*, is recorded, and a stored plan
// made on it is re-made the same.
TEST(Pipeline, ThePlanRecordsTheTemplateFitAndPlansOnAPickedHypothesis) {
  Capture c = Fixture();
  c.human.reset();  // the capture keeps its person mask
  const PlanRun best = PlanCapture(c, "h", OpenBodyModel(), SmallPlan());
  const nlohmann::json& fit = best.plan.template_fit;
  ASSERT_TRUE(fit.is_object()) << best.plan.ToJson().dump().substr(0, 400);
  EXPECT_EQ(fit["chosen"], 0);
  EXPECT_EQ(fit["person"]["provider"], "capture mask");
  EXPECT_EQ(fit["image_size"], nlohmann::json({320, 240}));
  const nlohmann::json& hyps = fit["hypotheses"];
  ASSERT_GE(hyps.size(), 2u) << fit.dump();
  ASSERT_TRUE(best.template_fit.has_value());
  ASSERT_EQ(best.template_fit->fit.hypotheses.size(), hyps.size());
  const RankedCandidate* rec = best.plan.Recommended();
  ASSERT_NE(rec, nullptr);
  // The chosen hypothesis' entry is the plan's own recommendation.
  EXPECT_DOUBLE_EQ(hyps[0]["recommendation_S_total"].get<double>(), rec->score.S_total);
  EXPECT_EQ(hyps[0]["best_candidate"], rec->candidate.id);
  for (size_t k = 0; k < hyps.size(); ++k) {
    EXPECT_EQ(hyps[k]["preset"], best.template_fit->fit.hypotheses[k].preset);
    const double s = hyps[k]["recommendation_S_total"].get<double>();
    EXPECT_GE(s, 0.0);
    EXPECT_LE(s, hyps[k]["best_S_total"].get<double>() + 1e-12) << "hypothesis " << k;
  }
  EXPECT_TRUE(fit["depends_on_guess"].is_boolean());
  // The plan's top candidates, scored under every hypothesis; under the
  // chosen one they are the plan's own scores.
  const nlohmann::json& top0 = hyps[0]["top_candidates"];
  ASSERT_GE(top0.size(), 1u);
  ASSERT_LE(top0.size(), 5u);
  EXPECT_EQ(top0[0][0], rec->candidate.id);
  for (const auto& t : top0)
    EXPECT_DOUBLE_EQ(t[1].get<double>(), best.plan.FindCandidate(t[0].get<int>())->score.S_total);
  for (size_t k = 1; k < hyps.size(); ++k) {
    ASSERT_EQ(hyps[k]["top_candidates"].size(), top0.size()) << k;
    for (size_t i = 0; i < top0.size(); ++i)
      EXPECT_EQ(hyps[k]["top_candidates"][i][0], top0[i][0]) << k;
    EXPECT_DOUBLE_EQ(hyps[k]["top_candidates"][0][1].get<double>(),
                     hyps[k]["recommendation_S_total"].get<double>());
  }
  EXPECT_FALSE(best.plan.extraction_options.contains("template_hypothesis"));

  PipelineOptions pick = SmallPlan();
  pick.hypothesis = 1;
  const PlanRun picked = PlanCapture(c, "h", OpenBodyModel(), pick);
  EXPECT_EQ(picked.plan.template_fit["chosen"], 1);
  EXPECT_EQ(picked.plan.extraction_options["template_hypothesis"], 1);
  EXPECT_NE(picked.plan.plan_id, best.plan.plan_id);
  std::string providers;
  for (const auto& p : picked.plan.providers) providers += p + "\n";
  EXPECT_NE(providers.find("template-fit:" + hyps[1]["preset"].get<std::string>()),
            std::string::npos)
      << providers;
  std::string notes;
  for (const auto& n : picked.plan.notes) notes += n + "\n";
  EXPECT_NE(notes.find("(hypothesis 1, " + hyps[1]["preset"].get<std::string>() +
                       ", picked by the operator)"),
            std::string::npos)
      << notes;
  // The mesh m* is hypothesis 1's: the plan's aligned mesh starts there.
  const Plan stored = Plan::FromJson(nlohmann::json::parse(picked.plan.ToJson().dump()));
  EXPECT_EQ(stored.template_fit, picked.plan.template_fit);
  EXPECT_EQ(PipelineOptionsOf(stored).hypothesis, 1);
  EXPECT_EQ(ReloadPlan(c, stored, OpenBodyModel()).plan.plan_id, picked.plan.plan_id);

  // A hypothesis the fit did not keep, or outside the option's range.
  pick.hypothesis = static_cast<int>(hyps.size());
  if (pick.hypothesis < TemplateFitOptions().keep) {
    try {
      PlanCapture(c, "h", OpenBodyModel(), pick);
      FAIL() << "no error";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("there is no hypothesis"), std::string::npos)
          << e.what();
    }
  }
  pick.hypothesis = TemplateFitOptions().keep;
  EXPECT_THROW(PlanCapture(c, "h", OpenBodyModel(), pick), InputError);
  pick.hypothesis = -1;
  EXPECT_THROW(PlanCapture(c, "h", OpenBodyModel(), pick), InputError);
  // With a mesh estimate there is no fit and no template_fit block.
  EXPECT_TRUE(
      PlanCapture(Fixture(), "h", OpenBodyModel(), SmallPlan()).plan.template_fit.is_null());
}

// Every reachable candidate has a walk from the robot over reachable
// cells (core/planning/walk.h): no shorter than the straight line, kept in
// plan.json; an unreachable one has none.
TEST(Pipeline, EveryReachableCandidateHasAWalkThere) {
  const PlanRun run = PlanCapture(Fixture(), "h", OpenBodyModel(), SmallPlan());
  const Eigen::Vector2d robot = Fixture().world_from_base.translation().head<2>();
  int walks = 0, unreachable = 0;
  for (const RankedCandidate& r : run.plan.ranked) {
    if (!r.candidate.reachable) {
      EXPECT_EQ(r.walk_m, -1) << r.candidate.id;
      ++unreachable;
      continue;
    }
    const double straight = (Eigen::Vector2d(r.candidate.x, r.candidate.y) - robot).norm();
    EXPECT_GE(r.walk_m, straight - 1e-9) << r.candidate.id;
    EXPECT_LE(r.walk_m, 1.5 * straight + 0.2) << r.candidate.id;  // open fixture ground
    ++walks;
  }
  EXPECT_GT(walks, 0);
  const Plan back = Plan::FromJson(nlohmann::json::parse(run.plan.ToJson().dump()));
  for (size_t i = 0; i < back.ranked.size(); ++i)
    EXPECT_DOUBLE_EQ(back.ranked[i].walk_m, run.plan.ranked[i].walk_m);
  // Without a map (shell candidates) there is no walk.
  Capture no_map = Fixture();
  no_map.elevation.reset();
  PipelineOptions shell = SmallPlan();
  shell.plan.generator.kind = GeneratorKind::kShell;
  shell.plan.generator.shell.per_shell = 10;
  for (const RankedCandidate& r : PlanCapture(no_map, "h", OpenBodyModel(), shell).plan.ranked)
    EXPECT_EQ(r.walk_m, -1);
}

TEST(Pipeline, NoPersonInTheMaskFallsBackToTheEstimate) {
  Capture c = Fixture();
  c.mask.setTo(0);
  const PlanRun run = PlanCapture(c, "h", OpenBodyModel(), SmallPlan());
  EXPECT_FALSE(run.extraction.segmentation.ok);
  EXPECT_TRUE(run.extraction.state.target_points_in_world.empty());
  EXPECT_FALSE(run.extraction.alignment.ran);
  ASSERT_FALSE(run.plan.notes.empty());
  bool noted = false;
  for (const auto& n : run.plan.notes)
    noted |= n.find("segmentation found no person") != std::string::npos;
  EXPECT_TRUE(noted);
  EXPECT_EQ(run.extraction.aligned_in_world, run.extraction.estimate_in_world);
}

TEST(Pipeline, PartAwareAlignmentImprovesASimulatedEstimate) {
  // One simulated outdoor capture: the noisy estimate is pulled towards the
  // truth by part-aware ICP (the full acceptance run over >= 100 captures is
  // `oanbv bench` and docs/RESULTS.md).
  SimulatorOptions so;
  so.scene.family = SceneFamily::kOutdoor;
  so.scene.env = 3;
  so.scene.seed = 7;
  so.sensor.camera.width = 320;
  so.sensor.camera.height = 240;
  so.write_scene_meshes = false;
  const SimulateResult s = SimulateCapture(so);
  ASSERT_TRUE(s.ok) << s.message;
  const std::string dir = test::TempDir() + "/cap";
  WriteCapture(s.observation.capture, dir);
  const Capture c = ReadCapture(dir);
  const ExtractionResult r =
      ExtractTarget(ExtractionInputFromCapture(c, OpenBodyModel()), ExtractionOptions());
  ASSERT_TRUE(r.alignment.ran) << r.alignment.message;
  const MeshData truth = LoadMesh(dir + "/truth/person.ply");
  ASSERT_EQ(truth.vertices.rows(), r.aligned_in_world.rows());
  const double before = Mpvpe(r.estimate_in_world, truth.vertices);
  const double after = Mpvpe(r.aligned_in_world, truth.vertices);
  EXPECT_LT(after, before) << r.Summary();
  EXPECT_LT(after, 0.3)
      << r.Summary();  // against the real truth mesh (person.ply reads back right)
  EXPECT_GE(r.alignment.inlier_fraction, r.alignment.initial_inlier_fraction);
}

}  // namespace
}  // namespace oanbv

namespace oanbv {
namespace {

TEST(Simulator, ObserveCameraRendersFromTheRequestedFreeCamera) {
  // The paper's simulated shell viewpoints are free cameras: the capture must
  // be taken from exactly the requested pose, with consistent frames.
  SimulatorOptions so;
  so.scene.family = SceneFamily::kIndoor;
  so.scene.env = 2;
  so.scene.seed = 3;
  so.sensor.camera.width = 160;
  so.sensor.camera.height = 120;
  so.write_scene_meshes = false;
  const Simulator sim(so);
  const Eigen::Vector3d target = sim.human().centroid_in_world;
  const Eigen::Vector3d eye =
      target + Eigen::Vector3d(2.0, 1.0, 2.5);  // 2.5 m up: no robot gets there
  const Rigid3d world_from_camera = LookAt(eye, target);
  const SimObservation ob = sim.ObserveCamera(world_from_camera, 1, 11);
  EXPECT_TRUE(ob.capture.world_from_camera().isApprox(world_from_camera, 1e-9));
  EXPECT_TRUE(ob.capture.base_from_camera.isApprox(so.sensor.robot.BaseFromCamera(), 0));
  EXPECT_NEAR(ob.pose.x, ob.capture.world_from_base.translation().x(), 1e-12);
  std::string err;
  EXPECT_TRUE(IsValidRigid(ob.capture.world_from_base.matrix(), &err)) << err;
  // Looking straight at a body vertex from above: the person is in view.
  EXPECT_GT(ob.keypoints.n_in_view, 0);
}

}  // namespace
}  // namespace oanbv
