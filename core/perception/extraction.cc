#include "core/perception/extraction.h"

#include <set>
#include <sstream>
#include <type_traits>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"

namespace oanbv {

void ReprojectFromHmrCamera(const std::array<double, 9>& hmr_K, const PinholeCamera& camera,
                            MeshVertices* v) {
  if (v->rows() == 0) return;
  const Eigen::Vector3d c = v->colwise().mean();
  if (!(c.z() > 0)) return;  // behind the estimator's camera: nothing sensible to keep
  const double f_hmr = 0.5 * (hmr_K[0] + hmr_K[4]);
  const double f_real = 0.5 * (camera.fx + camera.fy);
  const Eigen::Vector2d pixel(hmr_K[0] * c.x() / c.z() + hmr_K[2],
                              hmr_K[4] * c.y() / c.z() + hmr_K[5]);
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

ExtractionResult ExtractTarget(const ExtractionInput& in, const ExtractionOptions& opt,
                               const CancelToken* cancel) {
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
        if (parts.count(in.estimate.part_of_vertex[i]))
          r.part_vertices.push_back(static_cast<int>(i));
    } else {
      r.fallbacks.push_back(
          "visible parts given but the mesh has no part labels: full-mesh alignment");
    }
  }

  // Step 2: segmentation.
  SegmentationInput seg_in;
  seg_in.rgb = in.rgb;
  seg_in.depth = in.depth;
  seg_in.capture_mask = in.capture_mask;
  seg_in.bbox = in.bbox;
  if (opt.segmentation.provider == SegmentationProvider::kSilhouette ||
      (opt.segmentation.provider == SegmentationProvider::kAuto && in.capture_mask.empty() &&
       !in.bbox))
    seg_in.silhouette =
        ProjectSilhouette(in.estimate.vertices_in_camera, in.estimate.faces, in.camera);
  r.segmentation = Segment(seg_in, opt.segmentation);
  ThrowIfCancelled(cancel);

