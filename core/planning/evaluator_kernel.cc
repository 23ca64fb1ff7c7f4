// The evaluator's fast scorer: OaNbvScorer and ScoreCandidates
// (evaluator.h), which return the same n_in and n_occ as ReferenceScore
// (evaluator.cc) by pruning conservatively and deciding with the same float
// operations, 4 at a time. Everything vectorised is in this file: the SSE2
// (or SIMDe) intrinsics, the masked row helpers, the huge-page allocator of
// the scene index, the Offload hand-over between ScoreCandidates' threads,
// OaNbvScorer::Impl and the OaNbvScorer members; and CheckPoints, the SSE2
// finite check of the input validation (evaluator_internal.h). The steps are
// described below ("Fast scorer") and in docs/EVALUATOR.md, "How the fast
// scorer matches the reference".
#include "core/planning/evaluator.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <functional>
#include <limits>
#include <memory>
#include <new>
#include <numeric>
#include <string>
#include <thread>
#include <utility>
#include <vector>
// The fast scorer is written with SSE2 intrinsics, the x86-64 baseline (no
// -march is needed or used: see docs/EVALUATOR.md on bit-identical records).
// Elsewhere (aarch64: robot computers, ARM laptops) the same intrinsics come
// from SIMDe (Debian: libsimde-dev), which maps them to NEON with SSE2's
// exact results (no SIMDE_FAST_* options are set). Either way this file is
// compiled with -ffp-contract=off (core/CMakeLists.txt): a fused
// multiply-add would round differently from the reference's a * b + c.
#if defined(__SSE2__)
#include <emmintrin.h>
#elif __has_include(<simde/x86/sse2.h>)
#define SIMDE_ENABLE_NATIVE_ALIASES
#include <simde/x86/sse2.h>
#else
#error "core/planning/evaluator_kernel.cc needs SSE2 (x86-64) or SIMDe (libsimde-dev)"
#endif
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "core/geometry/error.h"
#include "core/geometry/rigid.h"
#include "core/planning/evaluator_internal.h"

namespace oanbv {

using evaluator_internal::CameraF;
using evaluator_internal::EyeF;
using evaluator_internal::EyeOf;
using evaluator_internal::Finalize;
using evaluator_internal::Footprint;
using evaluator_internal::kMinRange2;
using evaluator_internal::MakeCameraF;
using evaluator_internal::MakeFootprint;
using evaluator_internal::ProjectVertex;
using evaluator_internal::ValidateCandidates;
using evaluator_internal::ValidateState;

namespace evaluator_internal {

// Declared in evaluator_internal.h; defined here because its fast pass is SSE2.
void CheckPoints(const std::vector<Eigen::Vector3f>& pts, const char* field) {
  // Fast pass: x * 0 is 0 for finite x and NaN for NaN or +-Inf, so the sum
  // over every coordinate is 0 exactly when all are finite. Only then is the
  // slow loop (which names the first bad point) skipped.
  const float* f = reinterpret_cast<const float*>(pts.data());
  const size_t n = 3 * pts.size();
  __m128 acc = _mm_setzero_ps();
  const __m128 zero = _mm_setzero_ps();
  size_t k = 0;
  for (; k + 4 <= n; k += 4) acc = _mm_add_ps(acc, _mm_mul_ps(_mm_loadu_ps(f + k), zero));
  alignas(16) float t[4];
  _mm_store_ps(t, acc);
  float sum = t[0] + t[1] + t[2] + t[3];
  for (; k < n; ++k) sum += f[k] * 0.f;
  if (sum == 0.f) return;
  for (size_t i = 0; i < pts.size(); ++i)
    if (!pts[i].allFinite())
      throw InputError(
          "target state", field,
          "point " + std::to_string(i) + " is not finite (remove NaN/Inf points before scoring)");
}

}  // namespace evaluator_internal

namespace {

constexpr double kPi = 3.14159265358979323846;
// Slack added to every conservative bound of the fast scorer (orthographic
// units ~ rad). Float rounding in the records is ~1e-7; this is 100x that.
constexpr float kGridMargin = 1e-5f;
constexpr double kAngleMargin = 1e-3;  // rad, for the cone cull

}  // namespace

// ---------------------------------------------------------------------------
// Fast scorer.
//
// 1. Once per scene: points into a voxel grid and, inside each voxel, by
//    5 cm sub-cell (counting sorts, on 2 threads), so each non-empty
//    sub-cell is a contiguous *chunk* with a known centre; the mesh into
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
// 4. Per cluster, once for all its eyes: the chunks that can hold a point
//    occluding a needed vertex from any of its eyes. If p occludes v from e,
//    then with theta = angle(a, b): |a^ - b^| = 2 sin(theta / 2) <= rho_p, so
//    p lies at distance r_p sin(theta) <= r_p rho_p <= max(s, cmin r_v) from
//    the line e + t b^, at t = r_p cos(theta) in [0, r_v] (theta < 90 deg
//    when cmax <= 1). So p is within delta = max(s, cmin r_max) of the
//    segment [e, v], hence of the convex hull of the eyes' bounding sphere
//    and the needed blocks' bounding sphere (a round cone). Voxels, then
//    chunks, farther than delta (plus margins) from that round cone are
//    dropped.
// 5. Per eye, in a frame (e1, e2, e3) with e3 towards the mesh and 2D grids
//    over the orthographic coordinates (u, w) = (a^ . e1, a^ . e2). The map
//    is 1-Lipschitz, so |a^ - b^| <= rho_p puts both coordinates within
//    rho_p.
//    a. Per needed block, from its bounding sphere (alpha = asin(r / d)): a
//       rectangle holding its vertices' (u, w), a bound on their thresholds
//       and on their angle to e3 (blocks within 1 mm of the eye: from their
//       vertex records instead).
//    b. Level 0 has cells of ~2 footprints at the person's distance; level 1
//       (only when needed) cells as wide as the largest footprint. A record
//       whose radius rho_p + margin fits in a cell of a level can only
//       occlude vertices in its own cell or the 8 neighbours there: each
//       record is stored once, on the finest level it fits.
//    c. Chunk cull, 4 chunks at a time: a chunk is skipped when it lies
//       beyond every threshold, or its angular rectangle (centre direction +-
//       (tan of its angular radius + its largest footprint + slack)) covers
//       no block cell, or only cells whose blocks are all nearer than it.
//    d. Occluder records of the remaining chunks' points 4 at a time (SSE2,
//       bit-identical to MakeOccluder), kept when inside the cone of the
//       blocks and nearer than a block threshold around their cell;
//       counting-sorted by cell into SoA lists; per cell the minimum range
//       and its 3 x 3 minimum.
// 6. Per block: skipped (no vertex occluded) when on no level a cell of its
//    rectangle grown by one cell holds a record nearer than its threshold
//    bound. Else per vertex: its record (bit-identical to MakeVertex), its
//    cells; reject at once when no record of the 3 x 3 cells around it is
//    near enough on any level, else Occludes() over those cells' lists (own
//    cell first), 4 at a time with the same float operations in the same
//    order, stopping at the first hit.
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
    if (t > L_ * ca_) return std::sqrt((x - L_) * (x - L_) + y * y) - r2_;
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
  Eigen::Vector3d c1_ = Eigen::Vector3d::Zero(), c2_ = Eigen::Vector3d::Zero(),
                  u_ = Eigen::Vector3d::UnitX();
  double r1_ = 0, r2_ = 0, L_ = 0, sa_ = 0, ca_ = 1;
};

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

namespace {
// Writes the indices i < n with flags[i] != 0 (flags are 0 or 1), ascending,
// to out; returns their number. 8 flags at a time: runs of all-set or
// all-clear words (whole mesh blocks) cost one test.
inline size_t SetIndices(const std::uint8_t* flags, size_t n, std::uint32_t* out) {
  constexpr std::uint64_t kAll = 0x0101010101010101ull;
  size_t m = 0, i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t word;
    std::memcpy(&word, flags + i, 8);
    if (word == 0) continue;
    if (word == kAll) {
      for (int t = 0; t < 8; ++t) out[m + t] = static_cast<std::uint32_t>(i + t);
      m += 8;
      continue;
    }
    for (int t = 0; t < 8; ++t) {
      out[m] = static_cast<std::uint32_t>(i + t);
      m += flags[i + t];
    }
  }
  for (; i < n; ++i) {
    out[m] = static_cast<std::uint32_t>(i);
    m += flags[i];
  }
  return m;
}

// to[0, n) |= from[0, n), 16 bytes at a time (byte pointers may alias
// anything, which would keep the compiler from vectorising a plain loop).
inline void OrInto(std::uint8_t* to, const std::uint8_t* from, size_t n) {
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(to + i));
    const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(from + i));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(to + i), _mm_or_si128(a, b));
  }
  for (; i < n; ++i) to[i] |= from[i];
}

// Lanes j < r of 4 (r <= 0: none, r >= 4: all), as a float mask.
inline __m128 FirstLanes(int r) {
  return _mm_castsi128_ps(_mm_cmpgt_epi32(_mm_set1_epi32(r), _mm_setr_epi32(0, 1, 2, 3)));
}

// row[0, n) = max(row, v), 4 at a time (no NaNs here: max is exact). The
// last group is masked, not looped: it reads and rewrites (unchanged) up to
// 3 floats past row + n, which must exist (those arrays have 4 of padding).
inline void MaxInto(float* row, int n, float v) {
  const __m128 m = _mm_set1_ps(v);
  int i = 0;
  for (; i + 4 <= n; i += 4) _mm_storeu_ps(row + i, _mm_max_ps(_mm_loadu_ps(row + i), m));
  const __m128 x = _mm_loadu_ps(row + i), keep = FirstLanes(n - i);
  _mm_storeu_ps(row + i, _mm_or_ps(_mm_and_ps(keep, _mm_max_ps(x, m)), _mm_andnot_ps(keep, x)));
}

// min(init, row[0, n)), 4 at a time; reads up to 3 floats past row + n (the
// same padding), which do not count.
inline float MinOf(const float* row, int n, float init) {
  const __m128 inf = _mm_set1_ps(std::numeric_limits<float>::infinity());
  __m128 m = _mm_set1_ps(init);
  int i = 0;
  for (; i + 4 <= n; i += 4) m = _mm_min_ps(m, _mm_loadu_ps(row + i));
  const __m128 keep = FirstLanes(n - i);
  m = _mm_min_ps(m, _mm_or_ps(_mm_and_ps(keep, _mm_loadu_ps(row + i)), _mm_andnot_ps(keep, inf)));
  alignas(16) float t[4];
  _mm_store_ps(t, m);
  return std::min(std::min(t[0], t[1]), std::min(t[2], t[3]));
}

