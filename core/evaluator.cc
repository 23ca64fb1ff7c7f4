#include "core/evaluator.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numeric>
#include <sstream>
#include <thread>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "core/error.h"

namespace oanbv {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr float kMinRange = 1e-3f;  // m; points / vertices nearer the eye are ignored
constexpr float kMinRange2 = kMinRange * kMinRange;
// Slack added to every conservative bound of the fast scorer (orthographic
// units ~ rad). Float rounding in the records is ~1e-7; this is 100x that.
constexpr float kGridMargin = 1e-5f;
constexpr double kAngleMargin = 1e-3;  // rad, for the cone cull

// ---------------------------------------------------------------------------
// The occlusion definition (evaluator.h). Both scorers call exactly these
// functions, on the same float inputs, so they agree bit for bit.

struct Footprint {
  float s = 0, cmin = 0, cmax = 0;  // s (m); chord clamp (unit-sphere chord)
  float tau_abs = 0, tau_rel = 0;   // tau = tau_abs + tau_rel * r_v
};

Footprint MakeFootprint(const EvaluatorOptions& o, const PinholeCamera& camera) {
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

#if defined(__SSE2__)
// MakeOccluder for the 4 points px[0..3]: the same IEEE operations in the
// same order (the build does not contract a * b + c into FMA), so the
// records are bit-identical. Returns the mask of valid records.
inline int MakeOccluders4(const float* px, const float* py, const float* pz, const float* eye,
                          const Footprint& fp, OccluderRec* o, float* chord) {
  const __m128 ax = _mm_sub_ps(_mm_loadu_ps(px), _mm_set1_ps(eye[0]));
  const __m128 ay = _mm_sub_ps(_mm_loadu_ps(py), _mm_set1_ps(eye[1]));
  const __m128 az = _mm_sub_ps(_mm_loadu_ps(pz), _mm_set1_ps(eye[2]));
  const __m128 r2 =
      _mm_add_ps(_mm_add_ps(_mm_mul_ps(ax, ax), _mm_mul_ps(ay, ay)), _mm_mul_ps(az, az));
  const int ok = _mm_movemask_ps(_mm_cmpge_ps(r2, _mm_set1_ps(kMinRange2)));
  if (!ok) return 0;
  const __m128 r = _mm_sqrt_ps(r2);
  const __m128 inv = _mm_div_ps(_mm_set1_ps(1.0f), r);
  // Finite, non-NaN operands for the valid lanes: max/min equal std::max/min.
  const __m128 c = _mm_min_ps(_mm_max_ps(_mm_mul_ps(_mm_set1_ps(fp.s), inv), _mm_set1_ps(fp.cmin)),
                              _mm_set1_ps(fp.cmax));
  alignas(16) float dx[4], dy[4], dz[4], rr[4], cc[4];
  _mm_store_ps(dx, _mm_mul_ps(ax, inv));
  _mm_store_ps(dy, _mm_mul_ps(ay, inv));
  _mm_store_ps(dz, _mm_mul_ps(az, inv));
  _mm_store_ps(rr, r);
  _mm_store_ps(cc, c);
  for (int t = 0; t < 4; ++t) {
    o[t] = {dx[t], dy[t], dz[t], rr[t], cc[t] * cc[t]};
    chord[t] = cc[t];
  }
  return ok;
}
#endif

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

CameraF MakeCameraF(const PinholeCamera& camera, const Rigid3d& world_from_camera) {
  const Rigid3d camera_from_world = world_from_camera.inverse(Eigen::Isometry);
  CameraF c;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) c.r[3 * i + j] = static_cast<float>(camera_from_world.linear()(i, j));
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

// z > 0 and -0.5 <= u < w - 0.5, -0.5 <= v < h - 0.5 (core/camera.h). Branch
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

EyeF EyeOf(const Candidate& c, OcclusionEye mode) {
  const Eigen::Vector3d e =
      mode == OcclusionEye::kCamera ? c.world_from_camera.translation() : c.position_eye_in_world;
  return {static_cast<float>(e.x()), static_cast<float>(e.y()), static_cast<float>(e.z())};
}

// ---------------------------------------------------------------------------
// Validation and bookkeeping shared by both scorers.

void CheckPoints(const std::vector<Eigen::Vector3f>& pts, const char* field) {
  for (size_t i = 0; i < pts.size(); ++i)
    if (!pts[i].allFinite())
      throw InputError("target state", field,
                       "point " + std::to_string(i) +
                           " is not finite (remove NaN/Inf points before scoring)");
}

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
      throw InputError("candidates",
                       "candidates[" + std::to_string(i) + "].position_eye_in_world",
                       "must be finite");
  }
}

void Finalize(const std::vector<Candidate>& candidates, EvaluationResult* r) {
  r->best = -1;
  for (size_t i = 0; i < r->scores.size(); ++i) {
    const CandidateScore& s = r->scores[i];
    if (!s.reachable || s.n_in == 0) continue;
    if (r->best < 0 || s.S_total > r->scores[r->best].S_total) r->best = static_cast<int>(i);
  }
  std::ostringstream m;
  m << "scored " << r->scores.size() << " candidates (n_m = " << r->n_m << ", "
    << r->n_scene << " scene points";
  if (r->n_scene == 0) m << ": empty scene, nothing can occlude";
  m << ")";
  if (r->best >= 0) {
    const CandidateScore& b = r->scores[r->best];
    m << "; best candidate " << candidates[r->best].id << ": S_total " << b.S_total << " (S_v "
      << b.S_v << ", S_a " << b.S_a << ", S_o " << b.S_o << ")";
  } else {
    m << "; no reachable candidate sees the target";
  }
  r->message = m.str();
}

}  // namespace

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
  if (name == "camera") *eye = OcclusionEye::kCamera;
  else if (name == "position") *eye = OcclusionEye::kPosition;
  else return false;
  return true;
}

const char* ToString(OccluderSet set) { return set == OccluderSet::kAll ? "all" : "background"; }

bool FromString(const std::string& name, OccluderSet* set) {
  if (name == "all") *set = OccluderSet::kAll;
  else if (name == "background") *set = OccluderSet::kBackground;
  else return false;
  return true;
}

bool EvaluatorOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  const bool finite = std::isfinite(w_v) && std::isfinite(w_a) && std::isfinite(w_o);
  if (!finite || w_v < 0 || w_a < 0 || w_o < 0) {
    s << "weights (w_v, w_a, w_o) must be finite and >= 0 (got " << w_v << ", " << w_a << ", "
      << w_o << ")";
  } else if (std::abs(w_v + w_a + w_o - 1.0) > 1e-6) {
    s << "weights (w_v, w_a, w_o) must sum to 1 within 1e-6 (got " << w_v << " + " << w_a
      << " + " << w_o << " = " << (w_v + w_a + w_o) << ")";
  } else if (!std::isfinite(point_radius) || !(point_radius > 0) || point_radius > 1) {
    s << "point_radius must be in (0, 1] m (got " << point_radius << ")";
  } else if (!std::isfinite(min_footprint_px) || !std::isfinite(max_footprint_px) ||
             !(min_footprint_px > 0) || max_footprint_px < min_footprint_px ||
             max_footprint_px > 64) {
    s << "footprint clamp must satisfy 0 < min_footprint_px <= max_footprint_px <= 64 (got "
      << min_footprint_px << ", " << max_footprint_px << ")";
  } else if (!std::isfinite(tau_abs) || tau_abs < 0 || tau_abs > 10 || !std::isfinite(tau_rel) ||
             tau_rel < 0 || tau_rel > 1) {
    s << "depth tolerance needs 0 <= tau_abs <= 10 m and 0 <= tau_rel <= 1 (got " << tau_abs
      << ", " << tau_rel << ")";
  } else if (num_threads < 1 || num_threads > 64) {
    s << "num_threads must be in 1..64 (got " << num_threads << ")";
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
  s.S_v = static_cast<double>(n_in) / n_m;                          // Eq. (3)
  s.S_a = static_cast<double>(n_in) / n_I;                          // Eq. (3)
  s.S_o = 1.0 - static_cast<double>(n_occ) / n_in;                  // Eq. (3)
  s.S_total = o.w_v * s.S_v + o.w_a * s.S_a + o.w_o * s.S_o;        // Eq. (2)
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
  Finalize(candidates, &r);
  return r;
}

