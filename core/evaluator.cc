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
// 1. Once per scene: points into a voxel grid (counting sort).
// 2. Candidates grouped by occlusion eye; the occlusion flag of a vertex
//    depends on the eye only, so one group computes it once for all its
//    candidates (all pitches of a position in "position" mode).
// 3. Per group: project the mesh for every candidate (n_in, in-image flags);
//    occlusion is needed only for vertices inside some candidate's image.
// 4. Cull voxels to the cone from the eye around those vertices (widened by
//    the largest footprint), make occluder records for their points, and
//    splat each record into a 2D grid over the orthographic coordinates
//    (a^ . e1, a^ . e2) of a frame around the target direction e3. The map
//    a^ -> (a^ . e1, a^ . e2) is 1-Lipschitz, so |a^ - b^| <= rho_p implies
//    both coordinates differ by <= rho_p: a record splatted over
//    [coord +- (rho_p + margin)] reaches every cell holding a vertex it can
//    occlude.
// 5. Per needed vertex: reject at once when no record in its cell is near
//    enough (per-cell minimum range), else run Occludes() over the cell.
// Every prune is conservative and the final decision is Occludes(), so n_in
// and n_occ equal ReferenceScore's exactly.

struct OaNbvScorer::Impl {
  PinholeCamera camera;
  EvaluatorOptions options;
  Footprint fp;
  std::vector<float> vx, vy, vz;  // mesh, SoA
  Eigen::Vector3d sphere_centre = Eigen::Vector3d::Zero();
  size_t n_scene = 0;
  // Voxel grid of the scene.
  Eigen::Vector3d grid_min = Eigen::Vector3d::Zero();
  double voxel = 0.25;  // m
  int nx = 0, ny = 0, nz = 0;
  std::vector<std::uint32_t> voxel_start;  // nx*ny*nz + 1
  std::vector<float> px, py, pz;           // points in voxel order

  struct Scratch {
    std::vector<std::uint8_t> flags;  // group size x n_m in-image flags
    std::vector<std::uint8_t> needed, occ;
    std::vector<std::uint32_t> vidx;
    std::vector<VertexRec> vrec;
    std::vector<float> vu, vw;
    std::vector<OccluderRec> recs;
    std::vector<std::array<std::int16_t, 4>> rects;
    std::vector<std::uint32_t> cell_start, cell_fill;
    std::vector<float> cell_min;
    std::vector<OccluderRec> entries;
    std::vector<std::uint32_t> bucket_start, order;
    std::vector<std::uint16_t> rec_bucket;
    std::vector<std::uint8_t> cell_has_vertex;
    std::vector<std::int32_t> integral;
  };

  double sphere_radius = 0;  // bounding sphere of the mesh about sphere_centre, m

  enum class SphereSide { kInside, kOutsideInFront, kBehind, kStraddles };
  // Where the mesh's bounding sphere lies relative to the image frustum.
  SphereSide ClassifySphere(const Rigid3d& world_from_camera) const {
    const Eigen::Vector3d c = world_from_camera.inverse(Eigen::Isometry) * sphere_centre;
    const double m = 1e-3 + 1e-5 * c.norm();  // m; float error of a projection is ~1e-6 m
    const double r = sphere_radius + m;
    if (c.z() + r < 0) return SphereSide::kBehind;
    // Signed distances to the planes u = -0.5, u = w - 0.5, v = -0.5, v = h - 0.5
    // (positive inside), each plane through the optical centre.
    const double a0 = camera.cx + 0.5, a1 = camera.width - 0.5 - camera.cx;
    const double b0 = camera.cy + 0.5, b1 = camera.height - 0.5 - camera.cy;
    const double d[4] = {(camera.fx * c.x() + a0 * c.z()) / std::hypot(camera.fx, a0),
                         (-camera.fx * c.x() + a1 * c.z()) / std::hypot(camera.fx, a1),
                         (camera.fy * c.y() + b0 * c.z()) / std::hypot(camera.fy, b0),
                         (-camera.fy * c.y() + b1 * c.z()) / std::hypot(camera.fy, b1)};
    const bool in_front = c.z() - r > 0;
    bool inside = in_front;
    for (double di : d) {
      if (di < -r && in_front) return SphereSide::kOutsideInFront;
      inside = inside && di > r;
    }
    return inside ? SphereSide::kInside : SphereSide::kStraddles;
  }

