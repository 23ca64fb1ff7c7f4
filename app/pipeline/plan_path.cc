#include "app/pipeline/plan_path.h"

#include <chrono>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "core/planning/evaluator.h"

#if __has_include("datasets/mesh_io.h")
#include "datasets/mesh_io.h"
#define OANBV_HAVE_MESH_IO 1
#endif

namespace oanbv {
namespace fs = std::filesystem;

bool PipelineOptions::IsValid(std::string* error) const {
  const int keep = TemplateFitOptions().keep;
  if (hypothesis < 0 || hypothesis >= keep) {
    if (error)
      *error = "hypothesis must be in 0.." + std::to_string(keep - 1) +
               " (the template fit keeps " + std::to_string(keep) + "; got " +
               std::to_string(hypothesis) + ")";
    return false;
  }
  return extraction.IsValid(error) && plan.IsValid(error);
}

RobotModel RobotFromCapture(const Capture& c) {
  RobotModel r;
  r.standing_height = c.robot.standing_height;
  r.step_height = c.robot.step_height;
  r.pitch_range = c.robot.pitch_range;
  r.footprint_radius = c.robot.footprint_radius;
  r.base_from_camera = c.base_from_camera;
  return r;
}

Cloud::Ptr SceneCloud(const Capture& c, std::string* source) {
  if (c.has_cloud()) {
    if (source) *source = "cloud file " + c.files.cloud;
    return c.cloud;
  }
  if (c.has_depth()) {
    if (source) *source = "lifted from depth " + c.files.depth;
    return DepthToCloud(c.depth, c.camera, c.world_from_camera(), c.rgb);
  }
  throw InputError(c.directory, "files", "the capture has neither depth nor a cloud");
}

bool HasMeshEstimate(const Capture& c) { return c.human && (c.human->smpl || c.human->mesh_file); }

std::string TemplateFitReport::Describe() const {
  char s[256];
  if (fit.hypotheses.empty()) return "template fit: no hypothesis";
  const TemplateHypothesis& h = fit.hypotheses.front();
  std::snprintf(s, sizeof s,
                "template fit of the body model to %zu points of the person (%s): %s, yaw %.2f "
                "rad, %.2f m tall, cost %.3f m (%d hypotheses scored)",
                target_points, person.provider.c_str(), h.preset.c_str(), h.yaw, h.height, h.cost,
                fit.hypotheses_scored);
  return s;
}

EstimatedMesh EstimateFromCapture(const Capture& c, const BodyModel& model) {
  if (!HasMeshEstimate(c))
    throw InputError(c.directory, "files.human",
                     "the capture has no mesh estimate (person not found by the mesh estimator)");
  const HumanEstimate& h = *c.human;
  const Rigid3d camera_from_world = c.world_from_camera().inverse();
  if (h.smpl)
    return MeshFromSmpl(model, *h.smpl, h.frame, camera_from_world, c.camera, h.hmr_camera_K);
#ifdef OANBV_HAVE_MESH_IO
  const std::string path = (fs::path(c.directory) / *h.mesh_file).string();
  const MeshData mesh = LoadMesh(path, "human.mesh", c.mesh_limits);
  EstimatedMesh m;
  m.vertices_in_camera = mesh.vertices;
  m.faces = mesh.faces;
  if (h.frame == HumanEstimate::Frame::kWorld)
    for (Eigen::Index i = 0; i < m.vertices_in_camera.rows(); ++i)
      m.vertices_in_camera.row(i) =
          (camera_from_world * Eigen::Vector3d(m.vertices_in_camera.row(i))).transpose();
  if (m.vertices_in_camera.rows() == model.num_vertices()) m.part_of_vertex = model.part_of_vertex;
  if (h.hmr_camera_K && h.frame == HumanEstimate::Frame::kCamera) {
    ReprojectFromHmrCamera(*h.hmr_camera_K, c.camera, &m.vertices_in_camera);
    m.reprojected = true;
  }
  m.source = "mesh:" + *h.mesh_file;
  return m;
#else
  throw InputError(c.directory, "human.mesh", "mesh-file estimates need datasets/mesh_io");
#endif
}

LiftResult LocateAndLift(const Capture& c, const Cloud& cloud_in_world, const PersonHint& person,
                         PersonLocation* where) {
  PersonLocation found = LocatePerson(c, person);
  LiftResult lift = LiftMask(cloud_in_world, c.camera, c.world_from_camera().inverse(), found.mask);
  if (lift.empty()) {
    // A small or thin mask (a far or mostly hidden person) can vanish under
    // the erosion that keeps edge pixels out of P_tgt: lift it whole.
    LiftOptions whole;
    whole.erode_px = 0;
    lift = LiftMask(cloud_in_world, c.camera, c.world_from_camera().inverse(), found.mask, whole);
  }
  if (lift.empty())
    throw InputError(c.directory, "person",
                     "the person found (" + found.provider + ": " + found.message +
                         ") covers no valid depth: no points to fit a body to (" + lift.message +
                         ")");
  if (where) *where = std::move(found);
  return lift;
}

void CheckPersonHint(const Capture& c, const PersonHint& person) {
  std::string source;
  LocateAndLift(c, *SceneCloud(c, &source), person, nullptr);
}

ExtractionInput ExtractionInputFromCapture(const Capture& c, const BodyModel& model,
                                           std::string* cloud_source, Cloud::ConstPtr scene_cloud,
                                           const PersonHint& person, TemplateFitReport* fit,
                                           const CancelToken* cancel, int hypothesis) {
  ExtractionInput in;
  in.rgb = c.rgb;
  in.depth = c.depth;
  in.capture_mask = c.mask;
  if (scene_cloud) {
    in.cloud_in_world = scene_cloud;
    if (cloud_source)
      *cloud_source =
          c.has_cloud() ? "cloud file " + c.files.cloud : "lifted from depth " + c.files.depth;
  } else {
    in.cloud_in_world = SceneCloud(c, cloud_source);
  }
  in.camera = c.camera;
  in.world_from_camera = c.world_from_camera();
  if (HasMeshEstimate(c)) {
    in.estimate = EstimateFromCapture(c, model);
    in.visible_parts = c.human->parts;
    in.bbox = c.human->bbox;
    in.human_provider = c.human->provider;
    return in;
  }
  // No mesh estimate: find the person, lift their points and fit the body
  // model to them; the best hypothesis is m*, aligned by full-mesh ICP
  // (no visible-part labels without an estimator).
  TemplateFitReport report;
  const LiftResult lift = LocateAndLift(c, *in.cloud_in_world, person, &report.person);
  report.target_points = lift.target_in_world.size();
  ThrowIfCancelled(cancel);
  report.fit = FitTemplate(model, lift.target_in_world, c.depth, c.camera, c.world_from_camera(),
                           TemplateFitOptions(), cancel);
  if (!report.fit.ok || report.fit.hypotheses.empty())
    throw InputError(
        c.directory, "person",
        "the body model could not be fitted to the person's points: " + report.fit.message);
  if (hypothesis < 0 || hypothesis >= static_cast<int>(report.fit.hypotheses.size()))
    throw InputError(c.directory, "hypothesis",
                     "the template fit kept " + std::to_string(report.fit.hypotheses.size()) +
                         " hypotheses (0.." + std::to_string(report.fit.hypotheses.size() - 1) +
                         "); there is no hypothesis " + std::to_string(hypothesis));
  in.estimate = EstimateFromHypothesis(report.fit.hypotheses[hypothesis], c.world_from_camera());
  in.capture_mask = report.person.mask;
  in.bbox = report.person.box;
  in.human_provider = "template fit (" + report.person.provider + ")";
  if (fit) *fit = std::move(report);
  return in;
}

TargetExtraction ExtractFromCapture(const Capture& c, const BodyModel& model,
                                    const ExtractionOptions& options, Cloud::ConstPtr scene_cloud,
                                    const CancelToken* cancel, const PersonHint& person,
                                    int hypothesis) {
  const auto t0 = std::chrono::steady_clock::now();
  TargetExtraction t;
  // The cloud is lifted from depth at most once per step (when the capture
  // has no cloud file); previews reuse it through PlanRun::scene_cloud.
  TemplateFitReport fit;
  const ExtractionInput in = ExtractionInputFromCapture(c, model, &t.cloud_source, scene_cloud,
                                                        person, &fit, cancel, hypothesis);
  if (!HasMeshEstimate(c)) {
    t.template_fit = std::move(fit);
    t.hypothesis = hypothesis;
  }
  t.scene_cloud = in.cloud_in_world;
  t.estimate_source = in.estimate.source;
  ThrowIfCancelled(cancel);
  t.extraction = ExtractTarget(in, options, cancel);
  // The body's structure, for the per-view body-part prediction: M_aligned
  // is the model's mesh when the estimate came with its part labels.
  TargetState& state = t.extraction.state;
  if (in.estimate.part_of_vertex.size() == static_cast<size_t>(model.num_vertices()) &&
      t.extraction.aligned_in_world.rows() == model.num_vertices()) {
    state.part_of_mesh_vertex = in.estimate.part_of_vertex;
    state.keypoints_in_world.clear();
    for (const Eigen::Vector3d& k : CocoKeypointsOfMesh(model, t.extraction.aligned_in_world))
      state.keypoints_in_world.push_back(k.cast<float>());
  }
  t.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return t;
}

namespace {

// Without a mesh estimate the target is a guess: the recommendation's
// S_total (Eq. 2) under each other hypothesis of the template fit (its mesh
// in place of M_aligned, the same P_tgt and P_bg), and the view that
// hypothesis would recommend (the eligible candidate of highest S_total),
// so the operator sees whether the choice depends on the guess: it does
// when under some hypothesis the recommendation scores more than 0.01
// below that hypothesis' best view. `under` gets one entry per hypothesis;
// the chosen one's is the plan's own.
struct UnderHypotheses {
  std::vector<HypothesisChoice> under;
  std::optional<bool> depends_on_guess;
  std::string note;
};
UnderHypotheses ChoiceUnderHypotheses(const Plan& plan, const TargetState& state,
                                      const PinholeCamera& camera, const PlanOptions& options,
                                      const TemplateFitReport& fit, int chosen,
                                      const CancelToken* cancel) {
  UnderHypotheses u;
  const size_t n = fit.fit.hypotheses.size();
  u.under.resize(n);
  const RankedCandidate* rec = plan.Recommended();
  if (!rec) {
    u.note = "no recommendation, so none under the other hypotheses either";
    return u;
  }
  // The plan's top eligible candidates, scored under each hypothesis.
  std::vector<int> top_ids;
  for (const RankedCandidate& r : plan.ranked) {
    if (top_ids.size() >= 5) break;
    if (IsEligible(r, options.evaluator.min_in_frame)) top_ids.push_back(r.candidate.id);
  }
  u.under[chosen] = {rec->score.S_total, rec->candidate.id, rec->score.S_total, {}};
  for (int id : top_ids)
    u.under[chosen].top.emplace_back(id, plan.FindCandidate(id)->score.S_total);
  if (n < 2) {
    u.note = "the template fit kept one hypothesis only";
    return u;
  }
  std::vector<Candidate> candidates;
  candidates.reserve(plan.ranked.size());
  for (const RankedCandidate& r : plan.ranked) candidates.push_back(r.candidate);
  char line[256];
  std::snprintf(line, sizeof line,
                "the recommendation (candidate %d) scores S_total %.3f on hypothesis %d (%s)",
                rec->candidate.id, rec->score.S_total, chosen,
                fit.fit.hypotheses[chosen].preset.c_str());
  std::string out = line;
  int same = 0;
  for (size_t h = 0; h < n; ++h) {
    if (static_cast<int>(h) == chosen) continue;
    const TemplateHypothesis& hyp = fit.fit.hypotheses[h];
    TargetState alt = state;
    alt.mesh_vertices_in_world.clear();
    for (Eigen::Index i = 0; i < hyp.vertices_in_world.rows(); ++i)
      alt.mesh_vertices_in_world.push_back(hyp.vertices_in_world.row(i).transpose().cast<float>());
    const EvaluationResult ev = ScoreCandidates(alt, candidates, camera, options.evaluator, cancel);
    double rec_total = 0;
    int best = -1;
    double best_total = -1;
    for (size_t i = 0; i < ev.scores.size(); ++i) {
      const CandidateScore& s = ev.scores[i];
      if (s.candidate_id == rec->candidate.id) rec_total = s.S_total;
      RankedCandidate rc;
      rc.candidate = candidates[i];
      rc.score = s;
      if (IsEligible(rc, options.evaluator.min_in_frame) && s.S_total > best_total) {
        best_total = s.S_total;
        best = s.candidate_id;
      }
    }
    u.under[h] = {rec_total, best, best < 0 ? 0.0 : best_total, {}};
    for (int id : top_ids)
      for (const CandidateScore& sc : ev.scores)
        if (sc.candidate_id == id) u.under[h].top.emplace_back(id, sc.S_total);
    // Within 0.01 of that hypothesis' own best, the recommendation is as
    // good a view under it (the top of a ranking is often a near-tie).
    same += best == rec->candidate.id || rec_total >= best_total - 0.01;
    if (best == rec->candidate.id)
      std::snprintf(line, sizeof line,
                    "; %.3f on hypothesis %zu (%s, yaw %.2f rad), which would recommend it too",
                    rec_total, h, hyp.preset.c_str(), hyp.yaw);
    else
      std::snprintf(line, sizeof line,
                    "; %.3f on hypothesis %zu (%s, yaw %.2f rad), which would recommend "
                    "candidate %d (%.3f)",
                    rec_total, h, hyp.preset.c_str(), hyp.yaw, best, best_total);
    out += line;
  }
  const int others = static_cast<int>(n) - 1;
  u.depends_on_guess = same != others;
  u.note =
      "choice under the template fit's other hypotheses: " + out +
      (same == others ? " (the choice does not depend on the guess)"
                      : " (the choice depends on the guess: check the body on the camera image)");
  return u;
}

// `cloud` with `points` appended in mid grey.
Cloud::Ptr WithGreyPoints(const Cloud& cloud, const std::vector<Eigen::Vector3f>& points) {
  auto out = std::make_shared<Cloud>(cloud);
  out->reserve(out->size() + points.size());
  for (const auto& q : points) {
    PointT pt;
    pt.x = q.x(), pt.y = q.y(), pt.z = q.z();
    pt.r = pt.g = pt.b = 128;
    out->push_back(pt);
  }
  return out;
}

}  // namespace

PlanRun PlanOnTarget(const Capture& c, const std::string& capture_hash, TargetExtraction target,
                     const PipelineOptions& options, const CancelToken* cancel) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("options", "", err);
  PlanRun run;
  run.cloud_source = std::move(target.cloud_source);
  run.scene_cloud = std::move(target.scene_cloud);
  run.extraction = std::move(target.extraction);
  run.seconds_extract = target.seconds;

