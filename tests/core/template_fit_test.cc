// Template fit (core/perception/template_fit.h): the body model's presets
// fitted to P_tgt when there is no mesh estimate.
//
// Fixtures: a preset posed by the body model itself at a known yaw, height
// and place on the ground plane z = 0, seen by a camera; the depth image is
// a CPU z-buffer of the mesh, the ground and an optional occluder (a
// rectangle of the image at a nearer depth). P_tgt is the person's unoccluded
// depth pixels lifted to world with seeded noise.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/body/body_presets.h"
#include "core/body/body_template.h"
#include "core/geometry/error.h"
#include "core/perception/extraction.h"
#include "core/perception/template_fit.h"

namespace oanbv {
namespace {

const BodyModel& Model() { return OpenBodyModel(); }

struct Truth {
  std::string preset = "lying_supine";
  double yaw = 0.5;                     // rad about world z
  double height = 1.7;                  // m
  Eigen::Vector2d position{0.0, 0.0};   // mesh vertex centroid, world xy
  Eigen::Vector3d eye{-3.0, 0.6, 1.3};  // camera centre, world
  std::vector<int> hidden_parts;        // parts whose pixels are not in the mask
  // Image-space occluder [col0, col1) x [row0, row1) at camera depth `depth` m.
  bool occluder = false;
  int col0 = 0, col1 = 0, row0 = 0, row1 = 0;
  double occluder_depth = 1.0;
  uint32_t seed = 1;
  double noise = 0.01;  // m, depth noise of the lifted points
};

struct Scene {
  PinholeCamera camera;
  Rigid3d world_from_camera;
  cv::Mat depth;  // CV_16UC1 mm
  std::vector<Eigen::Vector3f> target;
  MeshVertices truth_in_world;
};

// The true mesh: the parameterisation the fit uses, written out again.
MeshVertices PoseTruth(const Truth& t) {
  BodyPreset preset;
  EXPECT_TRUE(BodyPresetFromString(t.preset, &preset));
  BodyParams params = PresetPose(preset);
  const PosedBody posed = PlaceOnGround(Model(), &params);
  const double s = t.height / BodyRestHeight(Model());
  const Eigen::Matrix3d A = RotationZ(t.yaw).linear() * WorldFromSmpl().linear() * s;
  MeshVertices v = posed.vertices * A.transpose();
  const Eigen::Vector3d c = v.colwise().mean().transpose();
  v.rowwise() += Eigen::RowVector3d(t.position.x() - c.x(), t.position.y() - c.y(), 0.0);
  return v;
}

Scene MakeScene(const Truth& t) {
  Scene sc;
  sc.camera = PinholeCamera::FromFov(320, 240, 1.2);
  sc.truth_in_world = PoseTruth(t);
  const Eigen::Vector3d centre = sc.truth_in_world.colwise().mean().transpose();
  sc.world_from_camera = LookAt(t.eye, centre);
  const Rigid3d camera_from_world = sc.world_from_camera.inverse();
  const int W = sc.camera.width, H = sc.camera.height;
  cv::Mat z(H, W, CV_64FC1, cv::Scalar(0.0));
  cv::Mat person(H, W, CV_8UC1, cv::Scalar(0));
  // Ground z = 0 by ray casting.
  const Eigen::Matrix3d R = sc.world_from_camera.linear();
  const Eigen::Vector3d eye = sc.world_from_camera.translation();
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const Eigen::Vector3d ray = R * sc.camera.Unproject(Eigen::Vector2d(c, r), 1.0);
      if (ray.z() < -1e-6) {
        const double depth = -eye.z() / ray.z();  // camera z, since the ray has z_cam = 1
        if (depth < 10) z.at<double>(r, c) = depth;
      }
    }
  // The body by a z-buffer over its triangles (screen-space barycentrics).
  const MeshVertices v_cam =
      (sc.truth_in_world * camera_from_world.linear().transpose()).rowwise() +
      camera_from_world.translation().transpose();
  const auto& faces = Model().faces;
  const auto& part = Model().part_of_vertex;
  for (int f = 0; f < faces.rows(); ++f) {
    Eigen::Vector2d p[3];
    double d[3];
    bool ok = true;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d x = v_cam.row(faces(f, k)).transpose();
      const auto uv = sc.camera.Project(x);
      if (!uv)
        ok = false;
      else
        p[k] = *uv;
      d[k] = x.z();
    }
    if (!ok) continue;
    const double area =
        (p[1] - p[0]).x() * (p[2] - p[0]).y() - (p[1] - p[0]).y() * (p[2] - p[0]).x();
    if (std::abs(area) < 1e-12) continue;
    const int c0 =
        std::max(0, static_cast<int>(std::floor(std::min({p[0].x(), p[1].x(), p[2].x()}))));
    const int c1 =
        std::min(W - 1, static_cast<int>(std::ceil(std::max({p[0].x(), p[1].x(), p[2].x()}))));
    const int r0 =
        std::max(0, static_cast<int>(std::floor(std::min({p[0].y(), p[1].y(), p[2].y()}))));
    const int r1 =
        std::min(H - 1, static_cast<int>(std::ceil(std::max({p[0].y(), p[1].y(), p[2].y()}))));
    const bool hidden = std::find(t.hidden_parts.begin(), t.hidden_parts.end(),
                                  part[faces(f, 0)]) != t.hidden_parts.end();
    for (int r = r0; r <= r1; ++r)
      for (int c = c0; c <= c1; ++c) {
        const Eigen::Vector2d q(c, r);
        auto edge = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
          return ((b - a).x() * (q - a).y() - (b - a).y() * (q - a).x()) / area;
        };
        const double w0 = edge(p[1], p[2]), w1 = edge(p[2], p[0]), w2 = edge(p[0], p[1]);
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const double depth = w0 * d[0] + w1 * d[1] + w2 * d[2];
        double& zb = z.at<double>(r, c);
        if (zb == 0 || depth < zb) {
          zb = depth;
          person.at<uint8_t>(r, c) = hidden ? 0 : 255;
        }
      }
  }
  if (t.occluder)
    for (int r = t.row0; r < t.row1; ++r)
      for (int c = t.col0; c < t.col1; ++c) {
        double& zb = z.at<double>(r, c);
        if (zb == 0 || t.occluder_depth < zb) {
          zb = t.occluder_depth;
          person.at<uint8_t>(r, c) = 0;
        }
      }
  sc.depth = cv::Mat(H, W, CV_16UC1, cv::Scalar(0));
  std::mt19937 rng(t.seed);
  std::normal_distribution<double> noise(0.0, t.noise);
  for (int r = 0; r < H; ++r)
    for (int c = 0; c < W; ++c) {
      const double depth = z.at<double>(r, c);
      if (depth <= 0) continue;
      sc.depth.at<uint16_t>(r, c) = static_cast<uint16_t>(std::lround(1000 * depth));
      if (person.at<uint8_t>(r, c)) {
        const Eigen::Vector3d x = sc.camera.Unproject(Eigen::Vector2d(c, r), depth + noise(rng));
        sc.target.push_back((sc.world_from_camera * x).cast<float>());
      }
    }
  return sc;
}

