// Segmentation providers, mask lifting and alignment (Alg. 1).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"
#include "core/perception/alignment.h"
#include "core/perception/mask_lifting.h"
#include "core/perception/segmentation.h"
#include "datasets/fixture_scene.h"

namespace oanbv {
namespace {

double IoU(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero((a > 0) & (b > 0));
  const double uni = cv::countNonZero((a > 0) | (b > 0));
  return uni > 0 ? inter / uni : 0.0;
}

Capture Fixture() {
  FixtureOptions o;
  o.width = 320;
  o.height = 240;
  return MakeFixtureCapture(o);
}

TEST(Segmentation, CaptureProviderReturnsStoredMask) {
  const Capture c = Fixture();
  SegmentationInput in;
  in.rgb = c.rgb;
  in.capture_mask = c.mask;
  const auto r = Segment(in, SegmentationOptions());
  EXPECT_TRUE(r.ok);
  EXPECT_EQ(r.provider, SegmentationProvider::kCapture);
  EXPECT_DOUBLE_EQ(IoU(r.mask, c.mask), 1.0);
  EXPECT_NE(r.message.find("capture"), std::string::npos);
}

TEST(Segmentation, GrabCutFromBoxRecoversThePerson) {
  const Capture c = Fixture();
  SegmentationInput in;
  in.rgb = c.rgb;
  in.depth = c.depth;
  in.bbox = c.human->bbox;
  SegmentationOptions o;
  o.provider = SegmentationProvider::kGrabCut;
  const auto r = Segment(in, o);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.provider, SegmentationProvider::kGrabCut);
  EXPECT_GT(IoU(r.mask, c.mask), 0.6) << r.message;
}

TEST(Segmentation, SilhouettePromptRecoversThePerson) {
  const Capture c = Fixture();
  SegmentationInput in;
  in.rgb = c.rgb;
  in.depth = c.depth;
  // A poorly localized estimate: the true mask dilated and shifted 4 px.
  cv::Mat sil;
  cv::dilate(c.mask, sil, cv::Mat(), cv::Point(-1, -1), 2);
  const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, 4, 0, 1, -2);
  cv::warpAffine(sil, sil, shift, sil.size(), cv::INTER_NEAREST);
  in.silhouette = sil;
  SegmentationOptions o;
  o.provider = SegmentationProvider::kSilhouette;
  const auto r = Segment(in, o);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_GT(IoU(r.mask, c.mask), IoU(sil, c.mask) - 0.05) << r.message;
  EXPECT_GT(IoU(r.mask, c.mask), 0.5);
}

TEST(Segmentation, MissingInputsAreClearErrors) {
  const Capture c = Fixture();
  SegmentationInput in;
  in.rgb = c.rgb;
  SegmentationOptions o;
  o.provider = SegmentationProvider::kCapture;
  EXPECT_THROW(Segment(in, o), InputError);
  o.provider = SegmentationProvider::kGrabCut;
  EXPECT_THROW(Segment(in, o), InputError);
  o.provider = SegmentationProvider::kAuto;
  EXPECT_THROW(Segment(in, o), InputError);
  in.capture_mask = cv::Mat(10, 10, CV_8UC1, cv::Scalar(255));
  EXPECT_THROW(Segment(in, o), InputError);  // size mismatch
  o.grabcut_iterations = 0;
  EXPECT_THROW(Segment(in, o), InputError);
}

TEST(Segmentation, EmptyMaskIsDataNotACrash) {
  const Capture c = Fixture();
  SegmentationInput in;
  in.rgb = c.rgb;
  in.capture_mask = cv::Mat(c.rgb.size(), CV_8UC1, cv::Scalar(0));
  const auto r = Segment(in, SegmentationOptions());
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.pixels, 0);
  EXPECT_NE(r.message.find("no person found"), std::string::npos);
}

TEST(Segmentation, ProviderNamesRoundTrip) {
  for (auto p : {SegmentationProvider::kAuto, SegmentationProvider::kCapture,
                 SegmentationProvider::kGrabCut, SegmentationProvider::kSilhouette}) {
    SegmentationProvider q;
    ASSERT_TRUE(SegmentationProviderFromString(ToString(p), &q));
    EXPECT_EQ(p, q);
  }
  SegmentationProvider q;
  EXPECT_FALSE(SegmentationProviderFromString("sam2", &q));
}

