#include "datasets/sim_scene.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>

#include <assimp/material.h>
#include <assimp/scene.h>
#include <assimp/Exporter.hpp>

#include "core/geometry/error.h"

namespace oanbv {

// ------------------------------------------------------------------ random --

double SimRandom::Uniform() {
  const uint64_t a = state_() >> 5;  // 27 bits
  const uint64_t b = state_() >> 6;  // 26 bits
  return (static_cast<double>(a) * 67108864.0 + static_cast<double>(b)) / 9007199254740992.0;
}

int SimRandom::Int(int n) {
  if (n <= 1) return 0;
  const int i = static_cast<int>(Uniform() * n);
  return std::min(i, n - 1);
}

double SimRandom::Normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u = Uniform();
  while (u <= 1e-300) u = Uniform();
  const double v = Uniform();
  const double r = std::sqrt(-2.0 * std::log(u));
  const double a = 2.0 * M_PI * v;
  spare_ = r * std::sin(a);
  has_spare_ = true;
  return r * std::cos(a);
}

uint32_t SubSeed(uint32_t seed, uint32_t stream) {
  // splitmix64 finaliser over (seed, stream).
  uint64_t z = (static_cast<uint64_t>(seed) << 32) ^ (0x9E3779B97F4A7C15ull * (stream + 1));
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return static_cast<uint32_t>(z ^ (z >> 32));
}

// ------------------------------------------------------------ vocabularies --

const char* ToString(SceneFamily family) {
  return family == SceneFamily::kIndoor ? "indoor" : "outdoor";
}
bool SceneFamilyFromString(const std::string& name, SceneFamily* family) {
  if (name == "indoor")
    *family = SceneFamily::kIndoor;
  else if (name == "outdoor")
    *family = SceneFamily::kOutdoor;
  else
    return false;
  return true;
}

const char* ToString(ObjectKind kind) {
  switch (kind) {
    case ObjectKind::kGround:
      return "ground";
    case ObjectKind::kWall:
      return "wall";
    case ObjectKind::kTable:
      return "table";
    case ObjectKind::kFurniture:
      return "furniture";
    case ObjectKind::kShelf:
      return "shelf";
    case ObjectKind::kDebris:
      return "debris";
    case ObjectKind::kClutter:
      return "clutter";
    case ObjectKind::kRubble:
      return "rubble";
    case ObjectKind::kVehicle:
      return "vehicle";
    case ObjectKind::kPole:
      return "pole";
    case ObjectKind::kTree:
      return "tree";
    case ObjectKind::kLargeOccluder:
      return "large_occluder";
  }
  return "unknown";
}

const char* ToString(PlacementMode mode) {
  switch (mode) {
    case PlacementMode::kFloor:
      return "floor";
    case PlacementMode::kAgainstWall:
      return "against_wall";
    case PlacementMode::kUnderTable:
      return "under_table";
  }
  return "unknown";
}
bool PlacementModeFromString(const std::string& name, PlacementMode* mode) {
  if (name == "floor")
    *mode = PlacementMode::kFloor;
  else if (name == "against_wall")
    *mode = PlacementMode::kAgainstWall;
  else if (name == "under_table")
    *mode = PlacementMode::kUnderTable;
  else
    return false;
  return true;
}

namespace {

// One sub-environment: extent and object mix. Indoor and outdoor use
// different fields (see the tables below).
struct EnvSpec {
  const char* name;
  double sx_lo, sx_hi, sy_lo, sy_hi;                // extent, m
  double wall_height;                               // indoor room walls, m
  int partitions;                                   // indoor partition walls (with a doorway)
  double w_floor, w_wall, w_table;                  // person site mode weights
  int furniture, shelves, fallen, debris, clutter;  // indoor counts
  double roughness;                                 // outdoor terrain amplitude, m
  int rubble, wall_fragments, vehicles, poles, trees, large;  // outdoor counts
};

// clang-format off
const EnvSpec kIndoor[kNumSubEnvironments] = {
  // name                sx         sy         wall_h part  floor wall table furn shelf fall debr clut
  {"office",            8, 10,     7, 9,      2.7, 1,   1.0, 1.0, 1.5,   5, 2, 1, 3,  8, 0, 0,0,0,0,0,0},
  {"open_office",      11, 14,     9, 12,     3.0, 0,   1.0, 1.0, 2.0,   9, 2, 1, 3, 10, 0, 0,0,0,0,0,0},
  {"corridor",         12, 15,   3.6, 4.2,    2.6, 0,   1.0, 2.0, 0.0,   1, 2, 1, 4,  8, 0, 0,0,0,0,0,0},
  {"classroom",         9, 11,     8, 10,     3.0, 0,   1.0, 1.0, 2.0,   8, 1, 0, 2, 10, 0, 0,0,0,0,0,0},
  {"living_room",       7,  9,     6, 8,      2.6, 1,   1.0, 1.0, 1.0,   4, 1, 1, 2, 10, 0, 0,0,0,0,0,0},
  {"bedroom",           6,  8,     6, 7,      2.6, 0,   1.5, 1.0, 0.5,   3, 1, 1, 2,  8, 0, 0,0,0,0,0,0},
  {"kitchen",           6,  8,     5, 7,      2.6, 0,   1.0, 1.5, 1.0,   4, 2, 1, 2, 12, 0, 0,0,0,0,0,0},
  {"warehouse",        14, 18,    12, 15,     4.5, 0,   1.5, 1.0, 0.5,   2, 6, 3, 5, 12, 0, 0,0,0,0,0,0},
  {"storage_room",      6,  8,     6, 8,      2.8, 0,   1.0, 1.0, 0.5,   2, 4, 2, 3, 14, 0, 0,0,0,0,0,0},
  {"hospital_ward",    10, 12,     7, 9,      2.8, 1,   1.0, 1.0, 0.5,   6, 1, 0, 2,  8, 0, 0,0,0,0,0,0},
  {"library",          10, 12,     9, 11,     3.2, 0,   1.0, 1.0, 1.0,   3, 6, 2, 2, 10, 0, 0,0,0,0,0,0},
  {"lobby",            12, 15,    10, 12,     3.5, 0,   1.5, 1.0, 1.0,   5, 0, 0, 3,  8, 0, 0,0,0,0,0,0},
  {"basement",          8, 11,     7, 10,     2.4, 1,   1.0, 1.0, 0.5,   2, 3, 2, 5, 14, 0, 0,0,0,0,0,0},
  {"garage",           10, 13,     7, 9,      3.0, 0,   1.5, 1.0, 0.5,   2, 3, 1, 4, 12, 0, 0,0,0,0,0,0},
  {"collapsed_office",  9, 12,     8, 10,     2.7, 1,   2.0, 1.0, 1.0,   5, 2, 3, 8, 16, 0, 0,0,0,0,0,0},
};
const EnvSpec kOutdoor[kNumSubEnvironments] = {
  // name                 sx        sy               floor wall           rough  rubb wall veh pole tree large
  {"street",            18, 22,  12, 14,  0, 0,     2.0, 1.0, 0,  0,0,0,0,4,  0.04, 2, 2, 3, 4,  2, 1},
  {"alley",             16, 20,   7, 9,   0, 0,     2.0, 1.0, 0,  0,0,0,0,5,  0.03, 2, 3, 1, 2,  0, 2},
  {"parking_lot",       18, 22,  16, 20,  0, 0,     2.0, 1.0, 0,  0,0,0,0,3,  0.02, 1, 1, 6, 3,  1, 0},
  {"rubble_field",      16, 20,  16, 20,  0, 0,     2.0, 1.0, 0,  0,0,0,0,8,  0.12, 8, 3, 0, 1,  0, 1},
  {"construction_site", 18, 22,  16, 20,  0, 0,     2.0, 1.0, 0,  0,0,0,0,8,  0.08, 4, 3, 1, 2,  0, 4},
  {"collapsed_building",16, 20,  16, 18,  0, 0,     2.0, 1.5, 0,  0,0,0,0,10, 0.10, 7, 6, 0, 1,  0, 2},
  {"park",              18, 22,  18, 22,  0, 0,     2.0, 1.0, 0,  0,0,0,0,3,  0.08, 0, 1, 0, 3, 10, 1},
  {"forest_edge",       18, 22,  18, 22,  0, 0,     2.0, 0.5, 0,  0,0,0,0,6,  0.12, 1, 1, 0, 0, 16, 1},
  {"plaza",             18, 22,  18, 22,  0, 0,     2.0, 1.0, 0,  0,0,0,0,3,  0.02, 2, 2, 1, 6,  3, 3},
  {"rail_yard",         20, 24,  14, 16,  0, 0,     2.0, 1.0, 0,  0,0,0,0,6,  0.05, 2, 1, 0, 5,  0, 6},
  {"market",            16, 20,  14, 18,  0, 0,     2.0, 1.0, 0,  0,0,0,0,6,  0.03, 2, 2, 2, 4,  1, 5},
  {"industrial_yard",   20, 24,  16, 20,  0, 0,     2.0, 1.0, 0,  0,0,0,0,6,  0.05, 3, 2, 2, 4,  0, 5},
  {"bridge_underpass",  18, 22,  10, 12,  0, 0,     2.0, 1.0, 0,  0,0,0,0,5,  0.04, 2, 4, 2, 2,  0, 2},
  {"village",           18, 22,  18, 22,  0, 0,     2.0, 1.0, 0,  0,0,0,0,5,  0.08, 3, 4, 1, 2,  5, 2},
  {"checkpoint",        18, 22,  14, 18,  0, 0,     2.0, 1.0, 0,  0,0,0,0,4,  0.04, 2, 3, 3, 4,  1, 4},
};
// clang-format on

const EnvSpec& Spec(SceneFamily family, int env) {
  return family == SceneFamily::kIndoor ? kIndoor[env] : kOutdoor[env];
}

using render::Color;
using render::TriangleMesh;

Color Jitter(const Color& c, SimRandom& rng, double amount = 0.12) {
  const double f = 1.0 + rng.Uniform(-amount, amount);
  auto ch = [f](uint8_t v) {
    return static_cast<uint8_t>(std::clamp(std::lround(v * f), 0L, 255L));
  };
  return {ch(c.r), ch(c.g), ch(c.b)};
}

Color Pick(SimRandom& rng, std::initializer_list<Color> palette) {
  const int i = rng.Int(static_cast<int>(palette.size()));
  return Jitter(*(palette.begin() + i), rng);
}

void PushColors(TriangleMesh* mesh, size_t from, const Color& color) {
  mesh->vertex_colors.resize(mesh->vertices.size(), color);
  for (size_t i = from; i < mesh->vertices.size(); ++i) mesh->vertex_colors[i] = color;
}

void AppendQuad(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c,
                const Eigen::Vector3d& d, TriangleMesh* mesh) {
  const int base = static_cast<int>(mesh->vertices.size());
  for (const auto* p : {&a, &b, &c, &d}) mesh->vertices.push_back(p->cast<float>());
  mesh->triangles.emplace_back(base, base + 1, base + 2);
  mesh->triangles.emplace_back(base, base + 2, base + 3);
}

Rigid3d Pose(const Eigen::Vector3d& t, double yaw, double roll = 0, double pitch = 0) {
  Rigid3d p = Rigid3d::Identity();
  p.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  p.translation() = t;
  return p;
}

// Value noise on a lattice of spacing `cell` (m), smooth-step interpolated.
double ValueNoise(uint32_t seed, double x, double y, double cell) {
  const double gx = x / cell, gy = y / cell;
  const int ix = static_cast<int>(std::floor(gx)), iy = static_cast<int>(std::floor(gy));
  const double fx = gx - ix, fy = gy - iy;
  auto lattice = [seed](int i, int j) {
    const uint32_t h = SubSeed(
        seed, (static_cast<uint32_t>(i) * 73856093u) ^ (static_cast<uint32_t>(j) * 19349663u));
    return h / 4294967295.0 * 2.0 - 1.0;
  };
  auto s = [](double t) { return t * t * (3 - 2 * t); };
  const double a = lattice(ix, iy), b = lattice(ix + 1, iy), c = lattice(ix, iy + 1),
               d = lattice(ix + 1, iy + 1);
  const double u = s(fx), v = s(fy);
  return (a * (1 - u) + b * u) * (1 - v) + (c * (1 - u) + d * u) * v;
}

// A part of a compound object in the object's own frame.
struct LocalBox {
  Eigen::Vector3d centre;
  Eigen::Vector3d half;
  Color color;
  Rigid3d rotation = Rigid3d::Identity();  // extra local rotation about the centre
};

class Builder {
 public:
  Builder(const SceneOptions& options)
      : rng_(SubSeed(options.seed, 1000u + static_cast<uint32_t>(options.env) +
                                       (options.family == SceneFamily::kOutdoor ? 100u : 0u))),
        spec_(Spec(options.family, options.env)) {
    scene_.options = options;
    scene_.env_name = spec_.name;
  }

