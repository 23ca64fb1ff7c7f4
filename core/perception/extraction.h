// 3D target extraction: Algorithm 1 end to end.
//
//   1. mesh m* from the estimator (SMPL parameters through the body model,
//      or a mesh), moved from the estimator's virtual camera to the real K
//      when it assumed one (`hmr_camera`);
//   2. mask_2D from a segmentation provider (core/perception/segmentation.h);
//   3. lifting: P_tgt / P_bg (core/perception/mask_lifting.h);
//   4. part submesh m_part of the visible parts Pi* and point-to-plane ICP
//      onto P_tgt (core/perception/alignment.h); M_aligned = T_icp * m*.
//
// Fallbacks (expected outcomes, reported in the result, never thrown):
//   * segmentation finds no person, or nothing is lifted: M_aligned is the
//     unaligned estimate, P_tgt is empty, every cloud point is background;
//     the planner still runs on the estimate and says so;
//   * too few target points for ICP: the estimate is only moved by the
//     centroid guess when there are any target points at all;
//   * ICP ends worse than it started: the initial guess is kept.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/body/body_model.h"
#include "core/body/human_estimate.h"
#include "core/geometry/camera.h"
#include "core/geometry/cancel.h"
#include "core/geometry/point_cloud.h"
#include "core/perception/alignment.h"
#include "core/perception/mask_lifting.h"
#include "core/perception/segmentation.h"
#include "core/perception/target_state.h"

namespace oanbv {

// The estimator's mesh in the real camera frame, with the per-vertex part
// labels when its topology is the body model's (else empty).
struct EstimatedMesh {
  MeshVertices vertices_in_camera;
  MeshFaces faces;
  std::vector<int> part_of_vertex;  // index into BodyPartNames(), or empty
  std::string source;               // "smpl:<model name>" or "mesh:<file>"
  bool reprojected = false;         // moved from the estimator's own camera to K
  std::string message;
};

// Poses the body model with the estimate's SMPL parameters. With frame
// "camera" the SMPL output plus transl are OpenCV camera coordinates (as
// SAT-HMR and most HMR networks emit them); with "world" they are world
// coordinates and `camera_from_world` brings them into the camera. When
// `hmr_K` is given the mesh is moved so that its centroid projects to the
// same pixel under `camera` as under hmr_K and its apparent size is kept:
// depth scales by f_real / f_hmr (f = (fx + fy) / 2). The mesh stays rigid
// (a pure translation); the small change of viewing angle is ignored.
EstimatedMesh MeshFromSmpl(const BodyModel& model, const SmplParams& smpl,
                           HumanEstimate::Frame frame, const Rigid3d& camera_from_world,
                           const PinholeCamera& camera,
                           const std::optional<std::array<double, 9>>& hmr_K);

// Same correction for a mesh given by vertices (mesh-file estimates).
void ReprojectFromHmrCamera(const std::array<double, 9>& hmr_K, const PinholeCamera& camera,
                            MeshVertices* vertices_in_camera);

// Filled-triangle silhouette of a camera-frame mesh (CV_8UC1, 255 inside).
cv::Mat ProjectSilhouette(const MeshVertices& vertices_in_camera, const MeshFaces& faces,
                          const PinholeCamera& camera);

struct ExtractionOptions {
  SegmentationOptions segmentation;
  LiftOptions lift;
  AlignmentOptions alignment;
  bool IsValid(std::string* error) const;
};

// Every field, as plans record them (app/pipeline: a stored plan is
// re-made from its own options). FromJson takes the defaults for absent
// keys (plans recorded before a field existed) and throws InputError
// naming `where` and the field for a wrong type or value.
nlohmann::json ExtractionOptionsToJson(const ExtractionOptions& options);
ExtractionOptions ExtractionOptionsFromJson(const nlohmann::json& j, const std::string& where);

struct ExtractionInput {
  cv::Mat rgb;                     // CV_8UC3
  cv::Mat depth;                   // CV_16UC1 mm, optional
  cv::Mat capture_mask;            // CV_8UC1, optional
  Cloud::ConstPtr cloud_in_world;  // scene cloud, required (lift from depth beforehand)
  PinholeCamera camera;
  Rigid3d world_from_camera = Rigid3d::Identity();
  EstimatedMesh estimate;                     // m*, camera frame
  std::vector<std::string> visible_parts;     // Pi* (24-part names)
  std::optional<std::array<double, 4>> bbox;  // b*
  std::string human_provider = "unknown";     // who produced m*, Pi*, b*
};

struct ExtractionResult {
  TargetState state;               // M_aligned, P_tgt, P_bg (world)
  MeshVertices aligned_in_world;   // M_aligned as a matrix (N x 3)
  MeshVertices estimate_in_world;  // m* before alignment
  MeshFaces faces;
  std::vector<int> part_vertices;   // m_part as indices into m*
  SegmentationResult segmentation;  // mask and the provider that ran
  LiftResult lift_summary;          // counts and message (point vectors moved into state)
  AlignmentResult alignment;
  std::string human_provider;
  std::vector<std::string> fallbacks;  // which fallbacks were taken, in words
  std::string Summary() const;         // multi-line human summary
};

// Runs Algorithm 1. Throws InputError on missing required inputs (no
// cloud, empty mesh, unknown part name, invalid options). Polls `cancel`
// between the steps and the ICP stages, and throws Cancelled
// (core/geometry/cancel.h).
ExtractionResult ExtractTarget(const ExtractionInput& input, const ExtractionOptions& options,
                               const CancelToken* cancel = nullptr);

}  // namespace oanbv