  // Step 3: lifting.
  const Rigid3d camera_from_world = in.world_from_camera.inverse();
  LiftResult lift;
  if (r.segmentation.ok) {
    lift =
        LiftMask(*in.cloud_in_world, in.camera, camera_from_world, r.segmentation.mask, opt.lift);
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
  ThrowIfCancelled(cancel);
  r.alignment = AlignMesh(al, opt.alignment, cancel);
  if (!r.alignment.ran && !lift.empty())
    r.fallbacks.push_back("too few target points for ICP: " + r.alignment.message);
  if (r.alignment.kept_initial)
    r.fallbacks.push_back("ICP ended worse than it started: initial guess kept");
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
    << " m, inliers " << alignment.inlier_fraction << " (initial "
    << alignment.initial_inlier_fraction << ")\n";
  s << "                " << alignment.message << "\n";
  for (const auto& f : fallbacks) s << "fallback        " << f << "\n";
  return s.str();
}

// ------------------------------------------------------------- options JSON --

nlohmann::json ExtractionOptionsToJson(const ExtractionOptions& o) {
  const SegmentationOptions& s = o.segmentation;
  const AlignmentOptions& a = o.alignment;
  return {{"segmentation",
           {{"provider", ToString(s.provider)},
            {"grabcut_iterations", s.grabcut_iterations},
            {"bbox_margin", s.bbox_margin},
            {"depth_band", s.depth_band},
            {"min_pixels", s.min_pixels}}},
          {"lift", {{"erode_px", o.lift.erode_px}, {"depth_tolerance", o.lift.depth_tolerance}}},
          {"alignment",
           {{"mode", ToString(a.mode)},
            {"initial_guess", ToString(a.initial_guess)},
            {"ray_iterations", a.ray_iterations},
            {"ray_cell_px", a.ray_cell_px},
            {"dof", ToString(a.dof)},
            {"max_iterations", a.max_iterations},
            {"correspondence_schedule", a.correspondence_schedule},
            {"inlier_distance", a.inlier_distance},
            {"trim_ratio", a.trim_ratio},
            {"robust_loss", ToString(a.robust_loss)},
            {"robust_scale", a.robust_scale},
            {"rotation_prior", a.rotation_prior},
            {"unlisted_part_weight", a.unlisted_part_weight},
            {"max_icp_points", a.max_icp_points},
            {"front_facing_only", a.front_facing_only},
            {"min_target_points", a.min_target_points}}}};
}

namespace {

// Reads j[key] into *out when present; the type must match.
template <typename T>
void Read(const nlohmann::json& j, const char* key, const std::string& where,
          const std::string& section, T* out) {
  if (!j.is_object() || !j.contains(key)) return;
  const nlohmann::json& v = j.at(key);
  const std::string field = section + "." + key;
  if constexpr (std::is_same_v<T, bool>) {
    if (!v.is_boolean()) throw InputError(where, field, "must be true or false");
  } else if constexpr (std::is_integral_v<T>) {
    if (!v.is_number_integer()) throw InputError(where, field, "must be an integer");
  } else if constexpr (std::is_floating_point_v<T>) {
    if (!v.is_number()) throw InputError(where, field, "must be a number");
  } else {
    if (!v.is_array()) throw InputError(where, field, "must be a list of numbers");
    for (const auto& x : v)
      if (!x.is_number()) throw InputError(where, field, "must be a list of numbers");
  }
  *out = v.get<T>();
}

std::string ReadName(const nlohmann::json& j, const char* key, const std::string& where,
                     const std::string& section, const std::string& fallback) {
  if (!j.is_object() || !j.contains(key)) return fallback;
  if (!j.at(key).is_string()) throw InputError(where, section + "." + key, "must be a string");
  return j.at(key).get<std::string>();
}

}  // namespace

ExtractionOptions ExtractionOptionsFromJson(const nlohmann::json& j, const std::string& where) {
  ExtractionOptions o;
  if (j.is_null()) return o;
  if (!j.is_object()) throw InputError(where, "extraction", "must be a JSON object");
  const nlohmann::json kEmpty = nlohmann::json::object();
  const nlohmann::json& s = j.contains("segmentation") ? j.at("segmentation") : kEmpty;
  const nlohmann::json& l = j.contains("lift") ? j.at("lift") : kEmpty;
  const nlohmann::json& a = j.contains("alignment") ? j.at("alignment") : kEmpty;
  const std::string seg = "extraction.segmentation", lift = "extraction.lift",
                    al = "extraction.alignment";
  const std::string provider =
      ReadName(s, "provider", where, seg, ToString(o.segmentation.provider));
  if (!SegmentationProviderFromString(provider, &o.segmentation.provider))
    throw InputError(where, seg + ".provider", "unknown provider '" + provider + "'");
  Read(s, "grabcut_iterations", where, seg, &o.segmentation.grabcut_iterations);
  Read(s, "bbox_margin", where, seg, &o.segmentation.bbox_margin);
  Read(s, "depth_band", where, seg, &o.segmentation.depth_band);
  Read(s, "min_pixels", where, seg, &o.segmentation.min_pixels);
  Read(l, "erode_px", where, lift, &o.lift.erode_px);
  Read(l, "depth_tolerance", where, lift, &o.lift.depth_tolerance);
  AlignmentOptions& al_o = o.alignment;
  const std::string mode = ReadName(a, "mode", where, al, ToString(al_o.mode));
  if (!AlignmentModeFromString(mode, &al_o.mode))
    throw InputError(where, al + ".mode", "unknown mode '" + mode + "'");
  const std::string guess = ReadName(a, "initial_guess", where, al, ToString(al_o.initial_guess));
  if (!InitialGuessFromString(guess, &al_o.initial_guess))
    throw InputError(where, al + ".initial_guess", "unknown initial guess '" + guess + "'");
  const std::string dof = ReadName(a, "dof", where, al, ToString(al_o.dof));
  if (!IcpDofFromString(dof, &al_o.dof))
    throw InputError(where, al + ".dof", "unknown ICP degrees of freedom '" + dof + "'");
  Read(a, "ray_iterations", where, al, &al_o.ray_iterations);
  Read(a, "ray_cell_px", where, al, &al_o.ray_cell_px);
  Read(a, "max_iterations", where, al, &al_o.max_iterations);
  Read(a, "correspondence_schedule", where, al, &al_o.correspondence_schedule);
  Read(a, "inlier_distance", where, al, &al_o.inlier_distance);
  Read(a, "trim_ratio", where, al, &al_o.trim_ratio);
  const std::string loss = ReadName(a, "robust_loss", where, al, ToString(al_o.robust_loss));
  if (!RobustLossFromString(loss, &al_o.robust_loss))
    throw InputError(where, al + ".robust_loss", "unknown robust loss '" + loss + "'");
  Read(a, "robust_scale", where, al, &al_o.robust_scale);
  Read(a, "rotation_prior", where, al, &al_o.rotation_prior);
  Read(a, "unlisted_part_weight", where, al, &al_o.unlisted_part_weight);
  Read(a, "max_icp_points", where, al, &al_o.max_icp_points);
  Read(a, "front_facing_only", where, al, &al_o.front_facing_only);
  Read(a, "min_target_points", where, al, &al_o.min_target_points);
  std::string err;
  if (!o.IsValid(&err)) throw InputError(where, "extraction", err);
  return o;
}

}  // namespace oanbv