// Flags (bytes 0 or 1) <-> bits, 16 at a time (bit j of 16-bit word w is
// flag 16 w + j). The byte side is read and written in whole 16-byte
// groups: it must have room for n rounded up to 16.
inline void PackBits(const std::uint8_t* flags, size_t n, std::uint8_t* bits) {
  for (size_t i = 0; i < n; i += 16) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(flags + i));
    const int m = _mm_movemask_epi8(_mm_cmpgt_epi8(v, _mm_setzero_si128()));
    const int keep = n - i >= 16 ? 0xffff : (1 << (n - i)) - 1;
    const std::uint16_t w = static_cast<std::uint16_t>(m & keep);
    std::memcpy(bits + i / 8, &w, sizeof w);
  }
}
inline void UnpackBits(const std::uint8_t* bits, size_t n, std::uint8_t* flags) {
  const __m128i sel = _mm_setr_epi8(1, 2, 4, 8, 16, 32, 64, -128, 1, 2, 4, 8, 16, 32, 64, -128);
  const __m128i one = _mm_set1_epi8(1);
  for (size_t i = 0; i < n; i += 16) {
    const __m128i lo = _mm_set1_epi8(static_cast<char>(bits[i / 8]));
    const __m128i hi = _mm_set1_epi8(static_cast<char>(bits[i / 8 + 1]));
    const __m128i b = _mm_unpacklo_epi64(lo, hi);
    const __m128i f = _mm_and_si128(_mm_cmpeq_epi8(_mm_and_si128(b, sel), sel), one);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(flags + i), f);
  }
}

// Allocator for the scene index's large arrays (a 300k-point scene: ~5 MB,
// written once per index). Blocks of 1 MiB and more are 2 MiB aligned and,
// on Linux, ask for transparent huge pages, so filling a fresh index takes a
// few page faults instead of ~1,500 (measured: 6 MB mapped and touched in
// 0.75 ms instead of 1.5-1.8 ms here). Without THP it is a plain allocation.
template <class T>
struct HugeAlloc {
  using value_type = T;
  static constexpr size_t kHuge = size_t{1} << 21;
  HugeAlloc() = default;
  template <class U>
  HugeAlloc(const HugeAlloc<U>&) {}
  T* allocate(size_t n) {
    const size_t bytes = n * sizeof(T);
    if (bytes < kHuge / 2) return std::allocator<T>().allocate(n);
    const size_t rounded = (bytes + kHuge - 1) & ~(kHuge - 1);
    void* p = std::aligned_alloc(kHuge, rounded);
    if (p == nullptr) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    madvise(p, rounded, MADV_HUGEPAGE);  // advice only: failure changes nothing
#endif
    return static_cast<T*>(p);
  }
  void deallocate(T* p, size_t n) {
    if (n * sizeof(T) < kHuge / 2)
      std::allocator<T>().deallocate(p, n);
    else
      std::free(p);
  }
  template <class U>
  bool operator==(const HugeAlloc<U>&) const {
    return true;
  }
  template <class U>
  bool operator!=(const HugeAlloc<U>&) const {
    return false;
  }
};

// One task handed to a thread that is already running (ScoreCandidates'
// second thread, while this one builds the index): starting a thread here
// costs ~0.7 ms before it runs (docs/BENCHMARKS.md). The poster
// runs the task itself if nobody has taken it by the time it waits.
class Offload {
 public:
  void Post(std::function<void()> task) {
    task_ = std::move(task);
    state_.store(kPosted, std::memory_order_release);
  }
  // On the other thread: runs a posted task; false when there is none.
  bool TryRun() {
    int s = kPosted;
    if (!state_.compare_exchange_strong(s, kRunning, std::memory_order_acq_rel)) return false;
    Run();
    state_.store(kDone, std::memory_order_release);
    return true;
  }
  // On the poster: returns once the task has run; rethrows what it threw.
  void Wait() {
    int s = kPosted;
    if (state_.compare_exchange_strong(s, kRunning, std::memory_order_acq_rel)) {
      Run();
    } else {
      while (state_.load(std::memory_order_acquire) != kDone) std::this_thread::yield();
    }
    state_.store(kIdle, std::memory_order_relaxed);
    if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
  }

 private:
  void Run() {
    try {
      task_();
    } catch (...) {
      error_ = std::current_exception();
    }
  }
  enum { kIdle, kPosted, kRunning, kDone };
  std::atomic<int> state_{kIdle};
  std::function<void()> task_;
  std::exception_ptr error_;
};

// Scratch vectors only grow: resizing down and up again would zero-fill.
template <class T>
inline void Grow(std::vector<T>* v, size_t n) {
  if (v->size() < n) v->resize(std::max(n, v->size() + v->size() / 2));
}
// floor() of 4 floats with |x| < 2^31 (SSE2 has no roundps): truncate, then
// subtract 1 where truncation rounded up. Same values as FloorToInt.
inline __m128i Floor4(__m128 x) {
  const __m128i i = _mm_cvttps_epi32(x);
  const __m128 fi = _mm_cvtepi32_ps(i);
  return _mm_add_epi32(i, _mm_castps_si128(_mm_cmpgt_ps(fi, x)));  // -1 where fi > x
}
}  // namespace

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
  std::vector<std::uint32_t> block_of;  // block of each internal vertex
  Eigen::Vector3d sphere_centre = Eigen::Vector3d::Zero();
  double sphere_radius = 0;  // bounding sphere of the mesh about sphere_centre, m
  size_t n_scene = 0;
  // Voxel grid of the scene.
  Eigen::Vector3d grid_min = Eigen::Vector3d::Zero();
  double coord_scale = 0;  // largest |coordinate| of the scene's bounding box, m
  double voxel = 0.25;     // m
  int nx = 0, ny = 0, nz = 0;
  std::vector<std::uint32_t> voxel_start;  // nx*ny*nz + 1
  // Points in voxel order, then sub-cell order: x, y, z arrays of n_scene + 4
  // (padding for 4-wide loads) in one block.
  std::vector<float, HugeAlloc<float>> points;
  float* px = nullptr;
  float* py = nullptr;
  float* pz = nullptr;
  // Each voxel is split into kSub^3 sub-cells; a non-empty sub-cell is a
  // chunk: points [chunk_first[c], chunk_first[c + 1]). Voxel v holds chunks
  // [chunk_begin[v], chunk_begin[v + 1]).
  static constexpr int kSub = 3;
  std::vector<std::uint32_t> chunk_begin, chunk_first;
  std::vector<std::uint8_t> chunk_sub;  // sub-cell of each chunk in its voxel (ChunkCentre)
  // Centre of chunk c's sub-cell; ix, iy, iz: its voxel.
  Eigen::Vector3d ChunkCentre(int ix, int iy, int iz, std::uint32_t c) const {
    const int q = chunk_sub[c];
    const Eigen::Vector3d corner =
        grid_min + voxel * Eigen::Vector3d(double(ix), double(iy), double(iz));
    return corner + (voxel / kSub) * Eigen::Vector3d(q % kSub + 0.5, (q / kSub) % kSub + 0.5,
                                                     q / (kSub * kSub) + 0.5);
  }
  static constexpr double kMaxGrid = 128;  // per-eye grid: at most ~kMaxGrid cells per axis

  // Per-thread buffers, reused across clusters (no allocation once warm).
  struct Scratch {
    std::vector<std::uint8_t> flags;       // cluster candidates x n_m in-image flags
    std::vector<size_t> n_in, n_front;     // per cluster candidate
    std::vector<std::uint8_t> any_needed;  // n_m: needed by some eye of the cluster
    std::vector<std::uint8_t> needed;      // n_m: needed by the current eye
    std::vector<std::uint32_t> occ;        // occluded vertices of the current eye (internal)
    struct Chunk {
      Eigen::Vector3d centre;    // of its sub-cell; every point within chunk_radius
      std::uint32_t begin, end;  // into px, py, pz
    };
    std::vector<Chunk> chunks;                  // step 4: the cluster's candidate occluders
    std::vector<float> ccx, ccy, ccz;           // their centres in float, padded to 4
    std::vector<std::uint8_t> chunk_pass;       // per chunk: passed the eye's cull
    std::vector<std::uint32_t> cluster_blocks;  // blocks with a needed vertex
    double chunk_radius = 0;                    // m
    std::vector<float> gx, gy, gz;              // needed vertices of the eye, gathered
    std::vector<std::uint32_t> vidx;            // their internal indices: vidx[0, nv)
    size_t nv = 0;
    // Vertex records of a run of vidx (SoA; thr = kNever: within 1 mm of
    // the eye) and their orthographic coordinates.
    std::vector<float> vdx, vdy, vdz, vthr, vu, vw;
    // One level of the per-eye grid (step 5b): cell size, dimensions (vertex
    // cells gu x gw, padded pu x pw, n cells + a trash cell), per cell the
    // largest block threshold around it, the records (SoA, cell-sorted
    // lists), per cell the minimum range and its 3 x 3 minimum; the vertex
    // cells of the current block.
    struct Level {
      float h = 0, inv = 0;
      int gu = 0, gw = 0, pu = 0, pw = 0;
      size_t n = 0, nr = 0;
      std::vector<float> bthr1;
      std::vector<float> rdx, rdy, rdz, rr, rc2;
      std::vector<std::uint32_t> rcell;
      std::vector<std::uint32_t> start, fill;
      std::vector<float> cmin, nmin, tmp;
      std::vector<float> ex, ey, ez, er, ec2;
    };
    Level lv[2];
    std::vector<float> cell_thr;  // level 0: largest threshold of the blocks covering a cell
    std::vector<float> tile_thr;  // the same, maximum over tiles of 4 x 4 cells
    std::vector<std::int32_t> integral;
    // The needed vertices of one mesh block for the current eye: vidx[j0, j1),
    // their orthographic rectangle, threshold bound and grid cells.
    struct EyeBlock {
      std::uint32_t j0, j1;
      float u0, u1, w0, w1, thr;
      int a0[2], a1[2], c0[2], c1[2];  // its cells on each level
    };
    std::vector<EyeBlock> eye_blocks;
  };

  // An occlusion eye and the candidates (indices into the input) that share it.
  struct EyeGroup {
    EyeF eye;
    std::vector<int> members;
  };

  void Configure(const PinholeCamera& c, const EvaluatorOptions& o) {
    camera = c;
    options = o;
    fp = MakeFootprint(o, c);
    planes = FrustumPlanes(c);
  }
  void BuildMesh(const std::vector<Eigen::Vector3f>& mesh);
  // The scene's voxel and chunk index; with `offload`, half of the last
  // pass runs on the thread behind it.
  void BuildIndex(const TargetState& state, Offload* offload = nullptr);
  // Step 2, from the candidates alone: the eyes, their clusters (the work
  // units) and each cluster's first row in cluster order (its candidates,
  // eye by eye, are consecutive rows).
  struct Clusters {
    std::vector<EyeGroup> groups;
    std::vector<std::vector<const EyeGroup*>> list;
    std::vector<size_t> first_row;  // per cluster: its first candidate row
    size_t n_rows = 0;
  };
  Clusters MakeClusters(const std::vector<Candidate>& candidates) const;
  // Step 3 computed ahead (ScoreCandidates): every candidate's in-image
  // flags as bits, n_in and n_front, by row.
  struct Projected {
    size_t row_bytes = 0;            // (n_m + 15) / 16 * 2
    std::vector<std::uint8_t> bits;  // n_rows x row_bytes: in-image flags, in cluster order
    std::vector<size_t> n_in, n_front;
  };
  // Projects cluster c's candidates through `row` (n_m + 16 bytes of
  // scratch) into out's bits and counts.
  void ProjectCluster(const std::vector<Candidate>& candidates, const Clusters& cl, size_t c,
                      std::uint8_t* row, Projected* out) const;
  void ProjectCandidate(const Rigid3d& world_from_camera, std::uint8_t* flags, size_t* n_in,
                        size_t* n_front) const;
  // Steps 3-6 for the eyes of one cluster. occluded_flags (optional, for a
  // cluster of one candidate) receives that candidate's per-vertex flags.
  // With `ahead`, step 3 is read from its rows first_row, ... instead.
  void ScoreCluster(const std::vector<Candidate>& candidates,
                    const std::vector<const EyeGroup*>& eyes, Scratch* s,
                    std::vector<CandidateScore>* out, std::vector<std::uint8_t>* occluded_flags,
                    const Projected* ahead = nullptr, size_t first_row = 0) const;
  void GatherClusterPoints(const std::vector<const EyeGroup*>& eyes, Scratch* s) const;
  static void ChunkCentresToFloat(Scratch* s);  // s->chunks' centres into s->ccx, ccy, ccz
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
  std::vector<std::pair<std::uint32_t, std::uint32_t>> todo = {
      {0u, static_cast<std::uint32_t>(nm)}};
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
        block.radius = std::max(block.radius, (mesh[perm[k]].cast<double>() - block.centre).norm());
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
  block_of.resize(nm);
  for (size_t b = 0; b < blocks.size(); ++b)
    for (std::uint32_t k = blocks[b].begin; k < blocks[b].end; ++k)
      block_of[k] = static_cast<std::uint32_t>(b);
  vx.resize(nm);
  vy.resize(nm);
  vz.resize(nm);
  for (size_t i = 0; i < nm; ++i) {
    vx[i] = mesh[perm[i]].x();
    vy[i] = mesh[perm[i]].y();
    vz[i] = mesh[perm[i]].z();
  }
}