// ---------------------------------------------------------------------------
// Fast scorer.
//
// 1. Once per scene: points into a voxel grid (counting sort); the mesh into
//    blocks (step 3).
// 2. Candidates grouped by occlusion eye (bitwise-equal float triples); the
//    occlusion flag of a vertex depends on the eye only, so one eye computes
//    it once for all its candidates (all pitches of a position in "position"
//    mode). Eyes are grouped into clusters: the eyes of one base position
//    (same generator and position_index, within kMaxClusterRadius of their
//    centre). A cluster is one work unit of the thread pool.
// 3. Per candidate: project the mesh (n_in, in-image flags); occlusion is
//    needed only for vertices inside some candidate's image. The mesh is
//    stored in spatially compact blocks of <= 64 vertices (median splits);
//    a block whose bounding sphere lies inside, outside or behind the
//    frustum with a margin far above float rounding is decided at once, only
//    straddling blocks are projected vertex by vertex (ClassifySphere).
// 4. Per cluster, once for all its eyes: the scene points that can occlude a
//    needed vertex from any of its eyes. If p occludes v from e, then with
//    theta = angle(a, b): |a^ - b^| = 2 sin(theta / 2) <= rho_p, so p lies
//    at distance r_p sin(theta) <= r_p rho_p <= max(s, cmin r_v) from the
//    line e + t b^, at t = r_p cos(theta) in [0, r_v] (theta < 90 deg when
//    cmax <= 1). So p is within delta = max(s, cmin r_max) of the segment
//    [e, v], hence of the convex hull of the eyes' bounding sphere and the
//    needed vertices' bounding sphere (a round cone). Voxels, then points,
//    farther than delta (plus margins) from that round cone are dropped.
// 5. Per eye: vertex records 4 at a time (SSE2, bit-identical to
//    MakeVertex); occluder records for the cluster's points, culled to the cone
//    around the eye's needed vertices (widened by the largest footprint), and
//    splatted into a 2D grid over the orthographic coordinates
//    (a^ . e1, a^ . e2) of a frame around the target direction e3. The map
//    a^ -> (a^ . e1, a^ . e2) is 1-Lipschitz, so |a^ - b^| <= rho_p implies
//    both coordinates differ by <= rho_p: a record splatted over
//    [coord +- (rho_p + margin)] reaches every cell holding a vertex it can
//    occlude.
//    Cells list 4-byte record indices; records are stored in order of range
//    buckets, so each list is sorted by bucket.
// 6. Per needed vertex: reject at once when no record in its cell is near
//    enough (per-cell minimum range), else run Occludes() over the cell.
// Every prune is conservative and the final decision is Occludes(), so n_in
// and n_occ equal ReferenceScore's exactly.

constexpr double kMaxClusterRadius = 1.0;  // m; eyes farther apart are not clustered

// floor() for |x| < 2^31, without the libm call (SSE2 has no roundss).
inline int FloorToInt(float x) {
  const int i = static_cast<int>(x);
  return i - (static_cast<float>(i) > x ? 1 : 0);
}

// Convex hull of two spheres (a round cone), as a signed distance: <= 0
// inside. Exact for the hull; used with explicit margins only.
class RoundCone {
 public:
  RoundCone(const Eigen::Vector3d& c1, double r1, const Eigen::Vector3d& c2, double r2) {
    const double L = (c2 - c1).norm();
    if (L <= std::abs(r1 - r2) + 1e-12) {  // one sphere holds the other
      sphere_ = true;
      c1_ = r1 >= r2 ? c1 : c2;
      r1_ = std::max(r1, r2);
      return;
    }
    c1_ = c1;
    c2_ = c2;
    r1_ = r1;
    r2_ = r2;
    L_ = L;
    u_ = (c2 - c1) / L;
    // The tangent lines of the two circles in an axial half-plane (x along
    // the axis, y >= 0 away from it) have outward normal (sa, ca).
    sa_ = (r1 - r2) / L;
    ca_ = std::sqrt(std::max(0.0, 1.0 - sa_ * sa_));
  }
  double Distance(const Eigen::Vector3d& q) const {
    const Eigen::Vector3d d = q - c1_;
    if (sphere_) return d.norm() - r1_;
    const double x = d.dot(u_);
    const double y = std::sqrt(std::max(0.0, d.squaredNorm() - x * x));
    const double t = x * ca_ - y * sa_;  // position along the tangent line
    if (t < 0) return d.norm() - r1_;
    if (t > L_ * ca_) return std::hypot(x - L_, y) - r2_;
    return x * sa_ + y * ca_ - r1_;
  }
  // Axis-aligned box holding the round cone.
  void Bounds(Eigen::Vector3d* lo, Eigen::Vector3d* hi) const {
    *lo = c1_.array() - r1_;
    *hi = c1_.array() + r1_;
    if (sphere_) return;
    *lo = lo->cwiseMin((c2_.array() - r2_).matrix());
    *hi = hi->cwiseMax((c2_.array() + r2_).matrix());
  }

 private:
  bool sphere_ = false;
  Eigen::Vector3d c1_ = Eigen::Vector3d::Zero(), c2_ = Eigen::Vector3d::Zero(), u_ = Eigen::Vector3d::UnitX();
  double r1_ = 0, r2_ = 0, L_ = 0, sa_ = 0, ca_ = 1;
};

#if defined(__SSE2__)
// MakeVertex for 4 vertices: the same IEEE operations in the same order
// (sqrt, then 3 true divisions, then r - (tau_abs + tau_rel * r)), so the
// records are bit-identical. Returns the mask of valid records.
inline int MakeVertices4(const float* vx, const float* vy, const float* vz, const float* eye,
                         const Footprint& fp, VertexRec* v) {
  const __m128 bx = _mm_sub_ps(_mm_loadu_ps(vx), _mm_set1_ps(eye[0]));
  const __m128 by = _mm_sub_ps(_mm_loadu_ps(vy), _mm_set1_ps(eye[1]));
  const __m128 bz = _mm_sub_ps(_mm_loadu_ps(vz), _mm_set1_ps(eye[2]));
  const __m128 r2 =
      _mm_add_ps(_mm_add_ps(_mm_mul_ps(bx, bx), _mm_mul_ps(by, by)), _mm_mul_ps(bz, bz));
  const int ok = _mm_movemask_ps(_mm_cmpge_ps(r2, _mm_set1_ps(kMinRange2)));
  if (!ok) return 0;
  const __m128 r = _mm_sqrt_ps(r2);
  alignas(16) float dx[4], dy[4], dz[4], thr[4];
  _mm_store_ps(dx, _mm_div_ps(bx, r));
  _mm_store_ps(dy, _mm_div_ps(by, r));
  _mm_store_ps(dz, _mm_div_ps(bz, r));
  _mm_store_ps(thr, _mm_sub_ps(r, _mm_add_ps(_mm_set1_ps(fp.tau_abs),
                                             _mm_mul_ps(_mm_set1_ps(fp.tau_rel), r))));
  for (int t = 0; t < 4; ++t) v[t] = {dx[t], dy[t], dz[t], thr[t]};
  return ok;
}
#endif

