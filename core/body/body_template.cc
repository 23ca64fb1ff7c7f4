#include "core/body/body_template.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

using Eigen::Vector3d;

// Mirror of a left-side point onto the right side (x -> -x).
Vector3d Mirror(const Vector3d& p) { return Vector3d(-p.x(), p.y(), p.z()); }

// ---- 1. rest skeleton ---------------------------------------------------------

std::array<Vector3d, kNumBodyJoints> MakeRestJoints() {
  std::array<Vector3d, kNumBodyJoints> J;
  J[0] = {0, 0, 0};                // pelvis
  J[1] = {0.085, -0.085, -0.005};  // left_hip
  J[3] = {0, 0.105, -0.025};       // spine1
  J[4] = {0.100, -0.475, 0.005};   // left_knee
  J[6] = {0, 0.240, -0.020};       // spine2
  J[7] = {0.105, -0.860, -0.040};  // left_ankle
  J[9] = {0, 0.295, -0.010};       // spine3
  J[10] = {0.115, -0.915, 0.085};  // left_foot (ball of the foot)
  J[12] = {0, 0.505, -0.030};      // neck
  J[13] = {0.075, 0.430, -0.020};  // left_collar
  J[15] = {0, 0.600, 0.010};       // head
  J[16] = {0.175, 0.455, -0.030};  // left_shoulder
  J[18] = {0.435, 0.450, -0.040};  // left_elbow
  J[20] = {0.690, 0.450, -0.040};  // left_wrist
  J[22] = {0.775, 0.445, -0.045};  // left_hand (knuckles)
  for (const int left : {1, 4, 7, 10, 13, 16, 18, 20, 22}) J[left + 1] = Mirror(J[left]);
  return J;
}

// ---- 2. implicit surface ----------------------------------------------------------

struct Primitive {
  bool ellipsoid = false;
  Vector3d a, b;          // capsule end points / ellipsoid centre (a)
  double ra = 0, rb = 0;  // capsule radius at a and at b
  Vector3d radii;         // ellipsoid semi-axes along body x, y, z
  Vector3d e, u, v;       // capsule axis and cross-section axes
  double length = 0;
  double su = 1, sv = 1;  // cross-section stretch along u and v
  double blend = 0;       // soft-min radius with everything before it, m
  // Lower bound of Eval at distance D from `centre`: (D - reach) * slope.
  Vector3d centre;
  double reach = 0, slope = 1;
};

Primitive Capsule(const Vector3d& a, const Vector3d& b, double ra, double rb, double blend,
                  const Vector3d& u_hint = Vector3d::UnitY(), double su = 1, double sv = 1) {
  Primitive p;
  p.a = a;
  p.b = b;
  p.ra = ra;
  p.rb = rb;
  p.length = (b - a).norm();
  p.e = (b - a) / p.length;
  p.u = (u_hint - u_hint.dot(p.e) * p.e).normalized();
  p.v = p.e.cross(p.u);
  p.su = su;
  p.sv = sv;
  p.blend = blend;
  // |w| >= D - L/2 from the midpoint; Eval >= (|w| / max(1, su, sv) - r_max) * min(1, su, sv).
  const double stretch = std::max({1.0, su, sv});
  p.centre = 0.5 * (a + b);
  p.reach = 0.5 * p.length + std::max(ra, rb) * stretch;
  p.slope = std::min({1.0, su, sv}) / stretch;
  return p;
}

Primitive Ellipsoid(const Vector3d& c, const Vector3d& radii, double blend) {
  Primitive p;
  p.ellipsoid = true;
  p.a = c;
  p.radii = radii;
  p.blend = blend;
  // |s| >= D / r_max, so Eval >= (D - r_max) * r_min / r_max.
  p.centre = c;
  p.reach = radii.maxCoeff();
  p.slope = radii.minCoeff() / radii.maxCoeff();
  return p;
}

// Approximate signed distance (exact zero set; the scale factors keep it
// within a factor ~2 of the true distance, enough for soft-min blending).
double Eval(const Primitive& q, const Vector3d& x) {
  if (q.ellipsoid) {
    const Vector3d s = (x - q.a).cwiseQuotient(q.radii);
    return (s.norm() - 1.0) * q.radii.minCoeff();
  }
  const double t = std::clamp((x - q.a).dot(q.e) / q.length, 0.0, 1.0);
  const Vector3d w = x - (q.a + t * q.length * q.e);
  const double we = w.dot(q.e), wu = w.dot(q.u) / q.su, wv = w.dot(q.v) / q.sv;
  const double r = q.ra + t * (q.rb - q.ra);
  return (std::sqrt(we * we + wu * wu + wv * wv) - r) * std::min({1.0, q.su, q.sv});
}

