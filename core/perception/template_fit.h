// A body from the points: fits the body model's pose presets to the lifted
// target points P_tgt when the mesh estimator saw no one, so that Algorithm 1
// (core/perception/extraction.h) still gets an m* to align (paper Alg. 1,
// line 2 replaced by a search; lines 14-20 then run on its result).
//
// Hypotheses: every preset x height x yaw (about world z) x translation
// start. Each one is the preset's pose through the body model, put on the
// ground by PlaceOnGround, scaled uniformly to the height, turned by the yaw
// about world z and moved by a translation:
//
//   x_in_world = t + R_z(yaw) * s * WorldFromSmpl() * v_ground,
//   s = height / model rest height,
//
// where v_ground are the posed vertices in the SMPL body frame with the
// lowest vertex at y = 0 (PlaceOnGround). Height is a uniform scale, not
// betas: the betas mean different things in the open model (beta_0 = +5 %
// size) and in a real SMPL file (beta_0 mixes stature and weight), while a
// scale means the same for both and keeps the topology, so part labels and
// MPVPE still apply. "Height" is the stature of the rest pose (T-pose, head
// top to sole) after scaling, m.
//
// Steps of FitTemplate:
//   1. P_tgt subsampled (every k-th point) to `max_points`; its centroid and
//      a low percentile of its z.
//   2. Ground (gravity is world -z, REP-103): the `ground_percentile` of the
//      world z of depth pixels within `ground_radius` of P_tgt's centroid
//      (horizontal distance), leaving out pixels in an 8 cm cell that holds
//      a target point (the person). Without usable depth (fewer than 30
//      pixels, or a "ground" above P_tgt's low z) P_tgt's own low z bounds
//      the body from above only, and t_z starts with the mesh's centroid at
//      P_tgt's height. Every
//      preset touches the ground with its lowest vertex, so t_z starts
//      there and stays in [ground - ground_below, ground + ground_above],
//      and never higher than the lowest target points allow (the body must
//      reach down to them: its lowest vertex is at most `ground_above` above
//      P_tgt's low z).
//   3. Per preset, a distance field of the posed, grounded mesh at the
//      model's rest height (a voxel grid of `field_voxel` m, exact squared
//      Euclidean distance transform of the voxelised surface, trilinear).
//      Other heights and yaws read the same field through the similarity:
//      d_s(x) = s * D(R^T (x - t) / s).
//   4. Per hypothesis: translation-only trimmed point-to-plane ICP on the
//      field (`icp_iterations` damped Gauss-Newton steps on
//      sum_i (d_i - g_i . delta)^2, g_i the field's gradient, over the
//      `trim_ratio` nearest points), then the costs:
//        points_cost     = mean over P_tgt of min(d(p), outlier_distance), m
//                          (a point the mesh does not explain counts as
//                          outlier_distance);
//        free_space_cost = share of (subsampled) mesh vertices that the
//                          camera looked through: the vertex projects into
//                          the image onto a pixel whose observed depth is
//                          more than `free_space_margin` behind the vertex.
//                          Pixels with no depth, vertices outside the image
//                          or behind the camera, and nearer observed
//                          surfaces (occluders) are neutral;
//        cost            = points_cost + free_space_weight * free_space_cost.
//   5. The best `refine_count` (distinct ones, each grid height counted
//      apart) are refined by a local search in two rounds (steps of 1/3,
//      then 1/9 of: the yaw step, 18 % of the scale, 0.18 m): yaw and
//      height moves each followed by ICP, then horizontal moves scored
//      without ICP, so that the free-space term can move a fit the points
//      leave loose. A move is kept when it lowers the cost. The height is
//      therefore continuous, not only the grid's.
//   6. Sorted by cost; near-duplicates (same preset, yaw within 1.5 yaw
//      steps and 90 deg, translation within 0.25 m) of a better one are dropped; the
//      best `keep` get their full mesh in world.
//
// Without depth the free-space term is 0 for every hypothesis and the
// result says so. Deterministic: no randomness, fixed iteration order.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/body/body_model.h"
#include "core/body/body_presets.h"
#include "core/geometry/camera.h"
#include "core/geometry/cancel.h"
#include "core/geometry/rigid.h"
#include "core/perception/alignment.h"

