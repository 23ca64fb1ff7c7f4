#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/geometry/camera.h"
#include "core/geometry/point_cloud.h"
#include "core/geometry/rigid.h"
#include "tests/geometry_matchers.h"

namespace oanbv {
namespace {

using test::NearRigid;
using test::NearVec;

Rigid3d RandomRigid(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Quaterniond q(u(rng), u(rng), u(rng), u(rng));
  q.normalize();
  Rigid3d t = Rigid3d::Identity();
  t.linear() = q.toRotationMatrix();
  t.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 5.0;
  return t;
}

PinholeCamera D435Like() {
  return PinholeCamera::FromK(640, 480, {615, 0, 320, 0, 615, 240, 0, 0, 1});
}

TEST(Rigid, ComposeFollowsFrameNames) {
  std::mt19937 rng(3);
  const Rigid3d b_from_a = RandomRigid(rng), c_from_b = RandomRigid(rng);
  const Rigid3d c_from_a = c_from_b * b_from_a;
  const Eigen::Vector3d x_in_a(0.3, -1.2, 2.0);
  EXPECT_TRUE(NearVec(c_from_a * x_in_a, c_from_b * (b_from_a * x_in_a), test::kRoundTripTol));
  EXPECT_TRUE(NearVec(b_from_a.inverse() * (b_from_a * x_in_a), x_in_a, test::kRoundTripTol));
  EXPECT_TRUE(NearRigid(c_from_a.inverse() * c_from_a, Rigid3d::Identity(), test::kRoundTripTol));
}

TEST(Rigid, RowMajorRoundTripIsExact) {
  std::mt19937 rng(5);
  for (int i = 0; i < 50; ++i) {
    const Rigid3d t = RandomRigid(rng);
    Rigid3d back;
    std::string err;
    ASSERT_TRUE(FromRowMajor(ToRowMajor(t), &back, &err)) << err;
    EXPECT_EQ(back.matrix(), t.matrix());
  }
  // Row-major: entries 3, 7, 11 are the translation.
  Rigid3d t = Rigid3d::Identity();
  t.translation() = Eigen::Vector3d(7, 8, 9);
  EXPECT_EQ(ToRowMajor(t)[3], 7.0);
  EXPECT_EQ(ToRowMajor(t)[7], 8.0);
  EXPECT_EQ(ToRowMajor(t)[11], 9.0);
}

TEST(Rigid, RejectsNonOrthonormalNaNAndBadLastRow) {
  std::array<double, 16> m = ToRowMajor(Rigid3d::Identity());
  std::string err;
  m[0] = 1.1;
  EXPECT_FALSE(FromRowMajor(m, nullptr, &err));
  EXPECT_NE(err.find("orthonormal"), std::string::npos) << err;
  m = ToRowMajor(Rigid3d::Identity());
  m[5] = std::nan("");
  EXPECT_FALSE(FromRowMajor(m, nullptr, &err));
  EXPECT_NE(err.find("NaN"), std::string::npos) << err;
  m = ToRowMajor(Rigid3d::Identity());
  m[14] = 0.5;
  EXPECT_FALSE(FromRowMajor(m, nullptr, &err));
  EXPECT_NE(err.find("last row"), std::string::npos) << err;
  m = ToRowMajor(Rigid3d::Identity());
  m[0] = -1;  // a reflection: orthonormal but det -1
  EXPECT_FALSE(FromRowMajor(m, nullptr, &err));
}

TEST(Rigid, LookAtPointsOpticalAxisAtTarget) {
  const Eigen::Vector3d eye(0, 0, 1), target(3, 1, 0.2);
  const Rigid3d world_from_camera = LookAt(eye, target);
  const Eigen::Vector3d target_in_cam = world_from_camera.inverse() * target;
  EXPECT_NEAR(target_in_cam.x(), 0.0, 1e-12);
  EXPECT_NEAR(target_in_cam.y(), 0.0, 1e-12);
  EXPECT_GT(target_in_cam.z(), 0.0);
  // Image "down" (optical +y) points towards world -z.
  EXPECT_LT((world_from_camera.linear() * Eigen::Vector3d::UnitY()).z(), 0.0);
}

TEST(Rigid, BodyFromOpticalMapsAxesPerRep103) {
  const Rigid3d b = BodyFromOptical();
  EXPECT_TRUE(NearVec(b * Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitX(), test::kExactTol));
  EXPECT_TRUE(NearVec(b * Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitY(), test::kExactTol));
  EXPECT_TRUE(NearVec(b * Eigen::Vector3d::UnitY(), -Eigen::Vector3d::UnitZ(), test::kExactTol));
}

TEST(Camera, ProjectUnprojectRoundTrip) {
  const PinholeCamera cam = D435Like();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.5, 639.49), v(-0.5, 479.49), z(0.3, 6.0);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector2d uv(u(rng), v(rng));
    const Eigen::Vector3d x = cam.Unproject(uv, z(rng));
    const auto back = cam.Project(x);
    ASSERT_TRUE(back.has_value());
    EXPECT_TRUE(NearVec(*back, uv, test::kRoundTripTol));
    EXPECT_TRUE(cam.InImage(*back));
  }
}