// Polynomial soft-min: equals min(a, b) when |a - b| >= k.
double SoftMin(double a, double b, double k) {
  if (k <= 0) return std::min(a, b);
  const double h = std::max(k - std::abs(a - b), 0.0) / k;
  return std::min(a, b) - 0.25 * h * h * k;
}

std::vector<Primitive> MakePrimitives() {
  std::vector<Primitive> P;
  const Vector3d Y = Vector3d::UnitY();
  // Torso.
  P.push_back(Ellipsoid({0, -0.040, -0.010}, {0.160, 0.115, 0.105}, 0));    // pelvis
  P.push_back(Ellipsoid({0, 0.110, 0.000}, {0.140, 0.150, 0.100}, 0.08));   // abdomen
  P.push_back(Ellipsoid({0, 0.310, -0.005}, {0.160, 0.150, 0.110}, 0.08));  // chest
  for (const double s : {1.0, -1.0}) {
    P.push_back(Ellipsoid({s * 0.065, -0.060, -0.050}, {0.085, 0.095, 0.075}, 0.05));  // buttock
    P.push_back(
        Capsule({s * 0.040, 0.430, -0.030}, {s * 0.170, 0.445, -0.035}, 0.060, 0.055, 0.06));
  }
  // Neck and head.
  P.push_back(Capsule({0, 0.420, -0.030}, {0, 0.600, -0.005}, 0.055, 0.050, 0.04));
  P.push_back(Ellipsoid({0, 0.685, 0.010}, {0.080, 0.105, 0.100}, 0.04));   // cranium
  P.push_back(Ellipsoid({0, 0.625, 0.040}, {0.062, 0.050, 0.065}, 0.03));   // jaw
  P.push_back(Ellipsoid({0, 0.665, 0.105}, {0.015, 0.025, 0.022}, 0.015));  // nose
  for (const double s : {1.0, -1.0})
    P.push_back(Ellipsoid({s * 0.080, 0.675, -0.005}, {0.012, 0.030, 0.020}, 0.01));  // ear
  // Limbs, left then mirrored.
  for (const double s : {1.0, -1.0}) {
    auto m = [s](double x, double y, double z) { return Vector3d(s * x, y, z); };
    // Arm (T-pose along x, palm down).
    P.push_back(Capsule(m(0.165, 0.448, -0.032), m(0.435, 0.450, -0.040), 0.050, 0.040, 0.04));
    P.push_back(Capsule(m(0.435, 0.450, -0.040), m(0.690, 0.450, -0.040), 0.040, 0.029, 0.02, Y,
                        0.85, 1.1));
    P.push_back(Capsule(m(0.700, 0.448, -0.040), m(0.790, 0.446, -0.045), 0.036, 0.036, 0.02, Y,
                        0.55, 1.15));
    P.push_back(Capsule(m(0.790, 0.446, -0.045), m(0.865, 0.442, -0.045), 0.032, 0.026, 0.015, Y,
                        0.6, 1.2));
    P.push_back(
        Capsule(m(0.715, 0.440, 0.000), m(0.765, 0.435, 0.045), 0.016, 0.014, 0.015));  // thumb
    // Leg.
    P.push_back(Capsule(m(0.085, -0.080, -0.005), m(0.100, -0.475, 0.005), 0.076, 0.055, 0.05));
    P.push_back(Capsule(m(0.100, -0.475, 0.005), m(0.105, -0.860, -0.040), 0.052, 0.036, 0.03));
    P.push_back(Ellipsoid(m(0.100, -0.600, -0.025), {0.050, 0.110, 0.055}, 0.03));  // calf muscle
    P.push_back(Capsule(m(0.105, -0.895, -0.070), m(0.115, -0.905, 0.120), 0.040, 0.032, 0.03, Y,
                        0.8, 1.2));
    P.push_back(Capsule(m(0.115, -0.905, 0.120), m(0.118, -0.910, 0.165), 0.030, 0.026, 0.02, Y,
                        0.75, 1.3));
  }
  return P;
}