  void Build(const TargetState& state);
  void ScoreGroup(const std::vector<Candidate>& candidates, const std::vector<int>& members,
                  const EyeF& eye, Scratch* s, std::vector<CandidateScore>* out) const;
};

void OaNbvScorer::Impl::Build(const TargetState& state) {
  const auto& mesh = state.mesh_vertices_in_world;
  vx.resize(mesh.size());
  vy.resize(mesh.size());
  vz.resize(mesh.size());
  Eigen::Vector3f lo = mesh[0], hi = mesh[0];
  for (size_t i = 0; i < mesh.size(); ++i) {
    vx[i] = mesh[i].x();
    vy[i] = mesh[i].y();
    vz[i] = mesh[i].z();
    lo = lo.cwiseMin(mesh[i]);
    hi = hi.cwiseMax(mesh[i]);
  }
  sphere_centre = (0.5f * (lo + hi)).cast<double>();
  sphere_radius = 0;
  for (const auto& v : mesh)
    sphere_radius = std::max(sphere_radius, (v.cast<double>() - sphere_centre).norm());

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
  voxel_start.assign(n_cells + 1, 0);
  const double inv = 1.0 / voxel;
  for (size_t i = 0; i < n_scene; ++i) {
    const Eigen::Vector3f& p = point(i);
    const int ix = std::min(nx - 1, static_cast<int>((p.x() - grid_min.x()) * inv));
    const int iy = std::min(ny - 1, static_cast<int>((p.y() - grid_min.y()) * inv));
    const int iz = std::min(nz - 1, static_cast<int>((p.z() - grid_min.z()) * inv));
    cell_of[i] = static_cast<std::uint32_t>((static_cast<size_t>(iz) * ny + iy) * nx + ix);
    ++voxel_start[cell_of[i] + 1];
  }
  std::partial_sum(voxel_start.begin(), voxel_start.end(), voxel_start.begin());
  std::vector<std::uint32_t> fill(voxel_start.begin(), voxel_start.end() - 1);
  px.resize(n_scene);
  py.resize(n_scene);
  pz.resize(n_scene);
  for (size_t i = 0; i < n_scene; ++i) {
    const std::uint32_t k = fill[cell_of[i]]++;
    const Eigen::Vector3f& p = point(i);
    px[k] = p.x();
    py[k] = p.y();
    pz[k] = p.z();
  }
}

