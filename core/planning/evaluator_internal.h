// Internals of the evaluator shared by its two scorers: ReferenceScore
// (evaluator.cc, the plain definition) and the fast scorer (evaluator_kernel.cc,
// SSE2). Included only by core/planning/evaluator*.cc; the contract is
// core/planning/evaluator.h, the long form docs/EVALUATOR.md.
//
// What both scorers take from here, so that each exists once:
//  - the occlusion test of evaluator.h (Footprint, OccluderRec, VertexRec,
//    MakeOccluder, MakeVertex, Occludes). ReferenceScore calls these
//    functions; the fast scorer computes MakeOccluder's and MakeVertex's
//    records and Occludes()'s comparisons 4 at a time with the same float
//    operations in the same order, so both give identical n_occ.
//  - the in-image test (CameraF, MakeCameraF, ProjectVertex) and the
//    occlusion eye (EyeF, EyeOf): both scorers call these for n_in, n_front
//    and the eye of every candidate.
//  - the input validation and the result bookkeeping (ValidateState,
//    ValidateCandidates, Finalize; defined in evaluator.cc, CheckPoints in
//    evaluator_kernel.cc because it is written with SSE2 intrinsics).
// The inline functions are float arithmetic that must round the same in
// both files: every file that includes this header is compiled with
// -ffp-contract=off (core/CMakeLists.txt: core/planning/evaluator*.cc), so
// no fused multiply-add replaces an a * b + c wherever they are inlined.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "core/geometry/rigid.h"
#include "core/planning/evaluator.h"

namespace oanbv::evaluator_internal {

inline constexpr float kMinRange = 1e-3f;  // m; points / vertices nearer the eye are ignored
inline constexpr float kMinRange2 = kMinRange * kMinRange;

// ---------------------------------------------------------------------------
// The occlusion definition (evaluator.h), the in-image test and the eye.

struct Footprint {
  float s = 0, cmin = 0, cmax = 0;  // s (m); chord clamp (unit-sphere chord)
  float tau_abs = 0, tau_rel = 0;   // tau = tau_abs + tau_rel * r_v
};

inline Footprint MakeFootprint(const EvaluatorOptions& o, const PinholeCamera& camera) {
  Footprint fp;
  fp.s = static_cast<float>(o.point_radius);
  fp.cmin = static_cast<float>(o.min_footprint_px / camera.fx);
  fp.cmax = static_cast<float>(o.max_footprint_px / camera.fx);
  fp.tau_abs = static_cast<float>(o.tau_abs);
  fp.tau_rel = static_cast<float>(o.tau_rel);
  return fp;
}

struct OccluderRec {
  float dx, dy, dz;  // a^, unit direction from the eye
  float range;       // r_p, m
  float chord2;      // rho_p^2
};

struct VertexRec {
  float dx, dy, dz;  // b^
  float thr;         // r_v - tau(r_v): occluders must be nearer than this
};

inline bool MakeOccluder(float px, float py, float pz, const float* eye, const Footprint& fp,
                         OccluderRec* o, float* chord) {
  const float ax = px - eye[0], ay = py - eye[1], az = pz - eye[2];
  const float r2 = ax * ax + ay * ay + az * az;
  if (!(r2 >= kMinRange2)) return false;
  const float r = std::sqrt(r2);
  const float inv = 1.0f / r;
  o->dx = ax * inv;
  o->dy = ay * inv;
  o->dz = az * inv;
  o->range = r;
  const float c = std::min(std::max(fp.s * inv, fp.cmin), fp.cmax);
  o->chord2 = c * c;
  *chord = c;
  return true;
}

inline bool MakeVertex(float vx, float vy, float vz, const float* eye, const Footprint& fp,
                       VertexRec* v) {
  const float bx = vx - eye[0], by = vy - eye[1], bz = vz - eye[2];
  const float r2 = bx * bx + by * by + bz * bz;
  if (!(r2 >= kMinRange2)) return false;
  const float r = std::sqrt(r2);
  v->dx = bx / r;
  v->dy = by / r;
  v->dz = bz / r;
  v->thr = r - (fp.tau_abs + fp.tau_rel * r);
  return true;
}

inline bool Occludes(const OccluderRec& p, const VertexRec& v) {
  if (!(p.range < v.thr)) return false;
  const float ex = p.dx - v.dx, ey = p.dy - v.dy, ez = p.dz - v.dz;
  return ex * ex + ey * ey + ez * ez <= p.chord2;
}

// Camera for the in-image test (n_in), float.
struct CameraF {
  float r[9], t[3];
  float fx, fy, cx, cy, umax, vmax;
};

inline CameraF MakeCameraF(const PinholeCamera& camera, const Rigid3d& world_from_camera) {
  const Rigid3d camera_from_world = world_from_camera.inverse(Eigen::Isometry);
  CameraF c;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j)
      c.r[3 * i + j] = static_cast<float>(camera_from_world.linear()(i, j));
    c.t[i] = static_cast<float>(camera_from_world.translation()(i));
  }
  c.fx = static_cast<float>(camera.fx);
  c.fy = static_cast<float>(camera.fy);
  c.cx = static_cast<float>(camera.cx);
  c.cy = static_cast<float>(camera.cy);
  c.umax = static_cast<float>(camera.width - 0.5);
  c.vmax = static_cast<float>(camera.height - 0.5);
  return c;
}

// z > 0 and -0.5 <= u < w - 0.5, -0.5 <= v < h - 0.5 (core/geometry/camera.h). Branch
// free so the fast scorer's loop vectorises; the results do not change.
inline void ProjectVertex(const CameraF& c, float x, float y, float z, int* front, int* in) {
  const float xc = c.r[0] * x + c.r[1] * y + c.r[2] * z + c.t[0];
  const float yc = c.r[3] * x + c.r[4] * y + c.r[5] * z + c.t[1];
  const float zc = c.r[6] * x + c.r[7] * y + c.r[8] * z + c.t[2];
  const int f = zc > 0.f;
  const float u = c.fx * xc / zc + c.cx;
  const float v = c.fy * yc / zc + c.cy;
  *front = f;
  *in = f & (u >= -0.5f) & (u < c.umax) & (v >= -0.5f) & (v < c.vmax);
}

using EyeF = std::array<float, 3>;

inline EyeF EyeOf(const Candidate& c, OcclusionEye mode) {
  const Eigen::Vector3d e =
      mode == OcclusionEye::kCamera ? c.world_from_camera.translation() : c.position_eye_in_world;
  return {static_cast<float>(e.x()), static_cast<float>(e.y()), static_cast<float>(e.z())};
}

// ---------------------------------------------------------------------------
// Validation and bookkeeping shared by both scorers.

// Throws InputError naming the first non-finite point of pts (field: its
// TargetState member). Defined in evaluator_kernel.cc (SSE2 fast pass).
void CheckPoints(const std::vector<Eigen::Vector3f>& pts, const char* field);
// Throws InputError on invalid options or camera, an empty mesh or a
// non-finite point of the state.
void ValidateState(const TargetState& state, const PinholeCamera& camera,
                   const EvaluatorOptions& options);
// Throws InputError on a candidate whose world_from_camera is not rigid or
// whose position_eye_in_world is not finite.
void ValidateCandidates(const std::vector<Candidate>& candidates);
// r->best (i* of evaluator.h, honouring min_in_frame and adding its reason)
// and r->message, from r->scores and the counts in r.
void Finalize(const std::vector<Candidate>& candidates, double min_in_frame, EvaluationResult* r);

}  // namespace oanbv::evaluator_internal