void OaNbvScorer::Impl::BuildIndex(const TargetState& state, Offload* offload) {
  static const std::vector<Eigen::Vector3f> kNone;
  const auto& tgt = options.occluders == OccluderSet::kAll ? state.target_points_in_world : kNone;
  const auto& bg = state.background_points_in_world;
  n_scene = tgt.size() + bg.size();
  if (n_scene == 0) {
    nx = ny = nz = 0;
    voxel_start.assign(1, 0);
    chunk_begin.assign(1, 0);
    chunk_first.assign(1, 0);
    return;
  }
  // The scene is P_tgt (with "all") then P_bg: two spans, so no loop below
  // branches per point on which array it reads. One thread: on the 2-vCPU
  // machine a second one made these memory-bound passes no faster
  // (docs/BENCHMARKS.md).
  const std::pair<const Eigen::Vector3f*, size_t> spans[2] = {{tgt.data(), tgt.size()},
                                                              {bg.data(), bg.size()}};
  auto for_each_point = [&](auto&& f) {  // f(index, point), in scene order
    size_t i = 0;
    for (const auto& [p, n] : spans)
      for (size_t k = 0; k < n; ++k, ++i) f(i, p[k]);
  };
  // Bounding box, 4 points (12 floats, 3 registers) at a time: lane j of
  // register r holds coordinate (4 r + j) mod 3.
  __m128 lo[3], hi[3];
  {
    const Eigen::Vector3f& p0 = tgt.empty() ? bg[0] : tgt[0];
    const __m128 init[3] = {_mm_setr_ps(p0.x(), p0.y(), p0.z(), p0.x()),
                            _mm_setr_ps(p0.y(), p0.z(), p0.x(), p0.y()),
                            _mm_setr_ps(p0.z(), p0.x(), p0.y(), p0.z())};
    for (int r = 0; r < 3; ++r) lo[r] = hi[r] = init[r];
    for (const auto& [p, n] : spans) {
      const float* f = reinterpret_cast<const float*>(p);
      static_assert(sizeof(Eigen::Vector3f) == 3 * sizeof(float), "packed points");
      size_t k = 0;
      for (; k + 4 <= n; k += 4, f += 12) {
        for (int r = 0; r < 3; ++r) {
          const __m128 v = _mm_loadu_ps(f + 4 * r);
          lo[r] = _mm_min_ps(lo[r], v);
          hi[r] = _mm_max_ps(hi[r], v);
        }
      }
      for (; k < n; ++k) {  // the rest into register 0, whose lanes hold x, y, z, x
        const Eigen::Vector3f& q = p[k];
        lo[0] = _mm_min_ps(lo[0], _mm_setr_ps(q.x(), q.y(), q.z(), q.x()));
        hi[0] = _mm_max_ps(hi[0], _mm_setr_ps(q.x(), q.y(), q.z(), q.x()));
      }
    }
  }
  alignas(16) float l[3][4], h[3][4];
  for (int r = 0; r < 3; ++r) {
    _mm_store_ps(l[r], lo[r]);
    _mm_store_ps(h[r], hi[r]);
  }
  Eigen::Vector3f plo, phi;
  for (int a = 0; a < 3; ++a) {
    plo(a) = std::numeric_limits<float>::infinity();
    phi(a) = -plo(a);
    for (int r = 0; r < 3; ++r)
      for (int j = 0; j < 4; ++j)
        if ((4 * r + j) % 3 == a) {
          plo(a) = std::min(plo(a), l[r][j]);
          phi(a) = std::max(phi(a), h[r][j]);
        }
  }
  grid_min = plo.cast<double>();
  coord_scale =
      std::max(plo.cast<double>().cwiseAbs().maxCoeff(), phi.cast<double>().cwiseAbs().maxCoeff());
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
  // Per point: voxel << 5 | sub-cell (n_cells <= 4e6 < 2^27, 27 sub-cells),
  // and the voxels' point counts.
  std::vector<std::uint32_t, HugeAlloc<std::uint32_t>> key_of(n_scene);
  std::vector<std::uint32_t> fill(n_cells, 0);
  {
    const double inv = 1.0 / voxel;
    const int n[3] = {nx, ny, nz};
    const double g[3] = {grid_min.x(), grid_min.y(), grid_min.z()};
    std::uint32_t* cnt = fill.data();
    std::uint32_t* key = key_of.data();
    for_each_point([&](size_t i, const Eigen::Vector3f& p) {
      const double tt[3] = {(p.x() - g[0]) * inv, (p.y() - g[1]) * inv, (p.z() - g[2]) * inv};
      int c[3], sc[3];
      for (int a = 0; a < 3; ++a) {
        c[a] = std::min(n[a] - 1, static_cast<int>(tt[a]));
        sc[a] = std::min(kSub - 1, static_cast<int>((tt[a] - c[a]) * kSub));
      }
      const std::uint32_t cell =
          static_cast<std::uint32_t>((static_cast<size_t>(c[2]) * n[1] + c[1]) * n[0] + c[0]);
      key[i] = cell << 5 | static_cast<std::uint32_t>((sc[2] * kSub + sc[1]) * kSub + sc[0]);
      ++cnt[cell];
    });
  }
  // Voxel starts; fill becomes the write positions.
  voxel_start.assign(n_cells + 1, 0);
  for (size_t c = 0; c < n_cells; ++c) {
    voxel_start[c + 1] = voxel_start[c] + fill[c];
    fill[c] = voxel_start[c];
  }
  // Coordinates and sub-cells scattered into voxel order (points keep their
  // input order inside a voxel), as 16-byte records (x, y, z, sub-cell): one
  // cache line per point instead of one per array.
  std::vector<float, HugeAlloc<float>> aos(4 * n_scene);
  {
    std::uint32_t* pos = fill.data();
    const std::uint32_t* key = key_of.data();
    float* out = aos.data();
    for_each_point([&](size_t i, const Eigen::Vector3f& p) {
      const std::uint32_t sub = key[i] & 31;
      float* o = out + 4 * static_cast<size_t>(pos[key[i] >> 5]++);
      o[0] = p.x();
      o[1] = p.y();
      o[2] = p.z();
      std::memcpy(o + 3, &sub, sizeof sub);
    });
  }
  // Then inside each voxel by sub-cell (stable), into the SoA arrays, so
  // that each non-empty sub-cell is one contiguous chunk. Padded by 4 so
  // that 4-wide loads past a chunk's end stay in bounds.
  points.assign(3 * (n_scene + 4), 0.f);
  px = points.data();
  py = px + (n_scene + 4);
  pz = py + (n_scene + 4);
  chunk_begin.assign(n_cells + 1, 0);
  chunk_first.clear();
  chunk_sub.clear();
  constexpr int kSubCells = kSub * kSub * kSub;
  // Voxels [c0, c1): their points into px, py, pz by sub-cell, their chunks
  // appended to first / subs, chunk_begin relative to first's start.
  auto sub_cells = [&](size_t c0, size_t c1, std::vector<std::uint32_t>* first,
                       std::vector<std::uint8_t>* subs) {
    const std::uint32_t n_pts = voxel_start[c1] - voxel_start[c0];
    first->reserve(first->size() + n_pts);  // at most one chunk per point
    subs->reserve(subs->size() + n_pts);
    for (size_t cell = c0; cell < c1; ++cell) {
      const std::uint32_t b = voxel_start[cell], e = voxel_start[cell + 1];
      chunk_begin[cell] = static_cast<std::uint32_t>(first->size());
      if (b == e) continue;
      const float* in = aos.data() + 4 * static_cast<size_t>(b);
      const size_t m = e - b;
      std::uint32_t cnt[kSubCells + 1] = {};
      for (size_t o = 0; o < m; ++o) {
        std::uint32_t sub;
        std::memcpy(&sub, in + 4 * o + 3, sizeof sub);
        ++cnt[sub + 1];
      }
      for (int q = 0; q < kSubCells; ++q) {
        if (cnt[q + 1] > 0) {
          first->push_back(b + cnt[q]);
          subs->push_back(static_cast<std::uint8_t>(q));
        }
        cnt[q + 1] += cnt[q];
      }
      for (size_t o = 0; o < m; ++o) {
        std::uint32_t sub;
        std::memcpy(&sub, in + 4 * o + 3, sizeof sub);
        const std::uint32_t dst = b + cnt[sub]++;
        px[dst] = in[4 * o];
        py[dst] = in[4 * o + 1];
        pz[dst] = in[4 * o + 2];
      }
    }
  };
  chunk_first.reserve(n_scene + 1);  // at most one chunk per point: no regrowth
  chunk_sub.reserve(n_scene);
  // With a second thread: it takes the voxels from the one holding the
  // median point on (disjoint ranges of px, py, pz), and its chunk lists are
  // appended to this one's.
  const size_t split = offload ? std::upper_bound(voxel_start.begin(), voxel_start.end() - 1,
                                                  static_cast<std::uint32_t>(n_scene / 2)) -
                                     voxel_start.begin()
                               : n_cells;
  if (split > 0 && split < n_cells) {
    std::vector<std::uint32_t> first1;
    std::vector<std::uint8_t> sub1;
    offload->Post([&] { sub_cells(split, n_cells, &first1, &sub1); });
    try {
      sub_cells(0, split, &chunk_first, &chunk_sub);
    } catch (...) {
      offload->Wait();  // the task uses this frame
      throw;
    }
    offload->Wait();
    const std::uint32_t shift = static_cast<std::uint32_t>(chunk_first.size());
    for (size_t cell = split; cell < n_cells; ++cell) chunk_begin[cell] += shift;
    chunk_first.insert(chunk_first.end(), first1.begin(), first1.end());
    chunk_sub.insert(chunk_sub.end(), sub1.begin(), sub1.end());
  } else {
    sub_cells(0, n_cells, &chunk_first, &chunk_sub);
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
                                     std::vector<std::uint8_t>* occluded_flags,
                                     const Projected* ahead, size_t first_row) const {
  const size_t nm = vx.size();
  const size_t n_I = static_cast<size_t>(camera.width) * camera.height;
  size_t nk = 0;
  for (const EyeGroup* g : eyes) nk += g->members.size();

  // 3. In-image flags of every candidate of the cluster (n_in, n_front),
  // unless computed ahead (then unpacked from bits).
  Grow(&s->flags, nk * nm + 16);
  s->n_in.resize(nk);
  s->n_front.resize(nk);
  if (ahead) {
    for (size_t k = 0; k < nk; ++k) {
      UnpackBits(ahead->bits.data() + (first_row + k) * ahead->row_bytes, nm,
                 s->flags.data() + k * nm);
      s->n_in[k] = ahead->n_in[first_row + k];
      s->n_front[k] = ahead->n_front[first_row + k];
    }
  } else {
    size_t k = 0;
    for (const EyeGroup* g : eyes)
      for (const int m : g->members) {
        ProjectCandidate(candidates[m].world_from_camera, s->flags.data() + k * nm, &s->n_in[k],
                         &s->n_front[k]);
        ++k;
      }
  }
  const std::uint8_t* flags = s->flags.data();
  const size_t* n_in = s->n_in.data();
  const size_t* n_front = s->n_front.data();
  s->any_needed.assign(nm, 0);
  for (size_t k = 0; k < nk; ++k) OrInto(s->any_needed.data(), flags + k * nm, nm);

  // 4. The cluster's candidate occluders, shared by its eyes.
  GatherClusterPoints(eyes, s);

  // 5-6. Occlusion per eye, then n_occ of its candidates.
  size_t k = 0;
  for (const EyeGroup* g : eyes) {
    const size_t kn = g->members.size();
    const std::uint8_t* needed = flags + k * nm;
    if (kn > 1) {
      s->needed.assign(needed, needed + nm);
      for (size_t j = 1; j < kn; ++j) {
        const std::uint8_t* row = flags + (k + j) * nm;
        OrInto(s->needed.data(), row, nm);
      }
      needed = s->needed.data();
    }
    s->nv = 0;
    s->occ.clear();
    if (!s->chunks.empty()) {  // else nothing can occlude
      Grow(&s->vidx, nm);
      s->nv = SetIndices(needed, nm, s->vidx.data());
      OccludeFromEye(g->eye, s);  // appends the occluded vertices of vidx[0, nv) to occ
    }
    const std::vector<std::uint32_t>& occ = s->occ;
    for (size_t j = 0; j < kn; ++j, ++k) {
      const std::uint8_t* row = flags + k * nm;
      // The eye's occluded vertices are needed ones: with one candidate,
      // all of them are in its image.
      size_t n_occ = occ.size();
      if (kn > 1) {
        n_occ = 0;
        for (const std::uint32_t i : occ) n_occ += row[i];
      }
      const Candidate& c = candidates[g->members[j]];
      CandidateScore sc = ScoreFromCounts(n_in[k], n_occ, n_front[k], nm, n_I, options);
      sc.candidate_id = c.id;
      sc.reachable = c.reachable;
      (*out)[g->members[j]] = std::move(sc);
      if (occluded_flags) {
        occluded_flags->assign(nm, 0);
        for (const std::uint32_t i : occ) (*occluded_flags)[perm[i]] = row[i];
      }
    }
  }
}

void OaNbvScorer::Impl::GatherClusterPoints(const std::vector<const EyeGroup*>& eyes,
                                            Scratch* s) const {
  s->chunks.clear();
  if (n_scene == 0 || eyes.empty()) return;
  // Bounding sphere of the needed vertices (from the spheres of the blocks
  // that hold one) and of the eyes, in double.
  Eigen::Vector3d blo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d bhi = -blo;
  s->cluster_blocks.clear();
  for (size_t b = 0; b < blocks.size(); ++b) {
    const Block& blk = blocks[b];
    bool any = false;
    for (std::uint32_t k = blk.begin; k < blk.end && !any; ++k) any = s->any_needed[k];
    if (!any) continue;
    s->cluster_blocks.push_back(static_cast<std::uint32_t>(b));
    blo = blo.cwiseMin((blk.centre.array() - blk.radius).matrix());
    bhi = bhi.cwiseMax((blk.centre.array() + blk.radius).matrix());
  }
  if (s->cluster_blocks.empty()) return;
  const Eigen::Vector3d cv = 0.5 * (blo + bhi);
  double rv = 0;
  for (const std::uint32_t b : s->cluster_blocks)
    rv = std::max(rv, (blocks[b].centre - cv).norm() + blocks[b].radius);
  rv = rv * (1.0 + 1e-9) + 1e-9;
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
    s->chunks.push_back({Eigen::Vector3d::Zero(), 0, static_cast<std::uint32_t>(n_scene)});
    s->chunk_radius = std::numeric_limits<double>::infinity();
    ChunkCentresToFloat(s);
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
  const double sub_half_diag = s->chunk_radius;
  // A chunk centre lies within sub_offset of its voxel's centre (2/3 of the
  // half diagonal), and the distance to the hull is 1-Lipschitz: a voxel
  // within sub_half_diag - sub_offset of the hull keeps all its chunks,
  // one farther than sub_half_diag + sub_offset none, without testing them
  // (the same chunks the test would keep; 1e-9 against rounding).
  const double sub_offset = std::sqrt(3.0) * voxel / kSub * (1.0 + 1e-9);
  for (int iz = z0; iz <= z1; ++iz) {
    for (int iy = y0; iy <= y1; ++iy) {
      for (int ix = x0; ix <= x1; ++ix) {
        const size_t cell = (static_cast<size_t>(iz) * ny + iy) * nx + ix;
        if (chunk_begin[cell] == chunk_begin[cell + 1]) continue;
        const Eigen::Vector3d q = grid_min + voxel * Eigen::Vector3d(ix + 0.5, iy + 0.5, iz + 0.5);
        const double dq = hull.Distance(q);
        if (dq > half_diag || dq - sub_offset - 1e-9 > sub_half_diag) continue;
        const bool all_in = dq <= -half_diag || dq + sub_offset + 1e-9 <= sub_half_diag;
        for (std::uint32_t c = chunk_begin[cell]; c < chunk_begin[cell + 1]; ++c) {
          const Eigen::Vector3d qc = ChunkCentre(ix, iy, iz, c);
          if (!all_in && hull.Distance(qc) > sub_half_diag) continue;
          s->chunks.push_back({qc, chunk_first[c], chunk_first[c + 1]});
        }
      }
    }
  }
  ChunkCentresToFloat(s);
}

void OaNbvScorer::Impl::ChunkCentresToFloat(Scratch* s) {
  const size_t nc = s->chunks.size(), nc4 = (nc + 3) & ~size_t{3};
  if (nc == 0) return;
  Grow(&s->ccx, nc4);
  Grow(&s->ccy, nc4);
  Grow(&s->ccz, nc4);
  for (size_t c = 0; c < nc4; ++c) {  // padded with copies of the last
    const Eigen::Vector3d& q = s->chunks[std::min(c, nc - 1)].centre;
    s->ccx[c] = static_cast<float>(q.x());
    s->ccy[c] = static_cast<float>(q.y());
    s->ccz[c] = static_cast<float>(q.z());
  }
}

void OaNbvScorer::Impl::OccludeFromEye(const EyeF& eye, Scratch* s) const {
  const size_t nv = s->nv;
  if (nv == 0 || s->chunks.empty()) return;
  constexpr float kNever = -std::numeric_limits<float>::infinity();
  const std::uint32_t* vidx = s->vidx.data();
  const Eigen::Vector3d e(eye[0], eye[1], eye[2]);
  Eigen::Vector3d e3 = sphere_centre - e;
  e3 = e3.norm() > 1e-9 ? e3.normalized() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d e1 = e3.unitOrthogonal();
  const Eigen::Vector3d e2 = e3.cross(e1);
  const float f1[3] = {float(e1.x()), float(e1.y()), float(e1.z())};
  const float f2[3] = {float(e2.x()), float(e2.y()), float(e2.z())};
  const float f3[3] = {float(e3.x()), float(e3.y()), float(e3.z())};
  const __m128 a1 = _mm_set1_ps(f1[0]), b1 = _mm_set1_ps(f1[1]), c1 = _mm_set1_ps(f1[2]);
  const __m128 a2 = _mm_set1_ps(f2[0]), b2 = _mm_set1_ps(f2[1]), c2 = _mm_set1_ps(f2[2]);
  const __m128 a3 = _mm_set1_ps(f3[0]), b3 = _mm_set1_ps(f3[1]), c3 = _mm_set1_ps(f3[2]);

  // Vertex records of vidx[j0, j1) at s->v*[0, j1 - j0) (SoA, 4 at a time,
  // the same IEEE operations in the same order as MakeVertex — sqrt, 3 true
  // divisions, r - (tau_abs + tau_rel * r) — so bit-identical), with u, w.
  // A vertex within 1 mm of the eye (never occluded) gets thr = kNever and
  // direction 0. Returns the number of valid records.
  const __m128 m_never = _mm_set1_ps(kNever);
  const __m128 m_tau_a = _mm_set1_ps(fp.tau_abs), m_tau_r = _mm_set1_ps(fp.tau_rel);
  auto vertex_records = [&](size_t j0, size_t j1) {
    const size_t n = j1 - j0, n4 = (n + 3) & ~size_t{3};
    for (std::vector<float>* v :
         {&s->gx, &s->gy, &s->gz, &s->vdx, &s->vdy, &s->vdz, &s->vthr, &s->vu, &s->vw})
      Grow(v, n4);
    float* gx = s->gx.data();
    float* gy = s->gy.data();
    float* gz = s->gz.data();
    for (size_t j = 0; j < n; ++j) {
      const std::uint32_t i = vidx[j0 + j];
      gx[j] = vx[i];
      gy[j] = vy[i];
      gz[j] = vz[i];
    }
    for (size_t j = n; j < n4; ++j) gx[j] = gy[j] = gz[j] = 0.f;
    const __m128 ex = _mm_set1_ps(eye[0]), ey = _mm_set1_ps(eye[1]), ez = _mm_set1_ps(eye[2]);
    size_t valid = 0;
    for (size_t j = 0; j < n4; j += 4) {
      const __m128 bx = _mm_sub_ps(_mm_loadu_ps(&gx[j]), ex);
      const __m128 by = _mm_sub_ps(_mm_loadu_ps(&gy[j]), ey);
      const __m128 bz = _mm_sub_ps(_mm_loadu_ps(&gz[j]), ez);
      const __m128 r2 =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(bx, bx), _mm_mul_ps(by, by)), _mm_mul_ps(bz, bz));
      const __m128 ok = _mm_cmpge_ps(r2, _mm_set1_ps(kMinRange2));
      const __m128 r = _mm_sqrt_ps(r2);
      const __m128 dx = _mm_and_ps(ok, _mm_div_ps(bx, r));
      const __m128 dy = _mm_and_ps(ok, _mm_div_ps(by, r));
      const __m128 dz = _mm_and_ps(ok, _mm_div_ps(bz, r));
      const __m128 thr = _mm_sub_ps(r, _mm_add_ps(m_tau_a, _mm_mul_ps(m_tau_r, r)));
      _mm_storeu_ps(&s->vdx[j], dx);
      _mm_storeu_ps(&s->vdy[j], dy);
      _mm_storeu_ps(&s->vdz[j], dz);
      _mm_storeu_ps(&s->vthr[j], _mm_or_ps(_mm_and_ps(ok, thr), _mm_andnot_ps(ok, m_never)));
      _mm_storeu_ps(&s->vu[j], _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, a1), _mm_mul_ps(dy, b1)),
                                          _mm_mul_ps(dz, c1)));
      _mm_storeu_ps(&s->vw[j], _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, a2), _mm_mul_ps(dy, b2)),
                                          _mm_mul_ps(dz, c2)));
      const int lanes = j + 4 > n ? (1 << (n - j)) - 1 : 15;
      valid += static_cast<size_t>(__builtin_popcount(_mm_movemask_ps(ok) & lanes));
    }
    return valid;
  };

  // 5a. The eye's needed vertices by mesh block (vidx is ascending, so each
  // block's vertices are one run). Per block, from its bounding sphere: an
  // orthographic rectangle that holds every vertex's (u, w), a bound on its
  // vertices' thresholds and on their angle to e3. A vertex within angle
  // alpha = asin(r / d) of the centre direction has |b^ - c^| <= alpha, so
  // (1-Lipschitz) u, w within alpha of the centre's; the margins hold float
  // rounding (~1e-7). Blocks whose sphere comes within 1 mm of the eye get
  // the bounds of their vertices' records instead ("exact" blocks).
  s->eye_blocks.clear();
  double cos_beta = 1.0;  // min over vertices of cos(angle to e3), bounded
  float thr_max = kNever;
  float u0 = std::numeric_limits<float>::infinity(), u1 = -u0, w0 = u0, w1 = -u0;
  const double tau_a = fp.tau_abs, tau_r = fp.tau_rel;
  for (size_t j = 0; j < nv;) {
    const std::uint32_t b = block_of[vidx[j]];
    // vidx is strictly ascending: the run is the whole rest of the block
    // when its last possible entry is the block's last vertex.
    const size_t rest = blocks[b].end - vidx[j];
    size_t j1;
    if (j + rest <= nv && vidx[j + rest - 1] == blocks[b].end - 1) {
      j1 = j + rest;
    } else {
      j1 = j + 1;
      while (j1 < nv && vidx[j1] < blocks[b].end) ++j1;
    }
    Scratch::EyeBlock eb;
    eb.j0 = static_cast<std::uint32_t>(j);
    eb.j1 = static_cast<std::uint32_t>(j1);
    const Block& blk = blocks[b];
    const Eigen::Vector3d q = blk.centre - e;
    const double d = q.norm();
    const double rb = blk.radius;
    if (d > rb + 2e-3 + 1e-5 * d) {
      const double alpha = std::asin(std::min(1.0, rb / d));
      const Eigen::Vector3d qh = q / d;
      const double uc = qh.dot(e1), wc = qh.dot(e2);
      const double m = alpha + 1e-5;
      eb.u0 = static_cast<float>(uc - m);
      eb.u1 = static_cast<float>(uc + m);
      eb.w0 = static_cast<float>(wc - m);
      eb.w1 = static_cast<float>(wc + m);
      const double t_lo = (d - rb) - (tau_a + tau_r * (d - rb));
      const double t_hi = (d + rb) - (tau_a + tau_r * (d + rb));
      eb.thr = static_cast<float>(std::max(t_lo, t_hi) + 1e-5 * (d + rb) + 1e-6);
      const double ang = std::acos(std::clamp(qh.dot(e3), -1.0, 1.0)) + alpha + 1e-6;
      cos_beta = std::min(cos_beta, ang >= kPi ? -1.0 : std::cos(ang));
    } else {
      if (vertex_records(j, j1) == 0) {  // every vertex within 1 mm of the eye: never occluded
        j = j1;
        continue;
      }
      float lo_u = std::numeric_limits<float>::infinity(), hi_u = -lo_u, lo_w = lo_u, hi_w = -lo_u;
      float thr = kNever;
      for (size_t qv = 0; qv < j1 - j; ++qv) {
        if (s->vthr[qv] == kNever) continue;  // within 1 mm of the eye
        lo_u = std::min(lo_u, s->vu[qv]);
        hi_u = std::max(hi_u, s->vu[qv]);
        lo_w = std::min(lo_w, s->vw[qv]);
        hi_w = std::max(hi_w, s->vw[qv]);
        thr = std::max(thr, s->vthr[qv]);
        const float d3 = s->vdx[qv] * f3[0] + s->vdy[qv] * f3[1] + s->vdz[qv] * f3[2];
        cos_beta = std::min(cos_beta, double(d3) - 1e-6);
      }
      eb.u0 = lo_u - 1e-5f;
      eb.u1 = hi_u + 1e-5f;
      eb.w0 = lo_w - 1e-5f;
      eb.w1 = hi_w + 1e-5f;
      eb.thr = thr;
    }
    u0 = std::min(u0, eb.u0);
    u1 = std::max(u1, eb.u1);
    w0 = std::min(w0, eb.w0);
    w1 = std::max(w1, eb.w1);
    thr_max = std::max(thr_max, eb.thr);
    s->eye_blocks.push_back(eb);
    j = j1;
  }
  if (s->eye_blocks.empty()) return;
  // Cone half-angle that holds every possible occluder direction.
  const double beta = std::acos(std::clamp(cos_beta, -1.0, 1.0));
  const double theta_max = 2.0 * std::asin(std::min(1.0, 0.5 * fp.cmax));
  const double gamma = beta + theta_max + kAngleMargin;
  const float cos_gamma_pt = gamma >= kPi ? -2.f : static_cast<float>(std::cos(gamma));

  // 5b. Grids over the orthographic coordinates, both with the origin
  // (u0, w0) and a border of one cell on every side. Level 0: cells of about
  // two typical footprints at the person's distance. A record whose splat
  // radius (chord + margin, with a relative slack far above the rounding of
  // the cell coordinates) fits in a cell can only occlude vertices in its
  // own cell or the 8 neighbours, so it is stored once, in its cell. Wider
  // ("near") records — points much nearer the eye than the person, with
  // footprints up to the clamp — go to level 1, whose cells fit the largest
  // footprint, again once each. Level 1 exists only when level 0's cells are
  // smaller than that.
  const double dist = std::max(1e-3, (sphere_centre - e).norm());
  const double typical =
      std::clamp(static_cast<double>(fp.s) / dist, double(fp.cmin), double(fp.cmax));
  const double ext = std::max(double(u1 - u0), double(w1 - w0));
  auto fits = [](double h) { return static_cast<float>((h - 1e-6) / (1.0 + 1e-3)); };
  const double h0 = std::max({2.0 * typical, ext / kMaxGrid, 1e-5});
  const float rad_small = fits(h0);
  const bool two_levels = !(double(fp.cmax) + kGridMargin <= rad_small);
  const double h1 = std::max(h0, (double(fp.cmax) + kGridMargin) * (1.0 + 1e-3) + 2e-6);
  const int n_levels = two_levels ? 2 : 1;
  for (int l = 0; l < n_levels; ++l) {
    Scratch::Level& L = s->lv[l];
    L.h = static_cast<float>(l == 0 ? h0 : h1);
    L.inv = 1.0f / L.h;
    L.gu = FloorToInt((u1 - u0) * L.inv) + 1;
    L.gw = FloorToInt((w1 - w0) * L.inv) + 1;
    L.pu = L.gu + 2;
    L.pw = L.gw + 2;
    L.n = static_cast<size_t>(L.pu) * L.pw;
    L.nr = 0;
    Grow(&L.bthr1, L.n + 1 + 4);  // + the trash cell (no record is kept there), + padding
    std::fill(L.bthr1.begin(), L.bthr1.begin() + L.n + 1, kNever);
  }
  const Scratch::Level& L0 = s->lv[0];
  const int gu = L0.gu, gw = L0.gw, pu = L0.pu;
  const float inv_hc = L0.inv;
  // Per padded cell (index (cw + 1) * pu + cu + 1): the largest threshold of
  // the blocks whose rectangle grown by one cell covers it (bthr1, per
  // level), of those whose rectangle covers it (bthr0, level 0) and the
  // integral image of "some block covers it" for the chunk cull.
  Grow(&s->cell_thr, L0.n + 4);  // + MaxInto's padding
  float* bthr0 = s->cell_thr.data();
  std::fill(bthr0, bthr0 + L0.n, kNever);
  for (Scratch::EyeBlock& eb : s->eye_blocks) {
    for (int l = 0; l < n_levels; ++l) {
      Scratch::Level& L = s->lv[l];
      eb.a0[l] = FloorToInt((eb.u0 - u0) * L.inv);
      eb.a1[l] = FloorToInt((eb.u1 - u0) * L.inv);
      eb.c0[l] = FloorToInt((eb.w0 - w0) * L.inv);
      eb.c1[l] = FloorToInt((eb.w1 - w0) * L.inv);
      for (int cw = eb.c0[l]; cw <= eb.c1[l] + 2; ++cw)
        MaxInto(L.bthr1.data() + static_cast<size_t>(cw) * L.pu + eb.a0[l], eb.a1[l] - eb.a0[l] + 3,
                eb.thr);
    }
    for (int cw = eb.c0[0]; cw <= eb.c1[0]; ++cw)
      MaxInto(bthr0 + static_cast<size_t>(cw + 1) * pu + 1 + eb.a0[0], eb.a1[0] - eb.a0[0] + 1,
              eb.thr);
  }
  Grow(&s->integral, static_cast<size_t>(gu + 1) * (gw + 1));
  std::int32_t* integral = s->integral.data();
  {
    const size_t g1 = static_cast<size_t>(gu) + 1;
    std::fill(integral, integral + g1, 0);
    for (int cw = 0; cw < gw; ++cw) {
      std::int32_t row = 0;
      integral[(cw + 1) * g1] = 0;
      const float* t = bthr0 + static_cast<size_t>(cw + 1) * pu + 1;
      for (int cu = 0; cu < gu; ++cu) {
        row += t[cu] != kNever;
        integral[(cw + 1) * g1 + cu + 1] = integral[cw * g1 + cu + 1] + row;
      }
    }
  }
  auto any_vertex = [&](int ra0, int ra1, int rc0, int rc1) {  // inclusive, in range
    const int g1 = gu + 1;
    return integral[(rc1 + 1) * g1 + ra1 + 1] - integral[rc0 * g1 + ra1 + 1] -
               integral[(rc1 + 1) * g1 + ra0] + integral[rc0 * g1 + ra0] >
           0;
  };
  // The largest block threshold over tiles of 4 x 4 cells, for "can any
  // vertex in this rectangle be farther than this chunk?".
  const int tu = (gu + 3) / 4, tw = (gw + 3) / 4;
  Grow(&s->tile_thr, static_cast<size_t>(tu) * tw);
  float* tile_thr = s->tile_thr.data();
  std::fill(tile_thr, tile_thr + static_cast<size_t>(tu) * tw, kNever);
  for (int cw = 0; cw < gw; ++cw) {
    const float* t = bthr0 + static_cast<size_t>(cw + 1) * pu + 1;
    float* o = tile_thr + static_cast<size_t>(cw / 4) * tu;
    for (int cu = 0; cu < gu; ++cu) o[cu / 4] = std::max(o[cu / 4], t[cu]);
  }
  auto max_thr = [&](int ra0, int ra1, int rc0, int rc1) {  // inclusive, in range
    float m = kNever;
    for (int b = rc0 / 4; b <= rc1 / 4; ++b)
      for (int a = ra0 / 4; a <= ra1 / 4; ++a)
        m = std::max(m, tile_thr[static_cast<size_t>(b) * tu + a]);
    return m;
  };

  // 5c. Records (SoA) for the cluster's points that some vertex can see:
  // nearer than the largest threshold, inside the cone (gamma), in a cell
  // whose neighbourhood a block with a larger threshold covers.
  // thr_max bounds every occluder's range; widened against rounding.
  const double L = std::max(0.0, double(thr_max)) * (1.0 + 1e-4) + 1e-4;
  const double rc = s->chunk_radius;
  const __m128 m_e0 = _mm_set1_ps(eye[0]), m_e1 = _mm_set1_ps(eye[1]), m_e2 = _mm_set1_ps(eye[2]);
  const __m128 m_s = _mm_set1_ps(fp.s), m_cmin = _mm_set1_ps(fp.cmin),
               m_cmax = _mm_set1_ps(fp.cmax);
  const __m128 m_one = _mm_set1_ps(1.0f), m_minr2 = _mm_set1_ps(kMinRange2);
  const __m128 m_thrmax = _mm_set1_ps(thr_max), m_cosg = _mm_set1_ps(cos_gamma_pt);
  const __m128 mu = _mm_set1_ps(u0), mw = _mm_set1_ps(w0), mi = _mm_set1_ps(inv_hc);
  const __m128 m_margin = _mm_set1_ps(kGridMargin), m_radsmall = _mm_set1_ps(rad_small);
  const __m128i m_neg1 = _mm_set1_epi32(-1), m_one_i = _mm_set1_epi32(1);
  // Padded cell of 4 (u, w) on a level, and the mask of those outside its
  // grid and border (-1 <= cu <= gu, -1 <= cw <= gw); products via 16-bit
  // halves (all values < 2^15 here).
  auto level_cells = [&](const Scratch::Level& lv, __m128 u, __m128 w, __m128i* cell) {
    const __m128 li = _mm_set1_ps(lv.inv);
    const __m128i cu = Floor4(_mm_mul_ps(_mm_sub_ps(u, mu), li));
    const __m128i cw = Floor4(_mm_mul_ps(_mm_sub_ps(w, mw), li));
    const __m128i out =
        _mm_or_si128(_mm_or_si128(_mm_cmplt_epi32(cu, m_neg1), _mm_cmplt_epi32(cw, m_neg1)),
                     _mm_or_si128(_mm_cmpgt_epi32(cu, _mm_set1_epi32(lv.gu)),
                                  _mm_cmpgt_epi32(cw, _mm_set1_epi32(lv.gw))));
    const __m128i mp = _mm_set1_epi32(lv.pu);
    const __m128i cw1 = _mm_add_epi32(cw, m_one_i);
    *cell = _mm_add_epi32(
        _mm_or_si128(_mm_mullo_epi16(cw1, mp), _mm_slli_epi32(_mm_mulhi_epu16(cw1, mp), 16)),
        _mm_add_epi32(cu, m_one_i));
    return _mm_movemask_ps(_mm_castsi128_ps(out));
  };
  auto reserve_records = [&](Scratch::Level& lv, size_t n) {
    Grow(&lv.rdx, n);
    Grow(&lv.rdy, n);
    Grow(&lv.rdz, n);
    Grow(&lv.rr, n);
    Grow(&lv.rc2, n);
    Grow(&lv.rcell, n);
  };
  // Stores the 4 lanes on a level; a lane not kept there goes to the trash
  // cell (index n), whose list is never read. Returns whether any was kept.
  const __m128 m_trash_c2 = _mm_set1_ps(-1.f);
  auto store4 = [&](Scratch::Level& lv, int lanes, __m128i cell, __m128 dx, __m128 dy, __m128 dz,
                    __m128 r, __m128 c2) {
    // Lanes not in `lanes` look up the trash cell (its threshold is -inf),
    // so they are not kept.
    const __m128i bits = _mm_set_epi32(8, 4, 2, 1);
    const __m128i in = _mm_cmpeq_epi32(_mm_and_si128(_mm_set1_epi32(lanes), bits), bits);
    const __m128i trash = _mm_set1_epi32(static_cast<std::int32_t>(lv.n));
    const __m128i safe = _mm_or_si128(_mm_and_si128(in, cell), _mm_andnot_si128(in, trash));
    alignas(16) std::int32_t tcell[4];
    _mm_store_si128(reinterpret_cast<__m128i*>(tcell), safe);
    const float* bt = lv.bthr1.data();
    const __m128 thr = _mm_set_ps(bt[tcell[3]], bt[tcell[2]], bt[tcell[1]], bt[tcell[0]]);
    const __m128i keep = _mm_castps_si128(_mm_cmplt_ps(r, thr));
    if (!_mm_movemask_ps(_mm_castsi128_ps(keep))) return;
    _mm_storeu_si128(reinterpret_cast<__m128i*>(&lv.rcell[lv.nr]),
                     _mm_or_si128(_mm_and_si128(keep, safe), _mm_andnot_si128(keep, trash)));
    _mm_storeu_ps(&lv.rdx[lv.nr], dx);
    _mm_storeu_ps(&lv.rdy[lv.nr], dy);
    _mm_storeu_ps(&lv.rdz[lv.nr], dz);
    _mm_storeu_ps(&lv.rr[lv.nr], r);
    // A lane not kept (a point within 1 mm of the eye, a lane past a chunk's
    // end, which may be the arrays' zero padding) lands in the trash cell
    // with chord^2 = -1: it never occludes, even when a scan that runs past
    // its cells reads it (step 6).
    _mm_storeu_ps(&lv.rc2[lv.nr], _mm_or_ps(_mm_and_ps(_mm_castsi128_ps(keep), c2),
                                            _mm_andnot_ps(_mm_castsi128_ps(keep), m_trash_c2)));
    lv.nr += 4;
  };
  // Chunk cull, exact in effect, 4 chunks at a time in float: a chunk is
  // skipped when its nearest possible point is beyond every threshold, or
  // when its angular rectangle (centre direction +- (tan of its angular
  // radius + its largest footprint + slack)) covers no cell of a block, or
  // only cells whose blocks are all nearer than the chunk — every record of
  // its points would then fail the tests below. The centres are the double
  // centres rounded to float, held by widening the radius (also for scenes
  // far from the origin, e.g. in map coordinates).
  const size_t nc = s->chunks.size();
  Grow(&s->chunk_pass, nc + 4);
  {
    // Rounding a centre to float moves it by up to half an ulp of its
    // largest coordinate (2^-24 relative): 4 ulps of slack, plus 20 µm.
    const float rcf = static_cast<float>(rc * (1.0 + 1e-4) + 2e-5 + 2.4e-7 * coord_scale);
    const __m128 m_rc = _mm_set1_ps(rcf), m_rc2 = _mm_set1_ps(rcf * rcf);
    const __m128 m_L = _mm_set1_ps(static_cast<float>(L));
    const __m128 m_slack = _mm_set1_ps(1e-4f);
    for (size_t c = 0; c < nc; c += 4) {
      const __m128 qx = _mm_sub_ps(_mm_loadu_ps(&s->ccx[c]), m_e0);
      const __m128 qy = _mm_sub_ps(_mm_loadu_ps(&s->ccy[c]), m_e1);
      const __m128 qz = _mm_sub_ps(_mm_loadu_ps(&s->ccz[c]), m_e2);
      const __m128 d2 =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(qx, qx), _mm_mul_ps(qy, qy)), _mm_mul_ps(qz, qz));
      const __m128 d = _mm_sqrt_ps(d2);
      // Chunks around the eye (d <= rc) always pass.
      const __m128 around = _mm_cmple_ps(d, m_rc);
      const __m128 near_ok = _mm_cmplt_ps(_mm_sub_ps(d, m_rc), m_L);
      const __m128 inv_d = _mm_div_ps(m_one, d);
      const __m128 ang =
          _mm_div_ps(m_rc, _mm_sqrt_ps(_mm_max_ps(_mm_sub_ps(d2, m_rc2), _mm_set1_ps(1e-30f))));
      // Clamped: a reach of 4 already covers every orthographic coordinate,
      // and the cell arithmetic must stay far inside the int range.
      // The chunk's largest footprint: its points are at range >= d - rc,
      // and the chord s / r is clamped to [cmin, cmax] (widened like the rest).
      const __m128 dmin = _mm_max_ps(_mm_sub_ps(d, m_rc), _mm_set1_ps(1e-6f));
      const __m128 chord_max = _mm_min_ps(
          _mm_max_ps(_mm_mul_ps(_mm_div_ps(m_s, dmin), _mm_set1_ps(1.0f + 1e-5f)), m_cmin), m_cmax);
      const __m128 reach =
          _mm_add_ps(_mm_add_ps(_mm_min_ps(ang, _mm_set1_ps(4.f)), chord_max), m_slack);
      const __m128 qu = _mm_mul_ps(
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(qx, a1), _mm_mul_ps(qy, b1)), _mm_mul_ps(qz, c1)),
          inv_d);
      const __m128 qw = _mm_mul_ps(
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(qx, a2), _mm_mul_ps(qy, b2)), _mm_mul_ps(qz, c2)),
          inv_d);
      const __m128i ra0 = Floor4(_mm_mul_ps(_mm_sub_ps(_mm_sub_ps(qu, reach), mu), mi));
      const __m128i ra1 = Floor4(_mm_mul_ps(_mm_sub_ps(_mm_add_ps(qu, reach), mu), mi));
      const __m128i rb0 = Floor4(_mm_mul_ps(_mm_sub_ps(_mm_sub_ps(qw, reach), mw), mi));
      const __m128i rb1 = Floor4(_mm_mul_ps(_mm_sub_ps(_mm_add_ps(qw, reach), mw), mi));
      const int n4 = static_cast<int>(std::min<size_t>(4, nc - c));
      const int m_around = _mm_movemask_ps(around);
      const int m_near = _mm_movemask_ps(near_ok);
      alignas(16) float tnear[4];
      _mm_store_ps(tnear, _mm_sub_ps(d, m_rc));
      alignas(16) std::int32_t t0[4], t1[4], t2[4], t3[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(t0), ra0);
      _mm_store_si128(reinterpret_cast<__m128i*>(t1), ra1);
      _mm_store_si128(reinterpret_cast<__m128i*>(t2), rb0);
      _mm_store_si128(reinterpret_cast<__m128i*>(t3), rb1);
      for (int t = 0; t < n4; ++t) {
        bool pass;
        if ((m_around >> t) & 1) {
          pass = true;
        } else if (!((m_near >> t) & 1)) {
          pass = false;
        } else if (t1[t] < 0 || t3[t] < 0 || t0[t] >= gu || t2[t] >= gw) {
          pass = false;
        } else {
          const int ra = std::max(t0[t], 0), rb = std::min(t1[t], gu - 1);
          const int ca = std::max(t2[t], 0), cb = std::min(t3[t], gw - 1);
          // Beyond every vertex it could reach (same slack as L): skipped.
          pass = any_vertex(ra, rb, ca, cb) &&
                 double(tnear[t]) < double(max_thr(ra, rb, ca, cb)) * (1.0 + 1e-4) + 1e-4;
        }
        s->chunk_pass[c + t] = pass;
      }
    }
  }
  for (size_t ci = 0; ci < nc; ++ci) {
    if (!s->chunk_pass[ci]) continue;
    const Scratch::Chunk& ch = s->chunks[ci];
    for (int l = 0; l < n_levels; ++l)
      reserve_records(s->lv[l], s->lv[l].nr + (ch.end - ch.begin) + 4);
    for (std::uint32_t k0 = ch.begin; k0 < ch.end; k0 += 4) {
      // Lanes past the chunk's end read the next points (the arrays are
      // padded) and are masked off.
      const std::uint32_t m = std::min<std::uint32_t>(4, ch.end - k0);
      const __m128 ax = _mm_sub_ps(_mm_loadu_ps(&px[k0]), m_e0);
      const __m128 ay = _mm_sub_ps(_mm_loadu_ps(&py[k0]), m_e1);
      const __m128 az = _mm_sub_ps(_mm_loadu_ps(&pz[k0]), m_e2);
      const __m128 r2 =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(ax, ax), _mm_mul_ps(ay, ay)), _mm_mul_ps(az, az));
      int ok = _mm_movemask_ps(_mm_cmpge_ps(r2, m_minr2)) & ((1 << m) - 1);
      if (!ok) continue;
      // MakeOccluder's operations in its order: r, 1 / r, a * (1 / r), clamp.
      const __m128 r = _mm_sqrt_ps(r2);
      const __m128 inv = _mm_div_ps(m_one, r);
      const __m128 dx = _mm_mul_ps(ax, inv), dy = _mm_mul_ps(ay, inv), dz = _mm_mul_ps(az, inv);
      const __m128 d3 =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, a3), _mm_mul_ps(dy, b3)), _mm_mul_ps(dz, c3));
      ok &= _mm_movemask_ps(_mm_and_ps(_mm_cmplt_ps(r, m_thrmax), _mm_cmpge_ps(d3, m_cosg)));
      if (!ok) continue;
      const __m128 chord = _mm_min_ps(_mm_max_ps(_mm_mul_ps(m_s, inv), m_cmin), m_cmax);
      const __m128 chord2 = _mm_mul_ps(chord, chord);
      const __m128 u =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, a1), _mm_mul_ps(dy, b1)), _mm_mul_ps(dz, c1));
      const __m128 w =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, a2), _mm_mul_ps(dy, b2)), _mm_mul_ps(dz, c2));
      const int big =
          two_levels ? _mm_movemask_ps(_mm_cmpgt_ps(_mm_add_ps(chord, m_margin), m_radsmall)) & ok
                     : 0;
      __m128i cell;
      const int small = ok & ~big;
      if (small) {
        const int out = level_cells(s->lv[0], u, w, &cell);
        if (small & ~out) store4(s->lv[0], small & ~out, cell, dx, dy, dz, r, chord2);
      }
      if (big) {
        const int out = level_cells(s->lv[1], u, w, &cell);
        if (big & ~out) store4(s->lv[1], big & ~out, cell, dx, dy, dz, r, chord2);
      }
    }
  }

  // 5d. Per level: records sorted by cell (counting sort) into SoA lists;
  // per cell the minimum range, then over the 3 x 3 cells around it.
  bool any_record = false;
  for (int l = 0; l < n_levels; ++l) {
    Scratch::Level& lv = s->lv[l];
    const size_t n = lv.n, nr = lv.nr;
    Grow(&lv.start, n + 2);
    Grow(&lv.cmin, n + 1 + 4);  // + MinOf's padding
    std::uint32_t* start = lv.start.data();
    float* cmin = lv.cmin.data();
    std::fill(start, start + n + 2, 0u);
    std::fill(cmin, cmin + n + 1, std::numeric_limits<float>::infinity());
    for (size_t j = 0; j < nr; ++j) {
      const std::uint32_t c = lv.rcell[j];
      ++start[c + 1];
      cmin[c] = std::min(cmin[c], lv.rr[j]);
    }
    for (size_t c = 0; c <= n; ++c) start[c + 1] += start[c];
    any_record |= start[n] > 0;  // records kept in real cells
    const size_t ne = start[n + 1];
    Grow(&lv.fill, n + 1);
    std::copy(start, start + n + 1, lv.fill.data());
    Grow(&lv.ex, ne + 3);
    Grow(&lv.ey, ne + 3);
    Grow(&lv.ez, ne + 3);
    Grow(&lv.er, ne + 3);
    Grow(&lv.ec2, ne + 3);
    for (size_t j = 0; j < nr; ++j) {
      const std::uint32_t to = lv.fill[lv.rcell[j]]++;
      lv.ex[to] = lv.rdx[j];
      lv.ey[to] = lv.rdy[j];
      lv.ez[to] = lv.rdz[j];
      lv.er[to] = lv.rr[j];
      lv.ec2[to] = lv.rc2[j];
    }
    for (size_t t = ne; t < ne + 3; ++t) {  // padding lanes never occlude
      lv.ex[t] = lv.ey[t] = lv.ez[t] = 0.f;
      lv.er[t] = std::numeric_limits<float>::infinity();
      lv.ec2[t] = -1.f;
    }
    // Separable 3 x 3 minimum (the border cells, which hold no vertex, get
    // only their inner neighbours).
    Grow(&lv.nmin, n);
    Grow(&lv.tmp, n);
    const int lpu = lv.pu, lpw = lv.pw;
    float* rowm = lv.tmp.data();
    for (int cw = 0; cw < lpw; ++cw) {
      const float* rr = cmin + static_cast<size_t>(cw) * lpu;
      float* o = rowm + static_cast<size_t>(cw) * lpu;
      o[0] = std::min(rr[0], rr[1]);
      for (int cu = 1; cu + 1 < lpu; ++cu) o[cu] = std::min({rr[cu - 1], rr[cu], rr[cu + 1]});
      o[lpu - 1] = std::min(rr[lpu - 2], rr[lpu - 1]);
    }
    for (int cw = 0; cw < lpw; ++cw) {
      const float* up = rowm + static_cast<size_t>(std::max(cw - 1, 0)) * lpu;
      const float* mid = rowm + static_cast<size_t>(cw) * lpu;
      const float* dn = rowm + static_cast<size_t>(std::min(cw + 1, lpw - 1)) * lpu;
      float* o = lv.nmin.data() + static_cast<size_t>(cw) * lpu;
      for (int cu = 0; cu < lpu; ++cu) o[cu] = std::min({up[cu], mid[cu], dn[cu]});
    }
  }
  if (!any_record) return;

  // 6. Per block: when on no level a cell of its rectangle grown by one cell
  // holds a record nearer than the block's threshold bound, none of its
  // vertices is occluded (a record can only hide vertices in the 3 x 3 cells
  // around its own on its level). Otherwise per vertex: its record
  // (bit-identical to MakeVertex) and cells; reject at once when no record
  // in the 3 x 3 cells around it is near enough on any level, else
  // Occludes() over those cells' lists (own cell and its right neighbour,
  // the left one, then the rows above and below; level 0, then level 1), 4
  // records at a time with the same float operations in the same order,
  // stopping at the first hit.
  // Scans cells [c0, c1) of level lv for a record that hides (mdx, mdy, mdz,
  // thr). The last group of 4 may run up to 3 records past the run, unmasked:
  // those belong to later cells of this level (real occluder records of this
  // eye, so a hit there is a true hit), to the trash cell (made harmless
  // in store4: chord^2 = -1) or to the padding (never occludes).
  auto scan = [](const Scratch::Level& lv, std::uint32_t c0, std::uint32_t c1, __m128 mdx,
                 __m128 mdy, __m128 mdz, __m128 mthr) {
    const std::uint32_t b = lv.start[c0], end = lv.start[c1];
    for (std::uint32_t p = b; p < end; p += 4) {
      const __m128 ex = _mm_sub_ps(_mm_loadu_ps(&lv.ex[p]), mdx);
      const __m128 ey = _mm_sub_ps(_mm_loadu_ps(&lv.ey[p]), mdy);
      const __m128 ez = _mm_sub_ps(_mm_loadu_ps(&lv.ez[p]), mdz);
      const __m128 d2 =
          _mm_add_ps(_mm_add_ps(_mm_mul_ps(ex, ex), _mm_mul_ps(ey, ey)), _mm_mul_ps(ez, ez));
      const __m128 mm = _mm_and_ps(_mm_cmplt_ps(_mm_loadu_ps(&lv.er[p]), mthr),
                                   _mm_cmple_ps(d2, _mm_loadu_ps(&lv.ec2[p])));
      if (_mm_movemask_ps(mm)) return true;
    }
    return false;
  };
  auto scan3x3 = [&](const Scratch::Level& lv, std::uint32_t c, __m128 mdx, __m128 mdy, __m128 mdz,
                     __m128 mthr) {
    const std::uint32_t p = static_cast<std::uint32_t>(lv.pu);
    return scan(lv, c, c + 2, mdx, mdy, mdz, mthr) || scan(lv, c - 1, c, mdx, mdy, mdz, mthr) ||
           scan(lv, c - p - 1, c - p + 2, mdx, mdy, mdz, mthr) ||
           scan(lv, c + p - 1, c + p + 2, mdx, mdy, mdz, mthr);
  };
  for (const Scratch::EyeBlock& eb : s->eye_blocks) {
    float bmin = std::numeric_limits<float>::infinity();
    for (int l = 0; l < n_levels; ++l) {
      const Scratch::Level& lv = s->lv[l];
      for (int cw = eb.c0[l]; cw <= eb.c1[l] + 2; ++cw)
        bmin = MinOf(lv.cmin.data() + static_cast<size_t>(cw) * lv.pu + eb.a0[l],
                     eb.a1[l] - eb.a0[l] + 3, bmin);
    }
    if (!(bmin < eb.thr)) continue;
    if (vertex_records(eb.j0, eb.j1) == 0) continue;
    const size_t n = eb.j1 - eb.j0;
    // 4 vertices at a time: their cells on each level (an invalid record's
    // direction 0 may fall outside the grid: it reads cell 0, and its
    // threshold kNever is never "near") and which of them have a record
    // near enough in the 3 x 3 cells around.
    const __m128i m_cell0 = _mm_setzero_si128();
    for (size_t q = 0; q < n; q += 4) {
      const __m128 u = _mm_loadu_ps(&s->vu[q]), w = _mm_loadu_ps(&s->vw[q]);
      const __m128 thr = _mm_loadu_ps(&s->vthr[q]);
      alignas(16) std::int32_t c[2][4];
      int near[2] = {0, 0};
      for (int l = 0; l < n_levels; ++l) {
        const Scratch::Level& lv = s->lv[l];
        __m128i cell;
        const int out = level_cells(lv, u, w, &cell);
        const __m128i bits = _mm_set_epi32(8, 4, 2, 1);
        const __m128i outv = _mm_cmpeq_epi32(_mm_and_si128(_mm_set1_epi32(out), bits), bits);
        cell = _mm_or_si128(_mm_andnot_si128(outv, cell), _mm_and_si128(outv, m_cell0));
        _mm_store_si128(reinterpret_cast<__m128i*>(c[l]), cell);
        const float* nm = lv.nmin.data();
        const __m128 nmin = _mm_set_ps(nm[c[l][3]], nm[c[l][2]], nm[c[l][1]], nm[c[l][0]]);
        near[l] = _mm_movemask_ps(_mm_cmplt_ps(nmin, thr));
      }
      int todo = (near[0] | near[1]) & (q + 4 > n ? (1 << (n - q)) - 1 : 15);
      while (todo) {
        const int t = __builtin_ctz(todo);
        todo &= todo - 1;
        const size_t qv = q + t;
        const __m128 mthr = _mm_set1_ps(s->vthr[qv]);
        const __m128 mdx = _mm_set1_ps(s->vdx[qv]), mdy = _mm_set1_ps(s->vdy[qv]),
                     mdz = _mm_set1_ps(s->vdz[qv]);
        const bool hit =
            (((near[0] >> t) & 1) && scan3x3(s->lv[0], c[0][t], mdx, mdy, mdz, mthr)) ||
            (((near[1] >> t) & 1) && scan3x3(s->lv[1], c[1][t], mdx, mdy, mdz, mthr));
        if (hit) s->occ.push_back(vidx[eb.j0 + qv]);
      }
    }
  }
}

