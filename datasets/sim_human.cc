#include "datasets/sim_human.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Dense>

#include "core/geometry/error.h"

namespace oanbv {

const char* ToString(PoseSource source) {
  return source == PoseSource::kPreset ? "preset" : "random";
}
bool PoseSourceFromString(const std::string& name, PoseSource* source) {
  if (name == "preset")
    *source = PoseSource::kPreset;
  else if (name == "random")
    *source = PoseSource::kRandom;
  else
    return false;
  return true;
}

bool HumanPlacementOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  BodyPreset p;
  if (!preset.empty() && !BodyPresetFromString(preset, &p))
    s << "preset '" << preset << "' is not a body preset";
  else if (!(pose_jitter >= 0 && pose_jitter <= 1))
    s << "pose_jitter must be in [0, 1] rad (got " << pose_jitter << ")";
  else if (!(random_mix >= 0 && random_mix <= 1))
    s << "random_mix must be in [0, 1] (got " << random_mix << ")";
  else if (!(beta_sigma >= 0 && beta_sigma <= 3))
    s << "beta_sigma must be in [0, 3] (got " << beta_sigma << ")";
  else if (!(heading_jitter >= 0 && heading_jitter <= M_PI))
    s << "heading_jitter must be in [0, pi] rad (got " << heading_jitter << ")";
  else if (!(penetration_tolerance > 0 && penetration_tolerance <= 0.2))
    s << "penetration_tolerance must be in (0, 0.2] m (got " << penetration_tolerance << ")";
  else if (!(contact_depth >= 0 && contact_depth < penetration_tolerance))
    s << "contact_depth must be in [0, penetration_tolerance) m (got " << contact_depth << ")";
  else if (max_tries < 1 || max_tries > 100000)
    s << "max_tries must be in [1, 100000] (got " << max_tries << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

namespace {

// Primitives near a point set, with precomputed inverses.
struct NearSolids {
  std::vector<std::pair<Rigid3d, Eigen::Vector3d>> boxes;  // box_from_world, half
  std::vector<SolidCylinder> cylinders;
};

NearSolids CollectNear(const SimScene& scene, const Eigen::AlignedBox3d& region) {
  NearSolids near;
  for (const auto& o : scene.objects) {
    if (o.has_terrain) continue;
    for (const auto& b : o.boxes) {
      Eigen::AlignedBox3d bb;
      for (int i = 0; i < 8; ++i)
        bb.extend(b.world_from_box * Eigen::Vector3d((i & 1 ? 1 : -1) * b.half.x(),
                                                     (i & 2 ? 1 : -1) * b.half.y(),
                                                     (i & 4 ? 1 : -1) * b.half.z()));
      if (bb.intersects(region)) near.boxes.emplace_back(b.world_from_box.inverse(), b.half);
    }
    for (const auto& c : o.cylinders) {
      Eigen::AlignedBox3d bb(c.base - Eigen::Vector3d(c.radius, c.radius, 0),
                             c.base + Eigen::Vector3d(c.radius, c.radius, c.height));
      if (bb.intersects(region)) near.cylinders.push_back(c);
    }
  }
  return near;
}

std::array<render::Color, 4> PickClothing(SimRandom& rng) {
  const render::Color skins[] = {
      {238, 200, 170}, {224, 172, 140}, {190, 140, 100}, {150, 100, 70}, {110, 75, 55}};
  const render::Color shirts[] = {{230, 110, 30}, {200, 40, 40},  {40, 90, 190},
                                  {60, 150, 70},  {230, 200, 40}, {235, 235, 235}};
  const render::Color trousers[] = {{40, 50, 90}, {60, 60, 60}, {150, 130, 90}, {25, 25, 30}};
  const render::Color shoes[] = {{60, 40, 30}, {30, 30, 30}, {110, 110, 110}};
  return {skins[rng.Int(5)], shirts[rng.Int(6)], trousers[rng.Int(4)], shoes[rng.Int(3)]};
}

void ClampToLimits(BodyParams* p) {
  const auto& limits = BodyJointLimits();
  for (int j = 1; j < kNumBodyJoints; ++j)
    p->pose[j] = p->pose[j].cwiseMax(limits[j].lo).cwiseMin(limits[j].hi);
}

BodyPreset PresetForMode(PlacementMode mode, SimRandom& rng) {
  if (mode == PlacementMode::kAgainstWall) return BodyPreset::kSitting;
  const BodyPreset lying[] = {BodyPreset::kLyingSupine, BodyPreset::kLyingProne,
                              BodyPreset::kLyingSide};
  return lying[rng.Int(3)];
}

std::vector<Eigen::Vector3d> Transform(const Rigid3d& world_from_body, const VertexMatrix& v) {
  std::vector<Eigen::Vector3d> out(static_cast<size_t>(v.rows()));
  for (Eigen::Index i = 0; i < v.rows(); ++i) out[i] = world_from_body * v.row(i).transpose();
  return out;
}

PlacedHuman Finish(const SimScene& scene, const BodyModel& model, PlacedHuman h) {
  h.mesh = PersonMesh(model, h.posed, h.world_from_body, h.clothing);
  const auto kp = CocoKeypoints(model, h.posed);
  for (int k = 0; k < kNumCocoKeypoints; ++k) h.keypoints_in_world[k] = h.world_from_body * kp[k];
  std::vector<Eigen::Vector3d> v = Transform(h.world_from_body, h.posed.vertices);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const auto& x : v) sum += x;
  h.centroid_in_world = sum / std::max<size_t>(v.size(), 1);
  h.max_penetration = MaxPenetration(scene, v);
  return h;
}

}  // namespace

