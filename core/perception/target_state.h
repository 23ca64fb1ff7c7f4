// What the viewpoint evaluator consumes (paper Sec. III-A output, Sec. III-B
// input): the aligned body mesh M_aligned and the scene split into target
// points P_tgt and background points P_bg, all in the world frame.
//
// Hot data is plain float vectors (no PCL types), so the evaluator and its
// benchmark do not depend on a point type. The extraction stage fills this
// from the capture cloud and the aligned body model.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace oanbv {

struct TargetState {
  // Vertices of the aligned mesh (M_aligned), world frame, m. n_m = size().
  std::vector<Eigen::Vector3f> mesh_vertices_in_world;
  // Scene points on the person (P_tgt), world frame, m.
  std::vector<Eigen::Vector3f> target_points_in_world;
  // All other scene points (P_bg), world frame, m.
  std::vector<Eigen::Vector3f> background_points_in_world;
  // Where the generators aim the candidates: the target's centroid, world, m.
  Eigen::Vector3d target_centroid_in_world = Eigen::Vector3d::Zero();

  // The body's structure, when M_aligned is the body model's mesh (an SMPL
  // estimate or the template fit; empty for a mesh-file estimate): the part
  // of each mesh vertex (BodyPartNames() index) and the 17 COCO keypoints of
  // the aligned body (world, m, COCO order). Not scored (Eq. 2-3 use the
  // vertices only): they say which body parts a view would show
  // (core/planning/body_visibility.h).
  std::vector<int> part_of_mesh_vertex;
  std::vector<Eigen::Vector3f> keypoints_in_world;
};

}  // namespace oanbv