TEST(MaskLifting, SplitsEveryPointAndMatchesTruthMask) {
  const Capture c = Fixture();
  const Rigid3d camera_from_world = c.world_from_camera().inverse();
  LiftOptions o;
  o.erode_px = 0;
  const auto r = LiftMask(*c.cloud, c.camera, camera_from_world, c.mask, o);
  EXPECT_EQ(r.target_in_world.size() + r.background_in_world.size(), c.cloud->size());
  // The cloud comes from this depth image, so every masked pixel gives one target point.
  EXPECT_EQ(r.target_in_world.size(),
            static_cast<size_t>(cv::countNonZero(c.mask & (c.depth > 0))));
  EXPECT_EQ(r.rejected_depth, 0u);
}

TEST(MaskLifting, ErosionMovesTheOutlineToBackground) {
  const Capture c = Fixture();
  const Rigid3d camera_from_world = c.world_from_camera().inverse();
  LiftOptions o0, o2;
  o0.erode_px = 0;
  o2.erode_px = 2;
  const auto r0 = LiftMask(*c.cloud, c.camera, camera_from_world, c.mask, o0);
  const auto r2 = LiftMask(*c.cloud, c.camera, camera_from_world, c.mask, o2);
  EXPECT_LT(r2.target_in_world.size(), r0.target_in_world.size());
  EXPECT_EQ(r2.rejected_edge, r0.target_in_world.size() - r2.target_in_world.size());
  EXPECT_GT(r2.target_in_world.size(), r0.target_in_world.size() / 4);
}

TEST(MaskLifting, PointsBehindThePersonGoToBackground) {
  // A person patch at 2 m and a wall at 4 m seen through the same pixels
  // (a cloud from another sensor): the wall must not become target.
  const PinholeCamera cam = PinholeCamera::FromK(64, 48, {60, 0, 31.5, 0, 60, 23.5, 0, 0, 1});
  Cloud cloud;
  for (int r = 10; r < 30; ++r)
    for (int col = 20; col < 40; ++col)
      for (double z : {2.0, 4.0}) {
        const Eigen::Vector3d x = cam.Unproject(Eigen::Vector2d(col, r), z);
        PointT p;
        p.x = float(x.x()), p.y = float(x.y()), p.z = float(x.z());
        cloud.push_back(p);
      }
  cv::Mat mask(48, 64, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(20, 10, 20, 20)).setTo(255);
  LiftOptions o;
  o.erode_px = 0;
  const auto r = LiftMask(cloud, cam, Rigid3d::Identity(), mask, o);
  EXPECT_EQ(r.target_in_world.size(), 400u);
  EXPECT_EQ(r.rejected_depth, 400u);
  for (const auto& p : r.target_in_world) EXPECT_NEAR(p.z(), 2.0, 1e-5);
}

TEST(MaskLifting, EmptyMaskLiftsNothingAndSaysSo) {
  const Capture c = Fixture();
  const cv::Mat empty(c.rgb.size(), CV_8UC1, cv::Scalar(0));
  const auto r = LiftMask(*c.cloud, c.camera, c.world_from_camera().inverse(), empty);
  EXPECT_TRUE(r.empty());
  EXPECT_NE(r.message.find("nothing lifted"), std::string::npos);
  EXPECT_THROW(LiftMask(*c.cloud, c.camera, Rigid3d::Identity(), cv::Mat(3, 3, CV_8UC1)),
               InputError);
}

// ---- alignment -------------------------------------------------------------