// Where a sphere lies relative to the image frustum of a camera.
enum class SphereSide { kInside, kOutsideInFront, kBehind, kStraddles };

// The four side planes of the image frustum (u = -0.5, u = w - 0.5,
// v = -0.5, v = h - 0.5), each through the optical centre, as unit normals
// in the camera frame pointing inside.
struct FrustumPlanes {
  Eigen::Vector3d n[4];
  explicit FrustumPlanes(const PinholeCamera& camera) {
    const double a0 = camera.cx + 0.5, a1 = camera.width - 0.5 - camera.cx;
    const double b0 = camera.cy + 0.5, b1 = camera.height - 0.5 - camera.cy;
    n[0] = Eigen::Vector3d(camera.fx, 0, a0) / std::hypot(camera.fx, a0);
    n[1] = Eigen::Vector3d(-camera.fx, 0, a1) / std::hypot(camera.fx, a1);
    n[2] = Eigen::Vector3d(0, camera.fy, b0) / std::hypot(camera.fy, b0);
    n[3] = Eigen::Vector3d(0, -camera.fy, b1) / std::hypot(camera.fy, b1);
  }
  FrustumPlanes() = default;
};

// The sphere (centre_in_world, radius) against the frustum, with a margin of
// 1 mm + 1e-5 * range: far above the float rounding of ProjectVertex (~1e-6
// relative), and a metric margin becomes a pixel margin that scales with
// 1 / z like the rounding of u, v does. kInside: every point of the sphere
// has z > 0 and projects inside the image; kOutsideInFront: z > 0 and
// outside; kBehind: z < 0.
inline SphereSide ClassifySphere(const FrustumPlanes& planes, const Eigen::Matrix3d& R,
                                 const Eigen::Vector3d& t, const Eigen::Vector3d& centre_in_world,
                                 double radius) {
  const Eigen::Vector3d c = R * centre_in_world + t;
  const double r = radius + 1e-3 + 1e-5 * c.norm();
  if (c.z() + r < 0) return SphereSide::kBehind;
  const bool in_front = c.z() - r > 0;
  bool inside = in_front;
  for (const Eigen::Vector3d& n : planes.n) {
    const double d = n.dot(c);
    if (d < -r && in_front) return SphereSide::kOutsideInFront;
    inside = inside && d > r;
  }
  return inside ? SphereSide::kInside : SphereSide::kStraddles;
}

struct OaNbvScorer::Impl {
  PinholeCamera camera;
  EvaluatorOptions options;
  Footprint fp;
  FrustumPlanes planes;
  // Mesh, SoA, in block order: internal vertex i is input vertex perm[i].
  // Blocks are spatially compact runs of at most kBlockSize vertices with a
  // bounding sphere, so projection (step 3) decides whole blocks at once.
  static constexpr size_t kBlockSize = 64;
  std::vector<float> vx, vy, vz;
  std::vector<std::uint32_t> perm;
  struct Block {
    Eigen::Vector3d centre;
    double radius;
    std::uint32_t begin, end;
  };
  std::vector<Block> blocks;
  Eigen::Vector3d sphere_centre = Eigen::Vector3d::Zero();
  double sphere_radius = 0;  // bounding sphere of the mesh about sphere_centre, m
  size_t n_scene = 0;
  // Voxel grid of the scene.
  Eigen::Vector3d grid_min = Eigen::Vector3d::Zero();
  double voxel = 0.25;  // m
  int nx = 0, ny = 0, nz = 0;
  std::vector<std::uint32_t> voxel_start;  // nx*ny*nz + 1
  std::vector<float> px, py, pz;           // points in voxel order, then sub-cell order
  // Each voxel is split into kSub^3 sub-cells; a non-empty sub-cell is a
  // chunk: points [chunk_first[c], chunk_first[c + 1]). Voxel v holds chunks
  // [chunk_begin[v], chunk_begin[v + 1]).
  static constexpr int kSub = 3;
  std::vector<std::uint32_t> chunk_begin, chunk_first;
  std::vector<std::uint8_t> chunk_sub;

  // Per-thread buffers, reused across clusters (no allocation once warm).
  struct Scratch {
    std::vector<std::uint8_t> flags;       // cluster candidates x n_m in-image flags
    std::vector<size_t> n_in, n_front;     // per cluster candidate
    std::vector<std::uint8_t> any_needed;  // n_m: needed by some eye of the cluster
    std::vector<std::uint8_t> needed;      // n_m: needed by the current eye
    std::vector<std::uint8_t> occ;         // n_m: occluded from the current eye
    std::vector<float> cpx, cpy, cpz;      // step 4: the cluster's candidate occluders
    struct Chunk {
      Eigen::Vector3d centre;  // of its sub-cell; every point within chunk_radius
      std::uint32_t begin, end;  // into cpx, cpy, cpz
    };
    std::vector<Chunk> chunks;
    double chunk_radius = 0;  // m
    std::vector<float> gx, gy, gz;     // needed vertices of the eye, gathered
    std::vector<std::uint32_t> vidx;   // their internal indices
    std::vector<VertexRec> vrec;       // their records (+ 3 padding)
    std::vector<std::uint32_t> valid;  // indices into vidx with a valid record
    std::vector<float> vu, vw;         // per valid vertex
    std::vector<std::uint32_t> vcell;  // grid cell of each valid vertex
    std::vector<OccluderRec> recs, sorted;  // records; sorted by range bucket
    std::vector<std::array<std::int16_t, 4>> rects, sorted_rects;  // their splats
    std::vector<std::uint32_t> cell_start, cell_fill;
    std::vector<float> cell_min;
    std::vector<std::uint32_t> entries;  // record indices (into sorted), per cell
    std::vector<std::uint32_t> bucket_start;
    std::vector<std::uint16_t> rec_bucket;
    std::vector<std::uint8_t> cell_has_vertex;
    std::vector<std::int32_t> integral;
  };

  // An occlusion eye and the candidates (indices into the input) that share it.
  struct EyeGroup {
    EyeF eye;
    std::vector<int> members;
  };

  void Build(const TargetState& state);
  void BuildMesh(const std::vector<Eigen::Vector3f>& mesh);
  void ProjectCandidate(const Rigid3d& world_from_camera, std::uint8_t* flags, size_t* n_in,
                        size_t* n_front) const;
  // Steps 3-6 for the eyes of one cluster. occluded_flags (optional, for a
  // cluster of one candidate) receives that candidate's per-vertex flags.
  void ScoreCluster(const std::vector<Candidate>& candidates,
                    const std::vector<const EyeGroup*>& eyes, Scratch* s,
                    std::vector<CandidateScore>* out,
                    std::vector<std::uint8_t>* occluded_flags) const;
  void GatherClusterPoints(const std::vector<const EyeGroup*>& eyes, Scratch* s) const;
  void OccludeFromEye(const EyeF& eye, Scratch* s) const;
};