const std::vector<Primitive>& Primitives() {
  static const std::vector<Primitive> primitives = MakePrimitives();
  return primitives;
}

double Field(const Vector3d& x) {
  const auto& P = Primitives();
  double f = Eval(P[0], x);
  for (size_t i = 1; i < P.size(); ++i) f = SoftMin(f, Eval(P[i], x), P[i].blend);
  return f;
}

// min(Field(x), cap) up to values >= cap: returns `cap` without evaluating
// when every primitive is provably at least cap + blend / 4 away (soft-min
// lowers a minimum by at most blend / 4).
double CappedField(const Vector3d& x, double cap) {
  for (const Primitive& q : Primitives())
    if (((x - q.centre).norm() - q.reach) * q.slope < cap + 0.25 * q.blend)
      return std::min(Field(x), cap);
  return cap;
}

// ---- segments (step 5) --------------------------------------------------------------

std::vector<BodySegment> MakeSegments() {
  const auto J = MakeRestJoints();
  std::vector<BodySegment> S;
  auto add = [&](int part, const Vector3d& a, const Vector3d& b, double r) {
    S.push_back({part, a, b, r});
  };
  add(0, {0, -0.060, -0.010}, {0, 0.040, -0.020}, 0.13);  // hips
  add(3, J[3], J[6], 0.13);                               // spine
  add(6, J[6], J[9], 0.14);                               // spine1
  add(9, J[9], {0, 0.420, -0.020}, 0.14);                 // spine2 (upper chest, below the neck)
  add(12, {0, 0.450, -0.030}, J[15], 0.05);               // neck (from its base)
  add(15, J[15], {0, 0.720, 0.010}, 0.085);               // head
  for (const double s : {1.0, -1.0}) {
    const int o = s > 0 ? 0 : 1;  // right joints are the left ones + 1
    auto m = [s](const Vector3d& p) { return Vector3d(s * p.x(), p.y(), p.z()); };
    add(1 + o, J[1 + o], J[4 + o], 0.070);                     // UpLeg
    add(4 + o, J[4 + o], J[7 + o], 0.045);                     // Leg
    add(7 + o, m({0.105, -0.895, -0.075}), J[10 + o], 0.035);  // Foot (heel on)
    add(10 + o, J[10 + o], m({0.118, -0.910, 0.165}), 0.030);  // ToeBase
    add(13 + o, J[13 + o], J[16 + o], 0.060);                  // Shoulder (collar)
    add(16 + o, J[16 + o], J[18 + o], 0.045);                  // Arm
    add(18 + o, J[18 + o], J[20 + o], 0.035);                  // ForeArm
    add(20 + o, J[20 + o], J[22 + o], 0.030);                  // Hand
    add(22 + o, J[22 + o], m({0.870, 0.442, -0.045}), 0.025);  // HandIndex1
  }
  std::sort(S.begin(), S.end(),
            [](const BodySegment& x, const BodySegment& y) { return x.part < y.part; });
  return S;
}