// A closed ellipsoid "torso" mesh (UV sphere scaled), radii in metres.
void Ellipsoid(const Eigen::Vector3d& radii, int rings, int segments, MeshVertices* v,
               MeshFaces* f) {
  std::vector<Eigen::Vector3d> verts;
  verts.push_back({0, 0, radii.z()});
  for (int i = 1; i < rings; ++i) {
    const double th = M_PI * i / rings;
    for (int j = 0; j < segments; ++j) {
      const double ph = 2 * M_PI * j / segments;
      verts.push_back({radii.x() * std::sin(th) * std::cos(ph),
                       radii.y() * std::sin(th) * std::sin(ph), radii.z() * std::cos(th)});
    }
  }
  verts.push_back({0, 0, -radii.z()});
  std::vector<Eigen::Vector3i> faces;
  auto idx = [&](int ring, int seg) { return 1 + (ring - 1) * segments + (seg % segments); };
  for (int j = 0; j < segments; ++j) faces.push_back({0, idx(1, j), idx(1, j + 1)});
  for (int i = 1; i < rings - 1; ++i)
    for (int j = 0; j < segments; ++j) {
      faces.push_back({idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)});
      faces.push_back({idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)});
    }
  const int last = static_cast<int>(verts.size()) - 1;
  for (int j = 0; j < segments; ++j)
    faces.push_back({last, idx(rings - 1, j + 1), idx(rings - 1, j)});
  v->resize(verts.size(), 3);
  for (size_t i = 0; i < verts.size(); ++i) v->row(i) = verts[i].transpose();
  f->resize(faces.size(), 3);
  for (size_t i = 0; i < faces.size(); ++i) f->row(i) = faces[i].transpose();
}

struct AlignFixture {
  MeshVertices truth, estimate;
  MeshFaces faces;
  std::vector<Eigen::Vector3f> target;
  Eigen::Vector3d camera{0, 0, 0.5};
};

// Truth: an ellipsoid at 3 m; the camera sees its front; the estimate is the
// truth displaced 0.35 m in depth, 0.1 m sideways and turned 12 degrees.
AlignFixture MakeAlignFixture(uint32_t seed, double noise) {
  AlignFixture a;
  MeshVertices base;
  Ellipsoid({0.18, 0.3, 0.6}, 40, 48, &base, &a.faces);
  Rigid3d world_from_truth = RotationZ(0.4);
  world_from_truth.translation() = Eigen::Vector3d(3.0, 0.2, 0.6);
  a.truth.resize(base.rows(), 3);
  for (Eigen::Index i = 0; i < base.rows(); ++i)
    a.truth.row(i) = (world_from_truth * Eigen::Vector3d(base.row(i))).transpose();
  Rigid3d offset = RotationZ(0.21);
  offset.translation() = Eigen::Vector3d(0.35, 0.1, 0.02);
  const Eigen::Vector3d c = a.truth.colwise().mean();
  a.estimate.resize(base.rows(), 3);
  for (Eigen::Index i = 0; i < base.rows(); ++i)
    a.estimate.row(i) = (offset * (Eigen::Vector3d(a.truth.row(i)) - c) + c).transpose();
  // Target points: the camera-facing truth surface, densely resampled on triangles.
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, noise);
  std::uniform_real_distribution<double> u(0, 1);
  const MeshVertices n = VertexNormals(a.truth, a.faces);
  for (Eigen::Index fi = 0; fi < a.faces.rows(); ++fi) {
    const Eigen::Vector3d p0 = a.truth.row(a.faces(fi, 0)), p1 = a.truth.row(a.faces(fi, 1)),
                          p2 = a.truth.row(a.faces(fi, 2));
    const Eigen::Vector3d centre = (p0 + p1 + p2) / 3;
    if ((p1 - p0).cross(p2 - p0).dot(a.camera - centre) <= 0) continue;
    for (int k = 0; k < 2; ++k) {
      double s = u(rng), t = u(rng);
      if (s + t > 1) s = 1 - s, t = 1 - t;
      const Eigen::Vector3d p = p0 + s * (p1 - p0) + t * (p2 - p0);
      a.target.push_back((p + Eigen::Vector3d(g(rng), g(rng), g(rng))).cast<float>());
    }
  }
  (void)n;
  return a;
}