OaNbvScorer::OaNbvScorer(const TargetState& state, const PinholeCamera& camera,
                         const EvaluatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  ValidateState(state, camera, options);
  impl_->Configure(camera, options);
  impl_->BuildMesh(state.mesh_vertices_in_world);
  impl_->BuildIndex(state);
}

OaNbvScorer::~OaNbvScorer() = default;
OaNbvScorer::OaNbvScorer(OaNbvScorer&&) noexcept = default;
OaNbvScorer& OaNbvScorer::operator=(OaNbvScorer&&) noexcept = default;

OaNbvScorer::Impl::Clusters OaNbvScorer::Impl::MakeClusters(
    const std::vector<Candidate>& candidates) const {
  Clusters out;
  // Step 2: candidates grouped by their occlusion eye (bitwise equal float
  // triples), in order of first appearance.
  std::vector<EyeF> eyes(candidates.size());
  for (size_t i = 0; i < candidates.size(); ++i) eyes[i] = EyeOf(candidates[i], options.eye);
  std::vector<int> order(candidates.size());
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) {
    std::array<std::uint32_t, 3> k;
    std::memcpy(k.data(), eyes[i].data(), sizeof(k));
    return k;
  };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return key(a) < key(b); });
  std::vector<EyeGroup>& groups = out.groups;
  for (size_t i = 0; i < order.size(); ++i) {
    if (i == 0 || key(order[i]) != key(order[i - 1])) groups.push_back({eyes[order[i]], {}});
    groups.back().members.push_back(order[i]);
  }

  // Clusters: the eyes of one base position (generator, position_index of
  // their first candidate), kept together only when they lie within
  // kMaxClusterRadius of their centre (else one cluster per eye).
  std::vector<int> gorder(groups.size());
  std::iota(gorder.begin(), gorder.end(), 0);
  auto gkey = [&](int g) {
    const Candidate& c = candidates[groups[g].members[0]];
    return std::make_pair(static_cast<int>(c.generator), c.position_index);
  };
  std::stable_sort(gorder.begin(), gorder.end(), [&](int a, int b) { return gkey(a) < gkey(b); });
  std::vector<std::vector<const EyeGroup*>>& clusters = out.list;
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
  for (const auto& cl : clusters) {
    out.first_row.push_back(out.n_rows);
    for (const EyeGroup* g : cl) out.n_rows += g->members.size();
  }
  return out;
}