void OaNbvScorer::Impl::BuildMesh(const std::vector<Eigen::Vector3f>& mesh) {
  const size_t nm = mesh.size();
  Eigen::Vector3f lo = mesh[0], hi = mesh[0];
  for (const auto& v : mesh) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  sphere_centre = (0.5f * (lo + hi)).cast<double>();
  sphere_radius = 0;
  for (const auto& v : mesh)
    sphere_radius = std::max(sphere_radius, (v.cast<double>() - sphere_centre).norm());
  // Blocks: split the vertex set at the median of its longest axis until a
  // part has at most kBlockSize vertices (ties by index: deterministic). The
  // order only affects speed: every count is a sum over the blocks.
  perm.resize(nm);
  std::iota(perm.begin(), perm.end(), 0u);
  blocks.clear();
  std::vector<std::pair<std::uint32_t, std::uint32_t>> todo = {{0u, static_cast<std::uint32_t>(nm)}};
  while (!todo.empty()) {
    const auto [b, e] = todo.back();
    todo.pop_back();
    Eigen::Vector3f blo = mesh[perm[b]], bhi = blo;
    for (std::uint32_t k = b; k < e; ++k) {
      blo = blo.cwiseMin(mesh[perm[k]]);
      bhi = bhi.cwiseMax(mesh[perm[k]]);
    }
    if (e - b <= kBlockSize) {
      Block block;
      block.centre = (0.5f * (blo + bhi)).cast<double>();
      block.radius = 0;
      for (std::uint32_t k = b; k < e; ++k)
        block.radius =
            std::max(block.radius, (mesh[perm[k]].cast<double>() - block.centre).norm());
      block.begin = b;
      block.end = e;
      blocks.push_back(block);
      continue;
    }
    int axis;
    (bhi - blo).maxCoeff(&axis);
    const std::uint32_t mid = b + (e - b) / 2;
    // A strict total order, so the two halves are unique as sets.
    std::nth_element(perm.begin() + b, perm.begin() + mid, perm.begin() + e,
                     [&](std::uint32_t i, std::uint32_t j) {
                       const float a = mesh[i](axis), c = mesh[j](axis);
                       return a < c || (a == c && i < j);
                     });
    todo.push_back({mid, e});
    todo.push_back({b, mid});
  }
  std::sort(blocks.begin(), blocks.end(),
            [](const Block& a, const Block& c) { return a.begin < c.begin; });
  vx.resize(nm);
  vy.resize(nm);
  vz.resize(nm);
  for (size_t i = 0; i < nm; ++i) {
    vx[i] = mesh[perm[i]].x();
    vy[i] = mesh[perm[i]].y();
    vz[i] = mesh[perm[i]].z();
  }
}

void OaNbvScorer::Impl::Build(const TargetState& state) {
  BuildMesh(state.mesh_vertices_in_world);

  static const std::vector<Eigen::Vector3f> kNone;
  const auto& tgt = options.occluders == OccluderSet::kAll ? state.target_points_in_world : kNone;
  const auto& bg = state.background_points_in_world;
  n_scene = tgt.size() + bg.size();
  auto point = [&](size_t i) -> const Eigen::Vector3f& {
    return i < tgt.size() ? tgt[i] : bg[i - tgt.size()];
  };
  if (n_scene == 0) {
    nx = ny = nz = 0;
    voxel_start.assign(1, 0);
    chunk_begin.assign(1, 0);
    chunk_first.assign(1, 0);
    return;
  }
  Eigen::Vector3f plo = point(0), phi = point(0);
  for (size_t i = 1; i < n_scene; ++i) {
    plo = plo.cwiseMin(point(i));
    phi = phi.cwiseMax(point(i));
  }
  grid_min = plo.cast<double>();
  const Eigen::Vector3d extent = (phi - plo).cast<double>();
  voxel = 0.15;
  for (;;) {
    nx = static_cast<int>(extent.x() / voxel) + 1;
    ny = static_cast<int>(extent.y() / voxel) + 1;
    nz = static_cast<int>(extent.z() / voxel) + 1;
    if (static_cast<double>(nx) * ny * nz <= 4e6) break;
    voxel *= 1.5;
  }
  const size_t n_cells = static_cast<size_t>(nx) * ny * nz;
  std::vector<std::uint32_t> cell_of(n_scene);
  std::vector<std::uint8_t> sub_of(n_scene);
  voxel_start.assign(n_cells + 1, 0);
  const double inv = 1.0 / voxel;
  for (size_t i = 0; i < n_scene; ++i) {
    const Eigen::Vector3f& p = point(i);
    const double t[3] = {(p.x() - grid_min.x()) * inv, (p.y() - grid_min.y()) * inv,
                         (p.z() - grid_min.z()) * inv};
    const int n[3] = {nx, ny, nz};
    int c[3], sc[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = std::min(n[a] - 1, static_cast<int>(t[a]));
      sc[a] = std::min(kSub - 1, static_cast<int>((t[a] - c[a]) * kSub));
    }
    cell_of[i] = static_cast<std::uint32_t>((static_cast<size_t>(c[2]) * ny + c[1]) * nx + c[0]);
    sub_of[i] = static_cast<std::uint8_t>((sc[2] * kSub + sc[1]) * kSub + sc[0]);
    ++voxel_start[cell_of[i] + 1];
  }
  std::partial_sum(voxel_start.begin(), voxel_start.end(), voxel_start.begin());
  // Counting sort by voxel, then by sub-cell inside each voxel, so that each
  // non-empty sub-cell is one contiguous chunk.
  std::vector<std::uint32_t> fill(voxel_start.begin(), voxel_start.end() - 1);
  std::vector<std::uint32_t> by_cell(n_scene);
  for (size_t i = 0; i < n_scene; ++i) by_cell[fill[cell_of[i]]++] = static_cast<std::uint32_t>(i);
  px.resize(n_scene);
  py.resize(n_scene);
  pz.resize(n_scene);
  chunk_begin.assign(n_cells + 1, 0);
  chunk_first.clear();
  chunk_sub.clear();
  constexpr int kSubCells = kSub * kSub * kSub;
  for (size_t cell = 0; cell < n_cells; ++cell) {
    const std::uint32_t b = voxel_start[cell], e = voxel_start[cell + 1];
    chunk_begin[cell] = static_cast<std::uint32_t>(chunk_first.size());
    if (b == e) continue;
    std::uint32_t count[kSubCells + 1] = {};
    for (std::uint32_t k = b; k < e; ++k) ++count[sub_of[by_cell[k]] + 1];
    for (int q = 0; q < kSubCells; ++q) {
      if (count[q + 1] > 0) {
        chunk_first.push_back(b + count[q]);
        chunk_sub.push_back(static_cast<std::uint8_t>(q));
      }
      count[q + 1] += count[q];
    }
    for (std::uint32_t k = b; k < e; ++k) {
      const std::uint32_t i = by_cell[k];
      const std::uint32_t dst = b + count[sub_of[i]]++;
      const Eigen::Vector3f& p = point(i);
      px[dst] = p.x();
      py[dst] = p.y();
      pz[dst] = p.z();
    }
  }
  chunk_begin[n_cells] = static_cast<std::uint32_t>(chunk_first.size());
  chunk_first.push_back(static_cast<std::uint32_t>(n_scene));  // end of the last chunk
}



