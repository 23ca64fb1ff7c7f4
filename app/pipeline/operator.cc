#include "app/pipeline/operator.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

#include "app/pipeline/app_util.h"
#include "app/pipeline/plan_outputs.h"
#include "app/pipeline/prediction_check.h"
#include "core/geometry/error.h"
#include "core/planning/candidates.h"
#include "render/preview.h"

namespace oanbv::app {

using nlohmann::json;

namespace {

constexpr double kPi = 3.14159265358979323846;

double Round(double v, double step) { return std::round(v / step) * step; }

json RowMajorJson(const Rigid3d& b_from_a) {
  json a = json::array();
  for (double v : ToRowMajor(b_from_a)) a.push_back(v);
  return a;
}

render::TriangleMesh RenderMesh(const ExtractionResult& ex) {
  return ToRenderMesh(ex.aligned_in_world, ex.faces);
}

const json& Field(const json& j, const char* key) {
  static const json kNull;
  auto it = j.find(key);
  return it == j.end() ? kNull : *it;
}

double Number(const json& j, const std::string& where, const std::string& field) {
  if (!j.is_number()) throw InputError(where, field, "must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) throw InputError(where, field, "must be finite");
  return v;
}

// An integer in [lo, hi]. JSON integers above INT64_MAX arrive unsigned and
// would wrap if read as signed, so each kind is compared as itself.
int Integer(const json& j, const std::string& where, const std::string& field, int64_t lo,
            int64_t hi) {
  if (!j.is_number_integer()) throw InputError(where, field, "must be an integer");
  bool in_range = false;
  if (j.is_number_unsigned()) {
    const uint64_t u = j.get<uint64_t>();
    in_range = hi >= 0 && u <= static_cast<uint64_t>(hi) && static_cast<int64_t>(u) >= lo;
  } else {
    const int64_t v = j.get<int64_t>();
    in_range = v >= lo && v <= hi;
  }
  if (!in_range)
    throw InputError(where, field,
                     "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) +
                         "] (got " + j.dump() + ")");
  return static_cast<int>(j.get<int64_t>());
}

std::string Text(const json& j, const std::string& where, const std::string& field,
                 size_t max_len) {
  if (!j.is_string()) throw InputError(where, field, "must be a string");
  std::string s = j.get<std::string>();
  if (s.size() > max_len)
    throw InputError(where, field, "is longer than " + std::to_string(max_len) + " characters");
  return s;
}

// True when `s` (valid UTF-8: the JSON parser checks) holds a control
// character: C0, DEL or C1; line breaks and tabs only if not `allow_breaks`.
bool HasControl(const std::string& s, bool allow_breaks) {
  for (size_t i = 0; i < s.size(); ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (allow_breaks && (c == '\n' || c == '\r' || c == '\t')) continue;
    if (c < 0x20 || c == 0x7F) return true;
    if (c == 0xC2 && i + 1 < s.size() && static_cast<unsigned char>(s[i + 1]) <= 0x9F)
      return true;  // U+0080..U+009F
  }
  return false;
}

size_t CodePoints(const std::string& s) {
  size_t n = 0;
  for (const char c : s) n += (static_cast<unsigned char>(c) & 0xC0) != 0x80;
  return n;
}

// A client's idempotency key: short and of a charset that needs no escaping
// in a log, a URL or JSON.
std::string RequestId(const json& j, const std::string& where) {
  constexpr size_t kMax = 64;
  const std::string what =
      "must be 1.." + std::to_string(kMax) + " characters of A-Z a-z 0-9 . _ : -";
  if (!j.is_string()) throw InputError(where, "request_id", what);
  const std::string s = j.get<std::string>();
  const bool ok = !s.empty() && s.size() <= kMax && std::all_of(s.begin(), s.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == ':' ||
           c == '-';
  });
  if (!ok) throw InputError(where, "request_id", what);
  return s;
}

json ScoreJson(const CandidateScore& s) {
  return {{"S_v", s.S_v},   {"S_a", s.S_a},     {"S_o", s.S_o},      {"S_total", s.S_total},
          {"n_in", s.n_in}, {"n_occ", s.n_occ}, {"reason", s.reason}};
}

json CandidatePoseJson(const Candidate& c) {
  return {{"base_pose_in_world", {{"x", c.x}, {"y", c.y}, {"z", c.z}, {"yaw", c.yaw}}},
          {"camera_pitch", c.pitch},
          {"world_from_camera", RowMajorJson(c.world_from_camera)}};
}

}  // namespace

// ------------------------------------------------------------------ weights --

Weights WeightsFromJson(const json& j, const std::string& where) {
  Weights w;
  if (j.is_array() && j.size() == 3) {
    w.w_v = Number(j[0], where, "weights[0]");
    w.w_a = Number(j[1], where, "weights[1]");
    w.w_o = Number(j[2], where, "weights[2]");
  } else if (j.is_object()) {
    w.w_v = Number(Field(j, "w_v"), where, "weights.w_v");
    w.w_a = Number(Field(j, "w_a"), where, "weights.w_a");
    w.w_o = Number(Field(j, "w_o"), where, "weights.w_o");
  } else {
    throw InputError(where, "weights", "must be {\"w_v\", \"w_a\", \"w_o\"} or three numbers");
  }
  for (const auto& [name, v] : {std::pair<const char*, double>{"weights.w_v", w.w_v},
                                {"weights.w_a", w.w_a},
                                {"weights.w_o", w.w_o}})
    if (v < 0) throw InputError(where, name, "must be >= 0");
  const double sum = w.w_v + w.w_a + w.w_o;
  if (std::abs(sum - 1.0) > 1e-3)
    throw InputError(where, "weights", "must sum to 1 (Eq. 2; got " + std::to_string(sum) + ")");
  w.w_v /= sum, w.w_a /= sum, w.w_o /= sum;
  return w;
}

json WeightsToJson(const Weights& w) { return {{"w_v", w.w_v}, {"w_a", w.w_a}, {"w_o", w.w_o}}; }

Weights PlanWeights(const Plan& plan) {
  const auto& e = plan.options.evaluator;
  return {e.w_v, e.w_a, e.w_o};
}

// ----------------------------------------------------------------- sessions --

std::string NameFromJson(const json& j, const std::string& where, const std::string& field,
                         size_t max_chars) {
  const std::string range = "1.." + std::to_string(max_chars) + " characters";
  if (!j.is_string()) throw InputError(where, field, "is required: a name of " + range);
  const std::string s = j.get<std::string>();
  if (s.find_first_not_of(" ") == std::string::npos)
    throw InputError(where, field, "is required: a name of " + range);
  if (CodePoints(s) > max_chars) throw InputError(where, field, "must be " + range);
  if (HasControl(s, false))
    throw InputError(where, field,
                     "must not contain control characters (a line break, tab or escape)");
  return s;
}

SessionRecord OpenOperatorSession(SessionStore& store, const std::string& mission,
                                  const std::string& session) {
  std::optional<MissionRecord> m;
  for (const auto& r : store.Missions())
    if (r.name == mission) m = r;
  if (!m) m = store.CreateMission(mission);
  for (const auto& s : store.Sessions(m->id))
    if (s.name == session) return s;
  return store.CreateSession(m->id, session);
}

PlanRecord PlanRecordFor(const Plan& plan) {
  PlanRecord r;
  r.plan_id = plan.plan_id;
  r.capture_hash = plan.capture_hash;
  r.capture_dir = plan.capture_dir;
  r.robot_pose = RowMajorJson(plan.world_from_base).dump();
  r.weights = WeightsToJson(PlanWeights(plan)).dump();
  r.plan_json = plan.ToJson().dump();
  return r;
}

PlanRecord PlanRecordFor(const Capture& capture, const PlanRun& run) {
  PlanRecord r = PlanRecordFor(run.plan);
  r.observed = ObservationRecord(capture, run);
  return r;
}

// ------------------------------------------------------- custom viewpoints --

CustomViewpointRequest CustomViewpointFromJson(const json& j, const std::string& where) {
  if (!j.is_object())
    throw InputError(where, "custom", "must be {\"cell\": [ix, iy], \"pitch\": rad}");
  const json& cell = Field(j, "cell");
  if (!cell.is_array() || cell.size() != 2)
    throw InputError(where, "custom.cell", "must be [ix, iy] (elevation map cell indices)");
  CustomViewpointRequest r;
  // Any int: the map's bounds are checked against the capture (EvaluateCustom).
  constexpr int64_t kMaxInt = std::numeric_limits<int>::max();
  r.ix = Integer(cell[0], where, "custom.cell[0]", -kMaxInt, kMaxInt);
  r.iy = Integer(cell[1], where, "custom.cell[1]", -kMaxInt, kMaxInt);
  r.pitch = Number(Field(j, "pitch"), where, "custom.pitch");
  if (j.contains("yaw") && !j["yaw"].is_null()) r.yaw = Number(j["yaw"], where, "custom.yaw");
  return r;
}

json CustomViewpoint::ToJson() const {
  json j = CandidatePoseJson(candidate);
  j["cell"] = {request.ix, request.iy};
  j["pitch"] = request.pitch;
  j["reachable"] = candidate.reachable;
  j["cell_state"] = oanbv::ToString(cell_state);
  j["terrain_z"] = std::isfinite(candidate.terrain_z) ? json(candidate.terrain_z) : json(nullptr);
  j["score"] = ScoreJson(score);
  j["unmapped_share"] = unmapped_share >= 0 ? json(unmapped_share) : json(nullptr);
  j["message"] = message;
  return j;
}

// ------------------------------------------------------------ plan context --

PlanContext::PlanContext(Capture capture, PlanRun run)
    : capture_(std::move(capture)), run_(std::move(run)) {}

PlanContext::~PlanContext() = default;

render::PreviewRenderer& PlanContext::Previews() {
  if (!previews_) {
    std::string source;
    const Cloud::ConstPtr scene =
        run_.scene_cloud ? run_.scene_cloud : SceneCloud(capture_, &source);
    previews_ = std::make_unique<render::PreviewRenderer>(*scene, RenderMesh(run_.extraction));
  }
  return *previews_;
}

const OaNbvScorer& PlanContext::Scorer() {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  if (!scorer_)
    scorer_ = std::make_unique<OaNbvScorer>(run_.extraction.state, capture_.camera,
                                            run_.plan.options.evaluator);
  return *scorer_;
}

std::string PlanContext::OverlayPng() {
  std::lock_guard<std::mutex> lock(render_mu_);
  auto& png = png_cache_["overlay"];
  if (png.empty()) {
    PlanOutputOptions o;
    o.previews = false;
    png = RenderPlanOutputs(capture_, run_, o).overlay_png;
  }
  return png;
}

std::string PlanContext::HypothesisOverlayPng(int k) {
  std::lock_guard<std::mutex> lock(render_mu_);
  auto& png = png_cache_["hypothesis-" + std::to_string(k)];
  if (png.empty()) png = app::HypothesisOverlayPng(capture_, run_, k);
  return png;
}

std::string PlanContext::CameraPng() {
  std::lock_guard<std::mutex> lock(render_mu_);
  auto& png = png_cache_["camera"];
  if (png.empty()) png = EncodePng(capture_.rgb);
  return png;
}

std::string PlanContext::PreviewPng(const Candidate& candidate, int width, const std::string& key) {
  const std::string full_key = key + "@" + std::to_string(width);
  {
    std::lock_guard<std::mutex> lock(render_mu_);
    auto it = png_cache_.find(full_key);
    if (it != png_cache_.end()) return it->second;
  }
  const auto occluded = Scorer().OccludedFlags(candidate);
  std::lock_guard<std::mutex> lock(render_mu_);
  const int height =
      std::max(1, static_cast<int>(std::lround(static_cast<double>(width) * capture_.camera.height /
                                               capture_.camera.width)));
  const PinholeCamera small = capture_.camera.Scaled(width, height);
  const cv::Mat image = Previews().Render(small, candidate.world_from_camera.inverse(), occluded);
  std::string png = EncodePng(image);
  // Bounded cache: previews are cheap to re-render, memory on a laptop is not.
  if (png_cache_.size() > 600) png_cache_.clear();
  png_cache_[full_key] = png;
  return png;
}

std::string PlanContext::CandidatePreviewPng(int candidate_id, int width) {
  const RankedCandidate* r = run_.plan.FindCandidate(candidate_id);
  if (!r)
    throw InputError("preview", "candidate",
                     "plan has no candidate " + std::to_string(candidate_id));
  return PreviewPng(r->candidate, width, "c" + std::to_string(candidate_id));
}

Walk PlanContext::WalkToBase(double x, double y) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  if (!capture_.elevation) return Walk();
  if (!walks_)
    walks_ = ComputeWalks(*capture_.elevation, Traversability(),
                          capture_.world_from_base.translation().head<2>());
  return WalkTo(*walks_, Eigen::Vector2d(x, y));
}