  GeneratorInput gi;
  gi.target_centroid_in_world = run.extraction.state.target_centroid_in_world;
  gi.world_from_base = c.world_from_base;
  gi.robot = RobotFromCapture(c);
  gi.elevation = c.elevation ? &*c.elevation : nullptr;
  PlanOptions popt = options.plan;
  if (popt.generator.kind == GeneratorKind::kElevation && !c.elevation)
    throw InputError(c.directory, "files.elevation",
                     "the elevation generator needs an elevation map; pass --generator shell to "
                     "sample a spherical shell instead");
  // Occluders the camera did not see, from the LiDAR map (core/planning/map_occluders.h).
  // They join P_bg of the state every later step scores with (the plan, the
  // previews' occluded-vertex marks, the operator page's re-scoring).
  const size_t n_cloud_bg = run.extraction.state.background_points_in_world.size();
  std::string map_line, map_note;
  if (popt.map_occluders && c.elevation) {
    try {
      const MapOccluders mo = AddMapOccluders(*c.elevation, popt.map, &run.extraction.state);
      run.n_map_occluders = mo.points.size();
      map_line = mo.Describe(popt.map);
      // Previews and the operator's 3D view draw them too (mid grey), so a
      // view the map blocks shows what blocks it.
      if (!mo.points.empty() && run.scene_cloud)
        run.scene_cloud = WithGreyPoints(*run.scene_cloud, mo.points);
    } catch (const InputError& e) {
      // Too rough a map for the point budget: plan without it and say so
      // (the state is untouched: the budget is checked before any sample).
      popt.map_occluders = false;
      map_note = std::string("elevation map not used as occluders: ") + e.what() +
                 "; scored with the camera cloud only";
    }
  } else {
    popt.map_occluders = false;  // recorded as not used, so the plan says what it scored
  }
  if (!popt.map_occluders)
    map_line = !c.elevation        ? "no elevation map in the capture"
               : !map_note.empty() ? "elevation map not used (too many obstacle faces)"
                                   : "elevation map not used (--no-map-occluders)";
  run.plan = MakePlan(run.extraction.state, c.camera, gi, popt, capture_hash, cancel);
  if (!map_note.empty()) run.plan.notes.push_back(map_note);
  if (target.template_fit) {
    const UnderHypotheses u =
        ChoiceUnderHypotheses(run.plan, run.extraction.state, c.camera, popt, *target.template_fit,
                              target.hypothesis, cancel);
    run.plan.notes.push_back(u.note);
    run.plan.template_fit = TemplateFitJson(*target.template_fit, target.hypothesis, c.camera.width,
                                            c.camera.height, u.under, u.depends_on_guess);
  }
  run.plan.extraction_options = ExtractionOptionsToJson(options.extraction);
  if (!options.person.empty()) run.plan.extraction_options["person_hint"] = options.person.ToJson();
  if (target.template_fit && target.hypothesis != 0)
    run.plan.extraction_options["template_hypothesis"] = target.hypothesis;
  run.plan.capture_dir = c.directory;
  run.plan.capture_stamp = c.stamp;
  run.plan.providers.push_back("human estimate: " + run.extraction.human_provider + " (" +
                               target.estimate_source + ")");
  // Who made the stored mask: an imported capture names its topic in the
  // manifest's provenance; the simulator names its provider in an optional
  // provenance.json next to the manifest (absent for robot captures, where
  // it is e.g. SAM 2's output).
  std::string stored_mask_by = "stored in the capture";
  if (target.template_fit) {
    const TemplateFitReport& f = *target.template_fit;
    const int k = target.hypothesis;
    run.plan.providers.push_back("person: " + f.person.provider + " (" + f.person.message + ")");
    run.plan.providers.push_back(f.Describe());
    std::string others;
    for (size_t i = 0; i < f.fit.hypotheses.size(); ++i) {
      if (static_cast<int>(i) == k) continue;
      char h[112];
      std::snprintf(h, sizeof h, "%s%zu %s (yaw %.2f, cost %.3f m)", others.empty() ? "" : ", ", i,
                    f.fit.hypotheses[i].preset.c_str(), f.fit.hypotheses[i].yaw,
                    f.fit.hypotheses[i].cost);
      others += h;
    }
    run.plan.notes.push_back(
        "no mesh estimate in the capture: the target is the body model fitted to the person's "
        "points (hypothesis " +
        std::to_string(k) + ", " + f.fit.hypotheses[k].preset +
        (k == 0 ? ", the best fit" : ", picked by the operator") +
        "); other hypotheses: " + (others.empty() ? "none" : others));
    run.template_fit = f;
  }
  const nlohmann::json* mask_input = c.provenance.is_object() && c.provenance.contains("inputs") &&
                                             c.provenance["inputs"].is_object() &&
                                             c.provenance["inputs"].contains("mask")
                                         ? &c.provenance["inputs"]["mask"]
                                         : nullptr;
  if (mask_input && mask_input->is_object() && mask_input->contains("topic") &&
      (*mask_input)["topic"].is_string()) {
    stored_mask_by = "stored in the capture, from topic " +
                     (*mask_input)["topic"].get<std::string>() + " of bag " +
                     c.provenance.value("bag", std::string("?"));
  } else if (!c.directory.empty()) {
    const fs::path prov = fs::path(c.directory) / "provenance.json";
    std::ifstream f(prov);
    if (f) {
      const nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
      if (j.is_object() && j.contains("mask") && j["mask"].is_object() &&
          j["mask"].contains("provider") && j["mask"]["provider"].is_string())
        stored_mask_by =
            "stored in the capture, made by " + j["mask"]["provider"].get<std::string>();
    }
  }
  const SegmentationProvider ran = run.extraction.segmentation.provider;
  if (target.template_fit)
    run.plan.providers.push_back("mask: " + target.template_fit->person.provider);
  else
    run.plan.providers.push_back(std::string("mask: ") + ToString(ran) +
                                 (ran == SegmentationProvider::kCapture
                                      ? " (" + stored_mask_by + ")"
                                      : " (classical fallback)"));
  run.plan.providers.push_back("cloud: " + run.cloud_source);
  run.plan.providers.push_back("occluders: camera cloud (" + std::to_string(n_cloud_bg) +
                               " background points); " + map_line);
  run.plan.providers.push_back(std::string("alignment: ") +
                               ToString(run.extraction.alignment.mode));
  for (const auto& f : run.extraction.fallbacks) run.plan.notes.push_back(f);
  return run;
}