double MaxPenetration(const SimScene& scene, const std::vector<Eigen::Vector3d>& points) {
  if (points.empty()) return 0.0;
  Eigen::AlignedBox3d region;
  for (const auto& p : points) region.extend(p);
  const NearSolids near = CollectNear(scene, region);
  double worst = 0;
  for (const auto& x : points) {
    worst = std::max(worst, scene.GroundHeightAt(x.x(), x.y()) - x.z());
    for (const auto& [box_from_world, half] : near.boxes) {
      const Eigen::Vector3d inside = half - (box_from_world * x).cwiseAbs();
      if (inside.minCoeff() > 0) worst = std::max(worst, inside.minCoeff());
    }
    for (const auto& c : near.cylinders) {
      const double r = (x.head<2>() - c.base.head<2>()).norm();
      const double d = std::min({c.radius - r, x.z() - c.base.z(), c.base.z() + c.height - x.z()});
      if (d > 0) worst = std::max(worst, d);
    }
  }
  return worst;
}

render::TriangleMesh PersonMesh(const BodyModel& model, const PosedBody& posed,
                                const Rigid3d& world_from_body,
                                const std::array<render::Color, 4>& clothing) {
  render::TriangleMesh mesh;
  const int n = static_cast<int>(posed.vertices.rows());
  mesh.vertices.reserve(n);
  mesh.vertex_colors.reserve(n);
  for (int i = 0; i < n; ++i) {
    mesh.vertices.push_back((world_from_body * posed.vertices.row(i).transpose()).cast<float>());
    const int part =
        i < static_cast<int>(model.part_of_vertex.size()) ? model.part_of_vertex[i] : 0;
    render::Color c;
    switch (GroupOfPart(part)) {
      case CoarsePart::kHead:
      case CoarsePart::kHands:
        c = clothing[0];
        break;
      case CoarsePart::kTorso:
      case CoarsePart::kUpperArms:
      case CoarsePart::kLowerArms:
        c = clothing[1];
        break;
      case CoarsePart::kUpperLegs:
      case CoarsePart::kLowerLegs:
        c = clothing[2];
        break;
      case CoarsePart::kFeet:
        c = clothing[3];
        break;
    }
    mesh.vertex_colors.push_back(c);
  }
  mesh.triangles.reserve(model.faces.rows());
  for (Eigen::Index f = 0; f < model.faces.rows(); ++f)
    mesh.triangles.emplace_back(model.faces(f, 0), model.faces(f, 1), model.faces(f, 2));
  return mesh;
}

