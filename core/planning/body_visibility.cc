#include "core/planning/body_visibility.h"

#include <bitset>
#include <cmath>
#include <cstdio>

#include "core/body/body_model.h"
#include "core/body/body_parts.h"
#include "core/geometry/error.h"

namespace oanbv {

namespace {

constexpr std::array<const char*, kNumBodyRegions> kRegionNames = {
    "head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"};

// COCO order: nose, left_eye, right_eye, left_ear, right_ear, ...
constexpr int kNose = 0, kLeftEar = 3, kRightEar = 4;

}  // namespace

const char* ToString(BodyRegion region) { return kRegionNames[static_cast<int>(region)]; }

bool FromString(const std::string& name, BodyRegion* region) {
  for (int i = 0; i < kNumBodyRegions; ++i)
    if (name == kRegionNames[i]) {
      *region = static_cast<BodyRegion>(i);
      return true;
    }
  return false;
}

BodyRegion RegionOfPart(int part) {
  const std::string& name = BodyPartNames().at(part);
  if (name == "head" || name == "neck") return BodyRegion::kHead;
  const bool left = name.rfind("left", 0) == 0, right = name.rfind("right", 0) == 0;
  if (name.find("Shoulder") != std::string::npos || (!left && !right)) return BodyRegion::kTorso;
  const bool leg = name.find("Leg") != std::string::npos ||
                   name.find("Foot") != std::string::npos || name.find("Toe") != std::string::npos;
  if (leg) return left ? BodyRegion::kLeftLeg : BodyRegion::kRightLeg;
  return left ? BodyRegion::kLeftArm : BodyRegion::kRightArm;
}

int BodyVisibility::num_keypoints() const {
  return static_cast<int>(std::bitset<32>(keypoints).count());
}

double BodyVisibility::r_vis() const { return num_keypoints() / double(kNumCocoKeypoints); }

std::string BodyVisibility::Describe() const {
  std::string out = face ? "face; " : "no face; ";
  for (int i = 0; i < kNumBodyRegions; ++i) {
    std::string name = kRegionNames[i];
    for (char& c : name)
      if (c == '_') c = ' ';
    char part[48];
    std::snprintf(part, sizeof part, "%s%s %.0f %%", i ? ", " : "", name.c_str(),
                  100 * region_share[i]);
    out += part;
  }
  return out + "; " + std::to_string(num_keypoints()) + " of 17 keypoints";
}

nlohmann::json BodyVisibility::ToJson() const {
  nlohmann::json j = nlohmann::json::object();
  for (int i = 0; i < kNumBodyRegions; ++i)
    j[kRegionNames[i]] = std::round(region_share[i] * 1e4) / 1e4;
  j["face"] = face;
  nlohmann::json kp = nlohmann::json::array();
  for (int k = 0; k < kNumCocoKeypoints; ++k)
    if (keypoints & (1u << k)) kp.push_back(k);
  j["keypoints"] = kp;
  j["r_vis"] = std::round(r_vis() * 1e4) / 1e4;
  return j;
}

BodyVisibility BodyVisibility::FromJson(const nlohmann::json& j) {
  auto bad = [](const std::string& key, const std::string& what) {
    return InputError("plan", "candidates[].body." + key, what);
  };
  if (!j.is_object()) throw bad("", "must be an object or null");
  BodyVisibility b;
  for (int i = 0; i < kNumBodyRegions; ++i) {
    const auto it = j.find(kRegionNames[i]);
    if (it == j.end() || !it->is_number()) throw bad(kRegionNames[i], "must be a number");
    const double v = it->get<double>();
    if (!(v >= 0 && v <= 1)) throw bad(kRegionNames[i], "must be in [0, 1]");
    b.region_share[i] = v;
  }
  const auto face = j.find("face");
  if (face == j.end() || !face->is_boolean()) throw bad("face", "must be true or false");
  b.face = face->get<bool>();
  const auto kp = j.find("keypoints");
  if (kp == j.end() || !kp->is_array()) throw bad("keypoints", "must be an array");
  for (const auto& k : *kp) {
    if (!k.is_number_integer() || k.get<int64_t>() < 0 || k.get<int64_t>() >= kNumCocoKeypoints)
      throw bad("keypoints", "entries must be COCO indices 0..16");
    b.keypoints |= 1u << k.get<int>();
  }
  return b;
}

bool HasBodyStructure(const TargetState& state) {
  if (state.keypoints_in_world.size() != static_cast<size_t>(kNumCocoKeypoints)) return false;
  if (state.part_of_mesh_vertex.size() != state.mesh_vertices_in_world.size()) return false;
  for (const int p : state.part_of_mesh_vertex)
    if (p < 0 || p >= kNumBodyParts) return false;
  return !state.mesh_vertices_in_world.empty();
}

struct BodyVisibilityPredictor::Impl {
  PinholeCamera camera;
  size_t n_m = 0;
  // The mesh with the keypoints appended: one scorer tests both with the
  // evaluator's occlusion test.
  std::vector<Eigen::Vector3f> points;
  std::vector<int> region_of_vertex;
  std::array<size_t, kNumBodyRegions> region_size{};
  std::unique_ptr<OaNbvScorer> scorer;
};

BodyVisibilityPredictor::BodyVisibilityPredictor(const TargetState& state,
                                                 const PinholeCamera& camera,
                                                 const EvaluatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  if (!HasBodyStructure(state))
    throw InputError("body visibility", "target",
                     "needs a part label per mesh vertex and 17 keypoints (the body model's "
                     "mesh); this target has " +
                         std::to_string(state.part_of_mesh_vertex.size()) + " labels for " +
                         std::to_string(state.mesh_vertices_in_world.size()) + " vertices and " +
                         std::to_string(state.keypoints_in_world.size()) + " keypoints");
  Impl& m = *impl_;
  m.camera = camera;
  m.n_m = state.mesh_vertices_in_world.size();
  m.points = state.mesh_vertices_in_world;
  m.points.insert(m.points.end(), state.keypoints_in_world.begin(), state.keypoints_in_world.end());
  m.region_of_vertex.resize(m.n_m);
  for (size_t i = 0; i < m.n_m; ++i) {
    const int r = static_cast<int>(RegionOfPart(state.part_of_mesh_vertex[i]));
    m.region_of_vertex[i] = r;
    ++m.region_size[r];
  }
  TargetState scored;
  scored.mesh_vertices_in_world = m.points;
  scored.target_points_in_world = state.target_points_in_world;
  scored.background_points_in_world = state.background_points_in_world;
  scored.target_centroid_in_world = state.target_centroid_in_world;
  EvaluatorOptions o = options;
  o.num_threads = 1;  // one candidate at a time
  m.scorer = std::make_unique<OaNbvScorer>(scored, camera, o);
}

BodyVisibilityPredictor::~BodyVisibilityPredictor() = default;
BodyVisibilityPredictor::BodyVisibilityPredictor(BodyVisibilityPredictor&&) noexcept = default;
BodyVisibilityPredictor& BodyVisibilityPredictor::operator=(BodyVisibilityPredictor&&) noexcept =
    default;

BodyVisibility BodyVisibilityPredictor::Predict(const Candidate& candidate) const {
  const Impl& m = *impl_;
  const std::vector<std::uint8_t> in =
      InImageFlags(m.points, m.camera, candidate.world_from_camera);
  BodyVisibility b;
  size_t n_in = 0;
  for (const std::uint8_t f : in) n_in += f;
  if (n_in == 0) return b;  // nothing in the image: nothing to test
  const std::vector<std::uint8_t> occluded = m.scorer->OccludedFlags(candidate);
  std::array<size_t, kNumBodyRegions> seen{};
  for (size_t i = 0; i < m.n_m; ++i)
    if (in[i] && !occluded[i]) ++seen[m.region_of_vertex[i]];
  for (int r = 0; r < kNumBodyRegions; ++r)
    b.region_share[r] = m.region_size[r] ? double(seen[r]) / double(m.region_size[r]) : 0.0;
  for (int k = 0; k < kNumCocoKeypoints; ++k) {
    const size_t i = m.n_m + k;
    if (in[i] && !occluded[i]) b.keypoints |= 1u << k;
  }
  if (b.keypoints & (1u << kNose)) {
    const Eigen::Vector3f nose = m.points[m.n_m + kNose];
    const Eigen::Vector3f mid_ear =
        0.5f * (m.points[m.n_m + kLeftEar] + m.points[m.n_m + kRightEar]);
    const Eigen::Vector3f eye = candidate.world_from_camera.translation().cast<float>();
    b.face = (nose - mid_ear).dot(eye - nose) > 0.f;
  }
  return b;
}

std::vector<BodyVisibility> BodyVisibilityPredictor::PredictAll(
    const std::vector<Candidate>& candidates, const CancelToken* cancel) const {
  std::vector<BodyVisibility> out;
  out.reserve(candidates.size());
  for (const Candidate& c : candidates) {
    ThrowIfCancelled(cancel);
    out.push_back(Predict(c));
  }
  return out;
}

}  // namespace oanbv
