#include "datasets/fixture_scene.h"

#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/body/body_model.h"

namespace oanbv {
namespace {

struct Sphere {
  Eigen::Vector3d c;
  double r;
};
struct Box {
  Eigen::Vector3d lo, hi;
};

struct Scene {
  std::vector<Box> boxes;
  std::vector<Sphere> person;
};

// Person lying on the ground behind the box: capsules approximated by
// overlapping spheres spaced a quarter radius apart.
void AddCapsule(std::vector<Sphere>* out, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                double r) {
  const int n = std::max(2, static_cast<int>(std::ceil((b - a).norm() / (0.25 * r))));
  for (int i = 0; i <= n; ++i) out->push_back({a + (b - a) * (static_cast<double>(i) / n), r});
}

Scene MakeScene() {
  Scene s;
  s.boxes.push_back({{1.9, -0.25, 0.0}, {2.2, 0.9, 0.55}});  // crate hiding the upper body
  s.boxes.push_back({{3.6, -1.8, 0.0}, {3.9, -1.2, 1.2}});   // a pillar to the right
  const double z = 0.14;
  AddCapsule(&s.person, {3.0, -0.35, z}, {3.0, 0.25, z}, 0.15);        // torso
  s.person.push_back({{3.0, 0.5, z}, 0.11});                           // head
  AddCapsule(&s.person, {2.95, -0.4, 0.1}, {2.95, -1.2, 0.08}, 0.08);  // right leg
  AddCapsule(&s.person, {3.12, -0.4, 0.1}, {3.15, -1.2, 0.08}, 0.08);  // left leg
  AddCapsule(&s.person, {2.8, 0.15, 0.1}, {2.7, -0.3, 0.08}, 0.05);    // arm
  return s;
}

bool HitBox(const Box& b, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t,
            Eigen::Vector3d* n) {
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  int axis = -1;
  double sign = 0;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-12) {
      if (o[i] < b.lo[i] || o[i] > b.hi[i]) return false;
      continue;
    }
    double a = (b.lo[i] - o[i]) / d[i], c = (b.hi[i] - o[i]) / d[i];
    double s = -1;
    if (a > c) {
      std::swap(a, c);
      s = 1;
    }
    if (a > t0) {
      t0 = a;
      axis = i;
      sign = s;
    }
    t1 = std::min(t1, c);
    if (t0 > t1) return false;
  }
  if (axis < 0) return false;
  *t = t0;
  *n = Eigen::Vector3d::Zero();
  (*n)[axis] = sign;
  return true;
}

bool HitSphere(const Sphere& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t) {
  const Eigen::Vector3d oc = o - s.c;
  const double b = oc.dot(d), c = oc.squaredNorm() - s.r * s.r;
  const double disc = b * b - c;
  if (disc < 0) return false;
  const double tt = -b - std::sqrt(disc);
  if (tt <= 1e-9) return false;
  *t = tt;
  return true;
}

}  // namespace