const TraversabilityResult& PlanContext::Traversability() {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  if (!traversability_) {
    if (!capture_.elevation)
      throw InputError("custom viewpoint", "cell",
                       "the capture has no elevation map, so no map cell can be chosen");
    const RobotModel robot = RobotFromCapture(capture_);
    TraversabilityOptions o;
    o.step_height = robot.step_height;
    o.footprint_radius = robot.footprint_radius;
    o.start_search_radius = run_.plan.options.generator.elevation.start_search_radius;
    traversability_ = ComputeTraversability(*capture_.elevation,
                                            capture_.world_from_base.translation().head<2>(), o);
  }
  return *traversability_;
}

CustomViewpoint PlanContext::EvaluateCustom(const CustomViewpointRequest& request,
                                            const Weights& weights, const std::string& where,
                                            const std::string& prefix) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  if (!capture_.elevation)
    throw InputError(where, prefix + "cell",
                     "the capture has no elevation map, so no map cell can be chosen");
  const TraversabilityResult& trav = Traversability();
  const ElevationMap& map = *capture_.elevation;
  if (!map.InBounds(request.ix, request.iy))
    throw InputError(where, prefix + "cell",
                     "cell (" + std::to_string(request.ix) + ", " + std::to_string(request.iy) +
                         ") is outside the " + std::to_string(map.width) + " x " +
                         std::to_string(map.height) + " elevation map");
  const RobotModel robot = RobotFromCapture(capture_);
  if (!(request.pitch >= robot.pitch_range[0] - 1e-9 &&
        request.pitch <= robot.pitch_range[1] + 1e-9))
    throw InputError(where, prefix + "pitch",
                     "must lie in the robot's pitch range [" +
                         std::to_string(robot.pitch_range[0]) + ", " +
                         std::to_string(robot.pitch_range[1]) + "] rad (got " +
                         json(request.pitch).dump() + ")");
  // One heading, one number: a goal's yaw is in (-pi, pi], as atan2 gives.
  if (request.yaw && !(*request.yaw > -kPi && *request.yaw <= kPi))
    throw InputError(where, prefix + "yaw",
                     "must lie in (-pi, pi] rad (got " + json(*request.yaw).dump() + ")");
  CustomViewpoint out;
  out.request = request;
  out.cell_state = trav.At(request.ix, request.iy);
  Candidate& c = out.candidate;
  c.id = -1;
  c.generator = GeneratorKind::kElevation;
  const Eigen::Vector2d xy = map.CellCentre(request.ix, request.iy);
  const double terrain = map.At(request.ix, request.iy);
  c.x = xy.x();
  c.y = xy.y();
  c.terrain_z = terrain;
  c.z = (std::isfinite(terrain)
             ? terrain
             : capture_.world_from_base.translation().z() - robot.standing_height) +
        robot.standing_height;
  // Eq. (1), as the elevation generator builds its candidates: the base on
  // the cell centre at standing height, facing the target unless told.
  const Eigen::Vector2d to_target = run_.extraction.state.target_centroid_in_world.head<2>() - xy;
  c.yaw = request.yaw
              ? *request.yaw
              : (to_target.squaredNorm() > 0 ? std::atan2(to_target.y(), to_target.x()) : 0.0);
  c.pitch = request.pitch;
  const Rigid3d world_from_base = BasePose(c.x, c.y, c.z, c.yaw);
  c.world_from_camera = CameraPoseFromBase(world_from_base, c.pitch, robot.base_from_camera);
  c.position_eye_in_world = (world_from_base * robot.base_from_camera).translation();
  c.reachable = out.cell_state == CellState::kReachable;
  c.reason = c.reachable ? "" : oanbv::ToString(out.cell_state);

  const EvaluationResult ev = Scorer().Score({c});
  const CandidateScore& s = ev.scores.at(0);
  if (capture_.elevation)
    out.unmapped_share = UnmappedShares(*capture_.elevation, {c.world_from_camera.translation()},
                                        run_.extraction.state.mesh_vertices_in_world)[0];
  EvaluatorOptions eo = run_.plan.options.evaluator;
  eo.w_v = weights.w_v, eo.w_a = weights.w_a, eo.w_o = weights.w_o;
  out.score = ScoreFromCounts(s.n_in, s.n_occ, s.n_front, ev.n_m, ev.n_I, eo);  // Eq. (2)-(3)
  out.score.candidate_id = -1;
  out.score.reachable = c.reachable;
  if (!s.reason.empty()) out.score.reason = s.reason;
  if (!c.reachable)
    out.message = "cell (" + std::to_string(request.ix) + ", " + std::to_string(request.iy) +
                  ") is not reachable: " + oanbv::ToString(out.cell_state);
  else if (out.score.n_in == 0)
    out.message = "reachable, but the camera does not see the target: " + out.score.reason;
  else
    out.message = "reachable";
  return out;
}