void OaNbvScorer::Impl::ScoreGroup(const std::vector<Candidate>& candidates,
                                   const std::vector<int>& members, const EyeF& eye, Scratch* s,
                                   std::vector<CandidateScore>* out) const {
  const size_t nm = vx.size();
  const size_t nk = members.size();
  const size_t n_I = static_cast<size_t>(camera.width) * camera.height;

  // 3. In-image flags for every candidate of the group (n_in, n_front).
  s->flags.resize(nk * nm);
  s->needed.assign(nm, 0);
  std::vector<size_t> n_in(nk, 0), n_front(nk, 0);
  for (size_t k = 0; k < nk; ++k) {
    const Rigid3d& world_from_camera = candidates[members[k]].world_from_camera;
    std::uint8_t* flags = s->flags.data() + k * nm;
    std::uint8_t* needed = s->needed.data();
    // Shortcut, exact: when the mesh's bounding sphere lies inside the view
    // frustum with a margin far above float rounding, every vertex passes.
    const SphereSide side = ClassifySphere(world_from_camera);
    if (side == SphereSide::kInside) {
      std::fill(flags, flags + nm, std::uint8_t{1});
      std::fill(needed, needed + nm, std::uint8_t{1});
      n_in[k] = n_front[k] = nm;
      continue;
    }
    if (side == SphereSide::kOutsideInFront || side == SphereSide::kBehind) {
      std::fill(flags, flags + nm, std::uint8_t{0});
      n_in[k] = 0;
      n_front[k] = side == SphereSide::kBehind ? 0 : nm;
      continue;
    }
    const CameraF cf = MakeCameraF(camera, world_from_camera);
    int sum_in = 0, sum_front = 0;
    for (size_t i = 0; i < nm; ++i) {
      int front, in;
      ProjectVertex(cf, vx[i], vy[i], vz[i], &front, &in);
      flags[i] = static_cast<std::uint8_t>(in);
      needed[i] |= static_cast<std::uint8_t>(in);
      sum_in += in;
      sum_front += front;
    }
    n_in[k] = sum_in;
    n_front[k] = sum_front;
  }

  // Vertex records for the vertices some candidate sees.
  s->vidx.clear();
  s->vrec.clear();
  for (size_t i = 0; i < nm; ++i) {
    if (!s->needed[i]) continue;
    VertexRec vr;
    if (!MakeVertex(vx[i], vy[i], vz[i], eye.data(), fp, &vr)) continue;
    s->vidx.push_back(static_cast<std::uint32_t>(i));
    s->vrec.push_back(vr);
  }
  s->occ.assign(nm, 0);

  if (!s->vrec.empty() && n_scene > 0) {
    // 4a. Frame around the target direction.
    const Eigen::Vector3d e(eye[0], eye[1], eye[2]);
    Eigen::Vector3d e3 = sphere_centre - e;
    e3 = e3.norm() > 1e-9 ? e3.normalized() : Eigen::Vector3d::UnitX();
    Eigen::Vector3d e1 = e3.unitOrthogonal();
    Eigen::Vector3d e2 = e3.cross(e1);
    const float f1[3] = {float(e1.x()), float(e1.y()), float(e1.z())};
    const float f2[3] = {float(e2.x()), float(e2.y()), float(e2.z())};
    double min_dot = 1.0;
    float thr_max = -std::numeric_limits<float>::infinity();
    const size_t nv = s->vrec.size();
    s->vu.resize(nv);
    s->vw.resize(nv);
    float u0 = std::numeric_limits<float>::infinity(), u1 = -u0, w0 = u0, w1 = -u0;
    for (size_t j = 0; j < nv; ++j) {
      const VertexRec& v = s->vrec[j];
      min_dot = std::min(min_dot, v.dx * e3.x() + v.dy * e3.y() + v.dz * e3.z());
      thr_max = std::max(thr_max, v.thr);
      const float u = v.dx * f1[0] + v.dy * f1[1] + v.dz * f1[2];
      const float w = v.dx * f2[0] + v.dy * f2[1] + v.dz * f2[2];
      s->vu[j] = u;
      s->vw[j] = w;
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

    // 2D grid over the orthographic coordinates of the needed vertices.
    const double dist = std::max(1e-3, (sphere_centre - e).norm());
    const double typical = std::clamp(static_cast<double>(fp.s) / dist, double(fp.cmin), double(fp.cmax));
    const double ext = std::max(double(u1 - u0), double(w1 - w0));
    const float hc = static_cast<float>(std::max({2.0 * typical, ext / 256.0, 1e-6}));
    const float inv_hc = 1.0f / hc;
    auto cell_u = [&](float u) { return static_cast<int>(std::floor((u - u0) * inv_hc)); };
    auto cell_w = [&](float w) { return static_cast<int>(std::floor((w - w0) * inv_hc)); };
    // Same function as the lookups, so every vertex cell is in range (<= 257).
    const int gu = cell_u(u1) + 1, gw = cell_w(w1) + 1;
    // Which cells hold a needed vertex (only those are ever queried), and its
    // integral image for O(1) "any vertex in this rectangle?".
    s->cell_has_vertex.assign(static_cast<size_t>(gu) * gw, 0);
    for (size_t j = 0; j < nv; ++j)
      s->cell_has_vertex[static_cast<size_t>(cell_w(s->vw[j])) * gu + cell_u(s->vu[j])] = 1;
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
                 I[c0 * g1 + a0] > 0;
    };

    // 4b. Voxels that can hold an occluder: inside the cone (gamma) and the
    // ball of radius thr_max around the eye.
    s->recs.clear();
    s->rects.clear();
    // thr_max bounds every occluder's range; widened against rounding.
    const double L = std::max(0.0, double(thr_max)) * (1.0 + 1e-4) + 1e-4;
    Eigen::Vector3d box_lo, box_hi;
    for (int a = 0; a < 3; ++a) {
      double dmax = 1, dmin = -1;  // range of direction component a inside the cone
      if (gamma < kPi) {
        const double ang_pos = std::acos(std::clamp(e3(a), -1.0, 1.0));
        const double ang_neg = kPi - ang_pos;
        dmax = std::cos(std::max(0.0, ang_pos - gamma));
        dmin = -std::cos(std::max(0.0, ang_neg - gamma));
      }
      box_lo(a) = e(a) + L * std::min(0.0, dmin);
      box_hi(a) = e(a) + L * std::max(0.0, dmax);
    }
    auto vlo = [&](int a, int n) {
      return std::clamp(static_cast<int>(std::floor((box_lo(a) - grid_min(a)) / voxel)), 0, n - 1);
    };
    auto vhi = [&](int a, int n) {
      return std::clamp(static_cast<int>(std::floor((box_hi(a) - grid_min(a)) / voxel)), 0, n - 1);
    };
    const bool box_empty = box_hi.x() < grid_min.x() || box_hi.y() < grid_min.y() ||
                           box_hi.z() < grid_min.z() || box_lo.x() > grid_min.x() + nx * voxel ||
                           box_lo.y() > grid_min.y() + ny * voxel ||
                           box_lo.z() > grid_min.z() + nz * voxel;
    const double rv = 0.5 * std::sqrt(3.0) * voxel;
    const double cg = std::cos(gamma), sg = std::sin(gamma);
    const float margin = kGridMargin;
    if (!box_empty) {
      const int x0 = vlo(0, nx), x1 = vhi(0, nx), y0 = vlo(1, ny), y1 = vhi(1, ny),
                z0 = vlo(2, nz), z1 = vhi(2, nz);
      for (int iz = z0; iz <= z1; ++iz) {
        for (int iy = y0; iy <= y1; ++iy) {
          for (int ix = x0; ix <= x1; ++ix) {
            const size_t cell = (static_cast<size_t>(iz) * ny + iy) * nx + ix;
            const std::uint32_t b = voxel_start[cell], end = voxel_start[cell + 1];
            if (b == end) continue;
            const Eigen::Vector3d q =
                grid_min + voxel * Eigen::Vector3d(ix + 0.5, iy + 0.5, iz + 0.5);
            const Eigen::Vector3d wv = q - e;
            const double d = wv.norm();
            if (d > rv) {
              if (d - rv >= L) continue;
              const double sd = rv / d, cd = std::sqrt(1.0 - sd * sd);
              // angle(w, e3) <= gamma + delta, with sin(delta) = rv / d.
              const double delta = std::asin(sd);
              if (gamma + delta < kPi && wv.dot(e3) / d < cg * cd - sg * sd - 1e-9) continue;
              // Every point of the voxel has orthographic coordinates within
              // delta (chord <= angle, 1-Lipschitz map) of the voxel centre's,
              // and splats at most cmax further.
              const double qu = wv.dot(e1) / d, qw = wv.dot(e2) / d;
              const double reach = delta + fp.cmax + 1e-4;
              if (qu + reach < u0 || qu - reach > u1 || qw + reach < w0 || qw - reach > w1) continue;
            }
            for (std::uint32_t k = b; k < end; ++k) {
              OccluderRec o;
              float chord;
              if (!MakeOccluder(px[k], py[k], pz[k], eye.data(), fp, &o, &chord)) continue;
              if (!(o.range < thr_max)) continue;
              const float d3 = o.dx * float(e3.x()) + o.dy * float(e3.y()) + o.dz * float(e3.z());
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
      }
    }

    // 4c. Counting sort of the splats into cells; per-cell minimum range.
    const size_t n_cells = static_cast<size_t>(gu) * gw;
    s->cell_start.assign(n_cells + 1, 0);
    s->cell_min.assign(n_cells, std::numeric_limits<float>::infinity());
    for (size_t j = 0; j < s->recs.size(); ++j) {
      const auto& rc = s->rects[j];
      const float range = s->recs[j].range;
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
    // Records in order of range buckets of width bw, so each cell's list is
    // sorted by bucket and a query can stop early (step 5).
    constexpr int kBuckets = 512;
    const float bw = static_cast<float>(L) / kBuckets;
    const float inv_bw = 1.0f / bw;
    s->bucket_start.assign(kBuckets + 1, 0);
    s->rec_bucket.resize(s->recs.size());
    for (size_t j = 0; j < s->recs.size(); ++j) {
      const int b = std::min(kBuckets - 1, static_cast<int>(s->recs[j].range * inv_bw));
      s->rec_bucket[j] = static_cast<std::uint16_t>(b);
      ++s->bucket_start[b + 1];
    }
    std::partial_sum(s->bucket_start.begin(), s->bucket_start.end(), s->bucket_start.begin());
    s->order.resize(s->recs.size());
    for (size_t j = 0; j < s->recs.size(); ++j)
      s->order[s->bucket_start[s->rec_bucket[j]]++] = static_cast<std::uint32_t>(j);
    for (const std::uint32_t j : s->order) {
      const auto& rc = s->rects[j];
      for (int cw = rc[2]; cw <= rc[3]; ++cw)
        for (int cu = rc[0]; cu <= rc[1]; ++cu) {
          const size_t cell = static_cast<size_t>(cw) * gu + cu;
          if (s->cell_has_vertex[cell]) s->entries[s->cell_fill[cell]++] = s->recs[j];
        }
    }

    // 5. Occlusion of each needed vertex.
    for (size_t j = 0; j < nv; ++j) {
      const VertexRec& v = s->vrec[j];
      const int cu = cell_u(s->vu[j]), cw = cell_w(s->vw[j]);
      const size_t cell = static_cast<size_t>(cw) * gu + cu;
      if (!(s->cell_min[cell] < v.thr)) continue;
      const OccluderRec* p = s->entries.data() + s->cell_start[cell];
      const OccluderRec* end = s->entries.data() + s->cell_start[cell + 1];
      // Entries are sorted by range bucket: once one is 2 buckets beyond thr,
      // every later one is at least a full bucket beyond it.
      const float stop = v.thr + 2.0f * bw;
      for (; p != end && p->range < stop; ++p) {
        if (Occludes(*p, v)) {
          s->occ[s->vidx[j]] = 1;
          break;
        }
      }
    }
  }

  // 6. n_occ per candidate.
  for (size_t k = 0; k < nk; ++k) {
    const std::uint8_t* flags = s->flags.data() + k * nm;
    size_t n_occ = 0;
    for (size_t i = 0; i < nm; ++i) n_occ += flags[i] & s->occ[i];
    const Candidate& c = candidates[members[k]];
    CandidateScore sc = ScoreFromCounts(n_in[k], n_occ, n_front[k], nm, n_I, options);
    sc.candidate_id = c.id;
    sc.reachable = c.reachable;
    (*out)[members[k]] = std::move(sc);
  }
}

OaNbvScorer::OaNbvScorer(const TargetState& state, const PinholeCamera& camera,
                         const EvaluatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  ValidateState(state, camera, options);
  impl_->camera = camera;
  impl_->options = options;
  impl_->fp = MakeFootprint(options, camera);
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

  // Group candidates by their occlusion eye (bitwise equal float triples).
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
  std::vector<std::vector<int>> groups;
  for (size_t i = 0; i < order.size(); ++i) {
    if (i == 0 || key(order[i]) != key(order[i - 1])) groups.emplace_back();
    groups.back().push_back(order[i]);
  }
  r.n_eyes = groups.size();

  std::atomic<size_t> next{0};
  auto worker = [&]() {
    Impl::Scratch scratch;
    for (size_t g; (g = next.fetch_add(1)) < groups.size();)
      m.ScoreGroup(candidates, groups[g], eyes[groups[g][0]], &scratch, &r.scores);
  };
  const int n_threads =
      static_cast<int>(std::min<size_t>(m.options.num_threads, std::max<size_t>(1, groups.size())));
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
  m.ScoreGroup(one, {0}, EyeOf(candidate, m.options.eye), &scratch, &scores);
  std::vector<std::uint8_t> flags(m.vx.size());
  for (size_t i = 0; i < flags.size(); ++i) flags[i] = scratch.flags[i] & scratch.occ[i];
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