TEST(Alignment, PointToPlaneIcpRecoversTheTruePose) {
  const AlignFixture a = MakeAlignFixture(1, 0.004);
  AlignmentInput in;
  in.vertices_in_world = a.estimate;
  in.faces = a.faces;
  in.target_in_world = a.target;
  in.camera_in_world = a.camera;
  AlignmentOptions o;
  o.mode = AlignmentMode::kFull;
  o.dof = IcpDof::kRigid;  // the estimate is turned 12 degrees
  o.rotation_prior = 0;    // a known turn: no prior towards no turn
  o.trim_ratio = 0.85;
  o.correspondence_schedule = {0.3, 0.12, 0.05};
  o.max_iterations = 60;
  const auto r = AlignMesh(in, o);
  ASSERT_TRUE(r.ran) << r.message;
  EXPECT_EQ(r.mode, AlignmentMode::kFull);
  EXPECT_EQ(r.initial_guess, InitialGuess::kCentroid);  // no camera given
  EXPECT_NE(r.message.find("no camera given"), std::string::npos);
  const double before = Mpvpe(a.estimate, a.truth), after = Mpvpe(r.aligned_vertices, a.truth);
  EXPECT_GT(before, 0.2);
  EXPECT_LT(after, 0.03) << r.message;
  EXPECT_GT(r.inlier_fraction, 0.9);
  EXPECT_LT(r.inlier_rmse, 0.02);
  EXPECT_GE(r.inlier_fraction, r.initial_inlier_fraction);
  EXPECT_FALSE(r.kept_initial);
}

TEST(Alignment, PartModeUsesOnlyThePartVertices) {
  const AlignFixture a = MakeAlignFixture(2, 0.003);
  AlignmentInput in;
  in.vertices_in_world = a.estimate;
  in.faces = a.faces;
  in.camera_in_world = a.camera;
  // The "visible part": the upper half; the target only covers that half.
  const double zmid = a.truth.col(2).mean();
  for (Eigen::Index i = 0; i < a.estimate.rows(); ++i)
    if (a.estimate(i, 2) > zmid) in.part_vertices.push_back(static_cast<int>(i));
  for (const auto& p : a.target)
    if (p.z() > zmid + 0.05) in.target_in_world.push_back(p);
  const auto part = AlignMesh(in, AlignmentOptions());
  EXPECT_EQ(part.mode, AlignmentMode::kPart);
  EXPECT_LT(part.source_points, static_cast<size_t>(a.estimate.rows()) / 2);
  EXPECT_LT(Mpvpe(part.aligned_vertices, a.truth), 0.05) << part.message;
  // Without parts, kPart falls back to the full mesh and says so.
  in.part_vertices.clear();
  const auto full = AlignMesh(in, AlignmentOptions());
  EXPECT_EQ(full.mode, AlignmentMode::kFull);
  EXPECT_NE(full.message.find("full mesh"), std::string::npos);
}

TEST(Alignment, TooFewTargetPointsKeepsTheEstimate) {
  const AlignFixture a = MakeAlignFixture(3, 0.0);
  AlignmentInput in;
  in.vertices_in_world = a.estimate;
  in.faces = a.faces;
  in.target_in_world.assign(a.target.begin(), a.target.begin() + 5);
  const auto r = AlignMesh(in, AlignmentOptions());
  EXPECT_FALSE(r.ran);
  EXPECT_EQ(r.mode, AlignmentMode::kNone);
  EXPECT_EQ(r.aligned_vertices, a.estimate);
  EXPECT_NE(r.message.find("unaligned"), std::string::npos);
}

TEST(Alignment, IcpThatEndsWorseKeepsTheInitialGuess) {
  // The estimate is already right. Clutter beside the person (a sparse wall
  // 0.12 m to one side) attracts the back and side vertices when
  // correspondences may be long and nothing is trimmed, so ICP slides the
  // mesh off the person: it explains P_tgt worse and the initial is kept.
  AlignFixture a = MakeAlignFixture(4, 0.0);
  AlignmentInput in;
  in.vertices_in_world = a.truth;
  in.faces = a.faces;
  in.camera_in_world = a.camera;
  in.target_in_world = a.target;
  const Eigen::Vector3d c = a.truth.colwise().mean();
  const double ymax = a.truth.col(1).maxCoeff();
  for (int i = 0; i < 40; ++i)
    for (int k = 0; k < 40; ++k)
      in.target_in_world.push_back(Eigen::Vector3f(
          float(c.x() - 0.6 + 0.03 * i), float(ymax + 0.12), float(c.z() - 0.6 + 0.03 * k)));
  AlignmentOptions o;
  o.mode = AlignmentMode::kFull;
  o.initial_guess = InitialGuess::kNone;
  o.front_facing_only = false;
  o.trim_ratio = 1.0;
  o.robust_loss = RobustLoss::kNone;  // least squares: the wall pulls
  o.correspondence_schedule = {1.0};
  const auto r = AlignMesh(in, o);
  ASSERT_TRUE(r.ran);
  EXPECT_TRUE(r.kept_initial) << r.message;
  EXPECT_EQ(r.aligned_vertices, a.truth);
  EXPECT_NE(r.message.find("kept the initial guess"), std::string::npos);
  EXPECT_DOUBLE_EQ(r.inlier_fraction, r.initial_inlier_fraction);
}