PlanRun PlanCapture(const Capture& c, const std::string& capture_hash, const BodyModel& model,
                    const PipelineOptions& options, const CancelToken* cancel) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("options", "", err);
  return PlanOnTarget(c, capture_hash,
                      ExtractFromCapture(c, model, options.extraction, nullptr, cancel,
                                         options.person, options.hypothesis),
                      options, cancel);
}

nlohmann::json TemplateFitJson(const TemplateFitReport& f, int chosen, int width, int height,
                               const std::vector<HypothesisChoice>& under,
                               std::optional<bool> depends_on_guess) {
  using nlohmann::json;
  json person = {{"provider", f.person.provider}, {"message", f.person.message}};
  person["box"] = f.person.box ? json(*f.person.box) : json(nullptr);
  json hyps = json::array();
  for (size_t i = 0; i < f.fit.hypotheses.size(); ++i) {
    const TemplateHypothesis& h = f.fit.hypotheses[i];
    json e = {{"index", i},
              {"preset", h.preset},
              {"yaw", h.yaw},
              {"height", h.height},
              {"points_cost", h.points_cost},
              {"free_space_cost", h.free_space_cost},
              {"cost", h.cost}};
    const HypothesisChoice* u = i < under.size() ? &under[i] : nullptr;
    const bool scored = u && u->recommendation_S_total;
    e["recommendation_S_total"] = scored ? json(*u->recommendation_S_total) : json(nullptr);
    e["best_candidate"] =
        scored && u->best_candidate >= 0 ? json(u->best_candidate) : json(nullptr);
    e["best_S_total"] = scored && u->best_candidate >= 0 ? json(u->best_S_total) : json(nullptr);
    json top = json::array();
    if (u)
      for (const auto& [id, total] : u->top) top.push_back({id, total});
    e["top_candidates"] = top;
    hyps.push_back(std::move(e));
  }
  return {{"person", person},
          {"image_size", {width, height}},
          {"target_points", f.target_points},
          {"hypotheses_scored", f.fit.hypotheses_scored},
          {"chosen", chosen},
          {"hypotheses", hyps},
          {"depends_on_guess", depends_on_guess ? json(*depends_on_guess) : json(nullptr)}};
}

