// OA-NBV viewpoint evaluator (paper Sec. III-B "Viewpoint evaluator",
// Eq. 2-3). docs/EVALUATOR.md is the long form.
//
// For candidate i with camera pose world_from_camera:
//   n_m    = number of mesh vertices,  n_I = width * height pixels,
//   n_in   = vertices v with z > 0 in the camera and InImage(K v),
//   n_occ  = vertices counted in n_in that are occluded (definition below),
//   S_v = n_in / n_m,  S_a = n_in / n_I,  S_o = 1 - n_occ / n_in      Eq. (3)
//   S_total = w_v S_v + w_a S_a + w_o S_o                              Eq. (2)
// n_in = 0 gives S_v = S_a = S_o = S_total = 0 and a reason.
//
// Occlusion (one definition; ReferenceScore implements it literally, the
// fast scorer returns identical n_in and n_occ). All arithmetic in float.
// Let e be the occlusion eye of the candidate (options.eye: its optical
// centre, or the pitch-0 camera centre of its base position). For a vertex v
// and a scene point p in P_tgt u P_bg:
//   b = v - e, r_v = |b|;   a = p - e, r_p = |a|;   unit directions b^, a^.
//   Point footprint: rho_p = clamp(s / r_p, r_min_px / f, r_max_px / f), a
//     chord on the unit sphere of view directions (= 2 sin(angle / 2), the
//     angle for these small values): the metric radius s seen from range
//     r_p, and about rho_p * f pixels near the image centre, f = fx.
//   Depth tolerance: tau(r_v) = tau_abs + tau_rel * r_v.
//   p occludes v  <=>  r_p < r_v - tau(r_v)  and  |a^ - b^|^2 <= rho_p^2.
//   v is occluded iff some p occludes it. Points with r_p < 1 mm (at the
//   eye) and vertices with r_v < 1 mm are ignored (never occlude / never
//   occluded). Range, not optical depth, is compared, so the test is the same
//   for every orientation of a camera at e: it depends on pitch only through
//   which vertices are inside the image.
// An empty scene is valid input: nothing occludes, S_o = 1 whenever n_in > 0.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry/camera.h"
#include "core/geometry/cancel.h"
#include "core/perception/target_state.h"
#include "core/planning/candidates.h"

namespace oanbv {

enum class ScorerKind { kOaNbv };
const char* ToString(ScorerKind kind);  // "oanbv"
bool FromString(const std::string& name, ScorerKind* kind);

// Where occlusion is judged from.
enum class OcclusionEye {
  kCamera,    // "camera": the candidate's optical centre (exact geometry)
  kPosition,  // "position": Candidate::position_eye_in_world, shared by the
              // pitches of one base position (faster, approximate when the
              // mount offset moves the camera with pitch)
};
const char* ToString(OcclusionEye eye);
bool FromString(const std::string& name, OcclusionEye* eye);

// Which scene points can hide a mesh vertex.
//  all        — P_tgt ∪ P_bg, the paper's wording ("transform the scene points
//               (P_tgt and P_bg) ... depth test"). The person's own observed
//               front surface then hides the far side of the mesh from most
//               candidates, so an unobstructed full view scores S_o ~ 0.5
//               while a view that crops the observed part out of the frame
//               scores S_o = 1 (measured on a simulated capture: the top 12
//               candidates all cropped the person, S_v ~ 0.4, S_o = 1).
//  background — P_bg only: S_o measures occlusion by the environment, which
//               is what the paper says S_o is for ("penalizes views where the
//               target is blocked by scene geometry"). Default; `all` is kept
//               for reproducing the paper literally (docs/EVALUATOR.md).
enum class OccluderSet { kBackground, kAll };
const char* ToString(OccluderSet set);  // "background" | "all"
bool FromString(const std::string& name, OccluderSet* set);

// The paper's Eq. (2) weights (Sec. IV-B), the defaults everywhere: plan,
// serve, bench, the operator page (which reads them from the plan).
inline constexpr double kDefaultWv = 0.03, kDefaultWa = 0.14, kDefaultWo = 0.83;

struct EvaluatorOptions {
  // Eq. (2) weights: finite, >= 0, w_v + w_a + w_o = 1 within 1e-6.
  double w_v = kDefaultWv, w_a = kDefaultWa, w_o = kDefaultWo;
  // s: metric footprint radius of a scene point, m (about half to one cloud
  // spacing; 2 cm covers a 5 mm depth-camera cloud at 3 m with overlap).
  double point_radius = 0.02;
  // Footprint clamp in pixels (via f = fx): 0.5 <= min <= max <= 64.
  double min_footprint_px = 0.5, max_footprint_px = 8.0;
  // Depth tolerance tau = tau_abs + tau_rel * r_v: a point must be this much
  // nearer than the vertex to hide it, so P_tgt on the body surface next to
  // a vertex never occludes it. m, and a fraction of range; both >= 0.
  double tau_abs = 0.05, tau_rel = 0.01;
  OcclusionEye eye = OcclusionEye::kCamera;
  int num_threads = 2;                               // fast scorer worker threads, 1..64
  OccluderSet occluders = OccluderSet::kBackground;  // see OccluderSet
  // Smallest S_v (share of the mesh inside the image) for a candidate to
  // be i*; 0 = the paper. Eq. 3's S_o = 1 - n_occ / n_in is a share of the
  // in-image vertices, so a view that crops the occluded part away, or
  // shows a hand at the image border, scores S_o = 1; with w_o = 0.83 it
  // then beats a full view with S_o = 0.95 (docs/EVALUATOR.md, "In-frame
  // floor"). Scores are unchanged; candidates below the floor are ranked
  // after the eligible ones and carry the reason. In [0, 1].
  double min_in_frame = 0.0;

