#include "app/pipeline/prediction_check.h"

#include <array>
#include <cmath>
#include <exception>
#include <utility>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/body/body_model.h"
#include "core/geometry/error.h"
#include "core/geometry/format.h"
#include "core/planning/evaluator.h"

namespace oanbv::app {

using nlohmann::json;

namespace {

constexpr int kKeypointSlack = 2;  // PredictionHeld
// COCO indices (core/body/body_model.h, CocoKeypointNames) of the face test.
constexpr int kNose = 0, kLeftEar = 3, kRightEar = 4;

json RowMajor(const Rigid3d& b_from_a) {
  json a = json::array();
  for (double v : ToRowMajor(b_from_a)) a.push_back(v);
  return a;
}

Rigid3d RigidFrom(const json& j, const std::string& where, const std::string& field) {
  if (!j.is_array() || j.size() != 16)
    throw InputError(where, field, "must be 16 numbers (a row-major 4x4 transform)");
  std::array<double, 16> m{};
  for (size_t i = 0; i < 16; ++i) {
    if (!j[i].is_number()) throw InputError(where, field, "must be 16 numbers");
    m[i] = j[i].get<double>();
  }
  Rigid3d t;
  std::string err;
  if (!FromRowMajor(m, &t, &err)) throw InputError(where, field, err);
  return t;
}

size_t Count(const json& j, const std::string& where, const char* field) {
  const auto it = j.find(field);
  if (it == j.end() || !it->is_number_integer() || it->get<int64_t>() < 0)
    throw InputError(where, field, "must be an integer >= 0");
  return it->get<size_t>();
}

double Share(const json& j, const std::string& where, const char* field) {
  const auto it = j.find(field);
  if (it == j.end() || !it->is_number() || !(it->get<double>() >= 0 && it->get<double>() <= 1))
    throw InputError(where, field, "must be a number in [0, 1]");
  return it->get<double>();
}

// The keypoints of `body` as JSON indices.
json KeypointList(const BodyVisibility& body) { return body.ToJson()["keypoints"]; }

json ViewJson(const ObservedView& v) {
  json j = v.ToJson();
  j["n_keypoints"] = v.body ? json(v.body->num_keypoints()) : json(nullptr);
  j["keypoints"] = v.body ? KeypointList(*v.body) : json(nullptr);
  j["face"] = v.body ? json(v.body->face) : json(nullptr);
  return j;
}

std::string Percent(double share) { return Fixed(100 * share, 1) + " %"; }

// The candidate (or custom viewpoint) the goal names, as the plan predicted
// it. nullopt with `why` when the stored records cannot say.
std::optional<PredictedView> PredictedOf(const PlanRecord& plan, const DecisionRecord& goal,
                                         std::string* why) {
  const std::string where = "plan " + std::to_string(plan.id);
  const json g = json::parse(goal.goal.empty() ? "null" : goal.goal, nullptr, false);
  if (!g.is_object() || !g.contains("world_from_camera")) {
    *why = where + ": decision " + std::to_string(goal.id) + " stores no goal pose";
    return std::nullopt;
  }
  try {
    PredictedView p;
    p.world_from_camera = RigidFrom(g["world_from_camera"], where, "goal.world_from_camera");
    json score = g.value("score", json());
    if (goal.candidate_id && g.contains("body")) {
      // The goal carries the candidate's prediction (BuildDecision).
      p.candidate_id = *goal.candidate_id;
      if (!g["body"].is_null()) p.body = BodyVisibility::FromJson(g["body"]);
    } else if (goal.candidate_id) {
      // A decision stored before goals carried it: the stored plan's candidate.
      p.candidate_id = *goal.candidate_id;
      const json doc = json::parse(plan.plan_json, nullptr, false);
      const json* found = nullptr;
      if (doc.is_object() && doc.contains("candidates") && doc["candidates"].is_array())
        for (const json& c : doc["candidates"])
          if (c.value("id", -1) == p.candidate_id) found = &c;
      if (!found) {
        *why = where + ": no candidate " + std::to_string(p.candidate_id) + " in the stored plan";
        return std::nullopt;
      }
      score = *found;
      const auto body = found->find("body");
      if (body != found->end() && !body->is_null()) p.body = BodyVisibility::FromJson(*body);
    }
    if (!score.is_object()) throw InputError(where, "goal.score", "missing");
    p.n_in = Count(score, where, "n_in");
    p.n_occ = Count(score, where, "n_occ");
    p.S_v = Share(score, where, "S_v");
    p.S_o = Share(score, where, "S_o");
    p.visible_share = p.S_v * p.S_o;  // Eq. 3: (n_in / n_m)(1 - n_occ / n_in)
    return p;
  } catch (const InputError& e) {
    *why = e.what();
    return std::nullopt;
  }
}

std::string CompareLine(const PredictionCheck& c) {
  const BodyVisibility& pb = *c.predicted->body;
  const BodyVisibility& ob = *c.observed->body;
  const int pk = pb.num_keypoints(), ok = ob.num_keypoints();
  std::string s = c.held ? "held: " : "not held: ";
  s += std::to_string(pk) + " keypoints predicted, " + std::to_string(ok) + " observed";
  if (ok < pk - kKeypointSlack) s += " (fewer than " + std::to_string(pk - kKeypointSlack) + ")";
  s += "; face ";
  if (pb.face)
    s += ob.face ? "predicted and observed" : "predicted, not observed";
  else
    s += ob.face ? "not predicted, observed" : "neither predicted nor observed";
  s += "; visible share " + Fixed(c.predicted->visible_share, 2) + " predicted, " +
       Fixed(c.observed->visible_share, 2) + " observed; area A " + Percent(c.observed->area);
  if (c.before) s += " (" + Percent(c.before->area) + " before the move)";
  if (c.position_error_m)
    s += "; after capture " + Fixed(*c.position_error_m, 2) + " m, " +
         Fixed(*c.angle_error_rad, 2) + " rad from the goal";
  return s;
}

}  // namespace

// ------------------------------------------------------------ observation --

json ObservedView::ToJson() const {
  return {{"world_from_camera", RowMajor(world_from_camera)},
          {"n_m", n_m},
          {"n_in", n_in},
          {"n_on_mask", n_on_mask},
          {"visible_share", visible_share},
          {"body", body ? body->ToJson() : json(nullptr)},
          {"body_note", body_note},
          {"mask_pixels", mask_pixels},
          {"image_pixels", image_pixels},
          {"area", area},
          {"mask_provider", mask_provider}};
}

ObservedView ObservedView::FromJson(const json& j, const std::string& where) {
  if (!j.is_object()) throw InputError(where, "", "must be an object");
  ObservedView v;
  v.world_from_camera = RigidFrom(j.value("world_from_camera", json()), where, "world_from_camera");
  v.n_m = Count(j, where, "n_m");
  v.n_in = Count(j, where, "n_in");
  v.n_on_mask = Count(j, where, "n_on_mask");
  if (v.n_in > v.n_m || v.n_on_mask > v.n_in)
    throw InputError(where, "n_on_mask", "needs n_on_mask <= n_in <= n_m");
  v.visible_share = Share(j, where, "visible_share");
  const json body = j.value("body", json());
  if (!body.is_null()) v.body = BodyVisibility::FromJson(body);
  v.body_note = j.value("body_note", std::string());
  v.mask_pixels = Count(j, where, "mask_pixels");
  v.image_pixels = Count(j, where, "image_pixels");
  v.area = Share(j, where, "area");
  v.mask_provider = j.value("mask_provider", std::string());
  return v;
}

ObservedView ObserveCapture(const Capture& capture, const PlanRun& run) {
  const TargetState& state = run.extraction.state;
  const PinholeCamera& camera = capture.camera;
  ObservedView v;
  v.world_from_camera = capture.world_from_camera();
  const Rigid3d camera_from_world = v.world_from_camera.inverse();
  const cv::Mat& mask = run.extraction.segmentation.mask;
  v.image_pixels = static_cast<size_t>(camera.width) * camera.height;
  const bool have_mask = !mask.empty() && mask.cols == camera.width && mask.rows == camera.height;
  v.mask_pixels = have_mask ? static_cast<size_t>(cv::countNonZero(mask)) : 0;
  v.area = v.image_pixels ? double(v.mask_pixels) / double(v.image_pixels) : 0.0;
  for (const std::string& p : run.plan.providers)
    if (p.rfind("mask: ", 0) == 0) v.mask_provider = p.substr(6);

  // Person pixels, grown by the slack.
  cv::Mat person;
  if (have_mask)
    cv::dilate(mask > 0, person,
               cv::getStructuringElement(cv::MORPH_ELLIPSE,
                                         cv::Size(2 * kMaskSlackPx + 1, 2 * kMaskSlackPx + 1)));
  // Mesh vertices, then the keypoints: in the image (n_in's test) and on the person.
  std::vector<Eigen::Vector3f> points = state.mesh_vertices_in_world;
  const bool structured = HasBodyStructure(state);
  if (structured)
    points.insert(points.end(), state.keypoints_in_world.begin(), state.keypoints_in_world.end());
  const std::vector<std::uint8_t> in = InImageFlags(points, camera, v.world_from_camera);
  std::vector<std::uint8_t> seen(points.size(), 0);
  for (size_t i = 0; i < points.size(); ++i) {
    if (!in[i] || person.empty()) continue;
    const auto uv = camera.Project(camera_from_world * points[i].cast<double>());
    if (!uv) continue;
    const Eigen::Vector2i px = PinholeCamera::PixelOf(*uv);
    seen[i] = person.at<std::uint8_t>(px.y(), px.x()) > 0;
  }
  v.n_m = state.mesh_vertices_in_world.size();
  for (size_t i = 0; i < v.n_m; ++i) {
    v.n_in += in[i];
    v.n_on_mask += seen[i];
  }
  v.visible_share = v.n_m ? double(v.n_on_mask) / double(v.n_m) : 0.0;
  if (!structured) {
    v.body_note = "the target is a mesh without the body model's part labels";
    return v;
  }
  BodyVisibility b;
  std::array<size_t, kNumBodyRegions> size{}, on{};
  for (size_t i = 0; i < v.n_m; ++i) {
    const int r = static_cast<int>(RegionOfPart(state.part_of_mesh_vertex[i]));
    ++size[r];
    on[r] += seen[i];
  }
  for (int r = 0; r < kNumBodyRegions; ++r)
    b.region_share[r] = size[r] ? double(on[r]) / double(size[r]) : 0.0;
  for (int k = 0; k < kNumCocoKeypoints; ++k)
    if (seen[v.n_m + k]) b.keypoints |= 1u << k;
  // The prediction's face test (core/planning/body_visibility.h): the nose
  // is seen and the face turns towards the camera.
  if (b.keypoints & (1u << kNose)) {
    const Eigen::Vector3f& nose = state.keypoints_in_world[kNose];
    const Eigen::Vector3f mid_ear =
        0.5f * (state.keypoints_in_world[kLeftEar] + state.keypoints_in_world[kRightEar]);
    const Eigen::Vector3f eye = v.world_from_camera.translation().cast<float>();
    b.face = (nose - mid_ear).dot(eye - nose) > 0.f;
  }
  v.body = b;
  return v;
}

std::string ObservationRecord(const Capture& capture, const PlanRun& run) {
  try {
    return ObserveCapture(capture, run).ToJson().dump();
  } catch (const InputError& e) {
    return json{{"error", e.what()}}.dump();
  }
}

bool PredictionHeld(int predicted_keypoints, bool predicted_face, int observed_keypoints,
                    bool observed_face) {
  return observed_keypoints >= predicted_keypoints - kKeypointSlack &&
         (!predicted_face || observed_face);
}

// ------------------------------------------------------------------ check --

json PredictionCheck::ToJson() const {
  json j = {{"plan", plan},      {"after_plan", after_plan}, {"decision", decision},
            {"action", action},  {"compared", compared},     {"rule", kPredictionRule},
            {"summary", summary}};
  j["held"] = compared ? json(held) : json(nullptr);
  j["candidate_id"] =
      predicted && predicted->candidate_id >= 0 ? json(predicted->candidate_id) : json(nullptr);
  if (predicted) {
    const PredictedView& p = *predicted;
    j["predicted"] = {{"candidate_id", p.candidate_id >= 0 ? json(p.candidate_id) : json(nullptr)},
                      {"world_from_camera", RowMajor(p.world_from_camera)},
                      {"n_in", p.n_in},
                      {"n_occ", p.n_occ},
                      {"S_v", p.S_v},
                      {"S_o", p.S_o},
                      {"visible_share", p.visible_share},
                      {"body", p.body ? p.body->ToJson() : json(nullptr)},
                      {"n_keypoints", p.body ? json(p.body->num_keypoints()) : json(nullptr)},
                      {"keypoints", p.body ? KeypointList(*p.body) : json(nullptr)},
                      {"face", p.body ? json(p.body->face) : json(nullptr)}};
  } else {
    j["predicted"] = nullptr;
  }
  j["observed"] = observed ? ViewJson(*observed) : json(nullptr);
  j["before"] = before ? ViewJson(*before) : json(nullptr);
  j["pose_error"] = position_error_m
                        ? json{{"position_m", *position_error_m}, {"angle_rad", *angle_error_rad}}
                        : json(nullptr);
  return j;
}

void PredictionTotals::Add(const PredictionCheck& c) {
  ++moves;
  compared += c.compared;
  held += c.compared && c.held;
}

void PredictionTotals::Add(const PredictionTotals& o) {
  moves += o.moves;
  compared += o.compared;
  held += o.held;
}

std::string PredictionTotals::Text() const {
  if (moves == 0) return "no move with an after capture";
  const int not_compared = moves - compared;
  const std::string rest = not_compared == 0
                               ? ""
                               : std::to_string(not_compared) +
                                     (not_compared == 1 ? " move" : " moves") + " not compared";
  if (compared == 0) return "no prediction compared; " + rest;
  return "predictions held on " + std::to_string(held) + " of " + std::to_string(compared) +
         (compared == 1 ? " move" : " moves") + (rest.empty() ? "" : "; " + rest);
}

json PredictionTotals::ToJson() const {
  return {{"moves", moves}, {"compared", compared}, {"held", held}, {"text", Text()}};
}

std::optional<ObservedView> Observations::Of(const PlanRecord& plan, std::string* why) {
  auto it = memo_.find(plan.id);
  if (it == memo_.end()) {
    Entry e;
    const std::string where = "plan " + std::to_string(plan.id);
    if (!plan.observed.empty()) {
      const json j = json::parse(plan.observed, nullptr, false);
      if (j.is_object() && j.contains("error")) {
        e.why = where + ": its capture's view could not be measured: " + j["error"].dump();
      } else {
        try {
          e.view = ObservedView::FromJson(j, where + ": observed");
        } catch (const InputError& x) {
          e.why = x.what();
        }
      }
    } else if (load_) {
      try {
        const std::shared_ptr<PlanContext> ctx = load_(plan);
        e.view = ObserveCapture(ctx->capture(), ctx->run());
      } catch (const std::exception& x) {
        e.why = where + ": its capture's view could not be measured: " + x.what();
      }
    } else {
      e.why = where + " was stored without its capture's view (before it was recorded)";
    }
    it = memo_.emplace(plan.id, std::move(e)).first;
  }
  if (why) *why = it->second.why;
  return it->second.view;
}

std::optional<PredictionCheck> CheckMove(SessionStore& store, const std::vector<PlanRecord>& plans,
                                         size_t i, Observations& observations) {
  if (i + 1 >= plans.size()) return std::nullopt;
  const PlanRecord& p = plans[i];
  const auto goal = store.GoalDecision(p.id);
  if (!goal) return std::nullopt;
  const PlanRecord& q = plans[i + 1];
  PredictionCheck c;
  c.plan = p.id;
  c.after_plan = q.id;
  c.decision = goal->id;
  c.action = ToString(goal->action);
  std::string predicted_why, observed_why;
  c.predicted = PredictedOf(p, *goal, &predicted_why);
  c.before = observations.Of(p, nullptr);
  if (q.capture_hash == p.capture_hash) {
    c.summary = "not compared: plan " + std::to_string(q.id) +
                " is of the same capture, not a view from the goal";
    return c;
  }
  c.observed = observations.Of(q, &observed_why);
  if (c.predicted && c.observed) {
    const Rigid3d goal_from_after =
        c.predicted->world_from_camera.inverse() * c.observed->world_from_camera;
    c.position_error_m = goal_from_after.translation().norm();
    c.angle_error_rad = Eigen::AngleAxisd(goal_from_after.rotation()).angle();
  }
  if (!c.predicted) {
    c.summary = "not compared: " + predicted_why;
  } else if (c.predicted->candidate_id < 0) {
    c.summary = "not compared: no prediction for a custom view";
  } else if (!c.predicted->body) {
    c.summary = "not compared: candidate " + std::to_string(c.predicted->candidate_id) +
                " has no body-part prediction (the plan's target has no part labels)";
  } else if (!c.observed) {
    c.summary = "not compared: " + observed_why;
  } else if (!c.observed->body) {
    c.summary = "not compared: plan " + std::to_string(q.id) + ": " + c.observed->body_note;
  } else {
    c.compared = true;
    c.held = PredictionHeld(c.predicted->body->num_keypoints(), c.predicted->body->face,
                            c.observed->body->num_keypoints(), c.observed->body->face);
    c.summary = CompareLine(c);
  }
  return c;
}

std::vector<PredictionCheck> SessionPredictionChecks(SessionStore& store, int64_t session,
                                                     Observations& observations) {
  const std::vector<PlanRecord> plans = store.Plans(session);
  std::vector<PredictionCheck> out;
  for (size_t i = 0; i < plans.size(); ++i)
    if (auto c = CheckMove(store, plans, i, observations)) out.push_back(std::move(*c));
  return out;
}

PredictionTotals MissionPredictionTotals(SessionStore& store, int64_t mission,
                                         Observations& observations) {
  PredictionTotals t;
  for (const SessionRecord& s : store.Sessions(mission))
    for (const PredictionCheck& c : SessionPredictionChecks(store, s.id, observations)) t.Add(c);
  return t;
}

}  // namespace oanbv::app