PipelineOptions PipelineOptionsOf(const Plan& plan) {
  PipelineOptions o;
  o.plan = plan.options;
  o.extraction = ExtractionOptionsFromJson(plan.extraction_options, "plan " + plan.plan_id);
  if (plan.extraction_options.is_object() && plan.extraction_options.contains("person_hint"))
    o.person = PersonHint::FromJson(plan.extraction_options["person_hint"],
                                    "plan " + plan.plan_id + ": person_hint");
  if (plan.extraction_options.is_object() &&
      plan.extraction_options.contains("template_hypothesis")) {
    const nlohmann::json& h = plan.extraction_options["template_hypothesis"];
    if (!h.is_number_integer())
      throw InputError("plan " + plan.plan_id, "extraction_options.template_hypothesis",
                       "must be an integer");
    o.hypothesis = h.get<int>();
  }
  return o;
}

PlanRun ReloadPlan(const Capture& capture, const Plan& stored, const BodyModel& model,
                   const CancelToken* cancel) {
  const std::string where = "plan " + stored.plan_id;
  PlanRun run = PlanCapture(capture, stored.capture_hash, model, PipelineOptionsOf(stored), cancel);
  const Plan& again = run.plan;
  auto refuse = [&](const std::string& what) {
    throw InputError(where, "reload",
                     "re-making the plan from its capture and stored options gave a different "
                     "plan (" +
                         what + "); this build cannot reproduce it: replan the capture");
  };
  if (again.plan_id != stored.plan_id) refuse("plan id " + again.plan_id);
  if (again.ranked.size() != stored.ranked.size())
    refuse(std::to_string(again.ranked.size()) + " candidates, stored " +
           std::to_string(stored.ranked.size()));
  for (const RankedCandidate& s : stored.ranked) {
    const RankedCandidate* r = again.FindCandidate(s.candidate.id);
    if (!r) refuse("no candidate " + std::to_string(s.candidate.id));
    if (r->score.n_in != s.score.n_in || r->score.n_occ != s.score.n_occ)
      refuse("candidate " + std::to_string(s.candidate.id) + ": n_in " +
             std::to_string(r->score.n_in) + ", n_occ " + std::to_string(r->score.n_occ) +
             "; stored " + std::to_string(s.score.n_in) + ", " + std::to_string(s.score.n_occ));
  }
  run.plan = stored;
  return run;
}

}  // namespace oanbv
