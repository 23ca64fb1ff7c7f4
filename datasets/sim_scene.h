// Procedural scene generator of the simulator (paper Sec. IV-A: "indoor
// and outdoor settings, each with 15 sub-environments").
//
// A scene is a set of objects, each a union of simple solids (oriented boxes,
// vertical cylinders, one terrain height field) with a material colour and an
// instance id. The solids are kept next to the triangle meshes built from
// them, so human placement can measure interpenetration exactly and the
// ground-truth height of any point is known.
//
// Families (enum <-> string "indoor" | "outdoor"):
//   indoor   a walled room (x: 0..size_x, y: 0..size_y, floor z = 0) split by
//            partition walls with doorways, furniture (tables, desks, shelves,
//            cabinets, beds, sofas), fallen shelves, debris planks and low
//            clutter. No ceiling (the LiDAR and cameras look from 0.3-0.4 m).
//   outdoor  uneven terrain (smooth noise height field centred on z = 0),
//            rubble piles, wall fragments, vehicles, poles, trees and large
//            occluders (containers, concrete blocks).
// Each family has 15 named sub-environments (SubEnvironmentNames) which set
// the extent and the mix and density of objects.
//
// Every scene reserves one or more person sites (PersonSite): a spot with a
// placement mode (on the floor, against a wall, under a table) and 1-3
// occluders nearby, and keeps a clear ring around the site so that a robot can
// see the person from some directions and not from others.
//
// Same (family, env, seed) -> the same scene, bit for bit (std::mt19937 with
// our own integer -> real mapping; no std:: distributions).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "render/renderer.h"

namespace oanbv {

// Seeded random numbers for the simulator. std::mt19937's raw 32-bit output
// is mapped to reals by hand (the std:: distributions differ between
// standard libraries), so a seed means the same numbers everywhere.
class SimRandom {
 public:
  explicit SimRandom(uint32_t seed) : state_(seed) {}
  uint32_t Next() { return state_(); }
  double Uniform();  // [0, 1), 53 bits
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int Int(int n);   // [0, n), n >= 1
  double Normal();  // N(0, 1), Box-Muller
  double Normal(double mean, double sigma) { return mean + sigma * Normal(); }
  bool Bernoulli(double p) { return Uniform() < p; }