TEST(Camera, PixelCentreConventionIsOpenCvs) {
  const PinholeCamera cam = D435Like();
  // The principal point (320, 240) is the centre of pixel (320, 240).
  const auto uv = cam.Project(Eigen::Vector3d(0, 0, 2));
  ASSERT_TRUE(uv);
  EXPECT_EQ(PinholeCamera::PixelOf(*uv), Eigen::Vector2i(320, 240));
  // Pixel (0, 0) spans [-0.5, 0.5): u = -0.5 is inside, u = -0.5001 is not;
  // u = 639.4999 is the last column, u = 639.5 is outside.
  EXPECT_TRUE(cam.InImage({-0.5, -0.5}));
  EXPECT_FALSE(cam.InImage({-0.5001, 0}));
  EXPECT_TRUE(cam.InImage({639.4999, 479.4999}));
  EXPECT_FALSE(cam.InImage({639.5, 0}));
  EXPECT_FALSE(cam.InImage({0, 479.5}));
  EXPECT_EQ(PinholeCamera::PixelOf({0.49, 0.5}), Eigen::Vector2i(0, 1));
  EXPECT_EQ(PinholeCamera::PixelOf({-0.5, -0.49}), Eigen::Vector2i(0, 0));
  // A point one focal length to the right at z = 1 lands fx pixels right.
  const auto right = cam.Project(Eigen::Vector3d(1, 0, 1));
  EXPECT_TRUE(NearVec(*right, Eigen::Vector2d(935, 240), test::kExactTol));
}

TEST(Camera, BehindCameraHasNoProjection) {
  const PinholeCamera cam = D435Like();
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(0, 0, -1)).has_value());
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(1, 1, 0)).has_value());
  EXPECT_FALSE(cam.Project(Eigen::Vector3d(0, 0, std::nan(""))).has_value());
}

TEST(Camera, ValidationNamesTheProblem) {
  std::string err;
  EXPECT_TRUE(D435Like().IsValid(&err));
  auto bad = D435Like();
  bad.fx = -1;
  EXPECT_FALSE(bad.IsValid(&err));
  EXPECT_NE(err.find("fx"), std::string::npos);
  bad = D435Like();
  bad.cx = 700;
  EXPECT_FALSE(bad.IsValid(&err));
  EXPECT_NE(err.find("principal point"), std::string::npos);
  bad = D435Like();
  bad.width = 0;
  EXPECT_FALSE(bad.IsValid(&err));
  bad = D435Like();
  bad.fy = std::nan("");
  EXPECT_FALSE(bad.IsValid(&err));
}