TemplateFitResult Fit(const Scene& sc, const TemplateFitOptions& o = {}) {
  return FitTemplate(Model(), sc.target, sc.depth, sc.camera, sc.world_from_camera, o);
}

// ---- recovery on partly occluded people -----------------------------------------

struct RecoveryCase {
  const char* name;
  Truth truth;
  double max_mpvpe;  // m
};

class TemplateFitRecovery : public ::testing::TestWithParam<RecoveryCase> {};

TEST_P(TemplateFitRecovery, TruePresetAndYawComeOutFirst) {
  const RecoveryCase& rc = GetParam();
  const Scene sc = MakeScene(rc.truth);
  ASSERT_GT(sc.target.size(), 300u);
  const TemplateFitResult r = Fit(sc);
  ASSERT_TRUE(r.ok) << r.message;
  ASSERT_FALSE(r.hypotheses.empty());
  const TemplateHypothesis& best = r.hypotheses.front();
  const double mpvpe = Mpvpe(best.vertices_in_world, sc.truth_in_world);
  EXPECT_EQ(best.preset, rc.truth.preset) << r.Summary();
  EXPECT_LT(std::abs(std::remainder(best.yaw - rc.truth.yaw, 2 * M_PI)), 0.25) << r.Summary();
  EXPECT_LT(mpvpe, rc.max_mpvpe) << r.Summary();
  EXPECT_TRUE(r.ground_from_depth) << r.message;
  EXPECT_NEAR(r.ground_z, 0.0, 0.03);
  std::cout << "[ template fit ] " << rc.name << ": " << sc.target.size() << " points, best "
            << best.preset << " yaw " << best.yaw << " (truth " << rc.truth.yaw << "), MPVPE "
            << mpvpe << " m, " << r.seconds << " s\n";
}

