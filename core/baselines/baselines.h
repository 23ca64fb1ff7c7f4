// Next-best-view scorers on one candidate interface (paper Sec. IV
// "Baselines"). docs/BASELINES.md is the long form: how each
// baseline follows its paper and where it departs.
//
// Every method takes the same inputs — the TargetState of one observation
// (M_aligned, P_tgt, P_bg in world), where that observation was taken from,
// the candidate list and the camera — and returns one gain per candidate and
// the index it selects. Only reachable candidates are ever selected (the
// generators decide reachability), so the methods "differ only in their
// scoring functions" as in the paper.
//
//   oanbv       Eq. (2)-(3), core/planning/evaluator.h; gain = S_total; argmax over
//               reachable candidates with n_in > 0.
//   volumetric  Aleotti et al. 2014: an OctoMap occupancy tree built from the
//               observation (every scene point inserted as a ray from the
//               sensor origin); gain = expected information of the unknown
//               voxels (p = 0.5, H = 1 bit each) inside the target region
//               (axis-aligned box around M_aligned, plus a margin) met by
//               rays cast from the candidate through a subsampled pixel grid,
//               each ray stopping at the first occupied voxel. Unique voxels
//               per candidate. argmax.
//   prednbv     Dhami et al. 2023: the target's partial cloud is completed
//               into a predicted full cloud (here: M_aligned's vertices, the
//               learned completion cannot run; or the partial cloud mirrored
//               about the mesh's vertical symmetry plane); gain = number of
//               predicted points not yet observed (no P_tgt point within
//               observed_radius) that are visible from the candidate after
//               hidden-point removal (Katz et al. 2007, CGAL convex hull) and
//               project inside the image. Selection as Pred-NBV: maximise the
//               gain traded against the control effort (distance from the
//               current camera): U = IG / IG_max - lambda * d / d_max.
//   random      a seeded uniform choice among the reachable candidates.
//
// Same inputs and seed -> same gains and choice.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/camera.h"
#include "core/perception/target_state.h"
#include "core/planning/candidates.h"
#include "core/planning/evaluator.h"

namespace oanbv {

// The scorer families of the benchmark (ScorerKind in core/planning/evaluator.h names
// only the production scorer; this enum covers the baselines too).
enum class NbvMethod { kOaNbv, kVolumetric, kPredNbv, kRandom };
const char* ToString(NbvMethod method);  // "oanbv" | "volumetric" | "prednbv" | "random"
bool FromString(const std::string& name, NbvMethod* method);
// The paper's display names ("OA-NBV", "Volumetric-NBV", "Pred-NBV", "Random").
const char* DisplayName(NbvMethod method);

struct VolumetricOptions {
  double resolution = 0.10;          // m, OctoMap voxel edge
  double target_margin = 0.25;       // m, added on every side of M_aligned's box
  double max_range = 6.0;            // m, longest inserted / cast ray
  int pixel_stride = 8;              // px, ray grid step over the candidate's image; 1..64
  size_t max_insert_points = 60000;  // scene points inserted (uniformly subsampled above)
  int num_threads = 2;               // candidates scored in parallel; 1..64
  bool IsValid(std::string* error) const;
};

enum class PredictionSource {
  kAlignedMesh,  // "mesh": the predicted full cloud is M_aligned's vertices
  kSymmetric,    // "symmetric": P_tgt plus P_tgt mirrored about the vertical plane
                 // through M_aligned's centroid facing the camera (front/back symmetry)
};
const char* ToString(PredictionSource source);
bool FromString(const std::string& name, PredictionSource* source);

struct PredNbvOptions {
  PredictionSource prediction = PredictionSource::kAlignedMesh;
  double observed_radius = 0.04;  // m, a predicted point this close to P_tgt counts as observed
  // Katz et al.'s radius: R = hpr_radius_factor * max |p - C|; larger keeps
  // more points (3.0-100 typical; Katz use exp(gamma)). > 1.
  double hpr_radius_factor = 100.0;
  double lambda = 0.1;                 // weight of the control effort in U; >= 0
  size_t max_predicted_points = 3000;  // predicted cloud subsampled above this
  bool IsValid(std::string* error) const;
};

struct RandomScorerOptions {
  std::uint32_t seed = 0;
};

struct ScorerOptions {
  NbvMethod method = NbvMethod::kOaNbv;
  EvaluatorOptions oanbv;
  VolumetricOptions volumetric;
  PredNbvOptions prednbv;
  RandomScorerOptions random;
  bool IsValid(std::string* error) const;
};

// Where the observation behind `state` was taken (the OctoMap's ray origin,
// Pred-NBV's current pose).
struct ObservationOrigin {
  Eigen::Vector3d camera_in_world = Eigen::Vector3d::Zero();
};

struct MethodScores {
  NbvMethod method = NbvMethod::kOaNbv;
  std::vector<double> gain;     // per candidate, input order (method's own unit)
  std::vector<double> utility;  // what is maximised (= gain except Pred-NBV)
  int best = -1;                // index into candidates; -1 if no reachable candidate
  EvaluationResult oanbv;       // the full evaluation when method == oanbv
  double seconds = 0;
  std::string message;
};

// Scores `candidates` with options.method. Throws InputError on invalid
// options, an empty mesh or an invalid camera. No reachable candidate is
// data (best = -1, message says so).
MethodScores ScoreWithMethod(const TargetState& state, const ObservationOrigin& origin,
                             const std::vector<Candidate>& candidates, const PinholeCamera& camera,
                             const ScorerOptions& options);

// ---- building blocks, exposed for tests ----

// Axis-aligned target region: M_aligned's bounding box grown by `margin` m.
struct TargetBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
  bool Contains(const Eigen::Vector3d& x) const {
    return (x.array() >= min.array()).all() && (x.array() <= max.array()).all();
  }
};
TargetBox TargetRegion(const TargetState& state, double margin);

// Volumetric gains from explicit occupied points (inserted as rays from
// `origin`), for tests: the number of bits per candidate.
std::vector<double> VolumetricGains(const std::vector<Eigen::Vector3f>& points_in_world,
                                    const Eigen::Vector3d& origin_in_world, const TargetBox& region,
                                    const std::vector<Candidate>& candidates,
                                    const PinholeCamera& camera, const VolumetricOptions& options);

// Katz, Tal & Basri 2007 "Direct visibility of point sets": spherical
// flipping p' = p + 2 (R - |p|) p / |p| about the viewpoint, with R =
// radius_factor * max |p|, then the convex hull of the flipped points and the
// viewpoint; a point is visible iff its flipped image is a hull vertex.
// Returns the indices of the visible points (ascending). Fewer than 4
// non-coincident points: all are returned. Defined in hidden_point_removal.cc
// (the only file that includes CGAL's hull).
std::vector<int> HiddenPointRemoval(const std::vector<Eigen::Vector3d>& points_in_world,
                                    const Eigen::Vector3d& viewpoint_in_world,
                                    double radius_factor);

// The predicted full cloud of Pred-NBV (see PredictionSource).
std::vector<Eigen::Vector3d> PredictedCloud(const TargetState& state,
                                            const ObservationOrigin& origin,
                                            const PredNbvOptions& options);

}  // namespace oanbv