Vector3d ClosestOnSegment(const BodySegment& s, const Vector3d& x) {
  const Vector3d ab = s.b - s.a;
  const double t = std::clamp((x - s.a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return s.a + t * ab;
}

double NormalisedDistance(const BodySegment& s, const Vector3d& x) {
  const Vector3d ab = s.b - s.a;
  const double len = ab.norm();
  const Vector3d e = ab / len;
  const double t = (x - s.a).dot(e);
  const double overshoot = t < 0 ? -t : (t > len ? t - len : 0.0);
  const double radial = (x - s.a - t * e).norm();
  const double axial_scale = std::min(s.radius, 0.04);
  return std::max(std::hypot(radial / s.radius, overshoot / axial_scale), 0.2);
}

// ---- 3. polygonisation ------------------------------------------------------------------

// Cube corner c = dx + 2 dy + 4 dz. Faces as corner cycles, counter-clockwise
// seen from outside the cube.
constexpr int kFaceCycles[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                   {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};

struct Grid {
  int nx = 0, ny = 0, nz = 0;
  Vector3d origin;
  double h = 0;
  std::vector<double> value;
  double& at(int i, int j, int k) { return value[(static_cast<size_t>(k) * ny + j) * nx + i]; }
  double at(int i, int j, int k) const { return value[(static_cast<size_t>(k) * ny + j) * nx + i]; }
  Vector3d point(int i, int j, int k) const { return origin + h * Vector3d(i, j, k); }
};

struct RawMesh {
  std::vector<Vector3d> vertices;
  std::vector<std::array<int, 3>> faces;
};

// The surface {field = 0} with inside = field < 0. Vertices sit on grid
// edges (one per crossing edge, shared by the four cells around it) plus a
// centre vertex for the rare cell polygons with more than four corners.
RawMesh Polygonize(const Grid& g) {
  RawMesh mesh;
  std::unordered_map<int64_t, int> vertex_of_edge;
  auto edge_vertex = [&](int i, int j, int k, int axis) {
    const int64_t id = ((static_cast<int64_t>(k) * g.ny + j) * g.nx + i) * 3 + axis;
    const auto it = vertex_of_edge.find(id);
    if (it != vertex_of_edge.end()) return it->second;
    int i2 = i, j2 = j, k2 = k;
    (axis == 0 ? i2 : axis == 1 ? j2 : k2) += 1;
    const double fa = g.at(i, j, k), fb = g.at(i2, j2, k2);
    const double t = std::clamp(fa / (fa - fb), 0.02, 0.98);
    mesh.vertices.push_back((1 - t) * g.point(i, j, k) + t * g.point(i2, j2, k2));
    const int v = static_cast<int>(mesh.vertices.size()) - 1;
    vertex_of_edge.emplace(id, v);
    return v;
  };

  for (int k = 0; k + 1 < g.nz; ++k)
    for (int j = 0; j + 1 < g.ny; ++j)
      for (int i = 0; i + 1 < g.nx; ++i) {
        double f[8];
        bool inside[8];
        int n_inside = 0;
        for (int c = 0; c < 8; ++c) {
          f[c] = g.at(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
          inside[c] = f[c] < 0;
          n_inside += inside[c];
        }
        if (n_inside == 0 || n_inside == 8) continue;
        // Segments on the faces, from an "exit" crossing (inside -> outside
        // along the counter-clockwise cycle) to an "entry" crossing, so the
        // inside lies on the left seen from outside the cube. Keyed by the
        // cube edge (corner pair) of the start point.
        int next[8][8];
        for (auto& row : next) std::fill(row, row + 8, -1);
        for (const auto& cyc : kFaceCycles) {
          int cross_from[4], n_cross = 0;
          for (int e = 0; e < 4; ++e)
            if (inside[cyc[e]] != inside[cyc[(e + 1) % 4]]) cross_from[n_cross++] = e;
          if (n_cross == 0) continue;
          // Exit edge ex -> entry edge en (cycle positions). The entry edge is
          // an exit of the neighbouring face, which runs it the other way, so
          // the link is stored under that face's key (reversed corner pair).
          auto link = [&](int ex, int en) {
            next[cyc[ex]][cyc[(ex + 1) % 4]] = cyc[(en + 1) % 4] * 8 + cyc[en];
          };
          if (n_cross == 2) {
            const int a = cross_from[0], b = cross_from[1];
            if (inside[cyc[a]])
              link(a, b);
            else
              link(b, a);
          } else {
            // Ambiguous face: corners alternate. Bilinear saddle value decides
            // whether the inside corners connect across the face.
            const double f0 = f[cyc[0]], f1 = f[cyc[1]], f2 = f[cyc[2]], f3 = f[cyc[3]];
            const double den = f0 + f2 - f1 - f3;
            const double saddle = den != 0 ? (f0 * f2 - f1 * f3) / den : 0.0;
            const bool connected = saddle < 0;
            const int s = inside[cyc[0]] ? 0 : 1;  // first exit edge position
            const int ex1 = s, ex2 = s + 2;
            if (connected) {
              link(ex1, (ex1 + 1) % 4);
              link(ex2, (ex2 + 1) % 4);
            } else {
              link(ex1, (ex1 + 3) % 4);
              link(ex2, (ex2 + 3) % 4);
            }
          }
        }
        // Trace loops. A crossing cube edge is the start of exactly one
        // segment (as an exit in one of its two faces) and the end of one.
        bool used[8][8] = {};
        for (int c0 = 0; c0 < 8; ++c0)
          for (int c1 = 0; c1 < 8; ++c1) {
            if (next[c0][c1] < 0 || used[c0][c1]) continue;
            std::vector<int> loop;
            int a = c0, b = c1;
            while (!used[a][b]) {
              used[a][b] = true;
              const int lo = std::min(a, b), hi = std::max(a, b);
              const int axis = (hi - lo) == 1 ? 0 : (hi - lo) == 2 ? 1 : 2;
              loop.push_back(
                  edge_vertex(i + (lo & 1), j + ((lo >> 1) & 1), k + ((lo >> 2) & 1), axis));
              const int nxt = next[a][b];
              a = nxt / 8;
              b = nxt % 8;
            }
            // The loop turns counter-clockwise around the inside; emit it
            // reversed so that triangle normals point out of the body.
            std::reverse(loop.begin(), loop.end());
            const int m = static_cast<int>(loop.size());
            if (m == 3) {
              mesh.faces.push_back({loop[0], loop[1], loop[2]});
            } else if (m == 4) {
              const auto& V = mesh.vertices;
              const bool d02 = (V[loop[0]] - V[loop[2]]).squaredNorm() <=
                               (V[loop[1]] - V[loop[3]]).squaredNorm();
              if (d02) {
                mesh.faces.push_back({loop[0], loop[1], loop[2]});
                mesh.faces.push_back({loop[0], loop[2], loop[3]});
              } else {
                mesh.faces.push_back({loop[1], loop[2], loop[3]});
                mesh.faces.push_back({loop[1], loop[3], loop[0]});
              }
            } else {
              // A centre vertex keeps every new edge private to this cell.
              Vector3d c = Vector3d::Zero();
              for (const int v : loop) c += mesh.vertices[v];
              mesh.vertices.push_back(c / m);
              const int cv = static_cast<int>(mesh.vertices.size()) - 1;
              for (int e = 0; e < m; ++e) mesh.faces.push_back({cv, loop[e], loop[(e + 1) % m]});
            }
          }
      }
  return mesh;
}

// ---- 4. component filtering and relaxation ----------------------------------------------

int FindRoot(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

// Keeps the largest connected component; returns the number of dropped vertices.
int KeepLargestComponent(RawMesh* mesh) {
  const int n = static_cast<int>(mesh->vertices.size());
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  for (const auto& f : mesh->faces)
    for (int e = 0; e < 2; ++e) {
      const int a = FindRoot(parent, f[e]), b = FindRoot(parent, f[e + 1]);
      if (a != b) parent[a] = b;
    }
  std::vector<int> size(n, 0);
  for (int v = 0; v < n; ++v) ++size[FindRoot(parent, v)];
  const int best = static_cast<int>(std::max_element(size.begin(), size.end()) - size.begin());
  std::vector<int> remap(n, -1);
  RawMesh out;
  for (int v = 0; v < n; ++v)
    if (FindRoot(parent, v) == best) {
      remap[v] = static_cast<int>(out.vertices.size());
      out.vertices.push_back(mesh->vertices[v]);
    }
  for (const auto& f : mesh->faces)
    if (remap[f[0]] >= 0) out.faces.push_back({remap[f[0]], remap[f[1]], remap[f[2]]});
  const int dropped = n - static_cast<int>(out.vertices.size());
  *mesh = std::move(out);
  return dropped;
}

std::vector<std::vector<int>> Neighbours(int n, const std::vector<std::array<int, 3>>& faces) {
  std::vector<std::vector<int>> nb(n);
  for (const auto& f : faces)
    for (int e = 0; e < 3; ++e) {
      nb[f[e]].push_back(f[(e + 1) % 3]);
      nb[f[e]].push_back(f[(e + 2) % 3]);
    }
  for (auto& list : nb) {
    std::sort(list.begin(), list.end());
    list.erase(std::unique(list.begin(), list.end()), list.end());
  }
  return nb;
}

// Moves each vertex halfway to its neighbours' centroid within the tangent
// plane, then back onto the surface by Newton steps along the gradient.
void Relax(RawMesh* mesh, const std::vector<std::vector<int>>& nb, int iterations, double h) {
  auto& V = mesh->vertices;
  const int n = static_cast<int>(V.size());
  constexpr double kEps = 1e-5;
  // Forward-difference gradient, reusing f(x).
  auto gradient = [&](const Vector3d& x, double fx) {
    Vector3d g;
    for (int c = 0; c < 3; ++c) {
      Vector3d y = x;
      y[c] += kEps;
      g[c] = (Field(y) - fx) / kEps;
    }
    return g;
  };
  std::vector<Vector3d> moved(n), normal(n);
  for (int v = 0; v < n; ++v) {
    const Vector3d g = gradient(V[v], Field(V[v]));
    normal[v] = g.norm() > 1e-12 ? Vector3d(g.normalized()) : Vector3d::Zero();
  }
  for (int it = 0; it < iterations; ++it) {
    for (int v = 0; v < n; ++v) {
      Vector3d c = Vector3d::Zero();
      for (const int w : nb[v]) c += V[w];
      c /= static_cast<double>(nb[v].size());
      Vector3d step = 0.5 * (c - V[v]);
      step -= step.dot(normal[v]) * normal[v];
      if (step.norm() > 0.5 * h) step *= 0.5 * h / step.norm();
      Vector3d x = V[v] + step;
      for (int newton = 0; newton < 2; ++newton) {
        const double fx = Field(x);
        const Vector3d gx = gradient(x, fx);
        const double g2 = gx.squaredNorm();
        if (g2 < 1e-12) break;
        if (newton == 1 || std::abs(fx) < 1e-6) normal[v] = gx / std::sqrt(g2);
        Vector3d d = fx / g2 * gx;
        if (d.norm() > 0.5 * h) d *= 0.5 * h / d.norm();
        x -= d;
        if (std::abs(fx) < 1e-6) break;
      }
      moved[v] = x;
    }
    V.swap(moved);
  }
}

double SignedVolume(const RawMesh& mesh) {
  double vol = 0;
  for (const auto& f : mesh.faces)
    vol += mesh.vertices[f[0]].dot(mesh.vertices[f[1]].cross(mesh.vertices[f[2]])) / 6.0;
  return vol;
}

// ---- 5. skinning weights ----------------------------------------------------------------

Eigen::MatrixXd SkinningWeights(const std::vector<Vector3d>& V,
                                const std::vector<std::vector<int>>& nb, int smoothing_iterations) {
  const auto& segments = OpenBodySegments();
  const auto& parents = BodyJointParents();
  const int n = static_cast<int>(V.size());
  std::array<std::vector<int>, kNumBodyJoints> children;
  for (int k = 1; k < kNumBodyJoints; ++k) children[parents[k]].push_back(k);

  Eigen::MatrixXd W = Eigen::MatrixXd::Zero(n, kNumBodyJoints);
  for (int v = 0; v < n; ++v) {
    // Normalised distance to each part's bone: radial distance over the
    // flesh radius, overshoot past the segment ends over min(radius, 4 cm)
    // (flat caps, so a thick trunk does not swallow the neck or the thighs).
    std::array<double, kNumBodyJoints> nd;
    for (const auto& s : segments) nd[s.part] = NormalisedDistance(s, V[v]);
    const int primary = static_cast<int>(std::min_element(nd.begin(), nd.end()) - nd.begin());
    // Restricted to the kinematic neighbourhood of the nearest part, so the
    // inner thighs do not follow the other leg.
    std::vector<int> candidates = children[primary];
    candidates.push_back(primary);
    if (parents[primary] >= 0) candidates.push_back(parents[primary]);
    double sum = 0;
    for (const int k : candidates) {
      const double w = std::pow(nd[k], -6.0);
      W(v, k) = w;
      sum += w;
    }
    W.row(v) /= sum;
  }
  // Smooth over the surface graph (mesh neighbours only, so weights never
  // jump across a gap between limbs).
  using Row = Eigen::Matrix<double, 1, kNumBodyJoints>;
  std::vector<Row> cur(n), next(n);
  for (int v = 0; v < n; ++v) cur[v] = W.row(v);
  for (int it = 0; it < smoothing_iterations; ++it) {
    for (int v = 0; v < n; ++v) {
      Row avg = Row::Zero();
      for (const int w : nb[v]) avg += cur[w];
      next[v] = 0.5 * cur[v] + (0.5 / static_cast<double>(nb[v].size())) * avg;
    }
    cur.swap(next);
  }
  for (int v = 0; v < n; ++v) W.row(v) = cur[v];
  // Keep the 4 largest weights >= 0.01 per vertex, like SMPL's sparse weights.
  for (int v = 0; v < n; ++v) {
    std::array<int, kNumBodyJoints> order;
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return W(v, a) > W(v, b); });
    for (int r = 0; r < kNumBodyJoints; ++r)
      if (r >= 4 || W(v, order[r]) < 0.01) W(v, order[r]) = 0;
    W.row(v) /= W.row(v).sum();
  }
  return W;
}

// ---- 7. joint regressor --------------------------------------------------------------------

// For each joint: the vertices of the joint's own and parent part within a
// slab through the joint perpendicular to its bone; weights closest to
// uniform (least norm) with sum 1 and sum w_i v_i = J exactly, so joints move
// affinely with the vertices.
Eigen::SparseMatrix<double, Eigen::RowMajor> JointRegressor(
    const VertexMatrix& V, const std::vector<int>& part_of_vertex) {
  const auto& J = OpenRestJoints();
  const auto& segments = OpenBodySegments();
  const auto& parents = BodyJointParents();
  const int n = static_cast<int>(V.rows());
  std::vector<Eigen::Triplet<double>> triplets;
  for (int k = 0; k < kNumBodyJoints; ++k) {
    Vector3d axis = Vector3d::UnitY();
    double radius = 0.1;
    for (const auto& s : segments)
      if (s.part == k) {
        axis = (s.b - s.a).normalized();
        radius = s.radius;
      }
    std::vector<int> ring;
    for (double slab = 0.6 * radius; ring.size() < 12 && slab < 1.0; slab *= 1.5) {
      ring.clear();
      for (int i = 0; i < n; ++i) {
        const int p = part_of_vertex[i];
        if (p != k && p != parents[k] && !(k == 0 && parents[p] == 0)) continue;
        const Vector3d d = V.row(i).transpose() - J[k];
        if (std::abs(d.dot(axis)) < slab && d.norm() < 3.0 * radius + 0.05) ring.push_back(i);
      }
    }
    const int m = static_cast<int>(ring.size());
    Eigen::MatrixXd A(4, m);
    for (int c = 0; c < m; ++c) {
      A.block<3, 1>(0, c) = V.row(ring[c]).transpose();
      A(3, c) = 1.0;
    }
    const Eigen::VectorXd w0 = Eigen::VectorXd::Constant(m, 1.0 / m);
    Eigen::Vector4d target;
    target << J[k], 1.0;
    const Eigen::Vector4d residual = target - A * w0;
    const Eigen::Vector4d lambda = (A * A.transpose()).ldlt().solve(residual);
    const Eigen::VectorXd w = w0 + A.transpose() * lambda;
    for (int c = 0; c < m; ++c) triplets.emplace_back(k, ring[c], w[c]);
  }
  Eigen::SparseMatrix<double, Eigen::RowMajor> R(kNumBodyJoints, n);
  R.setFromTriplets(triplets.begin(), triplets.end());
  return R;
}

}  // namespace

bool OpenBodyOptions::IsValid(std::string* error) const {
  auto fail = [&](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  if (!(voxel_size >= 0.008 && voxel_size <= 0.05))
    return fail("voxel_size must be in [0.008, 0.05] m");
  if (relax_iterations < 0 || relax_iterations > 50)
    return fail("relax_iterations must be in [0, 50]");
  if (weight_smoothing_iterations < 0 || weight_smoothing_iterations > 200)
    return fail("weight_smoothing_iterations must be in [0, 200]");
  if (!(std::abs(height_step) < 0.5) || !(std::abs(girth_step) < 0.5))
    return fail("height_step and girth_step must be in (-0.5, 0.5)");
  return true;
}

const std::array<Vector3d, kNumBodyJoints>& OpenRestJoints() {
  static const std::array<Vector3d, kNumBodyJoints> joints = MakeRestJoints();
  return joints;
}

const std::vector<BodySegment>& OpenBodySegments() {
  static const std::vector<BodySegment> segments = MakeSegments();
  return segments;
}

double OpenBodyField(const Vector3d& x_in_body) { return Field(x_in_body); }

BodyModel BuildOpenBodyModel(const OpenBodyOptions& options, OpenBodyReport* report) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("open body options", "", error);
  const auto t0 = std::chrono::steady_clock::now();
  const double h = options.voxel_size;

  // 3. Sample the field on a grid covering the body with a 2-cell margin.
  // Values are capped at 3h: a crossing edge (length h) only needs exact
  // values below that, since the field's slope stays below 3.
  Grid g;
  g.h = h;
  const Vector3d lo(-0.93, -0.98, -0.16), hi(0.93, 0.83, 0.22);
  g.origin = lo - Vector3d::Constant(2 * h);
  g.origin.x() = -h * std::ceil(-g.origin.x() / h);  // a grid plane at x = 0: left/right symmetric
  g.nx = 2 * static_cast<int>(std::lround(-g.origin.x() / h)) + 1;
  g.ny = static_cast<int>(std::ceil((hi.y() - lo.y()) / h)) + 5;
  g.nz = static_cast<int>(std::ceil((hi.z() - lo.z()) / h)) + 5;
  g.value.resize(static_cast<size_t>(g.nx) * g.ny * g.nz);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) g.at(i, j, k) = CappedField(g.point(i, j, k), 3 * h);
  RawMesh mesh = Polygonize(g);
  const int raw_vertices = static_cast<int>(mesh.vertices.size());

  // 4. One component, relaxed.
  const int dropped = KeepLargestComponent(&mesh);
  const int n = static_cast<int>(mesh.vertices.size());
  const auto nb = Neighbours(n, mesh.faces);
  Relax(&mesh, nb, options.relax_iterations, h);
  if (SignedVolume(mesh) < 0)  // cannot happen with the cycle convention; kept as a guard
    for (auto& f : mesh.faces) std::swap(f[1], f[2]);

  BodyModel model;
  model.name = "oanbv-open-v1";
  model.source = "procedural";
  model.v_template.resize(n, 3);
  for (int v = 0; v < n; ++v) model.v_template.row(v) = mesh.vertices[v].transpose();
  model.faces.resize(static_cast<int>(mesh.faces.size()), 3);
  for (size_t f = 0; f < mesh.faces.size(); ++f)
    for (int c = 0; c < 3; ++c) model.faces(f, c) = mesh.faces[f][c];
  model.parents = BodyJointParents();

  // 5. Skinning weights and labels.
  model.weights = SkinningWeights(mesh.vertices, nb, options.weight_smoothing_iterations);
  std::vector<int> label(n);
  for (int v = 0; v < n; ++v) model.weights.row(v).maxCoeff(&label[v]);

  // 6. Shape directions.
  const auto& segments = OpenBodySegments();
  // Girth scale per part: full on the trunk and thighs, less on the
  // extremities, a little on the head.
  static const double kGirth[kNumBodyParts] = {1.0, 1.0, 1.0, 1.0, 0.8, 0.8, 1.0, 0.3,
                                               0.3, 1.0, 0.3, 0.3, 0.5, 1.0, 1.0, 0.15,
                                               0.8, 0.8, 0.7, 0.7, 0.3, 0.3, 0.3, 0.3};
  model.shapedirs = Eigen::MatrixXd::Zero(3 * n, 2);
  for (int v = 0; v < n; ++v) {
    const Vector3d x = mesh.vertices[v];
    model.shapedirs.block<3, 1>(3 * v, 0) =
        options.height_step * x;  // about the pelvis at the origin
    Vector3d radial = Vector3d::Zero();
    for (const auto& s : segments) {
      const double w = model.weights(v, s.part);
      if (w > 0) radial += w * kGirth[s.part] * (x - ClosestOnSegment(s, x));
    }
    model.shapedirs.block<3, 1>(3 * v, 1) = options.girth_step * radial;
  }
  model.posedirs = Eigen::MatrixXd::Zero(3 * n, 0);

  // 7. Joint regressor.
  model.J_regressor = JointRegressor(model.v_template, label);

  FinalizeBodyModel(&model);
  if (report) {
    report->grid_size = {g.nx, g.ny, g.nz};
    report->raw_vertices = raw_vertices;
    report->dropped_vertices = dropped;
    report->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return model;
}

namespace {
struct CachedOpenModel {
  OpenBodyReport report;
  BodyModel model;
  CachedOpenModel() { model = BuildOpenBodyModel(OpenBodyOptions(), &report); }
};
const CachedOpenModel& Cached() {
  static const CachedOpenModel cached;  // built once, thread-safe (C++11 statics)
  return cached;
}
}  // namespace

const BodyModel& OpenBodyModel() { return Cached().model; }
const OpenBodyReport& OpenBodyModelReport() { return Cached().report; }

}  // namespace oanbv