Truth Occluded(Truth t, int col0, int col1, int row0, int row1, double depth) {
  t.occluder = true;
  t.col0 = col0, t.col1 = col1, t.row0 = row0, t.row1 = row1;
  t.occluder_depth = depth;
  return t;
}

Truth Make(const char* preset, double yaw, double height, uint32_t seed) {
  Truth t;
  t.preset = preset;
  t.yaw = yaw;
  t.height = height;
  t.seed = seed;
  return t;
}

// Left half of the image hidden by a box at 1.5 m; or the lower half; or
// the standing person's legs (a box narrower than the image).
INSTANTIATE_TEST_SUITE_P(
    TemplateFit, TemplateFitRecovery,
    ::testing::Values(
        RecoveryCase{"supine_left_half_hidden",
                     Occluded(Make("lying_supine", 0.5, 1.7, 1), 0, 160, 0, 240, 1.5), 0.06},
        RecoveryCase{"prone_lower_half_hidden",
                     Occluded(Make("lying_prone", 2.2, 1.62, 2), 0, 320, 130, 240, 1.5), 0.03},
        RecoveryCase{"side_unoccluded", Make("lying_side", 4.0, 1.8, 3), 0.03},
        RecoveryCase{"sitting_lower_half_hidden",
                     Occluded(Make("sitting", 1.0, 1.7, 4), 70, 250, 140, 240, 1.5), 0.03},
        RecoveryCase{"standing_legs_hidden",
                     Occluded(Make("standing", 5.5, 1.75, 5), 110, 210, 150, 240, 1.5), 0.03}),
    [](const ::testing::TestParamInfo<RecoveryCase>& info) { return info.param.name; });

// ---- the free-space term ---------------------------------------------------------------