void OaNbvScorer::Impl::ProjectCandidate(const Rigid3d& world_from_camera, std::uint8_t* flags,
                                         size_t* n_in, size_t* n_front) const {
  const size_t nm = vx.size();
  const Rigid3d camera_from_world = world_from_camera.inverse(Eigen::Isometry);
  const Eigen::Matrix3d R = camera_from_world.linear();
  const Eigen::Vector3d t = camera_from_world.translation();
  // Shortcut, exact: when a bounding sphere lies inside the view frustum (or
  // entirely outside it) with a margin far above float rounding, every
  // vertex in it passes (fails) ProjectVertex. First the whole mesh, then
  // block by block; only the vertices of straddling blocks are projected.
  const SphereSide side = ClassifySphere(planes, R, t, sphere_centre, sphere_radius);
  if (side == SphereSide::kInside) {
    std::fill(flags, flags + nm, std::uint8_t{1});
    *n_in = *n_front = nm;
    return;
  }
  if (side == SphereSide::kOutsideInFront || side == SphereSide::kBehind) {
    std::fill(flags, flags + nm, std::uint8_t{0});
    *n_in = 0;
    *n_front = side == SphereSide::kBehind ? 0 : nm;
    return;
  }
  const CameraF cf = MakeCameraF(camera, world_from_camera);
  size_t sum_in = 0, sum_front = 0;
  for (const Block& b : blocks) {
    const size_t n = b.end - b.begin;
    switch (ClassifySphere(planes, R, t, b.centre, b.radius)) {
      case SphereSide::kInside:
        std::fill(flags + b.begin, flags + b.end, std::uint8_t{1});
        sum_in += n;
        sum_front += n;
        continue;
      case SphereSide::kOutsideInFront:
        std::fill(flags + b.begin, flags + b.end, std::uint8_t{0});
        sum_front += n;
        continue;
      case SphereSide::kBehind:
        std::fill(flags + b.begin, flags + b.end, std::uint8_t{0});
        continue;
      case SphereSide::kStraddles:
        break;
    }
    int block_in = 0, block_front = 0;
    for (size_t i = b.begin; i < b.end; ++i) {
      int front, in;
      ProjectVertex(cf, vx[i], vy[i], vz[i], &front, &in);
      flags[i] = static_cast<std::uint8_t>(in);
      block_in += in;
      block_front += front;
    }
    sum_in += static_cast<size_t>(block_in);
    sum_front += static_cast<size_t>(block_front);
  }
  *n_in = sum_in;
  *n_front = sum_front;
}

void OaNbvScorer::Impl::ScoreCluster(const std::vector<Candidate>& candidates,
                                     const std::vector<const EyeGroup*>& eyes, Scratch* s,
                                     std::vector<CandidateScore>* out,
                                     std::vector<std::uint8_t>* occluded_flags) const {
  const size_t nm = vx.size();
  const size_t n_I = static_cast<size_t>(camera.width) * camera.height;
  size_t nk = 0;
  for (const EyeGroup* g : eyes) nk += g->members.size();

  // 3. In-image flags of every candidate of the cluster (n_in, n_front).
  s->flags.resize(nk * nm);
  s->n_in.assign(nk, 0);
  s->n_front.assign(nk, 0);
  s->any_needed.assign(nm, 0);
  size_t k = 0;
  for (const EyeGroup* g : eyes) {
    for (const int m : g->members) {
      std::uint8_t* row = s->flags.data() + k * nm;
      ProjectCandidate(candidates[m].world_from_camera, row, &s->n_in[k], &s->n_front[k]);
      std::uint8_t* any = s->any_needed.data();
      for (size_t i = 0; i < nm; ++i) any[i] |= row[i];
      ++k;
    }
  }

  // 4. The cluster's candidate occluders, shared by its eyes.
  GatherClusterPoints(eyes, s);

  // 5-6. Occlusion per eye, then n_occ of its candidates.
  s->occ.assign(nm, 0);
  k = 0;
  for (const EyeGroup* g : eyes) {
    const size_t kn = g->members.size();
    const std::uint8_t* needed = s->flags.data() + k * nm;
    if (kn > 1) {
      s->needed.assign(needed, needed + nm);
      for (size_t j = 1; j < kn; ++j) {
        const std::uint8_t* row = s->flags.data() + (k + j) * nm;
        for (size_t i = 0; i < nm; ++i) s->needed[i] |= row[i];
      }
      needed = s->needed.data();
    }
    s->vidx.clear();
    if (!s->cpx.empty()) {  // else nothing can occlude
      s->vidx.resize(nm);
      size_t nv = 0;
      for (size_t i = 0; i < nm; ++i) {
        s->vidx[nv] = static_cast<std::uint32_t>(i);
        nv += needed[i];
      }
      s->vidx.resize(nv);
      OccludeFromEye(g->eye, s);  // sets occ[i] = 1 for occluded i in vidx
    }

    for (size_t j = 0; j < kn; ++j, ++k) {
      const std::uint8_t* row = s->flags.data() + k * nm;
      size_t n_occ = 0;
      for (const std::uint32_t i : s->vidx) n_occ += row[i] & s->occ[i];
      const Candidate& c = candidates[g->members[j]];
      CandidateScore sc = ScoreFromCounts(s->n_in[k], n_occ, s->n_front[k], nm, n_I, options);
      sc.candidate_id = c.id;
      sc.reachable = c.reachable;
      (*out)[g->members[j]] = std::move(sc);
      if (occluded_flags) {
        occluded_flags->assign(nm, 0);
        for (const std::uint32_t i : s->vidx) (*occluded_flags)[perm[i]] = row[i] & s->occ[i];
      }
    }
    for (const std::uint32_t i : s->vidx) s->occ[i] = 0;
  }
}