 private:
  std::mt19937 state_;
  bool has_spare_ = false;
  double spare_ = 0;
};
// An independent seed for sub-stream `stream` of `seed` (a mixing hash).
uint32_t SubSeed(uint32_t seed, uint32_t stream);

enum class SceneFamily { kIndoor, kOutdoor };
const char* ToString(SceneFamily family);  // "indoor" | "outdoor"
bool SceneFamilyFromString(const std::string& name, SceneFamily* family);

inline constexpr int kNumSubEnvironments = 15;
// The 15 sub-environment names of a family, index = env number.
const std::array<std::string, kNumSubEnvironments>& SubEnvironmentNames(SceneFamily family);
// Parses a sub-environment given by name or by number ("0".."14"); false if unknown.
bool SubEnvironmentFromString(SceneFamily family, const std::string& text, int* env);

// What an object is; enum <-> string ("ground", "wall", ...).
enum class ObjectKind {
  kGround,
  kWall,
  kTable,
  kFurniture,
  kShelf,
  kDebris,
  kClutter,
  kRubble,
  kVehicle,
  kPole,
  kTree,
  kLargeOccluder
};
const char* ToString(ObjectKind kind);

// Instance ids: the ground is 1, scene objects 2, 3, ... in creation order;
// the person always gets kSimPersonInstanceId (never used by the scene).
inline constexpr uint16_t kSimGroundInstanceId = 1;
inline constexpr uint16_t kSimPersonInstanceId = 1000;

// A box of half extents `half` (m) at `world_from_box` (box centre, any
// rotation).
struct SolidBox {
  Rigid3d world_from_box = Rigid3d::Identity();
  Eigen::Vector3d half = Eigen::Vector3d::Constant(0.5);
};
// A vertical cylinder (axis +z) from base centre `base` up `height` m.
struct SolidCylinder {
  Eigen::Vector3d base = Eigen::Vector3d::Zero();
  double radius = 0.1;  // m
  double height = 1.0;  // m
};
// A height field z = h(x, y) on a regular grid, solid below.
struct HeightField {
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();  // world xy of sample (0, 0), m
  double spacing = 0.25;                             // m
  int nx = 0, ny = 0;                                // samples along x, y
  std::vector<double> z;                             // ny * nx heights, z[iy * nx + ix], m
  // Bilinear height at world (x, y), clamped to the grid's border.
  double HeightAt(double x, double y) const;
};

struct SceneObject {
  std::string name;  // "wall_03", "table_01", ...
  ObjectKind kind = ObjectKind::kDebris;
  uint16_t instance_id = 0;
  render::Color color;  // material colour (RGB)
  std::vector<SolidBox> boxes;
  std::vector<SolidCylinder> cylinders;
  bool has_terrain = false;   // the ground of an outdoor scene (`terrain` is its solid)
  render::TriangleMesh mesh;  // world frame; flat-shaded (vertices not shared across faces)
};

// Where a person can be placed.
enum class PlacementMode { kFloor, kAgainstWall, kUnderTable };
const char* ToString(PlacementMode mode);  // "floor" | "against_wall" | "under_table"
bool PlacementModeFromString(const std::string& name, PlacementMode* mode);

struct PersonSite {
  PlacementMode mode = PlacementMode::kFloor;
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();  // world, m: where the pelvis goes
  double yaw = 0;  // rad: floor: body axis heading; wall: outward wall normal; table: table axis
  int anchor_object = -1;  // index in SimScene::objects of the wall / table, or -1
};

struct SceneOptions {
  SceneFamily family = SceneFamily::kIndoor;
  int env = 0;        // sub-environment, 0..14
  uint32_t seed = 0;  // same seed, same scene
  // Multiplies the number of furniture/debris/rubble objects (not the site
  // occluders); 0 leaves only walls, ground and the person sites. [0, 4].
  double clutter_scale = 1.0;
  bool IsValid(std::string* error) const;
};

struct SimScene {
  SceneOptions options;
  std::string env_name;
  std::vector<SceneObject> objects;  // objects[0] is the ground
  HeightField terrain;               // outdoor ground; flat (all 0) indoors
  Eigen::AlignedBox2d bounds;        // the walkable area (inside the room walls), m
  std::vector<PersonSite> sites;     // at least one

  // Terrain (ground) height at (x, y), m, ignoring objects.
  double GroundHeightAt(double x, double y) const { return terrain.HeightAt(x, y); }
  // Index of the object with this instance id, or -1.
  int ObjectIndex(uint16_t instance_id) const;
  size_t NumTriangles() const;
};

// Builds the scene. Throws InputError for invalid options.
SimScene GenerateScene(const SceneOptions& options);

// Depth (m, >= 0) by which world point `x` lies inside the solid objects of
// the scene (boxes and cylinders; the terrain counts when `with_terrain`):
// the largest over solids of the distance to that solid's surface, 0 when
// outside all of them. `skip_object` (index) is ignored.
double PenetrationDepth(const SimScene& scene, const Eigen::Vector3d& x_in_world,
                        bool with_terrain = true, int skip_object = -1);

// Mesh helpers shared by the simulator (flat-shaded, world frame).
void AppendBox(const SolidBox& box, render::TriangleMesh* mesh);
void AppendCylinder(const SolidCylinder& cylinder, int segments, render::TriangleMesh* mesh);

// Exports meshes with assimp into memory: `format_id` is an assimp exporter
// id ("obj", "ply", "plyb", "stl", "glb2"...). Returns file name -> bytes;
// the first entry is `base_name` + extension, further entries are side files
// (e.g. the .mtl of an OBJ). One assimp mesh and one material (the colour)
// per entry of `meshes`. Throws RuntimeError when assimp fails.
struct NamedMesh {
  std::string name;
  const render::TriangleMesh* mesh = nullptr;
  render::Color color;
};
std::map<std::string, std::string> ExportMeshes(const std::vector<NamedMesh>& meshes,
                                                const std::string& format_id,
                                                const std::string& base_name);

}  // namespace oanbv
