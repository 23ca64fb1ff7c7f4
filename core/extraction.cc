#include "core/extraction.h"

#include <set>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace oanbv {

void ReprojectFromHmrCamera(const std::array<double, 9>& hmr_K, const PinholeCamera& camera,
                            MeshVertices* v) {
  if (v->rows() == 0) return;
  const Eigen::Vector3d c = v->colwise().mean();
  if (!(c.z() > 0)) return;  // behind the estimator's camera: nothing sensible to keep
  const double f_hmr = 0.5 * (hmr_K[0] + hmr_K[4]);
  const double f_real = 0.5 * (camera.fx + camera.fy);
  const Eigen::Vector2d pixel(hmr_K[0] * c.x() / c.z() + hmr_K[2], hmr_K[4] * c.y() / c.z() + hmr_K[5]);
  const double z_real = c.z() * f_real / f_hmr;
  const Eigen::Vector3d c_real = camera.Unproject(pixel, z_real);
  v->rowwise() += (c_real - c).transpose();
}

EstimatedMesh MeshFromSmpl(const BodyModel& model, const SmplParams& smpl,
                           HumanEstimate::Frame frame, const Rigid3d& camera_from_world,
                           const PinholeCamera& camera,
                           const std::optional<std::array<double, 9>>& hmr_K) {
  EstimatedMesh m;
  const PosedBody posed = PoseBody(model, BodyParamsFromSmpl(smpl));
  m.vertices_in_camera = posed.vertices;
  if (frame == HumanEstimate::Frame::kWorld) {
    for (Eigen::Index i = 0; i < m.vertices_in_camera.rows(); ++i)
      m.vertices_in_camera.row(i) =
          (camera_from_world * Eigen::Vector3d(m.vertices_in_camera.row(i))).transpose();
  }
  m.faces = model.faces;
  m.part_of_vertex = model.part_of_vertex;
  m.source = "smpl:" + model.name;
  if (hmr_K && frame == HumanEstimate::Frame::kCamera) {
    ReprojectFromHmrCamera(*hmr_K, camera, &m.vertices_in_camera);
    m.reprojected = true;
    m.message = "moved from the estimator's camera (fx " + std::to_string((*hmr_K)[0]) +
                ") to the real K (fx " + std::to_string(camera.fx) + ")";
  }
  return m;
}

cv::Mat ProjectSilhouette(const MeshVertices& v, const MeshFaces& f, const PinholeCamera& camera) {
  cv::Mat sil(camera.height, camera.width, CV_8UC1, cv::Scalar(0));
  std::vector<cv::Point> tri(3);
  constexpr int kShift = 4;  // sub-pixel precision for fillConvexPoly
  for (Eigen::Index i = 0; i < f.rows(); ++i) {
    bool ok = true;
    for (int k = 0; k < 3 && ok; ++k) {
      const auto uv = camera.Project(Eigen::Vector3d(v.row(f(i, k))));
      if (!uv || std::abs(uv->x()) > 1e5 || std::abs(uv->y()) > 1e5) {
        ok = false;
        break;
      }
      tri[k] = cv::Point(static_cast<int>(std::lround(uv->x() * (1 << kShift))),
                         static_cast<int>(std::lround(uv->y() * (1 << kShift))));
    }
    if (ok) cv::fillConvexPoly(sil, tri, cv::Scalar(255), cv::LINE_8, kShift);
  }
  return sil;
}

bool ExtractionOptions::IsValid(std::string* error) const {
  std::string e;
  if (!segmentation.IsValid(&e)) {
    if (error) *error = "segmentation: " + e;
    return false;
  }
  if (!lift.IsValid(&e)) {
    if (error) *error = "lift: " + e;
    return false;
  }
  if (!alignment.IsValid(&e)) {
    if (error) *error = "alignment: " + e;
    return false;
  }
  return true;
}

