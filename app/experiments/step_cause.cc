#include "app/experiments/step_cause.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <sstream>

#include "datasets/simulator.h"

namespace oanbv {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// Keypoints in view of the robot camera at `pose` (the simulator's own chain).
int InViewAt(const Simulator& sim, const RobotPose& pose) {
  VisibilityOptions vo;
  vo.min_range = sim.options().sensor.camera.min_range;
  vo.max_range = sim.options().sensor.camera.max_range;
  return sim.oracle().Keypoints(sim.camera(), sim.WorldFromCamera(pose), vo).n_in_view;
}

}  // namespace

const char* ToString(StepCause c) {
  switch (c) {
    case StepCause::kNone:
      return "";
    case StepCause::kCollision:
      return "collision";
    case StepCause::kNoMove:
      return "no_move";
    case StepCause::kDetectorFailed:
      return "detector_failed";
    case StepCause::kEstimateWrong:
      return "estimate_wrong";
    case StepCause::kPitchMissed:
      return "pitch_missed";
    case StepCause::kCropped:
      return "cropped";
    case StepCause::kBorder:
      return "border";
    case StepCause::kOccludedUnseen:
      return "occluded_unseen";
    case StepCause::kOccludedSeen:
      return "occluded_seen";
    case StepCause::kTooSmall:
      return "too_small";
    case StepCause::kOther:
      return "other";
  }
  return "other";
}

const std::vector<StepCause>& AllStepCauses() {
  static const std::vector<StepCause> all = {
      StepCause::kCollision,     StepCause::kNoMove,         StepCause::kDetectorFailed,
      StepCause::kEstimateWrong, StepCause::kPitchMissed,    StepCause::kCropped,
      StepCause::kBorder,        StepCause::kOccludedUnseen, StepCause::kOccludedSeen,
      StepCause::kTooSmall,      StepCause::kOther};
  return all;
}

bool FromString(const std::string& text, StepCause* cause) {
  if (text.empty()) {
    *cause = StepCause::kNone;
    return true;
  }
  for (StepCause c : AllStepCauses())
    if (text == ToString(c)) {
      *cause = c;
      return true;
    }
  return false;
}

bool StepCauseOptions::IsValid(std::string* error) const {
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(max_centroid_error_m))
    return Fail(error, "causes.max_centroid_error_m must be > 0");
  if (!positive(max_mpvpe_mm)) return Fail(error, "causes.max_mpvpe_mm must be > 0");
  if (!positive(seen_radius_m)) return Fail(error, "causes.seen_radius_m must be > 0");
  if (!(std::isfinite(keypoint_clearance_m) && keypoint_clearance_m >= 0))
    return Fail(error, "causes.keypoint_clearance_m must be >= 0");
  if (!(std::isfinite(border_margin_m) && border_margin_m >= 0))
    return Fail(error, "causes.border_margin_m must be >= 0");
  if (!(positive(pitch_step_rad) && pitch_step_rad <= 1.0))
    return Fail(error, "causes.pitch_step_rad must be in (0, 1]");
  return true;
}

StepCauseResult ClassifyStep(const StepEvidence& e, const StepCauseOptions& o) {
  StepCauseResult r;
  std::ostringstream d;
  d << std::fixed << std::setprecision(2);
  const int k = e.min_keypoints;
  const bool framed = e.n_in_view >= k;
  const bool good_view = e.person_mask && e.n_visible >= k && e.area >= e.min_area;
  if (e.in_collision) {
    r.cause = StepCause::kCollision;
    d << "pose in collision";
  } else if (e.success) {
    return r;  // detected, no collision: no cause
  } else if (!e.moved) {
    r.cause = StepCause::kNoMove;
    d << "no candidate chosen; " << e.n_visible << "/17 visible where the robot stayed";
  } else if (good_view) {
    r.cause = StepCause::kDetectorFailed;
    d << e.n_visible << "/17 visible, A " << 100 * e.area << " %, rejected by the detector";
  } else if (e.has_estimate &&
             (e.centroid_error_m >= o.max_centroid_error_m || e.mpvpe_mm >= o.max_mpvpe_mm)) {
    r.cause = StepCause::kEstimateWrong;
    d << "estimate centroid off by " << e.centroid_error_m << " m, MPVPE " << std::setprecision(0)
      << e.mpvpe_mm << " mm";
  } else if (!framed) {
    const bool missed = e.pitch_applicable && e.sampled_framing == 0 && e.range_framing > 0;
    r.cause = missed ? StepCause::kPitchMissed : StepCause::kCropped;
    d << e.n_in_view << "/17 in view";
    if (e.pitch_applicable)
      d << "; pitches framing the person: " << e.sampled_framing << "/" << e.sampled_pitches
        << " sampled, " << e.range_framing << "/" << e.range_pitches << " of the range";
  } else if (e.n_visible < k) {
    const bool unseen = e.n_occluded > 0 && 2 * e.n_occluded_unseen >= e.n_occluded;
    const bool at_border =
        e.border_applicable && e.unmapped_distance_m <= e.footprint_radius + o.border_margin_m;
    r.cause = !unseen     ? StepCause::kOccludedSeen
              : at_border ? StepCause::kBorder
                          : StepCause::kOccludedUnseen;
    d << e.n_visible << "/" << e.n_in_view << " in-view keypoints visible; " << e.n_occluded_unseen
      << "/" << e.n_occluded << " occluded lines of sight unseen";
    if (e.border_applicable) d << "; unmapped cell " << e.unmapped_distance_m << " m from the base";
  } else if (!e.person_mask || e.area < e.min_area) {
    r.cause = StepCause::kTooSmall;
    d << e.n_visible << "/17 visible, A " << std::setprecision(3) << 100 * e.area << " %";
  } else {
    r.cause = StepCause::kOther;
    d << "good view under the detector model's rule, not detected";
  }
  r.detail = d.str();
  return r;
}