Capture MakeFixtureCapture(const FixtureOptions& opt) {
  const Scene scene = MakeScene();
  Capture c;
  c.stamp = 1765580000.25;
  c.source = "sim";
  c.camera = PinholeCamera::FromFov(opt.width, opt.height, opt.hfov);
  c.world_from_base = BasePose(0.0, 0.0, c.robot.standing_height, 0.0);
  // Camera 0.28 m ahead of and 0.07 m above the base origin, pitched down 0.2 rad.
  Rigid3d mount = RotationY(0.2);
  mount.translation() = Eigen::Vector3d(0.28, 0.0, 0.07);
  c.base_from_camera = mount * BodyFromOptical();
  const Rigid3d world_from_camera = c.world_from_camera();
  const Eigen::Vector3d eye = world_from_camera.translation();

  std::mt19937 rng(opt.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  cv::Mat rgb(opt.height, opt.width, CV_8UC3), depth(opt.height, opt.width, CV_16UC1),
      mask(opt.height, opt.width, CV_8UC1);
  const Eigen::Vector3d light = Eigen::Vector3d(-0.4, 0.3, 1.0).normalized();
  for (int row = 0; row < opt.height; ++row) {
    for (int col = 0; col < opt.width; ++col) {
      const Eigen::Vector3d d_in_cam = c.camera.Unproject(Eigen::Vector2d(col, row), 1.0);
      const Eigen::Vector3d d = (world_from_camera.linear() * d_in_cam).normalized();
      double best = std::numeric_limits<double>::infinity();
      Eigen::Vector3d normal(0, 0, 1), albedo(0.45, 0.42, 0.38);
      bool person = false;
      if (d.z() < 0) best = -eye.z() / d.z();  // ground plane z = 0
      for (size_t i = 0; i < scene.boxes.size(); ++i) {
        double t;
        Eigen::Vector3d n;
        if (HitBox(scene.boxes[i], eye, d, &t, &n) && t < best) {
          best = t;
          normal = n;
          albedo = i == 0 ? Eigen::Vector3d(0.55, 0.35, 0.2) : Eigen::Vector3d(0.5, 0.5, 0.55);
          person = false;
        }
      }
      for (const Sphere& s : scene.person) {
        double t;
        if (HitSphere(s, eye, d, &t) && t < best) {
          best = t;
          normal = (eye + t * d - s.c).normalized();
          albedo = Eigen::Vector3d(0.85, 0.2, 0.15);
          person = true;
        }
      }
      const Eigen::Vector3d x_in_world = eye + best * d;
      double z = std::isfinite(best) ? (world_from_camera.inverse() * x_in_world).z() : 0.0;
      if (z > opt.max_range) z = 0.0;
      if (z > 0 && opt.depth_noise > 0) z += opt.depth_noise * z * z * gauss(rng);
      depth.at<uint16_t>(row, col) =
          z > 0 ? static_cast<uint16_t>(std::min(65535.0, std::round(z * 1000.0))) : 0;
      mask.at<uint8_t>(row, col) = person && z > 0 ? 255 : 0;
      const double shade = std::isfinite(best) ? 0.35 + 0.65 * std::max(0.0, normal.dot(light)) : 0;
      const Eigen::Vector3d colour =
          std::isfinite(best) ? Eigen::Vector3d(albedo * shade) : Eigen::Vector3d(0.6, 0.75, 0.9);
      rgb.at<cv::Vec3b>(row, col) =
          cv::Vec3b(static_cast<uint8_t>(std::round(255 * std::min(1.0, colour.z()))),
                    static_cast<uint8_t>(std::round(255 * std::min(1.0, colour.y()))),
                    static_cast<uint8_t>(std::round(255 * std::min(1.0, colour.x()))));
    }
  }
  c.rgb = rgb;
  if (opt.with_depth) c.depth = depth;
  if (opt.with_cloud) c.cloud = DepthToCloud(depth, c.camera, world_from_camera, rgb);
  if (opt.with_mask) c.mask = mask;

  if (opt.with_elevation) {
    // Height grid the way a LiDAR would see it: cells hidden behind a box
    // (in 2D, from the base) are invalid unless they are the box top itself.
    ElevationMap e;
    e.resolution = 0.06;
    e.width = e.height = 128;
    e.origin = Eigen::Vector2d(-63.5 * 0.06, -63.5 * 0.06);
    e.data.assign(static_cast<size_t>(e.width) * e.height, 0.0);
    const Eigen::Vector3d lidar(0.0, 0.0, c.robot.standing_height + 0.1);
    for (int iy = 0; iy < e.height; ++iy) {
      for (int ix = 0; ix < e.width; ++ix) {
        const Eigen::Vector2d xy = e.CellCentre(ix, iy);
        double h = 0.0;
        bool on_box = false;
        for (const Box& b : scene.boxes)
          if (xy.x() >= b.lo.x() && xy.x() <= b.hi.x() && xy.y() >= b.lo.y() &&
              xy.y() <= b.hi.y()) {
            h = std::max(h, b.hi.z());
            on_box = true;
          }
        if (!on_box) {
          const Eigen::Vector3d target(xy.x(), xy.y(), 0.0);
          const Eigen::Vector3d d = (target - lidar);
          const double len = d.norm();
          for (const Box& b : scene.boxes) {
            double t;
            Eigen::Vector3d n;
            if (HitBox(b, lidar, d / len, &t, &n) && t < len - 1e-6) {
              h = std::nan("");
              break;
            }
          }
          if (xy.norm() > 3.7) h = std::nan("");  // beyond the LiDAR map's useful range
        }
        e.At(ix, iy) = h;
      }
    }
    c.elevation = e;
  }

  if (opt.with_human) {
    HumanEstimate h;
    h.frame = HumanEstimate::Frame::kCamera;
    SmplParams p;
    p.betas = {0.0, 0.0};
    // The person lies on its back along world +y (head at +y, face up). In
    // SMPL's body frame (x left, y up the body, z out of the face) that is
    // world_from_smpl = identity, so the camera-frame estimate's root
    // rotation is camera_from_world's rotation, and the pelvis sits at the
    // hips' position in the camera frame.
    const Rigid3d camera_from_world = world_from_camera.inverse();
    const Eigen::Vector3d orient = RotationToAxisAngle(camera_from_world.linear());
    p.global_orient = {orient.x(), orient.y(), orient.z()};
    const Eigen::Vector3d pelvis_in_cam = camera_from_world * Eigen::Vector3d(3.05, -0.35, 0.14);
    p.transl = {pelvis_in_cam.x(), pelvis_in_cam.y(), pelvis_in_cam.z()};
    h.smpl = p;
    cv::Rect box = cv::boundingRect(mask);
    if (box.area() > 0)
      h.bbox = std::array<double, 4>{double(box.x), double(box.y), double(box.x + box.width),
                                     double(box.y + box.height)};
    h.score = 0.9;
    h.parts = {"leftUpLeg", "rightUpLeg", "leftLeg", "rightLeg"};
    h.provider = "fixture";
    c.human = h;
  }
  if (opt.with_truth) {
    c.truth = "truth/";
    std::ostringstream s;
    s << "{\"person_spheres\": [";
    for (size_t i = 0; i < scene.person.size(); ++i)
      s << (i ? "," : "") << "[" << scene.person[i].c.x() << "," << scene.person[i].c.y() << ","
        << scene.person[i].c.z() << "," << scene.person[i].r << "]";
    s << "]}\n";
    c.extra_files["truth/person.json"] = s.str();
  }
  return c;
}

}  // namespace oanbv