ExtractionResult ExtractTarget(const ExtractionInput& in, const ExtractionOptions& opt) {
  std::string err;
  if (!opt.IsValid(&err)) throw InputError("extraction options", "", err);
  if (!in.cloud_in_world || in.cloud_in_world->empty())
    throw InputError("extraction", "cloud", "the scene cloud is empty (no depth and no cloud)");
  const Eigen::Index n = in.estimate.vertices_in_camera.rows();
  if (n == 0) throw InputError("extraction", "human", "the estimated mesh has no vertices");
  ExtractionResult r;
  r.human_provider = in.human_provider;
  r.faces = in.estimate.faces;

  // Step 1: m* in world.
  r.estimate_in_world.resize(n, 3);
  for (Eigen::Index i = 0; i < n; ++i)
    r.estimate_in_world.row(i) =
        (in.world_from_camera * Eigen::Vector3d(in.estimate.vertices_in_camera.row(i))).transpose();

  // Visible parts -> m_part.
  if (!in.visible_parts.empty()) {
    std::set<int> parts;
    for (const auto& name : in.visible_parts) {
      const int idx = BodyPartIndex(name);
      if (idx < 0) throw InputError("extraction", "parts", "unknown part name '" + name + "'");
      parts.insert(idx);
    }
    if (static_cast<Eigen::Index>(in.estimate.part_of_vertex.size()) == n) {
      for (Eigen::Index i = 0; i < n; ++i)
        if (parts.count(in.estimate.part_of_vertex[i])) r.part_vertices.push_back(static_cast<int>(i));
    } else {
      r.fallbacks.push_back("visible parts given but the mesh has no part labels: full-mesh alignment");
    }
  }

  // Step 2: segmentation.
  SegmentationInput seg_in;
  seg_in.rgb = in.rgb;
  seg_in.depth = in.depth;
  seg_in.capture_mask = in.capture_mask;
  seg_in.bbox = in.bbox;
  if (opt.segmentation.provider == SegmentationProvider::kSilhouette ||
      (opt.segmentation.provider == SegmentationProvider::kAuto && in.capture_mask.empty() && !in.bbox))
    seg_in.silhouette = ProjectSilhouette(in.estimate.vertices_in_camera, in.estimate.faces, in.camera);
  r.segmentation = Segment(seg_in, opt.segmentation);

  // Step 3: lifting.
  const Rigid3d camera_from_world = in.world_from_camera.inverse();
  LiftResult lift;
  if (r.segmentation.ok) {
    lift = LiftMask(*in.cloud_in_world, in.camera, camera_from_world, r.segmentation.mask, opt.lift);
  } else {
    lift.background_in_world.reserve(in.cloud_in_world->size());
    for (const PointT& p : *in.cloud_in_world) lift.background_in_world.emplace_back(p.x, p.y, p.z);
    lift.message = "no person mask: every point is background";
    r.fallbacks.push_back("segmentation found no person (" + r.segmentation.message +
                          "): the unaligned estimate is used");
  }
  if (r.segmentation.ok && lift.empty())
    r.fallbacks.push_back("the mask covers no cloud point: the unaligned estimate is used");

  // Step 4: alignment.
  AlignmentInput al;
  al.vertices_in_world = r.estimate_in_world;
  al.faces = in.estimate.faces;
  al.part_vertices = r.part_vertices;
  al.target_in_world = lift.target_in_world;
  al.camera_in_world = in.world_from_camera.translation();
  al.camera = in.camera;
  al.world_from_camera = in.world_from_camera;
  r.alignment = AlignMesh(al, opt.alignment);
  if (!r.alignment.ran && !lift.empty())
    r.fallbacks.push_back("too few target points for ICP: " + r.alignment.message);
  if (r.alignment.kept_initial) r.fallbacks.push_back("ICP ended worse than it started: initial guess kept");
  r.aligned_in_world = r.alignment.aligned_vertices;

  // Target state for the planner.
  r.state.mesh_vertices_in_world.resize(n);
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    r.state.mesh_vertices_in_world[i] = r.aligned_in_world.row(i).transpose().cast<float>();
    centroid += r.aligned_in_world.row(i).transpose();
  }
  r.state.target_centroid_in_world = centroid / static_cast<double>(n);
  r.state.target_points_in_world = std::move(lift.target_in_world);
  r.state.background_points_in_world = std::move(lift.background_in_world);
  r.lift_summary.in_mask = lift.in_mask;
  r.lift_summary.rejected_edge = lift.rejected_edge;
  r.lift_summary.rejected_depth = lift.rejected_depth;
  r.lift_summary.message = lift.message;
  return r;
}

std::string ExtractionResult::Summary() const {
  std::ostringstream s;
  s << "human estimate  provider " << human_provider << ", " << estimate_in_world.rows()
    << " vertices, " << part_vertices.size() << " in the visible-part submesh\n";
  s << "segmentation    " << segmentation.message << "\n";
  s << "lifting         " << lift_summary.message << "\n";
  s << "alignment       mode " << ToString(alignment.mode) << (alignment.ran ? "" : " (not run)")
    << ", converged " << (alignment.converged ? "yes" : "no") << ", " << alignment.iterations
    << " iterations, fitness " << alignment.fitness << " m^2, inlier RMSE " << alignment.inlier_rmse
    << " m, inliers " << alignment.inlier_fraction << " (initial " << alignment.initial_inlier_fraction
    << ")\n";
  s << "                " << alignment.message << "\n";
  for (const auto& f : fallbacks) s << "fallback        " << f << "\n";
  return s.str();
}

}  // namespace oanbv