double UnmappedDistance(const ElevationMap& map, const Eigen::Vector2d& xy, double search_m) {
  const double res = map.resolution;
  const int reach = static_cast<int>(std::ceil(search_m / res)) + 1;
  const int cx = static_cast<int>(std::floor((xy.x() - map.origin.x()) / res + 0.5));
  const int cy = static_cast<int>(std::floor((xy.y() - map.origin.y()) / res + 0.5));
  double best = search_m + res;
  for (int iy = cy - reach; iy <= cy + reach; ++iy)
    for (int ix = cx - reach; ix <= cx + reach; ++ix) {
      if (map.Valid(ix, iy)) continue;  // outside the grid is not Valid either
      const double dist = (map.CellCentre(ix, iy) - xy).norm();
      best = std::min(best, dist);
    }
  return best;
}

int CountUnseenLinesOfSight(const Eigen::Vector3d& camera, const std::vector<Eigen::Vector3d>& kps,
                            const std::vector<Eigen::Vector3f>& seen, double radius,
                            double clearance) {
  int unseen = 0;
  const double r2 = radius * radius;
  for (const Eigen::Vector3d& kp : kps) {
    const Eigen::Vector3d dir = kp - camera;
    const double length = dir.norm();
    if (length <= 0) continue;
    const Eigen::Vector3d u = dir / length;
    const double t_max = length - clearance;
    bool blocked = false;
    for (const Eigen::Vector3f& pf : seen) {
      const Eigen::Vector3d a = pf.cast<double>() - camera;
      const double t = a.dot(u);
      if (t <= 0 || t >= t_max) continue;
      if ((a - t * u).squaredNorm() <= r2) {
        blocked = true;
        break;
      }
    }
    unseen += !blocked;
  }
  return unseen;
}

StepEvidence GatherStepEvidence(const Simulator& sim, const SimObservation& ob,
                                const StepPlanInfo& plan, bool success, int min_keypoints,
                                double min_area, const StepCauseOptions& options) {
  StepEvidence e;
  e.min_keypoints = min_keypoints;
  e.min_area = min_area;
  e.success = success;
  e.in_collision = ob.pose_in_collision;
  e.moved = plan.moved;
  e.person_mask = ob.person_detected;
  e.n_in_view = ob.keypoints.n_in_view;
  e.n_visible = ob.keypoints.n_visible;
  e.area = ob.normalized_area;
  e.footprint_radius = plan.robot.footprint_radius;
  if (plan.state && !plan.state->mesh_vertices_in_world.empty()) {
    e.has_estimate = true;
    e.centroid_error_m =
        (plan.state->target_centroid_in_world - sim.human().centroid_in_world).norm();
    const auto& truth = sim.human().mesh.vertices;
    const auto& est = plan.state->mesh_vertices_in_world;
    if (truth.size() == est.size()) {
      double sum = 0;
      for (size_t i = 0; i < est.size(); ++i) sum += (est[i] - truth[i].cast<float>()).norm();
      e.mpvpe_mm = 1000.0 * sum / est.size();
    }
  }
  // Occluded keypoints of the new view and whether the scorer's points lay on their lines of sight.
  const auto& kps = sim.oracle().keypoints_in_world();
  std::vector<Eigen::Vector3d> occluded;
  for (int i = 0; i < kNumCocoKeypoints; ++i)
    if (ob.keypoints.in_view[i] && !ob.keypoints.visible[i]) occluded.push_back(kps[i]);
  e.n_occluded = static_cast<int>(occluded.size());
  if (!occluded.empty()) {
    static const std::vector<Eigen::Vector3f> kNone;
    const std::vector<Eigen::Vector3f>& seen = plan.seen_points ? *plan.seen_points : kNone;
    e.n_occluded_unseen =
        CountUnseenLinesOfSight(ob.capture.world_from_camera().translation(), occluded, seen,
                                options.seen_radius_m, options.keypoint_clearance_m);
  }
  if (plan.moved && !plan.free_camera) {
    if (plan.step_map) {
      e.border_applicable = true;
      e.unmapped_distance_m = UnmappedDistance(
          *plan.step_map, Eigen::Vector2d(ob.pose.x, ob.pose.y), plan.robot.footprint_radius + 1.0);
    }
    if (plan.chosen.generator == GeneratorKind::kElevation) {
      e.pitch_applicable = true;
      RobotPose p = ob.pose;
      for (double pitch : plan.sampled_pitches) {
        p.pitch = pitch;
        ++e.sampled_pitches;
        e.sampled_framing += InViewAt(sim, p) >= min_keypoints;
      }
      const double lo = plan.robot.pitch_range[0], hi = plan.robot.pitch_range[1];
      const int n =
          std::max(1, static_cast<int>(std::ceil((hi - lo) / options.pitch_step_rad - 1e-9))) + 1;
      for (int i = 0; i < n; ++i) {
        p.pitch = n == 1 ? lo : lo + (hi - lo) * i / (n - 1);
        ++e.range_pitches;
        e.range_framing += InViewAt(sim, p) >= min_keypoints;
      }
    }
  }
  return e;
}

}  // namespace oanbv