void OaNbvScorer::Impl::GatherClusterPoints(const std::vector<const EyeGroup*>& eyes,
                                            Scratch* s) const {
  s->cpx.clear();
  s->cpy.clear();
  s->cpz.clear();
  s->chunks.clear();
  if (n_scene == 0 || eyes.empty()) return;
  const size_t nm = vx.size();
  // Bounding spheres of the needed vertices and of the eyes (double, from
  // the exact float inputs).
  float lo[3] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
                 std::numeric_limits<float>::infinity()};
  float hi[3] = {-lo[0], -lo[1], -lo[2]};
  bool any = false;
  for (size_t i = 0; i < nm; ++i) {
    if (!s->any_needed[i]) continue;
    any = true;
    lo[0] = std::min(lo[0], vx[i]);
    lo[1] = std::min(lo[1], vy[i]);
    lo[2] = std::min(lo[2], vz[i]);
    hi[0] = std::max(hi[0], vx[i]);
    hi[1] = std::max(hi[1], vy[i]);
    hi[2] = std::max(hi[2], vz[i]);
  }
  if (!any) return;
  const Eigen::Vector3d cv(0.5 * (double(lo[0]) + hi[0]), 0.5 * (double(lo[1]) + hi[1]),
                           0.5 * (double(lo[2]) + hi[2]));
  double rv = 0;
  for (size_t i = 0; i < nm; ++i)
    if (s->any_needed[i]) rv = std::max(rv, (Eigen::Vector3d(vx[i], vy[i], vz[i]) - cv).norm());
  Eigen::Vector3d elo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d ehi = -elo;
  for (const EyeGroup* g : eyes) {
    const Eigen::Vector3d e(g->eye[0], g->eye[1], g->eye[2]);
    elo = elo.cwiseMin(e);
    ehi = ehi.cwiseMax(e);
  }
  const Eigen::Vector3d ce = 0.5 * (elo + ehi);
  double re = 0;
  for (const EyeGroup* g : eyes)
    re = std::max(re, (Eigen::Vector3d(g->eye[0], g->eye[1], g->eye[2]) - ce).norm());

  if (!(fp.cmax <= 1.0f)) {  // footprints up to 60 deg and more: no cull
    s->cpx = px;
    s->cpy = py;
    s->cpz = pz;
    s->chunks.push_back({Eigen::Vector3d::Zero(), 0, static_cast<std::uint32_t>(px.size())});
    s->chunk_radius = std::numeric_limits<double>::infinity();
    return;
  }
  s->chunk_radius = 0.5 * std::sqrt(3.0) * (voxel / kSub) * (1.0 + 1e-6) + 1e-6;
  // delta (step 4) with a relative and an absolute margin far above float
  // rounding of the records (~1e-7 relative).
  const double r_max = (cv - ce).norm() + rv + re;
  const double delta =
      std::max(double(fp.s), double(fp.cmin) * r_max) * (1.0 + 1e-3) + 1e-4 * (1.0 + r_max);
  const RoundCone hull(ce, re + delta + 1e-9, cv, rv + delta + 1e-9);
  Eigen::Vector3d box_lo, box_hi;
  hull.Bounds(&box_lo, &box_hi);
  if (box_hi.x() < grid_min.x() || box_hi.y() < grid_min.y() || box_hi.z() < grid_min.z() ||
      box_lo.x() > grid_min.x() + nx * voxel || box_lo.y() > grid_min.y() + ny * voxel ||
      box_lo.z() > grid_min.z() + nz * voxel)
    return;
  auto index = [&](double x, int a, int n) {
    return std::clamp(static_cast<int>(std::floor((x - grid_min(a)) / voxel)), 0, n - 1);
  };
  const int x0 = index(box_lo.x(), 0, nx), x1 = index(box_hi.x(), 0, nx);
  const int y0 = index(box_lo.y(), 1, ny), y1 = index(box_hi.y(), 1, ny);
  const int z0 = index(box_lo.z(), 2, nz), z1 = index(box_hi.z(), 2, nz);
  // Half diagonal of a voxel, widened: points sit in their voxel up to the
  // rounding of the counting sort (and the clamp at the grid's far faces,
  // which only moves points that are on those faces).
  const double half_diag = 0.5 * std::sqrt(3.0) * voxel * (1.0 + 1e-6) + 1e-6;
  const double sub_size = voxel / kSub;
  const double sub_half_diag = 0.5 * std::sqrt(3.0) * sub_size * (1.0 + 1e-6) + 1e-6;
  for (int iz = z0; iz <= z1; ++iz) {
    for (int iy = y0; iy <= y1; ++iy) {
      for (int ix = x0; ix <= x1; ++ix) {
        const size_t cell = (static_cast<size_t>(iz) * ny + iy) * nx + ix;
        const std::uint32_t b = voxel_start[cell], end = voxel_start[cell + 1];
        if (b == end) continue;
        const Eigen::Vector3d q = grid_min + voxel * Eigen::Vector3d(ix + 0.5, iy + 0.5, iz + 0.5);
        const double dq = hull.Distance(q);
        if (dq > half_diag) continue;
        const Eigen::Vector3d corner = grid_min + voxel * Eigen::Vector3d(ix, iy, iz);
        for (std::uint32_t c = chunk_begin[cell]; c < chunk_begin[cell + 1]; ++c) {
          const int sub = chunk_sub[c];
          const Eigen::Vector3d qc =
              corner + sub_size * Eigen::Vector3d(sub % kSub + 0.5, (sub / kSub) % kSub + 0.5,
                                                  sub / (kSub * kSub) + 0.5);
          const double dc = hull.Distance(qc);
          if (dc > sub_half_diag) continue;
          const bool inside = dc <= -sub_half_diag;
          const std::uint32_t first = static_cast<std::uint32_t>(s->cpx.size());
          for (std::uint32_t j = chunk_first[c]; j < chunk_first[c + 1]; ++j) {
            if (!inside && hull.Distance(Eigen::Vector3d(px[j], py[j], pz[j])) > 0) continue;
            s->cpx.push_back(px[j]);
            s->cpy.push_back(py[j]);
            s->cpz.push_back(pz[j]);
          }
          const std::uint32_t last = static_cast<std::uint32_t>(s->cpx.size());
          if (last > first) s->chunks.push_back({qc, first, last});
        }
      }
    }
  }
}