// The fixture's truth seen by a 640x480 camera at the fixture's camera
// centre, looking at the ellipsoid.
PinholeCamera FixtureCamera() { return PinholeCamera::FromFov(640, 480, 1.0); }
Rigid3d FixtureWorldFromCamera(const AlignFixture& a) {
  return LookAt(a.camera, a.truth.colwise().mean().transpose());
}

// m* = the truth slid `along` metres along the camera ray through its
// centroid (SAT-HMR's depth error), plus a sideways offset.
MeshVertices SlideAlongRay(const AlignFixture& a, double along, const Eigen::Vector3d& sideways) {
  const Eigen::Vector3d c = a.truth.colwise().mean().transpose();
  const Eigen::Vector3d ray = (c - a.camera).normalized();
  MeshVertices v = a.truth;
  v.rowwise() += (along * ray + sideways).transpose();
  return v;
}

TEST(Alignment, RayDepthGuessUndoesTheDepthError) {
  const AlignFixture a = MakeAlignFixture(6, 0.004);
  AlignmentInput in;
  in.faces = a.faces;
  in.target_in_world = a.target;
  in.camera = FixtureCamera();
  in.world_from_camera = FixtureWorldFromCamera(a);
  for (double along : {-0.45, 0.6}) {
    in.vertices_in_world = SlideAlongRay(a, along, Eigen::Vector3d::Zero());
    AlignmentOptions o;
    o.mode = AlignmentMode::kNone;  // the guess alone
    const auto r = AlignMesh(in, o);
    EXPECT_EQ(r.initial_guess, InitialGuess::kRayDepth) << r.message;
    EXPECT_GT(r.ray_matched_pixels, 100);
    EXPECT_NEAR(r.ray_shift, -along, 0.03) << r.message;
    EXPECT_GT(Mpvpe(in.vertices_in_world, a.truth), 0.4);
    EXPECT_LT(Mpvpe(r.aligned_vertices, a.truth), 0.03) << r.message;
    EXPECT_LT(r.depth_residual_mad, 0.02);
  }
}

TEST(Alignment, TranslationIcpRefinesTheRayDepthGuess) {
  // Depth error plus 6 cm sideways: the ray-depth guess fixes the depth, the
  // translation ICP the rest.
  const AlignFixture a = MakeAlignFixture(7, 0.003);
  AlignmentInput in;
  in.faces = a.faces;
  in.target_in_world = a.target;
  in.camera = FixtureCamera();
  in.world_from_camera = FixtureWorldFromCamera(a);
  in.vertices_in_world = SlideAlongRay(a, 0.5, Eigen::Vector3d(0, 0.06, -0.03));
  AlignmentOptions guess_only;
  guess_only.mode = AlignmentMode::kNone;
  const double after_guess = Mpvpe(AlignMesh(in, guess_only).aligned_vertices, a.truth);
  AlignmentOptions o;
  o.mode = AlignmentMode::kFull;
  o.dof = IcpDof::kTranslation;
  const auto r = AlignMesh(in, o);
  ASSERT_TRUE(r.ran) << r.message;
  EXPECT_FALSE(r.kept_initial) << r.message;
  EXPECT_EQ(r.initial_guess, InitialGuess::kRayDepth);
  const double after = Mpvpe(r.aligned_vertices, a.truth);
  EXPECT_GT(after_guess, 0.04);
  EXPECT_LT(after, 0.015) << r.message;
  EXPECT_GE(r.inlier_fraction, r.initial_inlier_fraction);
  // Translation only: the rotation part stays the identity.
  EXPECT_TRUE(r.world_from_estimate.linear().isApprox(Eigen::Matrix3d::Identity(), 1e-9));
  EXPECT_GT(r.iterations, 0);
}

