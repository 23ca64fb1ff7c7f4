#include "core/planning/plan.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <sstream>
#include <thread>

#include "core/geometry/error.h"
#include "core/planning/stability.h"
#include "core/planning/walk.h"

namespace oanbv {
using json = nlohmann::json;

bool PlanOptions::IsValid(std::string* error) const {
  std::string e;
  if (!generator.IsValid(&e)) {
    if (error) *error = "generator: " + e;
    return false;
  }
  if (!evaluator.IsValid(&e)) {
    if (error) *error = "evaluator: " + e;
    return false;
  }
  if (top_k < 1 || top_k > 100) {
    if (error) *error = "top_k must be in 1..100";
    return false;
  }
  if (!map.IsValid(&e)) {
    if (error) *error = "map occluders: " + e;
    return false;
  }
  if (!(max_unmapped >= 0 && max_unmapped <= 1)) {
    if (error) *error = "max_unmapped must be in [0, 1] (got " + std::to_string(max_unmapped) + ")";
    return false;
  }
  if (!(travel_weight >= 0 && travel_weight <= 1)) {
    if (error)
      *error = "travel_weight must be in [0, 1] S_total per metre (got " +
               std::to_string(travel_weight) + ")";
    return false;
  }
  return true;
}

const RankedCandidate* Plan::Recommended() const { return FindCandidate(recommended_id); }

const RankedCandidate* Plan::FindCandidate(int id) const {
  for (const auto& r : ranked)
    if (r.candidate.id == id) return &r;
  return nullptr;
}

bool IsEligible(const RankedCandidate& r, double min_in_frame) {
  return r.candidate.reachable && r.score.n_in > 0 && r.score.S_v >= min_in_frame;
}

namespace {

// The one ranking rule (RankCandidates, RankPlan, BestPreferringMappedViews):
// eligible first (reachable, n_in > 0, S_v >= floor); among equals, mapped
// views first (unmapped share below max_unmapped; -1 = no map counts as
// mapped; max_unmapped 0 = no preference); then S_total descending, ties to
// the lower id.

bool RanksBefore(const RankedCandidate& a, const RankedCandidate& b, double floor,
                 double max_unmapped, double travel_weight = 0.0) {
  const bool ea = IsEligible(a, floor), eb = IsEligible(b, floor);
  if (ea != eb) return ea;
  const bool ma = max_unmapped > 0 && a.unmapped_share < max_unmapped;
  const bool mb = max_unmapped > 0 && b.unmapped_share < max_unmapped;
  if (ma != mb) return ma;
  const double ka = RankingScore(a, travel_weight), kb = RankingScore(b, travel_weight);
  if (ka != kb) return ka > kb;
  return a.candidate.id < b.candidate.id;
}

std::vector<RankedCandidate> Zip(const std::vector<Candidate>& candidates,
                                 const EvaluationResult& ev) {
  std::vector<RankedCandidate> out(candidates.size());
  for (size_t i = 0; i < candidates.size(); ++i) {
    out[i].candidate = candidates[i];
    out[i].score = ev.scores[i];
  }
  return out;
}

}  // namespace

std::vector<RankedCandidate> RankCandidates(const std::vector<Candidate>& candidates,
                                            const EvaluationResult& ev, double min_in_frame) {
  std::vector<RankedCandidate> out = Zip(candidates, ev);
  std::stable_sort(out.begin(), out.end(),
                   [min_in_frame](const RankedCandidate& a, const RankedCandidate& b) {
                     return RanksBefore(a, b, min_in_frame, 0.0);
                   });
  for (size_t i = 0; i < out.size(); ++i) out[i].rank = static_cast<int>(i) + 1;
  return out;
}

double RankingScore(const RankedCandidate& r, double travel_weight) {
  return travel_weight > 0 && r.walk_m > 0 ? r.score.S_total - travel_weight * r.walk_m
                                           : r.score.S_total;
}

void RankPlan(Plan* plan) {
  const double floor = plan->options.evaluator.min_in_frame,
               max_unmapped = plan->options.max_unmapped, travel = plan->options.travel_weight;
  std::stable_sort(plan->ranked.begin(), plan->ranked.end(),
                   [&](const RankedCandidate& a, const RankedCandidate& b) {
                     return RanksBefore(a, b, floor, max_unmapped, travel);
                   });
  for (size_t i = 0; i < plan->ranked.size(); ++i) plan->ranked[i].rank = static_cast<int>(i) + 1;
  plan->recommended_id = !plan->ranked.empty() && IsEligible(plan->ranked[0], floor)
                             ? plan->ranked[0].candidate.id
                             : -1;
}

int BestPreferringMappedViews(const std::vector<Candidate>& candidates, const EvaluationResult& ev,
                              const std::vector<double>& unmapped, double min_in_frame,
                              double max_unmapped) {
  if (unmapped.size() != candidates.size() || ev.scores.size() != candidates.size())
    throw InputError("mapped-view preference", "unmapped_share", "needs one share per candidate");
  std::vector<RankedCandidate> rc = Zip(candidates, ev);
  for (size_t i = 0; i < rc.size(); ++i) rc[i].unmapped_share = unmapped[i];
  const auto best = std::min_element(rc.begin(), rc.end(),
                                     [&](const RankedCandidate& a, const RankedCandidate& b) {
                                       return RanksBefore(a, b, min_in_frame, max_unmapped);
                                     });
  return best != rc.end() && IsEligible(*best, min_in_frame) ? static_cast<int>(best - rc.begin())
                                                             : -1;
}

namespace {

// Each point set enters as its count and its mean, minimum and maximum at
// 0.1 mm, not as the points' float bits: the aligned mesh comes out of
// ICP and nearest-neighbour searches whose last bits differ between CPUs
// (the libraries pick vector kernels at run time), and a plan id must
// name the same plan on the robot's computer and on the reviewer's laptop
// (ReloadPlan compares it). Rounding a mean of thousands of points rarely
// meets a last-bit difference; rounding each point would, often.
std::string StateFingerprint(const TargetState& s) {
  std::string bytes;
  auto put = [&](int64_t v) { bytes.append(reinterpret_cast<const char*>(&v), sizeof v); };
  auto add = [&](const std::vector<Eigen::Vector3f>& v) {
    put(static_cast<int64_t>(v.size()));
    if (v.empty()) return;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d lo = v.front().cast<double>(), hi = lo;
    for (const auto& p : v) {
      const Eigen::Vector3d q = p.cast<double>();
      sum += q;
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
    const Eigen::Vector3d mean = sum / static_cast<double>(v.size());
    for (const Eigen::Vector3d& x : {mean, lo, hi})
      for (int k = 0; k < 3; ++k) put(std::llround(x[k] * 1e4));
  };
  add(s.mesh_vertices_in_world);
  add(s.target_points_in_world);
  add(s.background_points_in_world);
  return Fnv1aHex(bytes);
}

json OptionsJson(const PlanOptions& o) {
  json j = {
      {"generator", ToString(o.generator.kind)},
      {"seed", o.generator.seed},
      {"num_positions", o.generator.elevation.num_positions},
      {"num_pitches", o.generator.elevation.num_pitches},
      {"shell",
       {{"radius_min", o.generator.shell.radius_min},
        {"radius_max", o.generator.shell.radius_max},
        {"radius_step", o.generator.shell.radius_step},
        {"per_shell", o.generator.shell.per_shell},
        {"upper_hemisphere_only", o.generator.shell.upper_hemisphere_only}}},
      {"weights", {{"w_v", o.evaluator.w_v}, {"w_a", o.evaluator.w_a}, {"w_o", o.evaluator.w_o}}},
      {"point_radius", o.evaluator.point_radius},
      {"tau_abs", o.evaluator.tau_abs},
      {"tau_rel", o.evaluator.tau_rel},
      {"occlusion_eye", ToString(o.evaluator.eye)},
      {"min_in_frame", o.evaluator.min_in_frame},
      {"occluders", ToString(o.evaluator.occluders)},
      {"map_occluders", o.map_occluders},
      {"max_unmapped", o.max_unmapped},
      {"map_min_face_height", o.map.min_face_height},
      {"map_spacing", o.map.spacing},
      {"map_keep_out_radius", o.map.keep_out_radius},
      {"top_k", o.top_k}};
  // Written only when on: a plan without it is the paper's ranking, and its
  // id (a hash of these options) stays what it was.
  if (o.travel_weight > 0) j["travel_weight"] = o.travel_weight;
  return j;
}

double Secs(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

}  // namespace

Plan MakePlan(const TargetState& state, const PinholeCamera& camera, const GeneratorInput& input,
              const PlanOptions& options, const std::string& capture_hash,
              const CancelToken* cancel) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("plan options", "", err);
  if (state.mesh_vertices_in_world.empty())
    throw InputError("plan", "mesh", "the target has no mesh vertices to score");
  Plan p;
  p.options = options;
  p.capture_hash = capture_hash;
  p.world_from_base = input.world_from_base;
  const auto t0 = std::chrono::steady_clock::now();
  CandidateSet set = GenerateCandidates(input, options.generator);
  ThrowIfCancelled(cancel);
  const auto t1 = std::chrono::steady_clock::now();
  const EvaluationResult ev =
      ScoreCandidates(state, set.candidates, camera, options.evaluator, cancel);
  const auto t2 = std::chrono::steady_clock::now();
  p.seconds_generate = Secs(t0, t1);
  p.seconds_score = Secs(t1, t2);
  p.generator_message = set.message;
  p.n_reachable = set.n_reachable;
  p.evaluator_message = ev.message;
  p.ranked = Zip(set.candidates, ev);
  if (input.elevation) {
    // How much of each view rests on ground the LiDAR never saw: shown, and
    // ranked by (max_unmapped), not scored.
    std::vector<Eigen::Vector3d> eyes;
    for (const auto& r : p.ranked) eyes.push_back(r.candidate.world_from_camera.translation());
    const std::vector<double> shares = UnmappedShares(
        *input.elevation, eyes, state.mesh_vertices_in_world, kUnmappedSamples, cancel);
    for (size_t i = 0; i < shares.size(); ++i) p.ranked[i].unmapped_share = shares[i];
  }
  if (input.elevation && set.has_traversability) {
    // The walk to each reachable candidate's base: one search for all.
    const WalkField walks = ComputeWalks(*input.elevation, set.traversability,
                                         input.world_from_base.translation().head<2>());
    for (auto& r : p.ranked)
      if (r.candidate.reachable) {
        const Walk w = WalkTo(walks, Eigen::Vector2d(r.candidate.x, r.candidate.y));
        r.walk_m = w.found ? w.length_m : -1;
      }
  }
  if (HasBodyStructure(state)) {
    // The body parts and keypoints each view would show, by the same
    // occlusion test (shown, not scored).
    const BodyVisibilityPredictor body(state, camera, options.evaluator);
    std::vector<RankedCandidate*> seeing;
    for (auto& r : p.ranked)
      if (r.score.n_in > 0) seeing.push_back(&r);
    // Candidates split over the scorer's threads (Predict is const).
    const size_t n_threads =
        std::max<size_t>(1, std::min<size_t>(options.evaluator.num_threads, seeing.size()));
    std::atomic<size_t> next{0};
    auto work = [&] {
      for (size_t i; !IsCancelled(cancel) && (i = next.fetch_add(1)) < seeing.size();)
        seeing[i]->body = body.Predict(seeing[i]->candidate);
    };
    std::vector<std::thread> threads;
    for (size_t t = 1; t < n_threads; ++t) threads.emplace_back(work);
    work();
    for (auto& t : threads) t.join();
    ThrowIfCancelled(cancel);
  } else {
    p.notes.push_back(
        "no body-part prediction: the estimate is a mesh without the body model's part labels");
  }
  const auto t3 = std::chrono::steady_clock::now();
  p.seconds_body = Secs(t2, t3);
  RankPlan(&p);
  const int by_score = ev.best >= 0 ? set.candidates[ev.best].id : -1;
  if (const RankedCandidate* best = p.Recommended()) {
    if (best->candidate.id != by_score)
      p.notes.push_back("recommending " + std::to_string(best->candidate.id) + " over " +
                        std::to_string(by_score) +
                        ", whose lines of sight cross unmapped ground (max_unmapped " +
                        std::to_string(options.max_unmapped).substr(0, 4) + ")");
    if (best->unmapped_share >= kUnmappedWarnShare) {
      char line[256];
      std::snprintf(
          line, sizeof line,
          "the recommended view looks across ground the LiDAR never saw: %.0f %% of its lines of "
          "sight to the body cross >= 0.3 m of unmapped cells; S_o cannot account for what stands "
          "there",
          100 * best->unmapped_share);
      p.notes.push_back(line);
    }
  }
  if (p.recommended_id < 0) {
    bool any_visible = false;
    for (const auto& r : p.ranked) any_visible |= r.candidate.reachable && r.score.n_in > 0;
    if (set.n_reachable == 0)
      p.notes.push_back("no reachable candidate: " + set.message);
    else if (any_visible)
      p.notes.push_back(
          "no reachable candidate has " +
          std::to_string(static_cast<int>(std::lround(100 * options.evaluator.min_in_frame))) +
          " % of the body in frame (min_in_frame); the ranking still lists them");
    else
      p.notes.push_back("no reachable candidate sees the target (n_in = 0 everywhere)");
  }
  std::ostringstream h;
  h << capture_hash << "|" << OptionsJson(options).dump() << "|" << StateFingerprint(state) << "|"
    << camera.width << "x" << camera.height << "|";
  for (double v : ToRowMajor(input.world_from_base)) h << v << ",";
  p.inputs_hash = Fnv1aHex(h.str());
  p.plan_id = p.inputs_hash;
  return p;
}

Plan Reweighted(const Plan& plan, double w_v, double w_a, double w_o) {
  Plan p = plan;
  p.options.evaluator.w_v = w_v;
  p.options.evaluator.w_a = w_a;
  p.options.evaluator.w_o = w_o;
  std::string err;
  if (!p.options.evaluator.IsValid(&err)) throw InputError("weights", "", err);
  for (auto& r : p.ranked) {
    CandidateScore& s = r.score;
    s.S_total = s.n_in > 0 ? w_v * s.S_v + w_a * s.S_a + w_o * s.S_o : 0.0;  // Eq. (2)
  }
  RankPlan(&p);
  return p;
}

// ------------------------------------------------------------------ JSON --

json Plan::ToJson() const {
  json j;
  j["schema"] = "oanbv-plan";
  j["schema_version"] = schema_version;
  j["plan_id"] = plan_id;
  j["inputs_hash"] = inputs_hash;
  j["capture_hash"] = capture_hash;
  j["capture_dir"] = capture_dir;
  j["capture_stamp"] = capture_stamp;
  j["world_from_base"] = ToRowMajor(world_from_base);
  j["options"] = OptionsJson(options);
  if (!extraction_options.is_null()) j["extraction_options"] = extraction_options;
  j["template_fit"] = template_fit;
  // Derived from the ranked list and the weights (core/planning/stability.h);
  // readers recompute it rather than read it back.
  j["stability"] = AnalyzeChoice(*this).ToJson();
  j["recommended_id"] = recommended_id;
  j["generator_message"] = generator_message;
  j["evaluator_message"] = evaluator_message;
  j["providers"] = providers;
  j["notes"] = notes;
  j["timing"] = {
      {"generate_s", seconds_generate}, {"score_s", seconds_score}, {"body_s", seconds_body}};
  json cands = json::array();
  for (const auto& r : ranked) {
    const Candidate& c = r.candidate;
    const CandidateScore& s = r.score;
    cands.push_back(
        {{"rank", r.rank},
         {"id", c.id},
         {"position_index", c.position_index},
         {"generator", ToString(c.generator)},
         {"reachable", c.reachable},
         {"reachability_note", c.reason},
         {"base", {{"x", c.x}, {"y", c.y}, {"z", c.z}, {"yaw", c.yaw}}},
         {"terrain_z", std::isfinite(c.terrain_z) ? json(c.terrain_z) : json(nullptr)},
         {"pitch", c.pitch},
         {"world_from_camera", ToRowMajor(c.world_from_camera)},
         {"n_in", s.n_in},
         {"n_occ", s.n_occ},
         {"n_front", s.n_front},
         {"S_v", s.S_v},
         {"S_a", s.S_a},
         {"S_o", s.S_o},
         {"S_total", s.S_total},
         {"unmapped_share", r.unmapped_share >= 0 ? json(r.unmapped_share) : json(nullptr)},
         {"walk_m", r.walk_m >= 0 ? json(r.walk_m) : json(nullptr)},
         {"body", r.body ? r.body->ToJson() : json(nullptr)},
         {"reason", s.reason}});
  }
  j["candidates"] = cands;
  return j;
}

namespace {
const json& Req(const json& j, const char* key) {
  if (!j.is_object() || !j.contains(key)) throw InputError("plan", key, "is missing");
  return j.at(key);
}
double Num(const json& j, const char* key) {
  const json& v = Req(j, key);
  if (!v.is_number()) throw InputError("plan", key, "must be a number");
  return v.get<double>();
}
// Integers are range-checked before conversion: a JSON 1e300 cast to int is
// undefined behaviour, not an error.
int64_t Integer(const json& v, const char* key, int64_t lo, int64_t hi) {
  if (!v.is_number_integer()) throw InputError("plan", key, "must be an integer");
  if (v.is_number_unsigned() ? v.get<uint64_t>() > static_cast<uint64_t>(hi)
                             : (v.get<int64_t>() < lo || v.get<int64_t>() > hi))
    throw InputError(
        "plan", key,
        "must be in " + std::to_string(lo) + ".." + std::to_string(hi) + " (got " + v.dump() + ")");
  return v.get<int64_t>();
}
int Int(const json& j, const char* key) {
  return static_cast<int>(
      Integer(Req(j, key), key, std::numeric_limits<int>::min(), std::numeric_limits<int>::max()));
}
size_t Count(const json& v, const char* key) {
  return static_cast<size_t>(Integer(v, key, 0, std::numeric_limits<int64_t>::max()));
}
Rigid3d Transform(const json& v, const char* key) {
  if (!v.is_array() || v.size() != 16) throw InputError("plan", key, "must be 16 numbers");
  std::array<double, 16> m{};
  for (size_t i = 0; i < 16; ++i) {
    if (!v[i].is_number()) throw InputError("plan", key, "must be 16 numbers");
    m[i] = v[i].get<double>();
  }
  Rigid3d t;
  std::string err;
  if (!FromRowMajor(m, &t, &err)) throw InputError("plan", key, err);
  return t;
}
}  // namespace

Plan Plan::FromJson(const json& j) {
  Plan p;
  try {
    if (Req(j, "schema") != "oanbv-plan")
      throw InputError("plan", "schema", "must be \"oanbv-plan\"");
    p.schema_version = Int(j, "schema_version");
    if (p.schema_version != kPlanSchemaVersion)
      throw InputError("plan", "schema_version",
                       "unsupported version " + std::to_string(p.schema_version));
    p.plan_id = Req(j, "plan_id").get<std::string>();
    p.inputs_hash = Req(j, "inputs_hash").get<std::string>();
    p.capture_hash = Req(j, "capture_hash").get<std::string>();
    p.capture_dir = Req(j, "capture_dir").get<std::string>();
    p.capture_stamp = Num(j, "capture_stamp");
    p.world_from_base = Transform(Req(j, "world_from_base"), "world_from_base");
    p.recommended_id = Int(j, "recommended_id");
    const json& o = Req(j, "options");
    GeneratorKind gk;
    if (!FromString(Req(o, "generator").get<std::string>(), &gk))
      throw InputError("plan", "options.generator", "unknown generator");
    p.options.generator.kind = gk;
    p.options.generator.seed =
        static_cast<uint32_t>(Integer(Req(o, "seed"), "options.seed", 0, 0xFFFFFFFFll));
    p.options.generator.elevation.num_positions = Int(o, "num_positions");
    p.options.generator.elevation.num_pitches = Int(o, "num_pitches");
    const json& w = Req(o, "weights");
    p.options.evaluator.w_v = Num(w, "w_v");
    p.options.evaluator.w_a = Num(w, "w_a");
    p.options.evaluator.w_o = Num(w, "w_o");
    p.options.top_k = Int(o, "top_k");
    // The occlusion test (optional: plans written before they were recorded
    // used the defaults).
    p.options.evaluator.point_radius = o.value("point_radius", p.options.evaluator.point_radius);
    p.options.evaluator.tau_abs = o.value("tau_abs", p.options.evaluator.tau_abs);
    p.options.evaluator.tau_rel = o.value("tau_rel", p.options.evaluator.tau_rel);
    if (o.contains("occlusion_eye") &&
        !FromString(o["occlusion_eye"].get<std::string>(), &p.options.evaluator.eye))
      throw InputError("plan", "options.occlusion_eye", "must be \"camera\" or \"position\"");
    if (o.contains("occluders") &&
        !FromString(o["occluders"].get<std::string>(), &p.options.evaluator.occluders))
      throw InputError("plan", "options.occluders", "must be \"background\" or \"all\"");
    // Plans written before the in-frame floor existed had none (the paper).
    p.options.evaluator.min_in_frame = o.value("min_in_frame", 0.0);
    // Plans written before map occluders existed did not use them.
    if (o.contains("map_occluders") && !o["map_occluders"].is_boolean())
      throw InputError("plan", "options.map_occluders", "must be true or false");
    p.options.map_occluders = o.value("map_occluders", false);
    p.options.max_unmapped = o.value("max_unmapped", 0.0);    // older plans: no preference
    p.options.travel_weight = o.value("travel_weight", 0.0);  // absent: off
    p.options.map.min_face_height = o.value("map_min_face_height", p.options.map.min_face_height);
    p.options.map.spacing = o.value("map_spacing", p.options.map.spacing);
    p.options.map.keep_out_radius = o.value("map_keep_out_radius", p.options.map.keep_out_radius);
    if (j.contains("extraction_options")) p.extraction_options = j.at("extraction_options");
    if (j.contains("template_fit")) {
      if (!j.at("template_fit").is_null() && !j.at("template_fit").is_object())
        throw InputError("plan", "template_fit", "must be an object or null");
      p.template_fit = j.at("template_fit");
    }
    p.generator_message = j.value("generator_message", "");
    p.evaluator_message = j.value("evaluator_message", "");
    p.providers = j.value("providers", std::vector<std::string>{});
    p.notes = j.value("notes", std::vector<std::string>{});
    for (const json& c : Req(j, "candidates")) {
      RankedCandidate r;
      r.rank = Int(c, "rank");
      r.candidate.id = Int(c, "id");
      r.candidate.position_index = Int(c, "position_index");
      FromString(Req(c, "generator").get<std::string>(), &r.candidate.generator);
      r.candidate.reachable = Req(c, "reachable").get<bool>();
      r.candidate.reason = c.value("reachability_note", "");
      const json& b = Req(c, "base");
      r.candidate.x = Num(b, "x");
      r.candidate.y = Num(b, "y");
      r.candidate.z = Num(b, "z");
      r.candidate.yaw = Num(b, "yaw");
      r.candidate.terrain_z = c.contains("terrain_z") && c["terrain_z"].is_number()
                                  ? c["terrain_z"].get<double>()
                                  : std::nan("");
      r.candidate.pitch = Num(c, "pitch");
      r.candidate.world_from_camera = Transform(Req(c, "world_from_camera"), "world_from_camera");
      r.score.candidate_id = r.candidate.id;
      r.score.reachable = r.candidate.reachable;
      r.score.n_in = Count(Req(c, "n_in"), "n_in");
      r.score.n_occ = Count(Req(c, "n_occ"), "n_occ");
      r.score.n_front = c.contains("n_front") ? Count(c["n_front"], "n_front") : 0;
      if (c.contains("unmapped_share") && c["unmapped_share"].is_number())
        r.unmapped_share = c["unmapped_share"].get<double>();
      if (c.contains("walk_m") && c["walk_m"].is_number()) r.walk_m = c["walk_m"].get<double>();
      if (c.contains("body") && !c["body"].is_null()) r.body = BodyVisibility::FromJson(c["body"]);
      r.score.S_v = Num(c, "S_v");
      r.score.S_a = Num(c, "S_a");
      r.score.S_o = Num(c, "S_o");
      r.score.S_total = Num(c, "S_total");
      r.score.reason = c.value("reason", "");
      p.ranked.push_back(r);
    }
  } catch (const json::exception& e) {
    throw InputError("plan", "", std::string("malformed plan JSON: ") + e.what());
  }
  return p;
}

}  // namespace oanbv