// Only a patch on the chest and belly is in the mask (the rest of the body
// is in the depth image but not in P_tgt). Turned by pi, the body explains
// the patch about as well, but then its legs lie where the camera saw the
// ground beyond the head: the free-space term must push that one down.
TEST(TemplateFit, FreeSpaceRejectsAHypothesisTheCameraSawThrough) {
  Truth t = Make("lying_supine", 0.0, 1.7, 7);
  t.eye = Eigen::Vector3d(0.3, -3.0, 1.6);  // from the side
  for (int p = 0; p < kNumBodyParts; ++p)
    if (p != 0 && p != 3 && p != 6 && p != 9) t.hidden_parts.push_back(p);  // keep hips, spine*
  const Scene sc = MakeScene(t);
  ASSERT_GT(sc.target.size(), 100u);
  TemplateFitOptions o;
  o.presets = {"lying_supine"};
  o.heights = {1.7};
  o.yaw_steps = 2;  // yaw 0 (truth) and pi (turned)
  o.keep = 6;
  auto find = [](const TemplateFitResult& r, double yaw) -> const TemplateHypothesis* {
    for (const auto& h : r.hypotheses)  // best first, so the first match is the best one
      if (std::abs(std::remainder(h.yaw - yaw, 2 * M_PI)) < 0.1) return &h;
    return nullptr;
  };
  const TemplateFitResult with = Fit(sc, o);
  ASSERT_TRUE(with.ok) << with.message;
  const TemplateHypothesis* truth = find(with, 0.0);
  const TemplateHypothesis* turned = find(with, M_PI);
  ASSERT_TRUE(truth && turned) << with.Summary();
  EXPECT_LT(Mpvpe(truth->vertices_in_world, sc.truth_in_world), 0.05) << with.Summary();
  EXPECT_LT(truth->free_space_cost, 0.03) << with.Summary();
  EXPECT_GT(turned->free_space_cost, 0.10) << with.Summary();
  EXPECT_LT(std::abs(with.hypotheses.front().yaw), 0.1) << with.Summary();
  // The points alone barely tell them apart: free space made the difference.
  EXPECT_LT(std::abs(turned->points_cost - truth->points_cost), 0.02) << with.Summary();

  // The same place hidden behind a nearer occluder (the camera did not see
  // beyond the head): neutral, the turned body is no longer contradicted.
  Truth hidden = t;
  hidden.occluder = true;
  hidden.occluder_depth = 1.0;
  hidden.row0 = 0, hidden.row1 = 240;
  // The head is towards -x of the world; with the camera at -y looking +y,
  // world -x is the image's left.
  hidden.col0 = 0, hidden.col1 = 110;
  const Scene sc_hidden = MakeScene(hidden);
  const TemplateFitResult without = Fit(sc_hidden, o);
  const TemplateHypothesis* turned_hidden = find(without, M_PI);
  ASSERT_TRUE(turned_hidden) << without.Summary();
  EXPECT_LT(turned_hidden->free_space_cost, 0.5 * turned->free_space_cost) << without.Summary();
}

TEST(TemplateFit, WithoutDepthTheFreeSpaceTermIsZero) {
  Scene sc = MakeScene(Make("lying_supine", 0.5, 1.7, 8));
  sc.depth = cv::Mat();
  const TemplateFitResult r = Fit(sc);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_FALSE(r.free_space_used);
  EXPECT_FALSE(r.ground_from_depth);
  for (const auto& h : r.hypotheses) EXPECT_EQ(h.free_space_cost, 0.0);
  EXPECT_NE(r.message.find("no depth"), std::string::npos);
}

// ---- edge cases, order, determinism ----------------------------------------------------

TEST(TemplateFit, EmptyOrTinyTargetIsNoFitNotACrash) {
  const Scene sc = MakeScene(Make("lying_supine", 0.5, 1.7, 9));
  for (size_t n : {size_t{0}, size_t{5}}) {
    const std::vector<Eigen::Vector3f> few(sc.target.begin(), sc.target.begin() + n);
    const TemplateFitResult r =
        FitTemplate(Model(), few, sc.depth, sc.camera, sc.world_from_camera, {});
    EXPECT_FALSE(r.ok);
    EXPECT_TRUE(r.hypotheses.empty());
    EXPECT_NE(r.message.find("target points"), std::string::npos) << r.message;
    EXPECT_NE(r.Summary().find("no fit"), std::string::npos);
  }
}

TEST(TemplateFit, HypothesesAreSortedAndCostsAddUp) {
  const Scene sc = MakeScene(Make("sitting", 2.5, 1.7, 10));
  TemplateFitOptions o;
  o.keep = 5;
  const TemplateFitResult r = Fit(sc, o);
  ASSERT_EQ(r.hypotheses.size(), 5u) << r.Summary();
  for (size_t i = 0; i < r.hypotheses.size(); ++i) {
    const auto& h = r.hypotheses[i];
    EXPECT_DOUBLE_EQ(h.cost, h.points_cost + o.free_space_weight * h.free_space_cost);
    EXPECT_EQ(h.vertices_in_world.rows(), Model().num_vertices());
    EXPECT_EQ(h.part_of_vertex.size(), static_cast<size_t>(Model().num_vertices()));
    if (i > 0) {
      EXPECT_LE(r.hypotheses[i - 1].cost, h.cost);
    }
    // world_from_body and scale reproduce the vertices.
    const PosedBody posed = PoseBody(Model(), h.params);
    const Eigen::Vector3d v0 = h.world_from_body * (h.scale * posed.vertices.row(0).transpose());
    EXPECT_LT((v0 - h.vertices_in_world.row(0).transpose()).norm(), 1e-9);
  }
  EXPECT_GT(r.hypotheses_scored, 6 * 3 * 14);
}

