// Ground-truth visibility oracle of the simulator, for the
// metrics: independent of the planner's depth test (core/planning/evaluator.h), it
// ray-casts exact segments against the scene's triangles with a CGAL AABB
// tree. The same ray caster drives the simulated LiDAR (datasets/sim_sensor.h).
//
// Definitions (what "visible" means here):
//   * A point is in view of a camera iff it lies in front of it
//     (min_range <= z <= max_range along the optical axis) and projects
//     inside the image (PinholeCamera::InImage).
//   * A COCO keypoint (a joint inside the body, or a face vertex) is visible
//     iff it is in view and the segment camera centre -> keypoint meets no
//     scene triangle (the person's own surface does not count: keypoints are
//     occluded by the environment, as in the paper's R_vis).
//   * A person vertex is visible iff it is in view and the segment camera
//     centre -> vertex, shortened by `surface_epsilon` at the vertex end,
//     meets no triangle at all (scene or person: self-occlusion counts).
//   * The normalized target area A of a view is the share of image pixels
//     whose rendered instance id is the person's (paper Sec. IV metrics).
//
// CGAL's templates live only in sim_oracle.cc (compile time).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/body/body_model.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid.h"
#include "render/renderer.h"

namespace oanbv {

struct SimScene;

// Triangle soup with an instance id per triangle and an AABB tree over it.
class RayCaster {
 public:
  RayCaster();
  ~RayCaster();
  RayCaster(RayCaster&&) noexcept;
  RayCaster& operator=(RayCaster&&) noexcept;

  // Adds triangles (world frame); call Build() once after the last Add.
  void AddMesh(const render::TriangleMesh& mesh_in_world, uint16_t instance_id);
  void Build();
  size_t num_triangles() const;

  struct Hit {
    bool hit = false;
    double distance = 0;  // m along the (unit) direction
    Eigen::Vector3d point_in_world = Eigen::Vector3d::Zero();
    uint16_t instance_id = 0;
  };
  // First triangle along the ray from `origin` in `direction` (normalised
  // here) within `max_distance` m.
  Hit FirstHit(const Eigen::Vector3d& origin_in_world, const Eigen::Vector3d& direction,
               double max_distance) const;
  // True if the segment a-b meets any triangle.
  bool SegmentBlocked(const Eigen::Vector3d& a_in_world, const Eigen::Vector3d& b_in_world) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The scene's meshes as a ray caster (objects' instance ids).
RayCaster MakeSceneRayCaster(const SimScene& scene);

struct VisibilityOptions {
  double min_range = 0.3;         // m, nearest depth (along the optical axis) in view
  double max_range = 6.0;         // m, farthest depth in view (D435i-like range)
  double surface_epsilon = 0.01;  // m, segment shortening at a vertex (its own faces)
  bool IsValid(std::string* error) const;
};

struct KeypointVisibility {
  std::array<bool, kNumCocoKeypoints> in_view{};
  std::array<bool, kNumCocoKeypoints> visible{};
  int n_in_view = 0;
  int n_visible = 0;
  double fraction() const { return n_visible / static_cast<double>(kNumCocoKeypoints); }
};

class VisibilityOracle {
 public:
  // `person_in_world` is the ground-truth person mesh (its vertex order is
  // the body model's); `keypoints_in_world` its 17 COCO keypoints.
  VisibilityOracle(const SimScene& scene, const render::TriangleMesh& person_in_world,
                   const std::array<Eigen::Vector3d, kNumCocoKeypoints>& keypoints_in_world);
  ~VisibilityOracle();

  bool InView(const PinholeCamera& camera, const Rigid3d& cam_from_world,
              const Eigen::Vector3d& x_in_world, const VisibilityOptions& options) const;

  KeypointVisibility Keypoints(const PinholeCamera& camera, const Rigid3d& world_from_camera,
                               const VisibilityOptions& options = VisibilityOptions()) const;
  // One flag per person vertex (1 = visible).
  std::vector<uint8_t> Vertices(const PinholeCamera& camera, const Rigid3d& world_from_camera,
                                const VisibilityOptions& options = VisibilityOptions()) const;

  const RayCaster& scene_caster() const { return scene_; }
  const RayCaster& person_caster() const { return person_; }
  // First hit among scene and person triangles.
  RayCaster::Hit FirstHit(const Eigen::Vector3d& origin_in_world, const Eigen::Vector3d& direction,
                          double max_distance) const;
  const std::array<Eigen::Vector3d, kNumCocoKeypoints>& keypoints_in_world() const {
    return keypoints_;
  }

 private:
  RayCaster scene_;
  RayCaster person_;
  std::vector<Eigen::Vector3d> person_vertices_;
  std::array<Eigen::Vector3d, kNumCocoKeypoints> keypoints_;
};

// Share of pixels of `ids` (CV_16UC1) equal to `person_id`, in [0, 1].
double NormalizedTargetArea(const cv::Mat& ids, uint16_t person_id);

// Agreement of the oracle with a rendered instance-id image: among the
// vertices the oracle calls visible, the share whose pixel holds the person's
// id (`visible_agree`), and among the in-view vertices it calls hidden, the
// share whose pixel does not hold it when the pixel is covered by a nearer
// surface (`hidden_agree`; silhouette pixels make this one noisier).
struct OracleAgreement {
  int n_visible = 0, n_visible_agree = 0;
  // Same, accepting the person's id anywhere in the pixel's 3x3 neighbourhood
  // (rasterisation at silhouettes decides coverage within half a pixel).
  int n_visible_agree_3x3 = 0;
  int n_hidden_in_view = 0, n_hidden_agree = 0;
  double visible_rate() const { return n_visible ? n_visible_agree / double(n_visible) : 1.0; }
  double visible_rate_3x3() const {
    return n_visible ? n_visible_agree_3x3 / double(n_visible) : 1.0;
  }
  double hidden_rate() const {
    return n_hidden_in_view ? n_hidden_agree / double(n_hidden_in_view) : 1.0;
  }
};
OracleAgreement CompareWithInstanceMask(const VisibilityOracle& oracle,
                                        const std::vector<uint8_t>& vertex_visible,
                                        const std::vector<Eigen::Vector3d>& person_vertices,
                                        const PinholeCamera& camera,
                                        const Rigid3d& world_from_camera, const cv::Mat& ids,
                                        uint16_t person_id, const VisibilityOptions& options);

}  // namespace oanbv