void OaNbvScorer::Impl::OccludeFromEye(const EyeF& eye, Scratch* s) const {
  const size_t nv = s->vidx.size();
  if (nv == 0 || s->cpx.empty()) return;
  // 5a. Vertex records, 4 at a time (bit-identical to MakeVertex). Invalid
  // records (r_v < 1 mm, never occluded) get thr = -inf so every test fails.
  // Gathered coordinates, padded to a multiple of 4.
  s->gx.assign(nv + 3, 0.f);
  s->gy.assign(nv + 3, 0.f);
  s->gz.assign(nv + 3, 0.f);
  for (size_t j = 0; j < nv; ++j) {
    const std::uint32_t i = s->vidx[j];
    s->gx[j] = vx[i];
    s->gy[j] = vy[i];
    s->gz[j] = vz[i];
  }
  s->vrec.resize(nv + 3);
  constexpr float kNever = -std::numeric_limits<float>::infinity();
  for (size_t j = 0; j < nv; j += 4) {
    int ok = 0;
#if defined(__SSE2__)
    ok = MakeVertices4(&s->gx[j], &s->gy[j], &s->gz[j], eye.data(), fp, &s->vrec[j]);
#else
    for (int t = 0; t < 4; ++t)
      if (MakeVertex(s->gx[j + t], s->gy[j + t], s->gz[j + t], eye.data(), fp, &s->vrec[j + t]))
        ok |= 1 << t;
#endif
    for (int t = 0; t < 4; ++t)
      if (!((ok >> t) & 1)) s->vrec[j + t] = {0.f, 0.f, 0.f, kNever};
  }

  s->valid.clear();
  for (size_t j = 0; j < nv; ++j)
    if (s->vrec[j].thr != kNever) s->valid.push_back(static_cast<std::uint32_t>(j));
  const size_t no = s->valid.size();
  if (no == 0) return;

  // 5b. Frame around the target direction and a 2D grid over the
  // orthographic coordinates of the valid vertices.
  const Eigen::Vector3d e(eye[0], eye[1], eye[2]);
  Eigen::Vector3d e3 = sphere_centre - e;
  e3 = e3.norm() > 1e-9 ? e3.normalized() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d e1 = e3.unitOrthogonal();
  const Eigen::Vector3d e2 = e3.cross(e1);
  const float f1[3] = {float(e1.x()), float(e1.y()), float(e1.z())};
  const float f2[3] = {float(e2.x()), float(e2.y()), float(e2.z())};
  const float f3[3] = {float(e3.x()), float(e3.y()), float(e3.z())};
  double min_dot = 1.0;
  float thr_max = -std::numeric_limits<float>::infinity();
  s->vu.resize(no);
  s->vw.resize(no);
  float u0 = std::numeric_limits<float>::infinity(), u1 = -u0, w0 = u0, w1 = -u0;
  for (size_t q = 0; q < no; ++q) {
    const VertexRec& v = s->vrec[s->valid[q]];
    min_dot = std::min(min_dot, v.dx * e3.x() + v.dy * e3.y() + v.dz * e3.z());
    thr_max = std::max(thr_max, v.thr);
    const float u = v.dx * f1[0] + v.dy * f1[1] + v.dz * f1[2];
    const float w = v.dx * f2[0] + v.dy * f2[1] + v.dz * f2[2];
    s->vu[q] = u;
    s->vw[q] = w;
    u0 = std::min(u0, u);
    u1 = std::max(u1, u);
    w0 = std::min(w0, w);
    w1 = std::max(w1, w);
  }
  // Cone half-angle that holds every possible occluder direction.
  const double beta = std::acos(std::clamp(min_dot - 1e-6, -1.0, 1.0));
  const double theta_max = 2.0 * std::asin(std::min(1.0, 0.5 * fp.cmax));
  const double gamma = beta + theta_max + kAngleMargin;
  const float cos_gamma_pt = gamma >= kPi ? -2.f : static_cast<float>(std::cos(gamma));

  const double dist = std::max(1e-3, (sphere_centre - e).norm());
  const double typical =
      std::clamp(static_cast<double>(fp.s) / dist, double(fp.cmin), double(fp.cmax));
  const double ext = std::max(double(u1 - u0), double(w1 - w0));
  const float hc = static_cast<float>(std::max({2.0 * typical, ext / 256.0, 1e-6}));
  const float inv_hc = 1.0f / hc;
  auto cell_u = [&](float u) { return FloorToInt((u - u0) * inv_hc); };
  auto cell_w = [&](float w) { return FloorToInt((w - w0) * inv_hc); };
  // Same function as the lookups, so every vertex cell is in range (<= 257).
  const int gu = cell_u(u1) + 1, gw = cell_w(w1) + 1;
  // Which cells hold a valid vertex (only those are ever queried), and its
  // integral image for O(1) "any vertex in this rectangle?".
  s->cell_has_vertex.assign(static_cast<size_t>(gu) * gw, 0);
  s->vcell.resize(no);
  for (size_t q = 0; q < no; ++q) {
    s->vcell[q] = static_cast<std::uint32_t>(cell_w(s->vw[q]) * gu + cell_u(s->vu[q]));
    s->cell_has_vertex[s->vcell[q]] = 1;
  }
  s->integral.assign(static_cast<size_t>(gu + 1) * (gw + 1), 0);
  for (int cw = 0; cw < gw; ++cw)
    for (int cu = 0; cu < gu; ++cu)
      s->integral[(cw + 1) * (gu + 1) + cu + 1] =
          s->cell_has_vertex[static_cast<size_t>(cw) * gu + cu] +
          s->integral[cw * (gu + 1) + cu + 1] + s->integral[(cw + 1) * (gu + 1) + cu] -
          s->integral[cw * (gu + 1) + cu];
  auto any_vertex = [&](int a0, int a1, int c0, int c1) {  // inclusive, in range
    const auto& I = s->integral;
    const int g1 = gu + 1;
    return I[(c1 + 1) * g1 + a1 + 1] - I[c0 * g1 + a1 + 1] - I[(c1 + 1) * g1 + a0] +
               I[c0 * g1 + a0] >
           0;
  };

  // 5c. Records for the cluster's points that the valid vertices can see:
  // nearer than max(r_v - tau), inside the cone (gamma), splat rectangle
  // over a cell holding a valid vertex.
  s->recs.clear();
  s->rects.clear();
  // thr_max bounds every occluder's range; widened against rounding.
  const double L = std::max(0.0, double(thr_max)) * (1.0 + 1e-4) + 1e-4;
  const float margin = kGridMargin;
  const double rc = s->chunk_radius;
  for (const Scratch::Chunk& ch : s->chunks) {
    // Chunk cull, exact in effect: when the chunk's angular rectangle
    // (centre direction +- (asin(rc / d) + cmax + slack)) covers no cell with
    // a vertex, every record of its points would fail any_vertex() below,
    // since the rectangle holds each of their splat rectangles.
    const Eigen::Vector3d q = ch.centre - e;
    const double d = q.norm();
    if (d > rc) {
      if (d - rc >= L) continue;
      const double ang = rc / std::sqrt(d * d - rc * rc);  // tan >= the angle
      const double reach = ang + fp.cmax + 1e-4;
      const double qu = q.dot(e1) / d, qw = q.dot(e2) / d;
      int a0 = cell_u(static_cast<float>(qu - reach)), a1 = cell_u(static_cast<float>(qu + reach));
      int c0 = cell_w(static_cast<float>(qw - reach)), c1 = cell_w(static_cast<float>(qw + reach));
      if (a1 < 0 || c1 < 0 || a0 >= gu || c0 >= gw) continue;
      if (!any_vertex(std::max(a0, 0), std::min(a1, gu - 1), std::max(c0, 0), std::min(c1, gw - 1)))
        continue;
    }
    for (std::uint32_t k0 = ch.begin; k0 < ch.end; k0 += 4) {
      OccluderRec block[4];
      float chords[4];
      const std::uint32_t m = std::min<std::uint32_t>(4, ch.end - k0);
      int ok = 0;
#if defined(__SSE2__)
      if (m == 4) {
        ok = MakeOccluders4(&s->cpx[k0], &s->cpy[k0], &s->cpz[k0], eye.data(), fp, block, chords);
      } else
#endif
      {
        for (std::uint32_t t = 0; t < m; ++t)
          if (MakeOccluder(s->cpx[k0 + t], s->cpy[k0 + t], s->cpz[k0 + t], eye.data(), fp,
                           &block[t], &chords[t]))
            ok |= 1 << t;
      }
      for (std::uint32_t t = 0; t < m; ++t) {
        if (!((ok >> t) & 1)) continue;
        const OccluderRec& o = block[t];
        const float chord = chords[t];
        if (!(o.range < thr_max)) continue;
        const float d3 = o.dx * f3[0] + o.dy * f3[1] + o.dz * f3[2];
        if (d3 < cos_gamma_pt) continue;
        const float u = o.dx * f1[0] + o.dy * f1[1] + o.dz * f1[2];
        const float w = o.dx * f2[0] + o.dy * f2[1] + o.dz * f2[2];
        const float rad = chord + margin;
        int a0 = cell_u(u - rad), a1 = cell_u(u + rad);
        int c0 = cell_w(w - rad), c1 = cell_w(w + rad);
        if (a1 < 0 || c1 < 0 || a0 >= gu || c0 >= gw) continue;
        a0 = std::max(a0, 0);
        c0 = std::max(c0, 0);
        a1 = std::min(a1, gu - 1);
        c1 = std::min(c1, gw - 1);
        if (!any_vertex(a0, a1, c0, c1)) continue;
        s->recs.push_back(o);
        s->rects.push_back({static_cast<std::int16_t>(a0), static_cast<std::int16_t>(a1),
                            static_cast<std::int16_t>(c0), static_cast<std::int16_t>(c1)});
      }
    }
  }
  const size_t nr = s->recs.size();
  if (nr == 0) return;
  // 5d. Records in order of range buckets of width bw (counting sort), so
  // each cell's list is sorted by bucket and a query can stop early.
  constexpr int kBuckets = 512;
  const float bw = static_cast<float>(L) / kBuckets;
  const float inv_bw = 1.0f / bw;
  s->bucket_start.assign(kBuckets + 1, 0);
  s->rec_bucket.resize(nr);
  for (size_t j = 0; j < nr; ++j) {
    const int b = std::min(kBuckets - 1, static_cast<int>(s->recs[j].range * inv_bw));
    s->rec_bucket[j] = static_cast<std::uint16_t>(b);
    ++s->bucket_start[b + 1];
  }
  std::partial_sum(s->bucket_start.begin(), s->bucket_start.end(), s->bucket_start.begin());
  s->sorted.resize(nr);
  s->sorted_rects.resize(nr);
  for (size_t j = 0; j < nr; ++j) {
    const std::uint32_t to = s->bucket_start[s->rec_bucket[j]]++;
    s->sorted[to] = s->recs[j];
    s->sorted_rects[to] = s->rects[j];
  }
  // 5e. Splats into the cells that hold a valid vertex (counting sort, in
  // record order, so each cell's list is ascending); per-cell minimum range.
  const size_t n_cells = static_cast<size_t>(gu) * gw;
  s->cell_start.assign(n_cells + 1, 0);
  s->cell_min.assign(n_cells, std::numeric_limits<float>::infinity());
  for (size_t j = 0; j < nr; ++j) {
    const auto& rc = s->sorted_rects[j];
    const float range = s->sorted[j].range;
    for (int cw = rc[2]; cw <= rc[3]; ++cw) {
      for (int cu = rc[0]; cu <= rc[1]; ++cu) {
        const size_t cell = static_cast<size_t>(cw) * gu + cu;
        if (!s->cell_has_vertex[cell]) continue;
        ++s->cell_start[cell + 1];
        s->cell_min[cell] = std::min(s->cell_min[cell], range);
      }
    }
  }
  std::partial_sum(s->cell_start.begin(), s->cell_start.end(), s->cell_start.begin());
  s->cell_fill.assign(s->cell_start.begin(), s->cell_start.end() - 1);
  s->entries.resize(s->cell_start.back());
  for (size_t j = 0; j < nr; ++j) {
    const auto& rc = s->sorted_rects[j];
    for (int cw = rc[2]; cw <= rc[3]; ++cw)
      for (int cu = rc[0]; cu <= rc[1]; ++cu) {
        const size_t cell = static_cast<size_t>(cw) * gu + cu;
        if (s->cell_has_vertex[cell])
          s->entries[s->cell_fill[cell]++] = static_cast<std::uint32_t>(j);
      }
  }

  // 6. Occlusion of each valid vertex: reject at once when no record in its
  // cell is near enough, else Occludes() over the cell's list. Entries are
  // sorted by range bucket: once one is 2 buckets beyond thr, every later
  // one is at least a full bucket beyond it.
  const OccluderRec* recs = s->sorted.data();
  for (size_t q = 0; q < no; ++q) {
    const std::uint32_t j = s->valid[q];
    const VertexRec& v = s->vrec[j];
    const size_t cell = s->vcell[q];
    if (!(s->cell_min[cell] < v.thr)) continue;
    const std::uint32_t* p = s->entries.data() + s->cell_start[cell];
    const std::uint32_t* end = s->entries.data() + s->cell_start[cell + 1];
    const float stop = v.thr + 2.0f * bw;
    for (; p != end && recs[*p].range < stop; ++p) {
      if (Occludes(recs[*p], v)) {
        const std::uint32_t i = s->vidx[j];
        s->occ[i] = 1;
        break;
      }
    }
  }
}