TEST(Camera, FovAndScalingKeepPixelCentres) {
  const PinholeCamera c = PinholeCamera::FromFov(640, 480, M_PI / 3);
  EXPECT_NEAR(c.HorizontalFov(), M_PI / 3, 1e-12);
  EXPECT_DOUBLE_EQ(c.cx, 319.5);
  // Halving the resolution: pixel edges scale, so u' = (u + 0.5) / 2 - 0.5.
  const PinholeCamera h = D435Like().Scaled(320, 240);
  const Eigen::Vector3d x(0.4, -0.2, 2.0);
  const Eigen::Vector2d full = *D435Like().Project(x), half = *h.Project(x);
  EXPECT_TRUE(NearVec(Eigen::Vector2d((full.x() + 0.5) / 2 - 0.5, (full.y() + 0.5) / 2 - 0.5), half,
                      test::kRoundTripTol));
}

TEST(PointCloud, DepthToCloudToDepthRoundTripsExactly) {
  const PinholeCamera cam = PinholeCamera::FromK(64, 48, {60, 0, 31.5, 0, 60, 23.5, 0, 0, 1});
  std::mt19937 rng(2);
  std::uniform_int_distribution<int> d(300, 6000);
  cv::Mat depth(48, 64, CV_16UC1);
  for (int r = 0; r < 48; ++r)
    for (int c = 0; c < 64; ++c) depth.at<uint16_t>(r, c) = (r * 64 + c) % 7 == 0 ? 0 : d(rng);
  const Rigid3d world_from_camera = RandomRigid(rng);
  const Cloud::Ptr cloud = DepthToCloud(depth, cam, world_from_camera);
  EXPECT_EQ(cloud->size(), static_cast<size_t>(cv::countNonZero(depth)));
  const cv::Mat back = CloudToDepth(*cloud, cam, world_from_camera.inverse());
  EXPECT_EQ(cv::countNonZero(back != depth), 0);
}

TEST(PointCloud, LiftedPointLiesOnItsPixelRay) {
  const PinholeCamera cam = D435Like();
  cv::Mat depth(480, 640, CV_16UC1, cv::Scalar(0));
  depth.at<uint16_t>(100, 200) = 2500;
  const Rigid3d world_from_camera = LookAt({0, 0, 1}, {3, 0, 0.5});
  const Cloud::Ptr cloud = DepthToCloud(depth, cam, world_from_camera);
  ASSERT_EQ(cloud->size(), 1u);
  const Eigen::Vector3d x_in_cam =
      world_from_camera.inverse() * Eigen::Vector3d((*cloud)[0].x, (*cloud)[0].y, (*cloud)[0].z);
  EXPECT_NEAR(x_in_cam.z(), 2.5, test::kFloatTol);
  const Eigen::Vector2d uv = *cam.Project(x_in_cam);
  EXPECT_TRUE(NearVec(uv, Eigen::Vector2d(200, 100), 1e-4));
}

TEST(PointCloud, CloudToDepthKeepsNearestAndDropsNonFinite) {
  const PinholeCamera cam = PinholeCamera::FromK(8, 8, {8, 0, 4, 0, 8, 4, 0, 0, 1});
  Cloud cloud;
  PointT p;
  p.x = 0;
  p.y = 0;
  p.z = 3.0;
  cloud.push_back(p);
  p.z = 2.0;
  cloud.push_back(p);
  p.z = std::nanf("");
  cloud.push_back(p);
  p.z = -1;  // behind the camera
  cloud.push_back(p);
  const cv::Mat d = CloudToDepth(cloud, cam, Rigid3d::Identity());
  EXPECT_EQ(cv::countNonZero(d), 1);
  EXPECT_EQ(d.at<uint16_t>(4, 4), 2000);
  EXPECT_EQ(CountFinite(cloud), 3u);
  EXPECT_EQ(RemoveNonFinite(&cloud), 1u);
  EXPECT_EQ(cloud.size(), 3u);
}

}  // namespace
}  // namespace oanbv