  bool IsValid(std::string* error) const;
};

// One line for reports: which eye and which points the occlusion test used,
// with its footprint and tolerance, e.g. "camera eye (each candidate's
// optical centre), background points (P_bg); s = 0.020 m, tau = 0.050 m +
// 1.0 % of range".
std::string DescribeOcclusionTest(const EvaluatorOptions& options);

// The reason a visible candidate below EvaluatorOptions::min_in_frame
// carries, e.g. "only 2 % of the body in frame (< 25 %): not recommended".
std::string InFrameReason(double S_v, double min_in_frame);

struct CandidateScore {
  int candidate_id = 0;
  bool reachable = true;                    // copied from the candidate
  size_t n_in = 0, n_occ = 0, n_front = 0;  // n_front: vertices with z > 0
  double S_v = 0, S_a = 0, S_o = 0, S_total = 0;
  // Empty, or why the score is what it is ("target behind the camera",
  // "target outside the image", "target fully occluded").
  std::string reason;
};

struct EvaluationResult {
  std::vector<CandidateScore> scores;  // one per candidate, input order
  // i* = argmax S_total (Eq. 2) over reachable candidates with n_in > 0,
  // ties to the lowest index; -1 when there is none. Index into `scores`.
  int best = -1;
  size_t n_m = 0, n_I = 0, n_scene = 0;
  size_t n_eyes = 0;  // distinct occlusion eyes (fast scorer work units)
  std::string message;
};

// Eq. (2)-(3) from counts (shared by every scorer).
CandidateScore ScoreFromCounts(size_t n_in, size_t n_occ, size_t n_front, size_t n_m, size_t n_I,
                               const EvaluatorOptions& options);

// Fast scorer. Builds a spatial index of the scene once (constructor), then
// scores candidate lists. Throws InputError on invalid state (empty mesh,
// non-finite coordinates), camera or options; Score throws on candidates
// whose world_from_camera is not rigid or eye is not finite.
class OaNbvScorer {
 public:
  OaNbvScorer(const TargetState& state, const PinholeCamera& camera,
              const EvaluatorOptions& options);
  ~OaNbvScorer();
  OaNbvScorer(OaNbvScorer&&) noexcept;
  OaNbvScorer& operator=(OaNbvScorer&&) noexcept;

  // Polls `cancel` (core/geometry/cancel.h) after each base position's
  // candidates and throws Cancelled.
  EvaluationResult Score(const std::vector<Candidate>& candidates,
                         const CancelToken* cancel = nullptr) const;
  // One flag per mesh vertex: 1 iff the vertex is counted in n_occ for this
  // candidate (inside the image and occluded). Sum of flags == n_occ.
  std::vector<std::uint8_t> OccludedFlags(const Candidate& candidate) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  friend EvaluationResult ScoreCandidates(const TargetState&, const std::vector<Candidate>&,
                                          const PinholeCamera&, const EvaluatorOptions&,
                                          const CancelToken*);
};

// OaNbvScorer(state, camera, options).Score(candidates, cancel), the same
// result; with 2 or more threads the mesh projection overlaps the index build.
EvaluationResult ScoreCandidates(const TargetState& state, const std::vector<Candidate>& candidates,
                                 const PinholeCamera& camera, const EvaluatorOptions& options,
                                 const CancelToken* cancel = nullptr);

// OaNbvScorer(state, camera, options).OccludedFlags(candidate), e.g. to
// colour the occluded vertices in a preview.
std::vector<std::uint8_t> OccludedVertexFlags(const TargetState& state, const Candidate& candidate,
                                              const PinholeCamera& camera,
                                              const EvaluatorOptions& options);

// One flag per point: 1 iff it is in front of a camera at world_from_camera
// and projects inside the image, the in-image test of n_in (same float
// arithmetic), e.g. for points that are not mesh vertices.
std::vector<std::uint8_t> InImageFlags(const std::vector<Eigen::Vector3f>& points_in_world,
                                       const PinholeCamera& camera,
                                       const Rigid3d& world_from_camera);

// The definition above, plainly: for every candidate, every in-image vertex
// is tested against every scene point. O(candidates x n_in x points); for
// tests and as the oracle. Same validation and result as ScoreCandidates.
EvaluationResult ReferenceScore(const TargetState& state, const std::vector<Candidate>& candidates,
                                const PinholeCamera& camera, const EvaluatorOptions& options);

}  // namespace oanbv