void OaNbvScorer::Impl::ProjectCluster(const std::vector<Candidate>& candidates, const Clusters& cl,
                                       size_t c, std::uint8_t* row, Projected* out) const {
  const size_t nm = vx.size();
  size_t k = cl.first_row[c];
  for (const EyeGroup* g : cl.list[c])
    for (const int m : g->members) {
      ProjectCandidate(candidates[m].world_from_camera, row, &out->n_in[k], &out->n_front[k]);
      PackBits(row, nm, out->bits.data() + k * out->row_bytes);
      ++k;
    }
}

namespace {

EvaluationResult EmptyResult(size_t n_m, const PinholeCamera& camera, size_t n_scene,
                             size_t n_candidates, size_t n_eyes) {
  EvaluationResult r;
  r.n_m = n_m;
  r.n_I = static_cast<size_t>(camera.width) * camera.height;
  r.n_scene = n_scene;
  r.n_eyes = n_eyes;
  r.scores.resize(n_candidates);
  return r;
}

int ThreadCount(const EvaluatorOptions& o, size_t n_clusters) {
  return static_cast<int>(std::min<size_t>(o.num_threads, std::max<size_t>(1, n_clusters)));
}

}  // namespace

EvaluationResult OaNbvScorer::Score(const std::vector<Candidate>& candidates,
                                    const CancelToken* cancel) const {
  ValidateCandidates(candidates);
  const Impl& m = *impl_;
  const Impl::Clusters cl = m.MakeClusters(candidates);
  EvaluationResult r =
      EmptyResult(m.vx.size(), m.camera, m.n_scene, candidates.size(), cl.groups.size());
  std::atomic<size_t> next{0};
  auto worker = [&]() {
    Impl::Scratch scratch;
    for (size_t c; !IsCancelled(cancel) && (c = next.fetch_add(1)) < cl.list.size();)
      m.ScoreCluster(candidates, cl.list[c], &scratch, &r.scores, nullptr);
  };
  const int n_threads = ThreadCount(m.options, cl.list.size());
  std::vector<std::thread> threads;
  for (int t = 1; t < n_threads; ++t) threads.emplace_back(worker);
  worker();
  for (auto& t : threads) t.join();
  ThrowIfCancelled(cancel);
  Finalize(candidates, m.options.min_in_frame, &r);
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

// One index, one candidate list: the same result as
// OaNbvScorer(state, camera, options).Score(candidates), but with 2 or more
// threads the mesh blocks and the projection of every candidate (step 3)
// are made on a second thread while this one builds the scene index, which
// is memory-bound (docs/BENCHMARKS.md); that thread also takes
// half of the index's last pass, then scores clusters as usual. The flags computed ahead are kept
// as bits (candidates x n_m / 8 bytes); very large candidate lists take the plain path.
EvaluationResult ScoreCandidates(const TargetState& state, const std::vector<Candidate>& candidates,
                                 const PinholeCamera& camera, const EvaluatorOptions& options,
                                 const CancelToken* cancel) {
  constexpr double kMaxAheadBytes = 8.0 * 64 * 1024 * 1024;  // in bits: 64 MiB
  if (options.num_threads < 2 || candidates.empty() ||
      double(candidates.size()) * double(state.mesh_vertices_in_world.size()) > kMaxAheadBytes)
    return OaNbvScorer(state, camera, options).Score(candidates, cancel);
  ValidateState(state, camera, options);
  ValidateCandidates(candidates);
  using Impl = OaNbvScorer::Impl;
  Impl m;
  m.Configure(camera, options);
  const size_t nm = state.mesh_vertices_in_world.size();
  const Impl::Clusters cl = m.MakeClusters(candidates);
  Impl::Projected pr;
  pr.row_bytes = (nm + 15) / 16 * 2;
  pr.bits.resize(cl.n_rows * pr.row_bytes);
  pr.n_in.resize(cl.n_rows);
  pr.n_front.resize(cl.n_rows);

  EvaluationResult r;
  std::atomic<size_t> projected{0};  // clusters whose flags are ready
  std::atomic<bool> index_ready{false}, stop{false};
  std::atomic<size_t> next{0};
  auto score_clusters = [&]() {
    Impl::Scratch scratch;
    // A cancelled projection stops short: its waiters leave with it.
    for (size_t c; !IsCancelled(cancel) && (c = next.fetch_add(1)) < cl.list.size();) {
      while (projected.load(std::memory_order_acquire) <= c) {
        if (IsCancelled(cancel)) return;
        std::this_thread::yield();
      }
      m.ScoreCluster(candidates, cl.list[c], &scratch, &r.scores, nullptr, &pr, cl.first_row[c]);
    }
  };
  Offload offload;
  std::thread ahead([&]() {
    m.BuildMesh(state.mesh_vertices_in_world);
    std::vector<std::uint8_t> row(nm + 16);
    for (size_t c = 0; c < cl.list.size() && !IsCancelled(cancel); ++c) {
      offload.TryRun();  // the index's work first: it is the longer path
      m.ProjectCluster(candidates, cl, c, row.data(), &pr);
      projected.store(c + 1, std::memory_order_release);
    }
    while (!index_ready.load(std::memory_order_acquire)) {
      if (stop.load(std::memory_order_acquire)) return;
      if (!offload.TryRun()) std::this_thread::yield();
    }
    score_clusters();
  });
  try {
    m.BuildIndex(state, &offload);
    r = EmptyResult(nm, camera, m.n_scene, candidates.size(), cl.groups.size());
  } catch (...) {
    stop.store(true, std::memory_order_release);
    ahead.join();
    throw;
  }
  index_ready.store(true, std::memory_order_release);
  std::vector<std::thread> more;
  for (int t = 2; t < ThreadCount(options, cl.list.size()); ++t) more.emplace_back(score_clusters);
  score_clusters();
  ahead.join();
  for (auto& t : more) t.join();
  ThrowIfCancelled(cancel);
  Finalize(candidates, options.min_in_frame, &r);
  return r;
}

}  // namespace oanbv