PlacedHuman PlaceHuman(const SimScene& scene, const BodyModel& model,
                       const HumanPlacementOptions& options, uint32_t seed) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("human placement options", "", error);
  if (scene.sites.empty())
    throw InputError("human placement", "scene", "the scene has no person site");
  SimRandom rng(SubSeed(seed, 2000));
  PlacedHuman best;
  best.clothing = PickClothing(rng);
  double best_pen = std::numeric_limits<double>::infinity();
  const int site_index = rng.Int(static_cast<int>(scene.sites.size()));
  const PersonSite& site = scene.sites[site_index];
  const bool outdoor = scene.options.family == SceneFamily::kOutdoor;
  const Rigid3d world_from_smpl = WorldFromSmpl();

  for (int t = 0; t < options.max_tries; ++t) {
    // Later tries wander further from the site and may fall back to the floor.
    const double wander = std::min(1.0, t / std::max(1.0, options.max_tries * 0.5));
    PlacementMode mode = site.mode;
    if (t >= options.max_tries * 2 / 3 && mode != PlacementMode::kFloor)
      mode = PlacementMode::kFloor;

    // 1. Pose.
    BodyPreset preset = PresetForMode(mode, rng);
    if (!options.preset.empty()) BodyPresetFromString(options.preset, &preset);
    BodyParams params = PresetPose(preset);
    std::string pose_name = ToString(preset);
    if (options.pose_source == PoseSource::kRandom) {
      RandomPoseOptions ro;
      const BodyParams random = RandomPose(rng.Next(), ro);
      for (int j = 1; j < kNumBodyJoints; ++j)
        params.pose[j] =
            (1 - options.random_mix) * params.pose[j] + options.random_mix * random.pose[j];
      pose_name = "random(" + pose_name + ")";
    }
    for (int j = 1; j < kNumBodyJoints; ++j)
      for (int c = 0; c < 3; ++c) params.pose[j][c] += rng.Normal(0, options.pose_jitter);
    ClampToLimits(&params);
    params.betas.assign(static_cast<size_t>(model.num_betas()), 0.0);
    for (auto& b : params.betas) b = std::clamp(rng.Normal(0, options.beta_sigma), -2.0, 2.0);
    PosedBody posed = PlaceOnGround(model, &params);

    // 2. Heading: head direction (lying) or leg direction (sitting) onto the site's yaw.
    const Eigen::Vector3d pelvis = posed.joints[0];
    const Eigen::Vector3d toward =
        mode == PlacementMode::kAgainstWall
            ? Eigen::Vector3d(0.5 * (posed.joints[7] + posed.joints[8]) - pelvis)
            : Eigen::Vector3d(posed.joints[15] - pelvis);
    const Eigen::Vector3d toward_world = world_from_smpl.linear() * toward;
    const double heading0 = std::atan2(toward_world.y(), toward_world.x());
    const double jitter_scale = mode == PlacementMode::kFloor ? 1.0 : 0.25;
    double heading = site.yaw + rng.Normal(0, options.heading_jitter * jitter_scale);
    if (mode == PlacementMode::kFloor && site.mode != PlacementMode::kFloor)
      heading = rng.Uniform(-M_PI, M_PI);
    Eigen::Vector2d xy = site.xy;
    const Eigen::Vector2d fwd(std::cos(site.yaw), std::sin(site.yaw)), left(-fwd.y(), fwd.x());
    if (mode == PlacementMode::kFloor)
      xy += Eigen::Vector2d(rng.Uniform(-1, 1), rng.Uniform(-1, 1)) * (0.1 + 0.6 * wander);
    else if (mode == PlacementMode::kAgainstWall)
      xy += left * rng.Uniform(-0.4, 0.4) * (0.3 + wander);
    else
      xy += fwd * rng.Uniform(-0.1, 0.1) + left * rng.Uniform(-0.05, 0.05);
    // The pelvis joint (body-frame origin after PlaceOnGround, x = z = 0) goes to xy.
    Rigid3d world_from_body = Eigen::Translation3d(xy.x(), xy.y(), 0) *
                              Eigen::AngleAxisd(heading - heading0, Eigen::Vector3d::UnitZ()) *
                              world_from_smpl;
    std::vector<Eigen::Vector3d> v = Transform(world_from_body, posed.vertices);

    // 3. Outdoors, tilt to the terrain plane fitted under the body.
    if (outdoor) {
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Vector3d b = Eigen::Vector3d::Zero();
      for (size_t i = 0; i < v.size(); i += 7) {
        const Eigen::Vector3d row(v[i].x(), v[i].y(), 1.0);
        const double h = scene.GroundHeightAt(v[i].x(), v[i].y());
        A += row * row.transpose();
        b += row * h;
      }
      const Eigen::Vector3d plane = A.ldlt().solve(b);  // z = a x + b y + c
      Eigen::Vector3d n(-plane.x(), -plane.y(), 1.0);
      n.normalize();
      const Eigen::Quaterniond tilt =
          Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), n);
      const Eigen::Vector3d pivot = world_from_body * pelvis;
      world_from_body =
          Eigen::Translation3d(pivot) * tilt * Eigen::Translation3d(-pivot) * world_from_body;
      v = Transform(world_from_body, posed.vertices);
    }

    // 4. Against a wall: slide back until the rearmost vertex touches the face.
    if (mode == PlacementMode::kAgainstWall) {
      const Eigen::Vector2d n = fwd;
      const Eigen::Vector2d face = site.xy - 0.3 * n;
      double min_dot = std::numeric_limits<double>::infinity();
      for (const auto& x : v) min_dot = std::min(min_dot, (x.head<2>() - face).dot(n));
      const double delta = -options.contact_depth - min_dot;
      world_from_body = Eigen::Translation3d(delta * n.x(), delta * n.y(), 0) * world_from_body;
      for (auto& x : v) x.head<2>() += delta * n;
    }

    // 5. Rest on the ground: the lowest vertex (relative to the terrain) sinks contact_depth.
    double min_clear = std::numeric_limits<double>::infinity();
    for (const auto& x : v)
      min_clear = std::min(min_clear, x.z() - scene.GroundHeightAt(x.x(), x.y()));
    const double dz = -options.contact_depth - min_clear;
    world_from_body = Eigen::Translation3d(0, 0, dz) * world_from_body;
    for (auto& x : v) x.z() += dz;

    // 6. Interpenetration check.
    const double pen = MaxPenetration(scene, v);
    if (pen < best_pen) {
      best_pen = pen;
      best.mode = mode;
      best.site = site_index;
      best.pose_name = pose_name;
      best.params = params;
      best.world_from_body = world_from_body;
      best.posed = posed;
      best.tries = t + 1;
    }
    if (pen <= options.penetration_tolerance) {
      best.ok = true;
      break;
    }
  }
  best.tries = best.ok ? best.tries : options.max_tries;
  PlacedHuman h = Finish(scene, model, best);
  std::ostringstream msg;
  msg << (h.ok ? "placed " : "no placement within tolerance; kept the best of ") << h.pose_name
      << " (" << ToString(h.mode) << ") after " << h.tries << " tries, max penetration "
      << std::lround(h.max_penetration * 1000) << " mm (tolerance "
      << std::lround(options.penetration_tolerance * 1000) << " mm)";
  h.message = msg.str();
  return h;
}

PlacedHuman RebuildHuman(const SimScene& scene, const BodyModel& model, const BodyParams& params,
                         const Rigid3d& world_from_body,
                         const std::array<render::Color, 4>& clothing) {
  PlacedHuman h;
  h.ok = true;
  h.params = params;
  h.world_from_body = world_from_body;
  h.posed = PoseBody(model, params);
  h.clothing = clothing;
  h.message = "rebuilt from stored parameters";
  return Finish(scene, model, h);
}

}  // namespace oanbv