TEST(Alignment, RayDepthFallsBackToTheCentroidOffTheSilhouette) {
  // The estimate sits 1.5 m to the side: no target pixel falls on it.
  const AlignFixture a = MakeAlignFixture(8, 0.0);
  AlignmentInput in;
  in.faces = a.faces;
  in.target_in_world = a.target;
  in.camera = FixtureCamera();
  in.world_from_camera = FixtureWorldFromCamera(a);
  in.vertices_in_world = SlideAlongRay(a, 0, Eigen::Vector3d(0, 1.5, 0));
  AlignmentOptions o;
  o.mode = AlignmentMode::kNone;
  const auto r = AlignMesh(in, o);
  EXPECT_EQ(r.initial_guess, InitialGuess::kCentroid);
  EXPECT_LT(r.ray_matched_pixels, 10);
  EXPECT_NE(r.message.find("used the centroid guess"), std::string::npos) << r.message;
  // The centroid guess still brings it back near the person (the target
  // covers only the front half, so its centroid is nearer the camera).
  EXPECT_LT(Mpvpe(r.aligned_vertices, a.truth), 0.25);
}

TEST(Alignment, OptionNamesRoundTrip) {
  for (auto g : {InitialGuess::kNone, InitialGuess::kCentroid, InitialGuess::kRayDepth}) {
    InitialGuess back = InitialGuess::kNone;
    ASSERT_TRUE(InitialGuessFromString(ToString(g), &back));
    EXPECT_EQ(back, g);
  }
  for (auto d : {IcpDof::kTranslation, IcpDof::kRigid}) {
    IcpDof back = IcpDof::kRigid;
    ASSERT_TRUE(IcpDofFromString(ToString(d), &back));
    EXPECT_EQ(back, d);
  }
  InitialGuess g;
  IcpDof d;
  EXPECT_FALSE(InitialGuessFromString("depth", &g));
  EXPECT_FALSE(IcpDofFromString("6", &d));
}

TEST(Alignment, BadInputIsRejected) {
  AlignmentInput in;
  EXPECT_THROW(AlignMesh(in, AlignmentOptions()), InputError);  // empty mesh
  const AlignFixture a = MakeAlignFixture(5, 0.0);
  in.vertices_in_world = a.estimate;
  in.faces = a.faces;
  in.part_vertices = {-1};
  EXPECT_THROW(AlignMesh(in, AlignmentOptions()), InputError);
  in.part_vertices.clear();
  in.vertices_in_world(3, 1) = std::nan("");
  EXPECT_THROW(AlignMesh(in, AlignmentOptions()), InputError);
  AlignmentOptions o;
  o.correspondence_schedule = {};
  in.vertices_in_world = a.estimate;
  EXPECT_THROW(AlignMesh(in, o), InputError);
  EXPECT_THROW(Mpvpe(a.truth, MeshVertices(3, 3)), InputError);
  // NaN target points, a bad camera, absurd new options.
  in.target_in_world = a.target;
  in.target_in_world[7].x() = std::nanf("");
  EXPECT_THROW(AlignMesh(in, AlignmentOptions()), InputError);
  in.target_in_world = a.target;
  in.camera = PinholeCamera();  // zero size
  EXPECT_THROW(AlignMesh(in, AlignmentOptions()), InputError);
  in.camera.reset();
  AlignmentOptions bad;
  bad.ray_iterations = 0;
  EXPECT_THROW(AlignMesh(in, bad), InputError);
  bad = AlignmentOptions();
  bad.ray_cell_px = 0.5;
  EXPECT_THROW(AlignMesh(in, bad), InputError);
  bad = AlignmentOptions();
  bad.max_icp_points = 10;
  EXPECT_THROW(AlignMesh(in, bad), InputError);
}

}  // namespace
}  // namespace oanbv