  SimScene Build() {
    if (scene_.options.family == SceneFamily::kIndoor)
      BuildIndoor();
    else
      BuildOutdoor();
    for (auto& o : scene_.objects) MeshObject(&o);
    return std::move(scene_);
  }

 private:
  // ---- bookkeeping ---------------------------------------------------------

  struct Footprint {
    Eigen::AlignedBox2d box;
  };

  SceneObject& NewObject(ObjectKind kind, const Color& color) {
    SceneObject o;
    const int n = ++counts_[static_cast<int>(kind)];
    std::ostringstream name;
    name << ToString(kind) << "_" << (n < 10 ? "0" : "") << n;
    o.name = name.str();
    o.kind = kind;
    o.color = color;
    o.instance_id = kind == ObjectKind::kGround ? kSimGroundInstanceId : next_id_++;
    scene_.objects.push_back(std::move(o));
    box_colors_.emplace_back();
    return scene_.objects.back();
  }

  static Eigen::AlignedBox2d BoxFootprint(const SolidBox& b) {
    Eigen::AlignedBox2d fp;
    for (int i = 0; i < 8; ++i) {
      const Eigen::Vector3d c((i & 1 ? 1 : -1) * b.half.x(), (i & 2 ? 1 : -1) * b.half.y(),
                              (i & 4 ? 1 : -1) * b.half.z());
      fp.extend((b.world_from_box * c).head<2>());
    }
    return fp;
  }

  Eigen::AlignedBox2d Footprint(const std::vector<SolidBox>& boxes,
                                const std::vector<SolidCylinder>& cylinders) const {
    Eigen::AlignedBox2d fp;
    for (const auto& b : boxes) fp.extend(BoxFootprint(b));
    for (const auto& c : cylinders) {
      fp.extend(c.base.head<2>() - Eigen::Vector2d::Constant(c.radius));
      fp.extend(c.base.head<2>() + Eigen::Vector2d::Constant(c.radius));
    }
    return fp;
  }

  bool Inside(const Eigen::AlignedBox2d& fp, double margin) const {
    Eigen::AlignedBox2d inner(scene_.bounds.min() + Eigen::Vector2d::Constant(margin),
                              scene_.bounds.max() - Eigen::Vector2d::Constant(margin));
    return inner.contains(fp);
  }

  bool Free(const Eigen::AlignedBox2d& fp, double margin) const {
    Eigen::AlignedBox2d grown(fp.min() - Eigen::Vector2d::Constant(margin),
                              fp.max() + Eigen::Vector2d::Constant(margin));
    for (const auto& o : occupied_)
      if (o.intersects(grown)) return false;
    return true;
  }

  bool ClearOfSites(const Eigen::AlignedBox2d& fp, double radius) const {
    for (const auto& s : scene_.sites) {
      const Eigen::Vector2d q = s.xy.cwiseMax(fp.min()).cwiseMin(fp.max());
      if ((q - s.xy).norm() < radius) return false;
    }
    return true;
  }

  // Boxes of a compound object in world: world_from_local * part; dropped so
  // the lowest corner rests on the ground (sunk by `sink` m).
  std::vector<std::pair<SolidBox, Color>> Place(const std::vector<LocalBox>& parts,
                                                const Rigid3d& world_from_local, bool drop,
                                                double sink) const {
    std::vector<std::pair<SolidBox, Color>> out;
    for (const auto& p : parts) {
      SolidBox b;
      b.world_from_box = world_from_local * Eigen::Translation3d(p.centre) * p.rotation;
      b.half = p.half;
      out.emplace_back(b, p.color);
    }
    if (drop) {
      double lowest = 1e9;
      for (const auto& [b, c] : out)
        for (int i = 0; i < 8; ++i) {
          const Eigen::Vector3d x =
              b.world_from_box * Eigen::Vector3d((i & 1 ? 1 : -1) * b.half.x(),
                                                 (i & 2 ? 1 : -1) * b.half.y(),
                                                 (i & 4 ? 1 : -1) * b.half.z());
          lowest = std::min(lowest, x.z() - scene_.terrain.HeightAt(x.x(), x.y()));
        }
      const double dz = -sink - lowest;
      for (auto& [b, c] : out) b.world_from_box.translation().z() += dz;
    }
    return out;
  }