OaNbvScorer::OaNbvScorer(const TargetState& state, const PinholeCamera& camera,
                         const EvaluatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  ValidateState(state, camera, options);
  impl_->camera = camera;
  impl_->options = options;
  impl_->fp = MakeFootprint(options, camera);
  impl_->planes = FrustumPlanes(camera);
  impl_->Build(state);
}

OaNbvScorer::~OaNbvScorer() = default;
OaNbvScorer::OaNbvScorer(OaNbvScorer&&) noexcept = default;
OaNbvScorer& OaNbvScorer::operator=(OaNbvScorer&&) noexcept = default;

EvaluationResult OaNbvScorer::Score(const std::vector<Candidate>& candidates) const {
  ValidateCandidates(candidates);
  const Impl& m = *impl_;
  EvaluationResult r;
  r.n_m = m.vx.size();
  r.n_I = static_cast<size_t>(m.camera.width) * m.camera.height;
  r.n_scene = m.n_scene;
  r.scores.resize(candidates.size());

  // Step 2: candidates grouped by their occlusion eye (bitwise equal float
  // triples), in order of first appearance.
  std::vector<EyeF> eyes(candidates.size());
  for (size_t i = 0; i < candidates.size(); ++i) eyes[i] = EyeOf(candidates[i], m.options.eye);
  std::vector<int> order(candidates.size());
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) {
    std::array<std::uint32_t, 3> k;
    std::memcpy(k.data(), eyes[i].data(), sizeof(k));
    return k;
  };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return key(a) < key(b); });
  std::vector<Impl::EyeGroup> groups;
  for (size_t i = 0; i < order.size(); ++i) {
    if (i == 0 || key(order[i]) != key(order[i - 1])) groups.push_back({eyes[order[i]], {}});
    groups.back().members.push_back(order[i]);
  }
  r.n_eyes = groups.size();

  // Clusters: the eyes of one base position (generator, position_index of
  // their first candidate), kept together only when they lie within
  // kMaxClusterRadius of their centre (else one cluster per eye).
  std::vector<int> gorder(groups.size());
  std::iota(gorder.begin(), gorder.end(), 0);
  auto gkey = [&](int g) {
    const Candidate& c = candidates[groups[g].members[0]];
    return std::make_pair(static_cast<int>(c.generator), c.position_index);
  };
  std::stable_sort(gorder.begin(), gorder.end(),
                   [&](int a, int b) { return gkey(a) < gkey(b); });
  std::vector<std::vector<const Impl::EyeGroup*>> clusters;
  for (size_t i = 0; i < gorder.size();) {
    size_t j = i + 1;
    while (j < gorder.size() && gkey(gorder[j]) == gkey(gorder[i])) ++j;
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
    Eigen::Vector3d hi = -lo;
    for (size_t t = i; t < j; ++t) {
      const EyeF& e = groups[gorder[t]].eye;
      lo = lo.cwiseMin(Eigen::Vector3d(e[0], e[1], e[2]));
      hi = hi.cwiseMax(Eigen::Vector3d(e[0], e[1], e[2]));
    }
    if (0.5 * (hi - lo).norm() <= kMaxClusterRadius) {
      clusters.emplace_back();
      for (size_t t = i; t < j; ++t) clusters.back().push_back(&groups[gorder[t]]);
    } else {
      for (size_t t = i; t < j; ++t) clusters.push_back({&groups[gorder[t]]});
    }
    i = j;
  }

  std::atomic<size_t> next{0};
  auto worker = [&]() {
    Impl::Scratch scratch;
    for (size_t c; (c = next.fetch_add(1)) < clusters.size();)
      m.ScoreCluster(candidates, clusters[c], &scratch, &r.scores, nullptr);
  };
  const int n_threads = static_cast<int>(
      std::min<size_t>(m.options.num_threads, std::max<size_t>(1, clusters.size())));
  std::vector<std::thread> threads;
  for (int t = 1; t < n_threads; ++t) threads.emplace_back(worker);
  worker();
  for (auto& t : threads) t.join();
  Finalize(candidates, &r);
  return r;
}

std::vector<std::uint8_t> OaNbvScorer::OccludedFlags(const Candidate& candidate) const {
  const std::vector<Candidate> one = {candidate};
  ValidateCandidates(one);
  const Impl& m = *impl_;
  Impl::Scratch scratch;
  std::vector<CandidateScore> scores(1);
  const Impl::EyeGroup group{EyeOf(candidate, m.options.eye), {0}};
  std::vector<std::uint8_t> flags;
  m.ScoreCluster(one, {&group}, &scratch, &scores, &flags);
  return flags;
}

std::vector<std::uint8_t> OccludedVertexFlags(const TargetState& state, const Candidate& candidate,
                                              const PinholeCamera& camera,
                                              const EvaluatorOptions& options) {
  return OaNbvScorer(state, camera, options).OccludedFlags(candidate);
}

EvaluationResult ScoreCandidates(const TargetState& state,
                                 const std::vector<Candidate>& candidates,
                                 const PinholeCamera& camera, const EvaluatorOptions& options) {
  return OaNbvScorer(state, camera, options).Score(candidates);
}

}  // namespace oanbv

