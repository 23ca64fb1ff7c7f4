// The evaluator apart from its fast kernel (evaluator.h is the contract,
// docs/EVALUATOR.md the long form): the names of the enums, option
// validation, DescribeOcclusionTest, Eq. (2)-(3) from counts
// (ScoreFromCounts), the input validation and result bookkeeping both
// scorers run, and ReferenceScore, the occlusion definition of evaluator.h
// written out plainly as the oracle. It is scalar C++ only.
//
// The fast scorer (OaNbvScorer, ScoreCandidates) is in evaluator_kernel.cc,
// with everything SSE2; the occlusion test and the in-image test that both
// scorers use are in evaluator_internal.h. OccludedVertexFlags, a thin
// wrapper over OaNbvScorer, is here.
#include "core/planning/evaluator.h"

#include <cmath>
#include <cstdio>
#include <iomanip>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/geometry/error.h"
#include "core/geometry/rigid.h"
#include "core/planning/evaluator_internal.h"

namespace oanbv {

using evaluator_internal::CameraF;
using evaluator_internal::EyeF;
using evaluator_internal::EyeOf;
using evaluator_internal::Finalize;
using evaluator_internal::Footprint;
using evaluator_internal::MakeCameraF;
using evaluator_internal::MakeFootprint;
using evaluator_internal::MakeOccluder;
using evaluator_internal::MakeVertex;
using evaluator_internal::OccluderRec;
using evaluator_internal::Occludes;
using evaluator_internal::ProjectVertex;
using evaluator_internal::ValidateCandidates;
using evaluator_internal::ValidateState;
using evaluator_internal::VertexRec;

// ---------------------------------------------------------------------------
// Validation and bookkeeping shared by both scorers (evaluator_internal.h).

namespace evaluator_internal {

void ValidateState(const TargetState& state, const PinholeCamera& camera,
                   const EvaluatorOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("evaluator options", "", error);
  if (!camera.IsValid(&error)) throw InputError("camera", "", error);
  if (state.mesh_vertices_in_world.empty())
    throw InputError("target state", "mesh_vertices_in_world",
                     "empty: the evaluator needs the aligned mesh (n_m > 0)");
  CheckPoints(state.mesh_vertices_in_world, "mesh_vertices_in_world");
  CheckPoints(state.target_points_in_world, "target_points_in_world");
  CheckPoints(state.background_points_in_world, "background_points_in_world");
}

void ValidateCandidates(const std::vector<Candidate>& candidates) {
  std::string error;
  for (size_t i = 0; i < candidates.size(); ++i) {
    const Candidate& c = candidates[i];
    if (!IsValidRigid(c.world_from_camera.matrix(), &error))
      throw InputError("candidates", "candidates[" + std::to_string(i) + "].world_from_camera",
                       error);
    if (!c.position_eye_in_world.allFinite())
      throw InputError("candidates", "candidates[" + std::to_string(i) + "].position_eye_in_world",
                       "must be finite");
  }
}

void Finalize(const std::vector<Candidate>& candidates, double min_in_frame, EvaluationResult* r) {
  r->best = -1;
  size_t below_floor = 0;
  for (size_t i = 0; i < r->scores.size(); ++i) {
    CandidateScore& s = r->scores[i];
    if (!s.reachable || s.n_in == 0) continue;
    if (s.S_v < min_in_frame) {
      ++below_floor;
      if (s.reason.empty()) s.reason = InFrameReason(s.S_v, min_in_frame);
      continue;
    }
    if (r->best < 0 || s.S_total > r->scores[r->best].S_total) r->best = static_cast<int>(i);
  }
  std::ostringstream m;
  m << "scored " << r->scores.size() << " candidates (n_m = " << r->n_m << ", " << r->n_scene
    << " scene points";
  if (r->n_scene == 0) m << ": empty scene, nothing can occlude";
  m << ")";
  if (below_floor > 0)
    m << "; " << below_floor << " with less than " << 100 * min_in_frame
      << " % of the mesh in frame not recommended";
  if (r->best >= 0) {
    const CandidateScore& b = r->scores[r->best];
    m << "; best candidate " << candidates[r->best].id << ": S_total " << b.S_total << " (S_v "
      << b.S_v << ", S_a " << b.S_a << ", S_o " << b.S_o << ")";
  } else {
    m << "; no reachable candidate sees the target";
  }
  r->message = m.str();
}

}  // namespace evaluator_internal

// ---------------------------------------------------------------------------

const char* ToString(ScorerKind) { return "oanbv"; }
bool FromString(const std::string& name, ScorerKind* kind) {
  if (name != "oanbv") return false;
  *kind = ScorerKind::kOaNbv;
  return true;
}

const char* ToString(OcclusionEye eye) {
  return eye == OcclusionEye::kCamera ? "camera" : "position";
}
bool FromString(const std::string& name, OcclusionEye* eye) {
  if (name == "camera")
    *eye = OcclusionEye::kCamera;
  else if (name == "position")
    *eye = OcclusionEye::kPosition;
  else
    return false;
  return true;
}

const char* ToString(OccluderSet set) { return set == OccluderSet::kAll ? "all" : "background"; }

bool FromString(const std::string& name, OccluderSet* set) {
  if (name == "all")
    *set = OccluderSet::kAll;
  else if (name == "background")
    *set = OccluderSet::kBackground;
  else
    return false;
  return true;
}

std::string DescribeOcclusionTest(const EvaluatorOptions& o) {
  std::ostringstream m;
  m.setf(std::ios::fixed);
  m << (o.eye == OcclusionEye::kCamera ? "camera eye (each candidate's optical centre)"
                                       : "position eye (the pitch-0 camera centre, shared by a "
                                         "position's pitches: approximate)")
    << ", "
    << (o.occluders == OccluderSet::kAll ? "all scene points (P_tgt and P_bg)"
                                         : "background points (P_bg)")
    << "; s = " << std::setprecision(3) << o.point_radius << " m, tau = " << o.tau_abs << " m + "
    << std::setprecision(1) << 100.0 * o.tau_rel << " % of range";
  return m.str();
}

std::string InFrameReason(double S_v, double min_in_frame) {
  char b[128];
  std::snprintf(b, sizeof b, "only %.0f %% of the body in frame (< %.0f %%): not recommended",
                100 * S_v, 100 * min_in_frame);
  return b;
}

bool EvaluatorOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  const bool finite = std::isfinite(w_v) && std::isfinite(w_a) && std::isfinite(w_o);
  if (!finite || w_v < 0 || w_a < 0 || w_o < 0) {
    s << "weights (w_v, w_a, w_o) must be finite and >= 0 (got " << w_v << ", " << w_a << ", "
      << w_o << ")";
  } else if (std::abs(w_v + w_a + w_o - 1.0) > 1e-6) {
    s << "weights (w_v, w_a, w_o) must sum to 1 within 1e-6 (got " << w_v << " + " << w_a << " + "
      << w_o << " = " << (w_v + w_a + w_o) << ")";
  } else if (!std::isfinite(point_radius) || !(point_radius > 0) || point_radius > 1) {
    s << "point_radius must be in (0, 1] m (got " << point_radius << ")";
  } else if (!std::isfinite(min_footprint_px) || !std::isfinite(max_footprint_px) ||
             !(min_footprint_px > 0) || max_footprint_px < min_footprint_px ||
             max_footprint_px > 64) {
    s << "footprint clamp must satisfy 0 < min_footprint_px <= max_footprint_px <= 64 (got "
      << min_footprint_px << ", " << max_footprint_px << ")";
  } else if (!std::isfinite(tau_abs) || tau_abs < 0 || tau_abs > 10 || !std::isfinite(tau_rel) ||
             tau_rel < 0 || tau_rel > 1) {
    s << "depth tolerance needs 0 <= tau_abs <= 10 m and 0 <= tau_rel <= 1 (got " << tau_abs << ", "
      << tau_rel << ")";
  } else if (num_threads < 1 || num_threads > 64) {
    s << "num_threads must be in 1..64 (got " << num_threads << ")";
  } else if (!(min_in_frame >= 0 && min_in_frame <= 1)) {
    s << "min_in_frame must be in [0, 1] (got " << min_in_frame << ")";
  } else {
    return true;
  }
  if (error) *error = s.str();
  return false;
}