  // Tries to add a compound object at random poses produced by `propose`
  // until one fits. Returns the object index or -1.
  template <typename Propose>
  int TryAdd(ObjectKind kind, const Color& color, const std::vector<LocalBox>& parts,
             Propose propose, int tries, double margin, double site_clearance, bool occupy,
             bool check_free, double sink) {
    for (int t = 0; t < tries; ++t) {
      const Rigid3d world_from_local = propose();
      auto boxes = Place(parts, world_from_local, true, sink);
      std::vector<SolidBox> solids;
      for (auto& [b, c] : boxes) solids.push_back(b);
      const Eigen::AlignedBox2d fp = Footprint(solids, {});
      if (!Inside(fp, 0.05)) continue;
      if (check_free && !Free(fp, margin)) continue;
      if (site_clearance > 0 && !ClearOfSites(fp, site_clearance)) continue;
      SceneObject& o = NewObject(kind, color);
      o.boxes = solids;
      for (auto& [b, c] : boxes) box_colors_.back().push_back(c);
      if (occupy) occupied_.push_back(fp);
      return static_cast<int>(scene_.objects.size()) - 1;
    }
    return -1;
  }

  Eigen::Vector3d RandomGroundPoint(double margin) {
    const double x =
        rng_.Uniform(scene_.bounds.min().x() + margin, scene_.bounds.max().x() - margin);
    const double y =
        rng_.Uniform(scene_.bounds.min().y() + margin, scene_.bounds.max().y() - margin);
    return {x, y, scene_.terrain.HeightAt(x, y)};
  }

  int Scaled(int n) {
    const double v = n * scene_.options.clutter_scale;
    const int base = static_cast<int>(std::floor(v));
    return base + (rng_.Uniform() < v - base ? 1 : 0);
  }

  // ---- object shapes (local frame: z up from 0, centred in xy) --------------

  std::vector<LocalBox> TableParts(double len, double wid, double h, const Color& c) {
    std::vector<LocalBox> p;
    const double top = 0.035;
    p.push_back({{0, 0, h - top / 2}, {len / 2, wid / 2, top / 2}, c});
    const double leg = 0.025;
    for (int sx : {-1, 1})
      for (int sy : {-1, 1})
        p.push_back({{sx * (len / 2 - 0.06), sy * (wid / 2 - 0.06), (h - top) / 2},
                     {leg, leg, (h - top) / 2},
                     c});
    return p;
  }

  std::vector<LocalBox> ShelfParts(double width, double depth, double h, const Color& c,
                                   const Color& goods) {
    std::vector<LocalBox> p;
    const double t = 0.02;
    p.push_back({{-width / 2 + t, 0, h / 2}, {t, depth / 2, h / 2}, c});
    p.push_back({{width / 2 - t, 0, h / 2}, {t, depth / 2, h / 2}, c});
    p.push_back({{0, -depth / 2 + t / 2, h / 2}, {width / 2, t / 2, h / 2}, c});
    const int levels = 4;
    for (int i = 0; i <= levels; ++i) {
      const double z = std::max(t, i * (h - t) / levels);
      p.push_back({{0, 0, z}, {width / 2, depth / 2, t}, c});
      if (i < levels && rng_.Bernoulli(0.7)) {
        const double gw = rng_.Uniform(0.2, width / 2 - 0.05);
        const double gh = rng_.Uniform(0.08, (h - t) / levels * 0.7);
        p.push_back({{rng_.Uniform(-width / 4, width / 4), 0, z + t + gh / 2},
                     {gw / 2, depth / 2 - 0.04, gh / 2},
                     goods});
      }
    }
    return p;
  }

  std::vector<LocalBox> BlockParts(double lx, double ly, double lz, const Color& c) {
    return {{{0, 0, lz / 2}, {lx / 2, ly / 2, lz / 2}, c}};
  }

  std::vector<LocalBox> SofaParts(const Color& c) {
    const double len = rng_.Uniform(1.6, 2.2), dep = 0.85;
    return {{{0, 0, 0.22}, {len / 2, dep / 2, 0.22}, c},
            {{0, -dep / 2 + 0.1, 0.45}, {len / 2, 0.1, 0.45}, c},
            {{-len / 2 + 0.1, 0, 0.33}, {0.1, dep / 2, 0.33}, c},
            {{len / 2 - 0.1, 0, 0.33}, {0.1, dep / 2, 0.33}, c}};
  }

  std::vector<LocalBox> BedParts(const Color& frame, const Color& sheet) {
    const double len = 2.0, wid = rng_.Uniform(0.9, 1.5);
    return {{{0, 0, 0.2}, {len / 2, wid / 2, 0.2}, frame},
            {{0, 0, 0.5}, {len / 2 - 0.02, wid / 2 - 0.02, 0.1}, sheet},
            {{-len / 2 + 0.03, 0, 0.45}, {0.03, wid / 2, 0.45}, frame}};
  }

  std::vector<LocalBox> PlankParts(const Color& c) {
    const double len = rng_.Uniform(0.8, 2.0), wid = rng_.Uniform(0.08, 0.3),
                 th = rng_.Uniform(0.03, 0.1);
    LocalBox b{{0, 0, th / 2}, {len / 2, wid / 2, th / 2}, c};
    b.rotation = Eigen::AngleAxisd(rng_.Uniform(-0.35, 0.35), Eigen::Vector3d::UnitY()) *
                 Eigen::AngleAxisd(rng_.Uniform(-0.3, 0.3), Eigen::Vector3d::UnitX());
    return {b};
  }

  std::vector<LocalBox> DebrisPileParts(const Color& c) {
    std::vector<LocalBox> p;
    const int n = 3 + rng_.Int(4);
    for (int i = 0; i < n; ++i) {
      auto plank = PlankParts(c)[0];
      plank.centre += Eigen::Vector3d(rng_.Uniform(-0.3, 0.3), rng_.Uniform(-0.3, 0.3),
                                      rng_.Uniform(0.0, 0.35));
      plank.rotation =
          Eigen::AngleAxisd(rng_.Uniform(-M_PI, M_PI), Eigen::Vector3d::UnitZ()) * plank.rotation;
      p.push_back(plank);
    }
    return p;
  }

  std::vector<LocalBox> RubbleParts(double radius, double peak,
                                    std::initializer_list<Color> palette) {
    std::vector<LocalBox> p;
    const int n = static_cast<int>(10 + 18 * radius);
    for (int i = 0; i < n; ++i) {
      const double r = radius * std::sqrt(rng_.Uniform()), a = rng_.Uniform(-M_PI, M_PI);
      const Eigen::Vector3d half(rng_.Uniform(0.05, 0.25), rng_.Uniform(0.05, 0.22),
                                 rng_.Uniform(0.04, 0.15));
      const double z = peak * (1.0 - r / radius) * rng_.Uniform(0.6, 1.0);
      LocalBox b{{r * std::cos(a), r * std::sin(a), z + half.z() * 0.3}, half, Pick(rng_, palette)};
      b.rotation = Pose(Eigen::Vector3d::Zero(), rng_.Uniform(-M_PI, M_PI), rng_.Uniform(-0.5, 0.5),
                        rng_.Uniform(-0.5, 0.5));
      p.push_back(b);
    }
    return p;
  }

  std::vector<LocalBox> WallFragmentParts(double len, double thick, double h_lo, double h_hi,
                                          const Color& c) {
    std::vector<LocalBox> p;
    const int k = 3 + rng_.Int(4);
    for (int i = 0; i < k; ++i) {
      const double seg = len / k;
      const double h = rng_.Uniform(h_lo, h_hi);
      p.push_back({{-len / 2 + seg * (i + 0.5), 0, h / 2}, {seg / 2 + 0.005, thick / 2, h / 2}, c});
    }
    return p;
  }

  std::vector<LocalBox> VehicleParts(const Color& body) {
    const Color glass{60, 70, 85}, tyre{25, 25, 25};
    const double len = rng_.Uniform(3.8, 4.8), wid = rng_.Uniform(1.7, 1.9);
    std::vector<LocalBox> p;
    p.push_back({{0, 0, 0.3 + 0.35}, {len / 2, wid / 2, 0.35}, body});
    p.push_back({{-0.2, 0, 1.0 + 0.25}, {len * 0.27, wid / 2 - 0.08, 0.25}, glass});
    for (int sx : {-1, 1})
      for (int sy : {-1, 1})
        p.push_back(
            {{sx * (len / 2 - 0.7), sy * (wid / 2 - 0.15), 0.32}, {0.32, 0.12, 0.32}, tyre});
    return p;
  }