json PlanContext::SceneJson(size_t max_points) {
  std::lock_guard<std::recursive_mutex> lock(mu_);
  if (!scene_json_.empty()) return json::parse(scene_json_);
  json j;
  std::string source;
  const Cloud::ConstPtr cloud = run_.scene_cloud ? run_.scene_cloud : SceneCloud(capture_, &source);
  const size_t n = cloud->size();
  const size_t stride = std::max<size_t>(1, (n + max_points - 1) / std::max<size_t>(1, max_points));
  json pos = json::array(), col = json::array();
  for (size_t i = 0; i < n; i += stride) {
    const PointT& p = (*cloud)[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    pos.push_back(Round(p.x, 1e-3));
    pos.push_back(Round(p.y, 1e-3));
    pos.push_back(Round(p.z, 1e-3));
    col.push_back(p.r);
    col.push_back(p.g);
    col.push_back(p.b);
  }
  j["cloud"] = {{"positions", pos}, {"colors", col}, {"source", source}, {"total_points", n}};

  const ExtractionResult& ex = run_.extraction;
  json mv = json::array(), mf = json::array();
  for (Eigen::Index i = 0; i < ex.aligned_in_world.rows(); ++i)
    for (int k = 0; k < 3; ++k) mv.push_back(Round(ex.aligned_in_world(i, k), 1e-4));
  for (Eigen::Index i = 0; i < ex.faces.rows(); ++i)
    for (int k = 0; k < 3; ++k) mf.push_back(ex.faces(i, k));
  j["mesh"] = {{"vertices", mv}, {"faces", mf}};
  const auto& c = ex.state.target_centroid_in_world;
  j["target_centroid_in_world"] = {c.x(), c.y(), c.z()};

  if (capture_.elevation) {
    const ElevationMap& map = *capture_.elevation;
    const TraversabilityResult& trav = Traversability();
    json h = json::array(), st = json::array();
    for (int iy = 0; iy < map.height; ++iy)
      for (int ix = 0; ix < map.width; ++ix) {
        const double v = map.At(ix, iy);
        h.push_back(std::isfinite(v) ? json(Round(v, 1e-3)) : json(nullptr));
        st.push_back(static_cast<int>(trav.At(ix, iy)));
      }
    json names = json::array();
    for (int s = 0; s <= static_cast<int>(CellState::kReachable); ++s)
      names.push_back(oanbv::ToString(static_cast<CellState>(s)));
    j["elevation"] = {{"resolution", map.resolution},
                      {"width", map.width},
                      {"height", map.height},
                      {"origin", {map.origin.x(), map.origin.y()}},
                      {"heights", h},
                      {"state", st},
                      {"state_names", names},
                      {"message", trav.message}};
  } else {
    j["elevation"] = nullptr;
  }
  const RobotModel robot = RobotFromCapture(capture_);
  j["robot"] = {{"world_from_base", RowMajorJson(capture_.world_from_base)},
                {"base_from_camera", RowMajorJson(capture_.base_from_camera)},
                {"standing_height", robot.standing_height},
                {"footprint_radius", robot.footprint_radius},
                {"pitch_range", {robot.pitch_range[0], robot.pitch_range[1]}}};
  const PinholeCamera& cam = capture_.camera;
  j["camera"] = {{"width", cam.width},
                 {"height", cam.height},
                 {"K", {cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0}}};
  scene_json_ = j.dump();
  return j;
}

std::shared_ptr<PlanContext> LoadPlanContext(const PlanRecord& record, const BodyModel& model,
                                             const CaptureReadOptions& read,
                                             const CancelToken* cancel) {
  const std::string where = "plan " + std::to_string(record.id);
  Capture capture = ReadCapture(record.capture_dir, read);
  if (CaptureHash(record.capture_dir, read) != record.capture_hash)
    throw InputError(
        where, "capture_dir",
        "the capture at " + record.capture_dir + " changed on disk since the plan was made");
  ThrowIfCancelled(cancel);
  PlanRun run = ReloadPlan(capture, Plan::FromJson(json::parse(record.plan_json)), model, cancel);
  return std::make_shared<PlanContext>(std::move(capture), std::move(run));
}

// ---------------------------------------------------------------- decisions --

DecisionRequest DecisionRequestFromJson(const json& j) {
  const std::string where = "decision";
  if (!j.is_object()) throw InputError(where, "", "the body must be a JSON object");
  DecisionRequest r;
  r.operator_name = NameFromJson(Field(j, "operator"), where, "operator", 100);
  const std::string action = Text(Field(j, "action"), where, "action", 20);
  if (!DecisionActionFromString(action, &r.action))
    throw InputError(where, "action",
                     "must be approve, override, reject or replan (got '" + action + "')");
  if (j.contains("candidate_id") && !j["candidate_id"].is_null())
    r.candidate_id =
        Integer(j["candidate_id"], where, "candidate_id", 0, std::numeric_limits<int>::max());
  if (j.contains("custom") && !j["custom"].is_null())
    r.custom = CustomViewpointFromJson(j["custom"], where);
  if (j.contains("reason") && !j["reason"].is_null()) {
    r.reason = Text(j["reason"], where, "reason", 2000);
    if (HasControl(r.reason, true))
      throw InputError(where, "reason",
                       "must not contain control characters other than line breaks and tabs");
  }
  if (j.contains("weights") && !j["weights"].is_null())
    r.weights = WeightsFromJson(j["weights"], where);
  if (j.contains("person") && !j["person"].is_null()) {
    r.person = PersonHint::FromJson(j["person"], "decision: person");
    if (r.person->empty())
      throw InputError(where, "person", "needs a \"box\" or \"points\" on the camera image");
  }
  if (j.contains("hypothesis") && !j["hypothesis"].is_null())
    r.hypothesis = Integer(j["hypothesis"], where, "hypothesis", 0, 1000);
  if (r.person && r.hypothesis)
    throw InputError(where, "hypothesis",
                     "give either person (re-fit where the operator marked the person) or "
                     "hypothesis (another fit of the same person), not both");
  if (j.contains("request_id") && !j["request_id"].is_null())
    r.request_id = RequestId(j["request_id"], where);
  return r;
}

json DecisionRequestJson(const DecisionRequest& r) {
  json j = {{"action", ToString(r.action)}, {"operator", r.operator_name}, {"reason", r.reason}};
  j["candidate_id"] = r.candidate_id ? json(*r.candidate_id) : json(nullptr);
  j["custom"] = nullptr;
  if (r.custom)
    j["custom"] = {{"cell", {r.custom->ix, r.custom->iy}},
                   {"pitch", r.custom->pitch},
                   {"yaw", r.custom->yaw ? json(*r.custom->yaw) : json(nullptr)}};
  j["weights"] = r.weights ? WeightsToJson(*r.weights) : json(nullptr);
  if (r.person) j["person"] = r.person->ToJson();
  if (r.hypothesis) j["hypothesis"] = *r.hypothesis;
  return j;
}

namespace {

// The fields every decision record takes from its request.
DecisionRecord RecordOf(const PlanRecord& record, const DecisionRequest& req) {
  DecisionRecord d;
  d.plan = record.id;
  d.operator_name = req.operator_name;
  d.action = req.action;
  d.reason = req.reason;
  d.credential = req.credential;
  d.remote_addr = req.remote_addr;
  d.request_id = req.request_id;
  d.request = DecisionRequestJson(req).dump();
  return d;
}

}  // namespace

DecisionRecord BuildWithdrawal(const PlanRecord& record, const DecisionRequest& req) {
  const std::string where = "decision";
  const std::string action = ToString(req.action);
  if (MovesRobot(req.action))
    throw InputError(where, "action", action + " is checked against the plan (BuildDecision)");
  if (req.reason.empty()) throw InputError(where, "reason", action + " needs a reason");
  if (req.candidate_id)
    throw InputError(where, "candidate_id", action + " takes no candidate: it sends no goal");
  if (req.custom)
    throw InputError(where, "custom", action + " takes no custom viewpoint: it sends no goal");
  if (req.action != DecisionAction::kReplan && (req.person || req.hypothesis))
    throw InputError(where, req.person ? "person" : "hypothesis",
                     action +
                         " makes no new plan; mark the person or pick a hypothesis with "
                         "replan");
  return RecordOf(record, req);
}

DecisionRecord BuildDecision(PlanContext& context, const PlanRecord& record,
                             const DecisionRequest& req) {
  if (!MovesRobot(req.action)) return BuildWithdrawal(record, req);
  const std::string where = "decision";
  if (req.person || req.hypothesis)
    throw InputError(where, req.person ? "person" : "hypothesis",
                     std::string(ToString(req.action)) +
                         " sends the robot to a view of this plan; mark the person or pick a "
                         "hypothesis with replan");
  const Plan& plan = context.plan();
  DecisionRecord d = RecordOf(record, req);
  const Weights weights = req.weights ? *req.weights : PlanWeights(plan);
  json goal = {{"plan", record.id},
               {"plan_id", record.plan_id},
               {"session", record.session_id},
               {"action", ToString(req.action)},
               {"operator", req.operator_name},
               {"weights", WeightsToJson(weights)}};
  if (req.action == DecisionAction::kApprove && req.custom)
    throw InputError(where, "custom", "a custom viewpoint is an override, not an approval");
  if (req.action == DecisionAction::kOverride && req.custom && req.candidate_id)
    throw InputError(where, "custom", "give either candidate_id or custom, not both");
  if (req.action == DecisionAction::kOverride && !req.custom && !req.candidate_id)
    throw InputError(where, "candidate_id", "override needs a candidate_id or a custom viewpoint");

  if (req.custom) {
    const CustomViewpoint v = context.EvaluateCustom(*req.custom, weights, where, "custom.");
    if (!v.candidate.reachable) throw InputError(where, "custom.cell", v.message);
    goal.update(CandidatePoseJson(v.candidate));
    goal["candidate_id"] = nullptr;
    goal["custom"] = true;
    goal["cell"] = {req.custom->ix, req.custom->iy};
    goal["score"] = ScoreJson(v.score);
    d.custom_pose = json{{"cell", {req.custom->ix, req.custom->iy}},
                         {"pitch", v.candidate.pitch},
                         {"x", v.candidate.x},
                         {"y", v.candidate.y},
                         {"z", v.candidate.z},
                         {"yaw", v.candidate.yaw}}
                        .dump();
  } else {
    const int id = req.candidate_id ? *req.candidate_id : plan.recommended_id;
    if (id < 0)
      throw InputError(where, "candidate_id",
                       "the plan has no recommendation (no reachable candidate sees the target); "
                       "override with a candidate or a custom viewpoint, or replan");
    const RankedCandidate* r = plan.FindCandidate(id);
    if (!r)
      throw InputError(where, "candidate_id",
                       "plan has no candidate " + std::to_string(id) + " (it has " +
                           std::to_string(plan.ranked.size()) + " candidates)");
    if (!r->candidate.reachable)
      throw InputError(
          where, "candidate_id",
          "candidate " + std::to_string(id) + " is not reachable: " + r->candidate.reason);
    if (req.action == DecisionAction::kApprove && r->score.n_in == 0)
      throw InputError(where, "candidate_id",
                       "candidate " + std::to_string(id) + " does not see the target (" +
                           r->score.reason + "); override explicitly if you mean it");
    CandidateScore s = r->score;
    s.S_total = s.n_in > 0 ? weights.w_v * s.S_v + weights.w_a * s.S_a + weights.w_o * s.S_o
                           : 0.0;  // Eq. (2)
    goal.update(CandidatePoseJson(r->candidate));
    goal["candidate_id"] = id;
    goal["custom"] = false;
    goal["recommended"] = id == plan.recommended_id;
    goal["score"] = ScoreJson(s);
    // What the view should show of the body (docs/PLAN_SCHEMA.md "body"),
    // so the review compares the capture taken there with the prediction
    // (app/pipeline/prediction_check.h) without re-reading the plan.
    goal["body"] = r->body ? r->body->ToJson() : json(nullptr);
    d.candidate_id = id;
  }
  d.goal = goal.dump();
  return d;
}

json GoalJson(const PlanRecord& plan, const DecisionRecord& decision) {
  json g = json::parse(decision.goal, nullptr, false);
  if (g.is_discarded() || !g.is_object()) g = json::object();
  g["decision"] = decision.id;
  g["time"] = decision.time;
  g["plan"] = plan.id;
  g["plan_id"] = plan.plan_id;
  g["current"] = !plan.superseded;
  return g;
}

json DecisionJson(const DecisionRecord& d) {
  json j = {{"id", d.id},
            {"plan", d.plan},
            {"operator", d.operator_name},
            {"time", d.time},
            {"action", ToString(d.action)},
            {"reason", d.reason},
            {"credential", d.credential},
            {"remote_addr", d.remote_addr}};
  j["request_id"] = d.request_id.empty() ? json(nullptr) : json(d.request_id);
  j["candidate_id"] = d.candidate_id ? json(*d.candidate_id) : json(nullptr);
  const json custom = json::parse(d.custom_pose.empty() ? "null" : d.custom_pose, nullptr, false);
  j["custom"] = custom.is_discarded() ? json(nullptr) : custom;
  const json goal = json::parse(d.goal.empty() ? "null" : d.goal, nullptr, false);
  j["goal"] = goal.is_discarded() ? json(nullptr) : goal;
  if (j["goal"].is_object()) j["goal"]["decision"] = d.id;
  // A replan on the operator's mark of the person or another hypothesis
  // says which (from the request as stored).
  const json request = json::parse(d.request.empty() ? "null" : d.request, nullptr, false);
  if (request.is_object()) {
    if (request.contains("person")) j["person"] = request["person"];
    if (request.contains("hypothesis")) j["hypothesis"] = request["hypothesis"];
  }
  return j;
}

std::string PlanState(const PlanRecord& plan, const std::vector<DecisionRecord>& decisions) {
  if (const auto goal = GoalOf(decisions))
    return goal->action == DecisionAction::kApprove ? "approved" : "overridden";
  if (!decisions.empty())
    return decisions.back().action == DecisionAction::kReject ? "rejected" : "replan";
  return plan.superseded ? "superseded" : "pending";
}

std::string NoGoalReason(const PlanRecord& plan, const std::vector<DecisionRecord>& decisions) {
  if (GoalOf(decisions)) return "";
  if (!decisions.empty()) {
    const DecisionRecord& d = decisions.back();
    return std::string(d.action == DecisionAction::kReject ? "rejected" : "replan asked") + " by " +
           d.operator_name + ": " + d.reason;
  }
  if (plan.superseded) return "superseded before any decision (" + plan.superseded_reason + ")";
  return "no decision yet (pending)";
}

}  // namespace oanbv::app