TEST(TemplateFit, SameInputSameOutput) {
  const Scene sc = MakeScene(Make("lying_side", 1.3, 1.7, 11));
  const TemplateFitResult a = Fit(sc), b = Fit(sc);
  ASSERT_EQ(a.hypotheses.size(), b.hypotheses.size());
  for (size_t i = 0; i < a.hypotheses.size(); ++i) {
    EXPECT_EQ(a.hypotheses[i].preset, b.hypotheses[i].preset);
    EXPECT_EQ(a.hypotheses[i].yaw, b.hypotheses[i].yaw);
    EXPECT_EQ(a.hypotheses[i].cost, b.hypotheses[i].cost);
    EXPECT_TRUE(a.hypotheses[i].vertices_in_world == b.hypotheses[i].vertices_in_world);
  }
  EXPECT_EQ(a.message, b.message);
}

TEST(TemplateFit, BadInputThrowsInputError) {
  const Scene sc = MakeScene(Make("lying_supine", 0.5, 1.7, 12));
  TemplateFitOptions o;
  o.presets = {"lying_upside_down"};
  std::string err;
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_NE(err.find("lying_upside_down"), std::string::npos);
  EXPECT_THROW(Fit(sc, o), InputError);
  o = {};
  o.heights = {};
  EXPECT_THROW(Fit(sc, o), InputError);
  std::vector<Eigen::Vector3f> nan_target = sc.target;
  nan_target[3].x() = std::nanf("");
  EXPECT_THROW(FitTemplate(Model(), nan_target, sc.depth, sc.camera, sc.world_from_camera, {}),
               InputError);
  const cv::Mat wrong(10, 10, CV_16UC1, cv::Scalar(0));
  EXPECT_THROW(FitTemplate(Model(), sc.target, wrong, sc.camera, sc.world_from_camera, {}),
               InputError);
  EXPECT_TRUE(TemplateFitOptions().IsValid(nullptr));
}

TEST(TemplateFit, CancelledTokenStopsTheSearch) {
  const Scene sc = MakeScene(Make("lying_supine", 0.5, 1.7, 13));
  CancelToken token;
  token.Cancel("operator pressed stop");
  EXPECT_THROW(
      FitTemplate(Model(), sc.target, sc.depth, sc.camera, sc.world_from_camera, {}, &token),
      Cancelled);
}

TEST(TemplateFit, EstimateFromHypothesisIsInTheCameraFrame) {
  const Scene sc = MakeScene(Make("crouching", 0.8, 1.7, 14));
  const TemplateFitResult r = Fit(sc);
  ASSERT_TRUE(r.ok) << r.message;
  const TemplateHypothesis& h = r.hypotheses.front();
  const EstimatedMesh e = EstimateFromHypothesis(h, sc.world_from_camera);
  EXPECT_EQ(e.source, "template-fit:" + h.preset);
  EXPECT_EQ(e.faces.rows(), Model().num_faces());
  EXPECT_EQ(e.part_of_vertex, Model().part_of_vertex);
  ASSERT_EQ(e.vertices_in_camera.rows(), h.vertices_in_world.rows());
  for (int i : {0, 100, 5000}) {
    const Eigen::Vector3d back = sc.world_from_camera * e.vertices_in_camera.row(i).transpose();
    EXPECT_LT((back - h.vertices_in_world.row(i).transpose()).norm(), 1e-9);
  }
  EXPECT_THROW(EstimateFromHypothesis(TemplateHypothesis(), sc.world_from_camera), InputError);
}

}  // namespace
}  // namespace oanbv