  // ---- indoor ------------------------------------------------------------------

  void AddWall(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double thick, double z0,
               double z1, const Color& c) {
    const Eigen::Vector2d d = b - a;
    const double len = d.norm();
    if (len < 0.05) return;
    SceneObject& o = NewObject(ObjectKind::kWall, c);
    SolidBox box;
    const Eigen::Vector2d m = 0.5 * (a + b);
    box.world_from_box = Pose({m.x(), m.y(), 0.5 * (z0 + z1)}, std::atan2(d.y(), d.x()));
    box.half = {len / 2, thick / 2, 0.5 * (z1 - z0)};
    o.boxes.push_back(box);
    box_colors_.back().push_back(c);
    walls_.push_back(static_cast<int>(scene_.objects.size()) - 1);
  }

  void BuildIndoor() {
    const double sx = rng_.Uniform(spec_.sx_lo, spec_.sx_hi);
    const double sy = rng_.Uniform(spec_.sy_lo, spec_.sy_hi);
    scene_.bounds = Eigen::AlignedBox2d(Eigen::Vector2d(0, 0), Eigen::Vector2d(sx, sy));
    scene_.terrain.origin = {-5, -5};
    scene_.terrain.spacing = std::max(sx, sy) + 10;
    scene_.terrain.nx = scene_.terrain.ny = 2;
    scene_.terrain.z.assign(4, 0.0);

    // 1. Floor (tiles of 1 m in two shades, so the images have texture).
    const Color floor_a = Pick(rng_, {{150, 150, 145}, {165, 140, 110}, {120, 120, 125}});
    const Color floor_b = Jitter(floor_a, rng_, 0.05);
    SceneObject& ground = NewObject(ObjectKind::kGround, floor_a);
    ground.has_terrain = true;
    indoor_floor_ = {floor_a, floor_b};

    // 2. Outer walls (just outside the bounds) and partitions with doorways.
    const double H = spec_.wall_height, t = 0.2;
    const Color wall_c = Pick(rng_, {{220, 214, 200}, {200, 205, 210}, {215, 200, 180}});
    AddWall({-t / 2, -t / 2}, {sx + t / 2, -t / 2}, t, 0, H, wall_c);
    AddWall({sx + t / 2, -t / 2}, {sx + t / 2, sy + t / 2}, t, 0, H, wall_c);
    AddWall({sx + t / 2, sy + t / 2}, {-t / 2, sy + t / 2}, t, 0, H, wall_c);
    AddWall({-t / 2, sy + t / 2}, {-t / 2, -t / 2}, t, 0, H, wall_c);
    for (int p = 0; p < spec_.partitions; ++p) {
      // Along y at x = xp (first) or along x at y = yp (second).
      const bool along_y = p % 2 == 0;
      const double span = along_y ? sy : sx;
      const double pos = (along_y ? sx : sy) * rng_.Uniform(0.38, 0.62);
      const double door_w = rng_.Uniform(1.1, 1.5);
      const double door_c = rng_.Uniform(1.0 + door_w / 2, span - 1.0 - door_w / 2);
      auto pt = [&](double s) {
        return along_y ? Eigen::Vector2d(pos, s) : Eigen::Vector2d(s, pos);
      };
      const double pt_ = 0.12;
      AddWall(pt(0), pt(door_c - door_w / 2), pt_, 0, H, wall_c);
      AddWall(pt(door_c + door_w / 2), pt(span), pt_, 0, H, wall_c);
      AddWall(pt(door_c - door_w / 2), pt(door_c + door_w / 2), pt_, 2.1, H, wall_c);
      // Keep the doorway and its approach free.
      Eigen::AlignedBox2d door;
      door.extend(pt(door_c - door_w / 2));
      door.extend(pt(door_c + door_w / 2));
      door.extend(door.min() - Eigen::Vector2d::Constant(0.9));
      door.extend(door.max() + Eigen::Vector2d::Constant(0.9));
      occupied_.push_back(door);
      partitions_.push_back({along_y, pos});
    }

    // 3. The person site, its anchor and occluders.
    MakeIndoorSite();

    // 4. Fill: shelves against walls, furniture, fallen shelves, debris, clutter.
    const Color wood = Pick(rng_, {{140, 100, 60}, {170, 130, 85}, {110, 80, 55}});
    const Color metal = Pick(rng_, {{120, 130, 140}, {70, 90, 130}, {150, 150, 150}});
    const Color goods = Pick(rng_, {{190, 160, 110}, {180, 60, 50}, {60, 120, 170}});
    for (int i = 0, n = Scaled(spec_.shelves); i < n; ++i) {
      const double w = rng_.Uniform(0.8, 1.6), d = rng_.Uniform(0.35, 0.55),
                   h = rng_.Uniform(1.4, std::min(2.2, H - 0.2));
      auto parts = ShelfParts(w, d, h, metal, goods);
      TryAdd(
          ObjectKind::kShelf, metal, parts, [&] { return AgainstWallPose(d); }, 30, 0.1, 1.8, true,
          true, 0);
    }
    for (int i = 0, n = Scaled(spec_.furniture); i < n; ++i) AddFurniture(wood);
    for (int i = 0, n = Scaled(spec_.fallen); i < n; ++i) {
      const double w = rng_.Uniform(0.8, 1.4), d = rng_.Uniform(0.35, 0.5),
                   h = rng_.Uniform(1.4, 2.0);
      auto parts = ShelfParts(w, d, h, metal, goods);
      const double tilt = rng_.Uniform(1.2, 1.57) * (rng_.Bernoulli(0.5) ? 1 : -1);
      TryAdd(
          ObjectKind::kShelf, metal, parts,
          [&] { return Pose(RandomGroundPoint(0.8), rng_.Uniform(-M_PI, M_PI), tilt); }, 30, 0.1,
          2.0, true, true, 0);
    }
    const Color debris_c = Pick(rng_, {{150, 120, 90}, {160, 160, 155}, {120, 95, 70}});
    for (int i = 0, n = Scaled(spec_.debris); i < n; ++i)
      TryAdd(
          ObjectKind::kDebris, debris_c, DebrisPileParts(debris_c),
          [&] { return Pose(RandomGroundPoint(0.5), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.0, 1.8,
          false, true, 0);
    for (int i = 0, n = Scaled(spec_.clutter); i < n; ++i) {
      const Color c = Pick(
          rng_, {{180, 60, 50}, {60, 110, 170}, {200, 180, 120}, {90, 90, 90}, {200, 200, 200}});
      const double s = rng_.Uniform(0.08, 0.35);
      TryAdd(
          ObjectKind::kClutter, c,
          BlockParts(s, s * rng_.Uniform(0.6, 1.4), s * rng_.Uniform(0.4, 1.2), c),
          [&] { return Pose(RandomGroundPoint(0.3), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.0, 1.3,
          false, false, 0);
    }
  }

  // A pose whose local -y face touches a random outer wall from inside
  // (objects built with their back at local y = -depth/2).
  Rigid3d AgainstWallPose(double depth) {
    const Eigen::Vector2d lo = scene_.bounds.min(), hi = scene_.bounds.max();
    const int side = rng_.Int(4);
    const double gap = depth / 2 + 0.02;
    Eigen::Vector2d p;
    double yaw;  // local +y points into the room
    switch (side) {
      case 0:
        p = {rng_.Uniform(lo.x() + 1, hi.x() - 1), lo.y() + gap};
        yaw = 0;
        break;
      case 1:
        p = {hi.x() - gap, rng_.Uniform(lo.y() + 1, hi.y() - 1)};
        yaw = M_PI / 2;
        break;
      case 2:
        p = {rng_.Uniform(lo.x() + 1, hi.x() - 1), hi.y() - gap};
        yaw = M_PI;
        break;
      default:
        p = {lo.x() + gap, rng_.Uniform(lo.y() + 1, hi.y() - 1)};
        yaw = -M_PI / 2;
        break;
    }
    return Pose({p.x(), p.y(), 0}, yaw);
  }

  void AddFurniture(const Color& wood) {
    const int kind = rng_.Int(5);
    std::vector<LocalBox> parts;
    ObjectKind k = ObjectKind::kFurniture;
    if (kind == 0 || kind == 1) {
      parts = TableParts(rng_.Uniform(1.0, 1.8), rng_.Uniform(0.6, 0.9), rng_.Uniform(0.72, 0.76),
                         wood);
      k = ObjectKind::kTable;
    } else if (kind == 2) {
      parts = BlockParts(rng_.Uniform(0.5, 1.2), rng_.Uniform(0.4, 0.6), rng_.Uniform(0.7, 1.2),
                         Jitter(wood, rng_));  // cabinet
    } else if (kind == 3) {
      parts = SofaParts(Pick(rng_, {{90, 60, 50}, {60, 70, 90}, {120, 110, 100}}));
    } else {
      parts = BedParts(wood, Pick(rng_, {{220, 220, 230}, {180, 200, 220}}));
    }
    TryAdd(
        k, wood, parts, [&] { return Pose(RandomGroundPoint(0.9), rng_.Uniform(-M_PI, M_PI)); }, 30,
        0.35, 2.0, true, true, 0);
  }

  void MakeIndoorSite() {
    const double wsum = spec_.w_floor + spec_.w_wall + spec_.w_table;
    const double u = rng_.Uniform(0, wsum);
    PersonSite site;
    site.mode = u < spec_.w_floor                  ? PlacementMode::kFloor
                : u < spec_.w_floor + spec_.w_wall ? PlacementMode::kAgainstWall
                                                   : PlacementMode::kUnderTable;
    const Eigen::Vector2d lo = scene_.bounds.min(), hi = scene_.bounds.max();
    if (site.mode == PlacementMode::kAgainstWall) {
      // One of the four outer walls (index 0..3 in walls_), away from corners.
      const int side = rng_.Int(4);
      const double off = 0.1 + 0.02;  // wall half-thickness is outside the bounds
      (void)off;
      Eigen::Vector2d p, n;
      switch (side) {
        case 0:
          p = {rng_.Uniform(lo.x() + 1.5, hi.x() - 1.5), lo.y()};
          n = {0, 1};
          break;
        case 1:
          p = {hi.x(), rng_.Uniform(lo.y() + 1.5, hi.y() - 1.5)};
          n = {-1, 0};
          break;
        case 2:
          p = {rng_.Uniform(lo.x() + 1.5, hi.x() - 1.5), hi.y()};
          n = {0, -1};
          break;
        default:
          p = {lo.x(), rng_.Uniform(lo.y() + 1.5, hi.y() - 1.5)};
          n = {1, 0};
          break;
      }
      site.xy = p + 0.3 * n;
      site.yaw = std::atan2(n.y(), n.x());
      site.anchor_object = walls_[side];
    } else if (site.mode == PlacementMode::kUnderTable) {
      const Color wood = Pick(rng_, {{140, 100, 60}, {170, 130, 85}});
      const double len = rng_.Uniform(1.6, 1.9), wid = rng_.Uniform(0.85, 0.95);
      const Eigen::Vector3d c = RandomGroundPoint(2.2);
      const double yaw = rng_.Uniform(-M_PI, M_PI);
      const int idx = TryAdd(
          ObjectKind::kTable, wood, TableParts(len, wid, 0.75, wood), [&] { return Pose(c, yaw); },
          1, 0.0, 0.0, true, false, 0);
      const Eigen::Vector2d axis(std::cos(yaw), std::sin(yaw));
      // Pelvis near one end; head and torso under the table.
      site.xy = c.head<2>() - axis * 0.45;
      site.yaw = yaw;
      site.anchor_object = idx;
    } else {
      site.xy = RandomGroundPoint(1.8).head<2>();
      site.yaw = rng_.Uniform(-M_PI, M_PI);
    }
    scene_.sites.push_back(site);
    AddSiteOccluders(site);
  }

  // 1-3 occluders around the site, each on a different side of the person.
  void AddSiteOccluders(const PersonSite& site) {
    const bool indoor = scene_.options.family == SceneFamily::kIndoor;
    const int n = 1 + rng_.Int(3);
    const Eigen::Vector2d fwd(std::cos(site.yaw), std::sin(site.yaw));
    const Eigen::Vector2d left(-fwd.y(), fwd.x());
    const int first_side = rng_.Int(4);
    for (int i = 0; i < n; ++i) {
      const int side = (first_side + i) % 4;
      Eigen::Vector2d dir;
      double dist;
      if (site.mode == PlacementMode::kAgainstWall) {
        // In front of the person, or to either side along the wall.
        if (side == 0 || side == 3) {
          dir = fwd;
          dist = rng_.Uniform(1.5, 2.2);
        } else if (side == 1) {
          dir = left;
          dist = rng_.Uniform(1.2, 1.8);
        } else {
          dir = -left;
          dist = rng_.Uniform(1.2, 1.8);
        }
      } else {
        // Beside the body (left/right) or beyond the head/feet.
        if (side == 0) {
          dir = left;
          dist = rng_.Uniform(0.9, 1.3);
        } else if (side == 1) {
          dir = -left;
          dist = rng_.Uniform(0.9, 1.3);
        } else if (side == 2) {
          dir = fwd;
          dist = rng_.Uniform(1.6, 2.1);
        } else {
          dir = -fwd;
          dist = rng_.Uniform(1.7, 2.2);
        }
      }
      const double lateral = rng_.Uniform(-0.4, 0.4);
      const Eigen::Vector2d along(-dir.y(), dir.x());
      const Eigen::Vector2d c = site.xy + dir * dist + along * lateral;
      const double yaw = std::atan2(along.y(), along.x()) + rng_.Uniform(-0.4, 0.4);
      const Eigen::Vector3d at(c.x(), c.y(), scene_.terrain.HeightAt(c.x(), c.y()));
      std::vector<LocalBox> parts;
      ObjectKind kind;
      Color color;
      Rigid3d pose = Pose(at, yaw);
      // Occluders sized so that a camera at ~0.4 m sees over some of them and
      // not over others.
      const int choice = rng_.Int(4);
      if (indoor) {
        if (choice == 0) {
          color = Pick(rng_, {{120, 130, 140}, {70, 90, 130}});
          parts = ShelfParts(rng_.Uniform(1.0, 1.4), 0.4, rng_.Uniform(1.5, 1.9), color,
                             Pick(rng_, {{190, 160, 110}, {60, 120, 170}}));
          pose = Pose(at, yaw, rng_.Uniform(1.35, 1.57) * (rng_.Bernoulli(0.5) ? 1 : -1));
          kind = ObjectKind::kShelf;
        } else if (choice == 1) {
          color = Pick(rng_, {{140, 100, 60}, {110, 80, 55}, {150, 150, 150}});
          parts = BlockParts(rng_.Uniform(0.8, 1.3), rng_.Uniform(0.4, 0.6),
                             rng_.Uniform(0.55, 1.1), color);
          kind = ObjectKind::kFurniture;
        } else if (choice == 2) {
          color = Pick(rng_, {{150, 120, 90}, {160, 160, 155}});
          parts = DebrisPileParts(color);
          kind = ObjectKind::kDebris;
        } else {
          color = Pick(rng_, {{90, 60, 50}, {60, 70, 90}});
          parts = SofaParts(color);
          kind = ObjectKind::kFurniture;
        }
      } else {
        if (choice == 0) {
          color = Pick(rng_, {{150, 150, 145}, {140, 90, 70}});
          parts = RubbleParts(rng_.Uniform(0.6, 1.0), rng_.Uniform(0.5, 0.9),
                              {{150, 150, 145}, {140, 90, 70}, {120, 115, 110}});
          kind = ObjectKind::kRubble;
        } else if (choice == 1) {
          color = Pick(rng_, {{170, 165, 155}, {150, 95, 75}});
          parts = WallFragmentParts(rng_.Uniform(1.4, 2.4), 0.25, 0.5, 1.4, color);
          kind = ObjectKind::kWall;
        } else if (choice == 2) {
          color = Pick(rng_, {{170, 30, 30}, {30, 60, 140}, {200, 200, 205}, {40, 40, 45}});
          parts = VehicleParts(color);
          pose = Pose(at + Eigen::Vector3d(dir.x(), dir.y(), 0) * 0.8, yaw);
          kind = ObjectKind::kVehicle;
        } else {
          color = Pick(rng_, {{160, 160, 155}, {140, 140, 135}});
          parts = BlockParts(rng_.Uniform(0.9, 1.5), rng_.Uniform(0.6, 1.0), rng_.Uniform(0.6, 1.2),
                             color);
          kind = ObjectKind::kLargeOccluder;
        }
      }
      const int idx = TryAdd(
          kind, color, parts, [&] { return pose; }, 1, 0.0, 0.0, true, false, indoor ? 0.0 : 0.03);
      if (idx < 0) continue;
      // Reject an occluder that reaches into the person's own space.
      bool clash = false;
      for (const auto& b : scene_.objects[idx].boxes)
        for (double s = -1.0; s <= 0.9 + 1e-9; s += 0.1) {
          const Eigen::Vector2d q = site.mode == PlacementMode::kAgainstWall
                                        ? site.xy + fwd * (0.6 * (s + 1.0) / 1.9)
                                        : site.xy + fwd * s;
          const double gz = scene_.terrain.HeightAt(q.x(), q.y());
          const Eigen::Vector3d local =
              b.world_from_box.inverse() * Eigen::Vector3d(q.x(), q.y(), gz + 0.2);
          const Eigen::Vector3d d = (local.cwiseAbs() - b.half).cwiseMax(0.0);
          if (d.norm() < 0.5) clash = true;
        }
      if (clash) {
        scene_.objects.pop_back();
        box_colors_.pop_back();
        occupied_.pop_back();
        --next_id_;
        --counts_[static_cast<int>(kind)];
      }
    }
  }

  // ---- outdoor -----------------------------------------------------------------

  void BuildOutdoor() {
    const double sx = rng_.Uniform(spec_.sx_lo, spec_.sx_hi);
    const double sy = rng_.Uniform(spec_.sy_lo, spec_.sy_hi);
    scene_.bounds = Eigen::AlignedBox2d(Eigen::Vector2d(0, 0), Eigen::Vector2d(sx, sy));
    // 1. Terrain: three octaves of value noise plus a few broad mounds.
    HeightField& hf = scene_.terrain;
    hf.spacing = 0.25;
    hf.origin = {-3, -3};
    hf.nx = static_cast<int>(std::ceil((sx + 6) / hf.spacing)) + 1;
    hf.ny = static_cast<int>(std::ceil((sy + 6) / hf.spacing)) + 1;
    hf.z.assign(static_cast<size_t>(hf.nx) * hf.ny, 0.0);
    const uint32_t noise_seed = rng_.Next();
    struct Mound {
      Eigen::Vector2d c;
      double r, h;
    };
    std::vector<Mound> mounds;
    for (int i = 0, n = 1 + spec_.rubble / 3; i < n; ++i)
      mounds.push_back({RandomGroundPoint(0).head<2>(), rng_.Uniform(1.5, 3.0),
                        rng_.Uniform(0.1, 0.3) * spec_.roughness / 0.1});
    for (int iy = 0; iy < hf.ny; ++iy)
      for (int ix = 0; ix < hf.nx; ++ix) {
        const double x = hf.origin.x() + ix * hf.spacing, y = hf.origin.y() + iy * hf.spacing;
        double h = spec_.roughness * (ValueNoise(noise_seed, x, y, 4.0) +
                                      0.4 * ValueNoise(noise_seed + 1, x, y, 1.6) +
                                      0.15 * ValueNoise(noise_seed + 2, x, y, 0.7));
        for (const auto& m : mounds) {
          const double d2 = (Eigen::Vector2d(x, y) - m.c).squaredNorm();
          h += m.h * std::exp(-d2 / (m.r * m.r));
        }
        hf.z[static_cast<size_t>(iy) * hf.nx + ix] = h;
      }
    SceneObject& ground = NewObject(ObjectKind::kGround, {120, 105, 85});
    ground.has_terrain = true;
    terrain_seed_ = rng_.Next();

    // 2. Person site with its anchor and occluders.
    MakeOutdoorSite();

    // 3. Fill.
    const int n_rubble = Scaled(spec_.rubble);
    for (int i = 0; i < n_rubble; ++i) {
      const double r = rng_.Uniform(0.8, 2.0);
      TryAdd(
          ObjectKind::kRubble, {150, 150, 145},
          RubbleParts(r, rng_.Uniform(0.4, 1.2), {{150, 150, 145}, {140, 90, 70}, {110, 105, 100}}),
          [&] { return Pose(RandomGroundPoint(1.0), 0); }, 20, 0.3, 2.2, true, true, 0.05);
    }
    for (int i = 0, n = Scaled(spec_.wall_fragments); i < n; ++i) {
      const Color c = Pick(rng_, {{170, 165, 155}, {150, 95, 75}, {190, 185, 175}});
      TryAdd(
          ObjectKind::kWall, c, WallFragmentParts(rng_.Uniform(1.5, 4.0), 0.25, 0.5, 2.2, c),
          [&] { return Pose(RandomGroundPoint(1.0), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.4, 2.2,
          true, true, 0.05);
    }
    for (int i = 0, n = Scaled(spec_.vehicles); i < n; ++i) {
      const Color c =
          Pick(rng_, {{170, 30, 30}, {30, 60, 140}, {200, 200, 205}, {40, 40, 45}, {220, 190, 40}});
      TryAdd(
          ObjectKind::kVehicle, c, VehicleParts(c),
          [&] { return Pose(RandomGroundPoint(2.0), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.6, 2.5,
          true, true, 0.0);
    }
    for (int i = 0, n = Scaled(spec_.large); i < n; ++i) {
      const Color c = Pick(rng_, {{60, 110, 150}, {170, 80, 40}, {150, 150, 145}, {90, 120, 70}});
      const bool container = rng_.Bernoulli(0.5);
      auto parts = container ? BlockParts(rng_.Uniform(4.0, 6.0), 2.4, 2.6, c)
                             : BlockParts(rng_.Uniform(1.2, 2.5), rng_.Uniform(1.0, 2.0),
                                          rng_.Uniform(1.0, 2.0), c);
      TryAdd(
          ObjectKind::kLargeOccluder, c, parts,
          [&] { return Pose(RandomGroundPoint(2.0), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.6, 2.5,
          true, true, 0.05);
    }
    for (int i = 0, n = Scaled(spec_.poles); i < n; ++i) {
      const Eigen::Vector3d p = RandomGroundPoint(0.5);
      SolidCylinder cyl{p - Eigen::Vector3d(0, 0, 0.1), rng_.Uniform(0.06, 0.14),
                        rng_.Uniform(3, 7)};
      const Eigen::AlignedBox2d fp = Footprint({}, {cyl});
      if (!Free(fp, 0.3) || !ClearOfSites(fp, 1.8)) continue;
      SceneObject& o = NewObject(ObjectKind::kPole, Pick(rng_, {{130, 130, 130}, {90, 80, 70}}));
      o.cylinders.push_back(cyl);
      occupied_.push_back(fp);
    }
    for (int i = 0, n = Scaled(spec_.trees); i < n; ++i) AddTree();
    const Color debris_c = Pick(rng_, {{150, 120, 90}, {160, 160, 155}, {120, 95, 70}});
    for (int i = 0, n = Scaled(spec_.debris); i < n; ++i)
      TryAdd(
          ObjectKind::kDebris, debris_c, DebrisPileParts(debris_c),
          [&] { return Pose(RandomGroundPoint(0.5), rng_.Uniform(-M_PI, M_PI)); }, 20, 0.0, 1.8,
          false, true, 0.02);
  }

  void AddTree() {
    for (int t = 0; t < 20; ++t) {
      const Eigen::Vector3d p = RandomGroundPoint(1.0);
      const double r = rng_.Uniform(0.12, 0.3), h = rng_.Uniform(2.0, 3.2);
      SolidCylinder trunk{p - Eigen::Vector3d(0, 0, 0.1), r, h};
      const Eigen::AlignedBox2d fp = Footprint({}, {trunk});
      if (!Free(fp, 0.5) || !ClearOfSites(fp, 2.0)) continue;
      SceneObject& o = NewObject(ObjectKind::kTree, {100, 75, 50});
      o.cylinders.push_back(trunk);
      const Color leaves = Pick(rng_, {{60, 110, 50}, {80, 130, 60}, {50, 90, 45}});
      for (int k = 0, n = 3 + rng_.Int(4); k < n; ++k) {
        SolidBox b;
        const double s = rng_.Uniform(0.6, 1.2);
        b.half = Eigen::Vector3d(s, s * rng_.Uniform(0.7, 1.2), s * 0.6);
        b.world_from_box =
            Pose(p + Eigen::Vector3d(rng_.Uniform(-0.8, 0.8), rng_.Uniform(-0.8, 0.8),
                                     h + rng_.Uniform(-0.3, 0.8)),
                 rng_.Uniform(-M_PI, M_PI));
        o.boxes.push_back(b);
        box_colors_.back().push_back(leaves);
      }
      occupied_.push_back(fp);
      return;
    }
  }

  void MakeOutdoorSite() {
    PersonSite site;
    const double u = rng_.Uniform(0, spec_.w_floor + spec_.w_wall);
    site.mode = u < spec_.w_floor ? PlacementMode::kFloor : PlacementMode::kAgainstWall;
    if (site.mode == PlacementMode::kAgainstWall) {
      const Color c = Pick(rng_, {{170, 165, 155}, {150, 95, 75}});
      const Eigen::Vector3d at = RandomGroundPoint(3.0);
      const double yaw = rng_.Uniform(-M_PI, M_PI);
      const double len = rng_.Uniform(2.6, 3.6), thick = 0.3;
      const int idx = TryAdd(
          ObjectKind::kWall, c, WallFragmentParts(len, thick, 1.0, 2.2, c),
          [&] { return Pose(at, yaw); }, 1, 0.0, 0.0, true, false, 0.05);
      const Eigen::Vector2d n(-std::sin(yaw), std::cos(yaw));  // the wall's local +y
      site.xy = at.head<2>() + n * (thick / 2 + 0.3) +
                Eigen::Vector2d(std::cos(yaw), std::sin(yaw)) * rng_.Uniform(-0.5, 0.5);
      site.yaw = std::atan2(n.y(), n.x());
      site.anchor_object = idx;
    } else {
      site.xy = RandomGroundPoint(3.0).head<2>();
      site.yaw = rng_.Uniform(-M_PI, M_PI);
    }
    scene_.sites.push_back(site);
    AddSiteOccluders(site);
  }

  // ---- meshes --------------------------------------------------------------------

  void MeshObject(SceneObject* o) {
    TriangleMesh& m = o->mesh;
    const size_t index = static_cast<size_t>(o - scene_.objects.data());
    if (o->has_terrain) {
      if (scene_.options.family == SceneFamily::kIndoor) {
        // 1 m floor tiles over the bounds plus a 1 m margin under the walls.
        const Eigen::Vector2d lo = scene_.bounds.min().array() - 1.0;
        const Eigen::Vector2d hi = scene_.bounds.max().array() + 1.0;
        for (double y = lo.y(); y < hi.y() - 1e-9; y += 1.0)
          for (double x = lo.x(); x < hi.x() - 1e-9; x += 1.0) {
            const double x1 = std::min(x + 1.0, hi.x()), y1 = std::min(y + 1.0, hi.y());
            const size_t from = m.vertices.size();
            AppendQuad({x, y, 0}, {x1, y, 0}, {x1, y1, 0}, {x, y1, 0}, &m);
            const bool odd =
                (static_cast<int>(std::floor(x)) + static_cast<int>(std::floor(y))) & 1;
            PushColors(&m, from, odd ? indoor_floor_[1] : indoor_floor_[0]);
          }
      } else {
        const HeightField& hf = scene_.terrain;
        for (int iy = 0; iy < hf.ny; ++iy)
          for (int ix = 0; ix < hf.nx; ++ix) {
            const double x = hf.origin.x() + ix * hf.spacing, y = hf.origin.y() + iy * hf.spacing;
            m.vertices.emplace_back(x, y, hf.z[static_cast<size_t>(iy) * hf.nx + ix]);
            const double t = 0.5 + 0.5 * ValueNoise(terrain_seed_, x, y, 1.2);
            const Color dirt{124, 104, 80}, gravel{140, 138, 130};
            auto mix = [t](uint8_t a, uint8_t b) {
              return static_cast<uint8_t>(std::lround(a * (1 - t) + b * t));
            };
            m.vertex_colors.push_back(
                {mix(dirt.r, gravel.r), mix(dirt.g, gravel.g), mix(dirt.b, gravel.b)});
          }
        for (int iy = 0; iy + 1 < hf.ny; ++iy)
          for (int ix = 0; ix + 1 < hf.nx; ++ix) {
            const int a = iy * hf.nx + ix, b = a + 1, c = a + hf.nx, d = c + 1;
            m.triangles.emplace_back(a, b, d);
            m.triangles.emplace_back(a, d, c);
          }
      }
      return;
    }
    for (size_t i = 0; i < o->boxes.size(); ++i) {
      const size_t from = m.vertices.size();
      AppendBox(o->boxes[i], &m);
      const auto& colors = box_colors_[index];
      PushColors(&m, from, i < colors.size() ? colors[i] : o->color);
    }
    for (const auto& c : o->cylinders) {
      const size_t from = m.vertices.size();
      AppendCylinder(c, 16, &m);
      PushColors(&m, from, o->color);
    }
  }

  SimScene scene_;
  SimRandom rng_;
  const EnvSpec& spec_;
  uint16_t next_id_ = 2;
  std::map<int, int> counts_;
  std::vector<std::vector<Color>> box_colors_;  // per object, per box
  std::vector<Eigen::AlignedBox2d> occupied_;
  std::vector<int> walls_;
  std::vector<std::pair<bool, double>> partitions_;
  std::array<Color, 2> indoor_floor_{};
  uint32_t terrain_seed_ = 0;
};

}  // namespace

// ---------------------------------------------------------------- geometry --

double HeightField::HeightAt(double x, double y) const {
  if (nx <= 0 || ny <= 0 || z.empty()) return 0.0;
  const double gx = std::clamp((x - origin.x()) / spacing, 0.0, nx - 1.0);
  const double gy = std::clamp((y - origin.y()) / spacing, 0.0, ny - 1.0);
  const int ix = std::min(static_cast<int>(gx), std::max(nx - 2, 0));
  const int iy = std::min(static_cast<int>(gy), std::max(ny - 2, 0));
  const double fx = gx - ix, fy = gy - iy;
  auto at = [&](int i, int j) {
    return z[static_cast<size_t>(std::min(j, ny - 1)) * nx + std::min(i, nx - 1)];
  };
  // Split each cell along the same diagonal as the terrain mesh (a-d), so
  // this is exactly the rendered surface.
  const double a = at(ix, iy), b = at(ix + 1, iy), c = at(ix, iy + 1), d = at(ix + 1, iy + 1);
  if (fx >= fy) return a + fx * (b - a) + fy * (d - b);
  return a + fy * (c - a) + fx * (d - c);
}

bool SceneOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (env < 0 || env >= kNumSubEnvironments)
    s << "env must be in [0, " << kNumSubEnvironments - 1 << "] (got " << env << ")";
  else if (!(clutter_scale >= 0 && clutter_scale <= 4))
    s << "clutter_scale must be in [0, 4] (got " << clutter_scale << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

const std::array<std::string, kNumSubEnvironments>& SubEnvironmentNames(SceneFamily family) {
  static const auto make = [](const EnvSpec* specs) {
    std::array<std::string, kNumSubEnvironments> names;
    for (int i = 0; i < kNumSubEnvironments; ++i) names[i] = specs[i].name;
    return names;
  };
  static const std::array<std::string, kNumSubEnvironments> indoor = make(kIndoor);
  static const std::array<std::string, kNumSubEnvironments> outdoor = make(kOutdoor);
  return family == SceneFamily::kIndoor ? indoor : outdoor;
}

bool SubEnvironmentFromString(SceneFamily family, const std::string& text, int* env) {
  const auto& names = SubEnvironmentNames(family);
  for (int i = 0; i < kNumSubEnvironments; ++i)
    if (names[i] == text) {
      *env = i;
      return true;
    }
  if (text.empty() || text.size() > 2) return false;
  for (char c : text)
    if (c < '0' || c > '9') return false;
  const int v = std::stoi(text);
  if (v < 0 || v >= kNumSubEnvironments) return false;
  *env = v;
  return true;
}

int SimScene::ObjectIndex(uint16_t instance_id) const {
  for (size_t i = 0; i < objects.size(); ++i)
    if (objects[i].instance_id == instance_id) return static_cast<int>(i);
  return -1;
}

size_t SimScene::NumTriangles() const {
  size_t n = 0;
  for (const auto& o : objects) n += o.mesh.triangles.size();
  return n;
}

SimScene GenerateScene(const SceneOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("scene options", "", error);
  return Builder(options).Build();
}

double PenetrationDepth(const SimScene& scene, const Eigen::Vector3d& x, bool with_terrain,
                        int skip_object) {
  double depth = 0;
  if (with_terrain) depth = std::max(depth, scene.GroundHeightAt(x.x(), x.y()) - x.z());
  for (size_t i = 0; i < scene.objects.size(); ++i) {
    if (static_cast<int>(i) == skip_object) continue;
    const SceneObject& o = scene.objects[i];
    for (const auto& b : o.boxes) {
      const Eigen::Vector3d p = b.world_from_box.inverse() * x;
      const Eigen::Vector3d inside = b.half - p.cwiseAbs();
      if (inside.minCoeff() > 0) depth = std::max(depth, inside.minCoeff());
    }
    for (const auto& c : o.cylinders) {
      const double r = (x.head<2>() - c.base.head<2>()).norm();
      const double d = std::min({c.radius - r, x.z() - c.base.z(), c.base.z() + c.height - x.z()});
      if (d > 0) depth = std::max(depth, d);
    }
  }
  return depth;
}

void AppendBox(const SolidBox& box, render::TriangleMesh* mesh) {
  auto corner = [&](int sx, int sy, int sz) -> Eigen::Vector3d {
    return box.world_from_box *
           Eigen::Vector3d(sx * box.half.x(), sy * box.half.y(), sz * box.half.z());
  };
  // Six faces, counter-clockwise seen from outside, four own vertices each.
  AppendQuad(corner(-1, -1, 1), corner(1, -1, 1), corner(1, 1, 1), corner(-1, 1, 1), mesh);  // +z
  AppendQuad(corner(-1, 1, -1), corner(1, 1, -1), corner(1, -1, -1), corner(-1, -1, -1),
             mesh);                                                                          // -z
  AppendQuad(corner(1, -1, -1), corner(1, 1, -1), corner(1, 1, 1), corner(1, -1, 1), mesh);  // +x
  AppendQuad(corner(-1, 1, -1), corner(-1, -1, -1), corner(-1, -1, 1), corner(-1, 1, 1),
             mesh);                                                                          // -x
  AppendQuad(corner(1, 1, -1), corner(-1, 1, -1), corner(-1, 1, 1), corner(1, 1, 1), mesh);  // +y
  AppendQuad(corner(-1, -1, -1), corner(1, -1, -1), corner(1, -1, 1), corner(-1, -1, 1),
             mesh);  // -y
}

void AppendCylinder(const SolidCylinder& c, int segments, render::TriangleMesh* mesh) {
  segments = std::max(segments, 3);
  auto at = [&](int i, double z) {
    const double a = 2.0 * M_PI * i / segments;
    return Eigen::Vector3d(c.base.x() + c.radius * std::cos(a), c.base.y() + c.radius * std::sin(a),
                           z);
  };
  const double z0 = c.base.z(), z1 = c.base.z() + c.height;
  for (int i = 0; i < segments; ++i)
    AppendQuad(at(i, z0), at(i + 1, z0), at(i + 1, z1), at(i, z1), mesh);
  for (double z : {z0, z1}) {
    const int centre = static_cast<int>(mesh->vertices.size());
    mesh->vertices.emplace_back(c.base.x(), c.base.y(), z);
    for (int i = 0; i <= segments; ++i) mesh->vertices.push_back(at(i, z).cast<float>());
    for (int i = 0; i < segments; ++i)
      if (z == z1)
        mesh->triangles.emplace_back(centre, centre + 1 + i, centre + 2 + i);
      else
        mesh->triangles.emplace_back(centre, centre + 2 + i, centre + 1 + i);
  }
}

namespace {

// Binary little-endian PLY of all `meshes` in one vertex/face list, with
// 8-bit RGBA vertex colours when every mesh has them. Written here because
// assimp 5.2's binary PLY exporter ("plyb") writes colours as four floats
// under a header that declares uchar, so no reader (assimp's own included)
// can read its files back.
std::string BinaryPly(const std::vector<NamedMesh>& meshes) {
  size_t nv = 0, nf = 0;
  bool colours = true;
  for (const auto& m : meshes) {
    nv += m.mesh->vertices.size();
    nf += m.mesh->triangles.size();
    colours = colours && m.mesh->vertex_colors.size() == m.mesh->vertices.size();
  }
  std::string out =
      "ply\nformat binary_little_endian 1.0\ncomment written by oanbv\nelement vertex " +
      std::to_string(nv) + "\nproperty float x\nproperty float y\nproperty float z\n";
  if (colours)
    out += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n";
  out +=
      "element face " + std::to_string(nf) + "\nproperty list uchar int vertex_index\nend_header\n";
  auto put = [&out](const auto& value) {  // x86-64 and ARM64 are little-endian
    out.append(reinterpret_cast<const char*>(&value), sizeof(value));
  };
  for (const auto& m : meshes)
    for (size_t v = 0; v < m.mesh->vertices.size(); ++v) {
      for (int k = 0; k < 3; ++k) put(static_cast<float>(m.mesh->vertices[v][k]));
      if (colours) {
        const auto& c = m.mesh->vertex_colors[v];
        for (uint8_t b : {c.r, c.g, c.b, uint8_t{255}}) put(b);
      }
    }
  int32_t offset = 0;
  for (const auto& m : meshes) {
    for (const auto& t : m.mesh->triangles) {
      put(uint8_t{3});
      for (int k = 0; k < 3; ++k) put(static_cast<int32_t>(t[k] + offset));
    }
    offset += static_cast<int32_t>(m.mesh->vertices.size());
  }
  return out;
}

}  // namespace

std::map<std::string, std::string> ExportMeshes(const std::vector<NamedMesh>& meshes,
                                                const std::string& format_id,
                                                const std::string& base_name) {
  if (format_id == "plyb") return {{base_name + ".ply", BinaryPly(meshes)}};
  auto scene = std::make_unique<aiScene>();
  scene->mRootNode = new aiNode();
  scene->mRootNode->mName = aiString("root");
  const unsigned n = static_cast<unsigned>(meshes.size());
  scene->mNumMeshes = n;
  scene->mMeshes = new aiMesh*[n];
  scene->mNumMaterials = n;
  scene->mMaterials = new aiMaterial*[n];
  scene->mRootNode->mNumChildren = n;
  scene->mRootNode->mChildren = new aiNode*[n];
  for (unsigned i = 0; i < n; ++i) {
    const render::TriangleMesh& src = *meshes[i].mesh;
    auto* mat = new aiMaterial();
    const aiColor4D diffuse(meshes[i].color.r / 255.f, meshes[i].color.g / 255.f,
                            meshes[i].color.b / 255.f, 1.f);
    mat->AddProperty(&diffuse, 1, AI_MATKEY_COLOR_DIFFUSE);
    mat->AddProperty(&diffuse, 1, AI_MATKEY_BASE_COLOR);
    const aiString mat_name(meshes[i].name + "_material");
    mat->AddProperty(&mat_name, AI_MATKEY_NAME);
    scene->mMaterials[i] = mat;

    auto* mesh = new aiMesh();
    mesh->mName = aiString(meshes[i].name);
    mesh->mMaterialIndex = i;
    mesh->mPrimitiveTypes = aiPrimitiveType_TRIANGLE;
    mesh->mNumVertices = static_cast<unsigned>(src.vertices.size());
    mesh->mVertices = new aiVector3D[mesh->mNumVertices];
    for (unsigned v = 0; v < mesh->mNumVertices; ++v)
      mesh->mVertices[v] =
          aiVector3D(src.vertices[v].x(), src.vertices[v].y(), src.vertices[v].z());
    if (src.vertex_colors.size() == src.vertices.size()) {
      mesh->mColors[0] = new aiColor4D[mesh->mNumVertices];
      for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
        const auto& c = src.vertex_colors[v];
        mesh->mColors[0][v] = aiColor4D(c.r / 255.f, c.g / 255.f, c.b / 255.f, 1.f);
      }
    }
    mesh->mNumFaces = static_cast<unsigned>(src.triangles.size());
    mesh->mFaces = new aiFace[mesh->mNumFaces];
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      aiFace& face = mesh->mFaces[f];
      face.mNumIndices = 3;
      face.mIndices = new unsigned[3];
      for (int k = 0; k < 3; ++k) face.mIndices[k] = static_cast<unsigned>(src.triangles[f][k]);
    }
    scene->mMeshes[i] = mesh;

    auto* node = new aiNode();
    node->mName = aiString(meshes[i].name);
    node->mParent = scene->mRootNode;
    node->mNumMeshes = 1;
    node->mMeshes = new unsigned[1]{i};
    scene->mRootNode->mChildren[i] = node;
  }

  Assimp::Exporter exporter;
  const aiExportDataBlob* blob = exporter.ExportToBlob(scene.get(), format_id);
  if (!blob) throw RuntimeError("mesh export (" + format_id + "): " + exporter.GetErrorString());
  std::string extension = format_id;
  for (size_t i = 0; i < exporter.GetExportFormatCount(); ++i) {
    const aiExportFormatDesc* d = exporter.GetExportFormatDescription(i);
    if (format_id == d->id) extension = d->fileExtension;
  }
  std::map<std::string, std::string> files;
  for (const aiExportDataBlob* b = blob; b; b = b->next) {
    const std::string ext = b == blob ? extension : std::string(b->name.C_Str());
    files[base_name + "." + ext] =
        std::string(static_cast<const char*>(b->data), static_cast<size_t>(b->size));
  }
  return files;
}

}  // namespace oanbv