namespace oanbv {

struct EstimatedMesh;  // core/perception/extraction.h

struct TemplateFitOptions {
  // Presets searched, by the names of core/body/body_presets.h.
  std::vector<std::string> presets = {"lying_supine", "lying_prone", "lying_side",
                                      "sitting",      "crouching",   "standing"};
  int yaw_steps = 14;                             // yaws k * 2 pi / yaw_steps, k = 0..yaw_steps-1
  std::vector<double> heights = {1.5, 1.7, 1.9};  // statures searched, m
  // Translation starts: the mesh's vertex centroid on P_tgt's horizontal
  // centroid, and moved by each offset along +- the body's longest
  // horizontal axis (P_tgt is the visible part only, so its centroid is
  // biased towards it), m.
  std::vector<double> translation_offsets = {0.35};
  int icp_iterations = 8;                // translation-only ICP iterations per hypothesis
  double trim_ratio = 0.8;               // share of nearest points used by each ICP step, (0, 1]
  double outlier_distance = 0.15;        // points_cost truncation, m
  int keep = 3;                          // hypotheses returned, best first
  int refine_count = 8;                  // hypotheses refined by the local search (0 = off)
  size_t max_points = 400;               // P_tgt subsample for the search
  size_t max_free_space_vertices = 500;  // mesh vertices tested against the depth image
  double free_space_margin = 0.10;       // observed depth must be this far behind a vertex, m
  double free_space_weight = 0.5;        // m of points_cost per unit free-space share
  // The observed depth of a vertex's pixel is the nearest within this
  // radius (px), so a vertex on the silhouette's edge is not counted
  // against the body for rounding onto the background next to it.
  int free_space_erode_px = 1;
  double field_voxel = 0.025;       // distance-field voxel, m
  double field_margin = 0.5;        // distance field reaches this far beyond the mesh, m
  double ground_radius = 1.2;       // depth pixels within this (horizontal) of P_tgt, m
  double ground_percentile = 0.05;  // of their world z gives the ground, [0, 1)
  double ground_below = 0.05;       // the lowest vertex may sink this far into the ground, m
  double ground_above = 0.15;       // or float this far above it, m
  int ground_pixel_stride = 4;    // every k-th depth row and column for the ground, at 640 px wide
  size_t min_target_points = 20;  // fewer P_tgt points: no fit (ok = false)

  bool IsValid(std::string* error) const;
};

struct TemplateHypothesis {
  std::string preset;  // name as in body_presets.h
  double yaw = 0;      // rad about world z (0 = the SMPL face direction along world +x)
  double height = 0;   // stature, m
  double scale = 1;    // height / model rest height
  BodyParams params;   // the preset's pose; transl from PlaceOnGround (body frame)
  // x_in_world = world_from_body * (scale * v_body), v_body the vertices
  // PoseBody(model, params) gives (SMPL body frame, lowest vertex at y = 0).
  Rigid3d world_from_body = Rigid3d::Identity();
  MeshVertices vertices_in_world;   // N x 3, m (filled for the returned hypotheses)
  MeshFaces faces;                  // the model's faces
  std::vector<int> part_of_vertex;  // the model's part labels (BodyPartNames() indices)
  double points_cost = 0;           // truncated mean distance P_tgt -> mesh surface, m
  double free_space_cost = 0;       // share of mesh vertices the camera saw through, [0, 1]
  double cost = 0;                  // points_cost + free_space_weight * free_space_cost (ranking)
};

struct TemplateFitResult {
  bool ok = false;                             // at least one hypothesis was scored
  std::vector<TemplateHypothesis> hypotheses;  // best first (ascending cost)
  int hypotheses_scored = 0;                   // how many were searched
  size_t target_points_used = 0;               // P_tgt after subsampling
  double ground_z = 0;                         // world z of the ground used, m
  bool ground_from_depth = false;              // from the depth image (else P_tgt's low z)
  bool free_space_used = false;                // a depth image was given and used
  std::string message;                         // summary, or why there is no fit
  double seconds = 0;                          // wall time
  std::string Summary() const;                 // multi-line human summary
};

// Fits the presets to P_tgt (world frame, as LiftResult / TargetState hold
// it). `depth_mm` is the capture's depth (CV_16UC1 mm, 0 = no data, camera
// size) or empty. Throws InputError for invalid options or camera, an
// unknown preset name, non-finite target points, a depth image of another
// type or size, or a body model that fails IsValid. Too few target points
// is data (ok = false, message says why). Polls `cancel` between
// hypotheses and throws Cancelled.
TemplateFitResult FitTemplate(const BodyModel& model,
                              const std::vector<Eigen::Vector3f>& target_in_world,
                              const cv::Mat& depth_mm, const PinholeCamera& camera,
                              const Rigid3d& world_from_camera, const TemplateFitOptions& options,
                              const CancelToken* cancel = nullptr);

// The hypothesis as Algorithm 1's m*: its vertices in the camera frame, the
// model's faces and part labels, source "template-fit:<preset>". Include
// core/perception/extraction.h to use it (EstimatedMesh is defined there;
// declared here without the include so extraction may include this header).
// Throws InputError when the hypothesis carries no vertices.
EstimatedMesh EstimateFromHypothesis(const TemplateHypothesis& hypothesis,
                                     const Rigid3d& world_from_camera);

// The rest-pose stature of the model: max - min of the up (SMPL y)
// coordinate of v_template, m. Heights in TemplateFitOptions are relative
// to it.
double BodyRestHeight(const BodyModel& model);

}  // namespace oanbv