CandidateScore ScoreFromCounts(size_t n_in, size_t n_occ, size_t n_front, size_t n_m, size_t n_I,
                               const EvaluatorOptions& o) {
  CandidateScore s;
  s.n_in = n_in;
  s.n_occ = n_occ;
  s.n_front = n_front;
  if (n_in == 0) {
    s.reason = n_front == 0 ? "target behind the camera (no mesh vertex has z > 0)"
                            : "target outside the image (" + std::to_string(n_front) +
                                  " vertices in front of the camera, none inside the image)";
    return s;
  }
  s.S_v = static_cast<double>(n_in) / n_m;                    // Eq. (3)
  s.S_a = static_cast<double>(n_in) / n_I;                    // Eq. (3)
  s.S_o = 1.0 - static_cast<double>(n_occ) / n_in;            // Eq. (3)
  s.S_total = o.w_v * s.S_v + o.w_a * s.S_a + o.w_o * s.S_o;  // Eq. (2)
  if (n_occ == n_in) s.reason = "target fully occluded";
  return s;
}

// ---------------------------------------------------------------------------
// Reference scorer: the definition, literally.

EvaluationResult ReferenceScore(const TargetState& state, const std::vector<Candidate>& candidates,
                                const PinholeCamera& camera, const EvaluatorOptions& options) {
  ValidateState(state, camera, options);
  ValidateCandidates(candidates);
  const Footprint fp = MakeFootprint(options, camera);
  std::vector<Eigen::Vector3f> scene;
  if (options.occluders == OccluderSet::kAll) scene = state.target_points_in_world;
  scene.insert(scene.end(), state.background_points_in_world.begin(),
               state.background_points_in_world.end());

  EvaluationResult r;
  r.n_m = state.mesh_vertices_in_world.size();
  r.n_I = static_cast<size_t>(camera.width) * camera.height;
  r.n_scene = scene.size();
  r.n_eyes = candidates.size();
  std::vector<OccluderRec> occluders;
  for (const Candidate& c : candidates) {
    const EyeF eye = EyeOf(c, options.eye);
    occluders.clear();
    for (const auto& p : scene) {
      OccluderRec o;
      float chord;
      if (MakeOccluder(p.x(), p.y(), p.z(), eye.data(), fp, &o, &chord)) occluders.push_back(o);
    }
    const CameraF cf = MakeCameraF(camera, c.world_from_camera);
    size_t n_in = 0, n_occ = 0, n_front = 0;
    for (const auto& v : state.mesh_vertices_in_world) {
      int front, in;
      ProjectVertex(cf, v.x(), v.y(), v.z(), &front, &in);
      n_front += front;
      if (!in) continue;
      ++n_in;
      VertexRec vr;
      if (!MakeVertex(v.x(), v.y(), v.z(), eye.data(), fp, &vr)) continue;
      for (const OccluderRec& o : occluders) {
        if (Occludes(o, vr)) {
          ++n_occ;
          break;
        }
      }
    }
    CandidateScore s = ScoreFromCounts(n_in, n_occ, n_front, r.n_m, r.n_I, options);
    s.candidate_id = c.id;
    s.reachable = c.reachable;
    r.scores.push_back(std::move(s));
  }
  Finalize(candidates, options.min_in_frame, &r);
  return r;
}

// ---------------------------------------------------------------------------
// Thin wrapper over the fast scorer (evaluator_kernel.cc).

std::vector<std::uint8_t> OccludedVertexFlags(const TargetState& state, const Candidate& candidate,
                                              const PinholeCamera& camera,
                                              const EvaluatorOptions& options) {
  return OaNbvScorer(state, camera, options).OccludedFlags(candidate);
}

std::vector<std::uint8_t> InImageFlags(const std::vector<Eigen::Vector3f>& points_in_world,
                                       const PinholeCamera& camera,
                                       const Rigid3d& world_from_camera) {
  const CameraF c = MakeCameraF(camera, world_from_camera);
  std::vector<std::uint8_t> flags(points_in_world.size(), 0);
  for (size_t i = 0; i < points_in_world.size(); ++i) {
    int front = 0, in = 0;
    const Eigen::Vector3f& x = points_in_world[i];
    ProjectVertex(c, x.x(), x.y(), x.z(), &front, &in);
    flags[i] = static_cast<std::uint8_t>(in);
  }
  return flags;
}

}  // namespace oanbv
