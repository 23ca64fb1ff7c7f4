// Scene generator and human placement.
#include <gtest/gtest.h>

#include <set>

#include "core/body/body_template.h"
#include "core/geometry/error.h"
#include "datasets/sim_human.h"
#include "datasets/sim_scene.h"

namespace oanbv {
namespace {

SceneOptions Opts(SceneFamily family, int env, uint32_t seed) {
  SceneOptions o;
  o.family = family;
  o.env = env;
  o.seed = seed;
  return o;
}

TEST(SimScene, VocabulariesRoundTrip) {
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor}) {
    SceneFamily back;
    ASSERT_TRUE(SceneFamilyFromString(ToString(f), &back));
    EXPECT_EQ(back, f);
    const auto& names = SubEnvironmentNames(f);
    std::set<std::string> unique(names.begin(), names.end());
    EXPECT_EQ(unique.size(), static_cast<size_t>(kNumSubEnvironments));
    for (int i = 0; i < kNumSubEnvironments; ++i) {
      int env = -1;
      ASSERT_TRUE(SubEnvironmentFromString(f, names[i], &env));
      EXPECT_EQ(env, i);
      ASSERT_TRUE(SubEnvironmentFromString(f, std::to_string(i), &env));
      EXPECT_EQ(env, i);
    }
    int env;
    EXPECT_FALSE(SubEnvironmentFromString(f, "15", &env));
    EXPECT_FALSE(SubEnvironmentFromString(f, "moon", &env));
  }
  SceneFamily f;
  EXPECT_FALSE(SceneFamilyFromString("space", &f));
  for (PlacementMode m :
       {PlacementMode::kFloor, PlacementMode::kAgainstWall, PlacementMode::kUnderTable}) {
    PlacementMode back;
    ASSERT_TRUE(PlacementModeFromString(ToString(m), &back));
    EXPECT_EQ(back, m);
  }
}

TEST(SimScene, InvalidOptionsThrow) {
  SceneOptions o;
  o.env = 15;
  EXPECT_THROW(GenerateScene(o), InputError);
  o.env = 0;
  o.clutter_scale = -1;
  EXPECT_THROW(GenerateScene(o), InputError);
}

TEST(SimScene, SameSeedSameSceneOtherSeedOtherScene) {
  const SimScene a = GenerateScene(Opts(SceneFamily::kOutdoor, 3, 11));
  const SimScene b = GenerateScene(Opts(SceneFamily::kOutdoor, 3, 11));
  const SimScene c = GenerateScene(Opts(SceneFamily::kOutdoor, 3, 12));
  ASSERT_EQ(a.objects.size(), b.objects.size());
  for (size_t i = 0; i < a.objects.size(); ++i) {
    ASSERT_EQ(a.objects[i].mesh.vertices.size(), b.objects[i].mesh.vertices.size());
    for (size_t v = 0; v < a.objects[i].mesh.vertices.size(); ++v)
      ASSERT_EQ(a.objects[i].mesh.vertices[v], b.objects[i].mesh.vertices[v]);
  }
  bool differs = a.objects.size() != c.objects.size();
  for (size_t i = 0; !differs && i < a.objects.size(); ++i)
    differs = a.objects[i].mesh.vertices != c.objects[i].mesh.vertices;
  EXPECT_TRUE(differs);
}

// Every sub-environment of both families builds a sane scene.
TEST(SimScene, AllThirtySubEnvironmentsAreWellFormed) {
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor})
    for (int env = 0; env < kNumSubEnvironments; ++env) {
      SCOPED_TRACE(std::string(ToString(f)) + " " + SubEnvironmentNames(f)[env]);
      const SimScene s = GenerateScene(Opts(f, env, 5));
      EXPECT_EQ(s.env_name, SubEnvironmentNames(f)[env]);
      ASSERT_GE(s.objects.size(), 3u);
      EXPECT_EQ(s.objects[0].kind, ObjectKind::kGround);
      EXPECT_EQ(s.objects[0].instance_id, kSimGroundInstanceId);
      ASSERT_FALSE(s.sites.empty());
      EXPECT_TRUE(s.bounds.contains(s.sites[0].xy));
      std::set<uint16_t> ids;
      for (const auto& o : s.objects) {
        EXPECT_FALSE(o.mesh.triangles.empty()) << o.name;
        EXPECT_EQ(o.mesh.vertex_colors.size(), o.mesh.vertices.size()) << o.name;
        EXPECT_NE(o.instance_id, kSimPersonInstanceId);
        ids.insert(o.instance_id);
        for (const auto& v : o.mesh.vertices) ASSERT_TRUE(v.allFinite());
      }
      EXPECT_EQ(ids.size(), s.objects.size());
      if (f == SceneFamily::kIndoor) {
        int walls = 0;
        for (const auto& o : s.objects) walls += o.kind == ObjectKind::kWall;
        EXPECT_GE(walls, 4);
      }
    }
}

TEST(SimScene, PenetrationDepthOfABox) {
  SimScene s = GenerateScene(Opts(SceneFamily::kIndoor, 0, 1));
  SceneObject o;
  SolidBox b;
  b.world_from_box = Eigen::Translation3d(100, 100, 0.5) * Rigid3d::Identity();
  b.half = {0.5, 0.5, 0.5};
  o.boxes.push_back(b);
  s.objects.push_back(o);
  EXPECT_NEAR(PenetrationDepth(s, {100.0, 100.2, 0.5}, false), 0.3, 1e-12);
  EXPECT_NEAR(PenetrationDepth(s, {100.0, 100.0, 0.95}, false), 0.05, 1e-12);
  EXPECT_EQ(PenetrationDepth(s, {100.0, 101.0, 0.5}, false), 0.0);
  EXPECT_NEAR(PenetrationDepth(s, {100.0, 101.0, -0.1}, true), 0.1, 1e-12);  // floor z = 0
}

TEST(SimScene, ExportsMeshesWithAssimp) {
  const SimScene s = GenerateScene(Opts(SceneFamily::kIndoor, 2, 3));
  std::vector<NamedMesh> meshes;
  for (const auto& o : s.objects) meshes.push_back({o.name, &o.mesh, o.color});
  const auto glb = ExportMeshes(meshes, "glb2", "scene");
  ASSERT_EQ(glb.count("scene.glb"), 1u);
  EXPECT_EQ(glb.at("scene.glb").substr(0, 4), "glTF");
  const auto ply = ExportMeshes({meshes[1]}, "plyb", "wall");
  ASSERT_EQ(ply.count("wall.ply"), 1u);
  EXPECT_EQ(ply.at("wall.ply").substr(0, 3), "ply");
  // Deterministic bytes.
  EXPECT_EQ(ExportMeshes(meshes, "glb2", "scene"), glb);
}

// ------------------------------------------------------------------ human --

// The stated interpenetration tolerance holds, the body rests on the ground,
// and every placement mode occurs.
TEST(SimHuman, PlacementsRespectTheStatedTolerance) {
  const BodyModel& model = OpenBodyModel();
  HumanPlacementOptions opt;
  std::set<PlacementMode> modes;
  int placed = 0, total = 0;
  for (SceneFamily f : {SceneFamily::kIndoor, SceneFamily::kOutdoor})
    for (int env : {0, 3, 7, 9, 14})
      for (uint32_t seed : {1u, 2u}) {
        SCOPED_TRACE(std::string(ToString(f)) + " env " + std::to_string(env) + " seed " +
                     std::to_string(seed));
        const SimScene s = GenerateScene(Opts(f, env, seed));
        const PlacedHuman h = PlaceHuman(s, model, opt, seed);
        ++total;
        if (!h.ok) continue;
        ++placed;
        modes.insert(h.mode);
        EXPECT_LE(h.max_penetration, opt.penetration_tolerance) << h.message;
        // Resting: the lowest vertex is within the contact depth of the terrain.
        double min_clear = 1e9;
        for (const auto& v : h.mesh.vertices)
          min_clear = std::min(min_clear, v.z() - s.GroundHeightAt(v.x(), v.y()));
        EXPECT_NEAR(min_clear, -opt.contact_depth, 2e-3);
        EXPECT_EQ(h.mesh.vertices.size(), static_cast<size_t>(model.num_vertices()));
        // Rebuilding from the stored parameters reproduces the mesh.
        const PlacedHuman r = RebuildHuman(s, model, h.params, h.world_from_body, h.clothing);
        ASSERT_EQ(r.mesh.vertices.size(), h.mesh.vertices.size());
        for (size_t i = 0; i < r.mesh.vertices.size(); i += 97)
          EXPECT_LT((r.mesh.vertices[i] - h.mesh.vertices[i]).norm(), 1e-5);
      }
  EXPECT_GE(placed, total - 1);  // at most one fallback in 20
  EXPECT_EQ(modes.size(), 3u);
}

TEST(SimHuman, SittingAgainstAWallTouchesIt) {
  const BodyModel& model = OpenBodyModel();
  for (uint32_t seed = 1; seed < 40; ++seed) {
    const SimScene s =
        GenerateScene(Opts(SceneFamily::kIndoor, 2, seed));  // corridor: walls likely
    if (s.sites[0].mode != PlacementMode::kAgainstWall) continue;
    const PlacedHuman h = PlaceHuman(s, model, HumanPlacementOptions(), seed);
    if (!h.ok || h.mode != PlacementMode::kAgainstWall) continue;
    const SceneObject& wall = s.objects[s.sites[0].anchor_object];
    double deepest = -1e9;  // largest signed depth of any vertex inside the wall box
    for (const auto& v : h.mesh.vertices) {
      const Eigen::Vector3d p = wall.boxes[0].world_from_box.inverse() * v.cast<double>();
      deepest = std::max(deepest, (wall.boxes[0].half - p.cwiseAbs()).minCoeff());
    }
    EXPECT_NEAR(deepest, HumanPlacementOptions().contact_depth, 0.01);
    EXPECT_EQ(h.pose_name.substr(0, 7), "sitting");
    return;
  }
  GTEST_SKIP() << "no against-wall placement in the seeds tried";
}

TEST(SimHuman, RandomPosesAndBadOptions) {
  const BodyModel& model = OpenBodyModel();
  const SimScene s = GenerateScene(Opts(SceneFamily::kIndoor, 1, 4));
  HumanPlacementOptions opt;
  opt.pose_source = PoseSource::kRandom;
  const PlacedHuman h = PlaceHuman(s, model, opt, 4);
  EXPECT_EQ(h.pose_name.substr(0, 6), "random");
  if (h.ok) {
    EXPECT_LE(h.max_penetration, opt.penetration_tolerance);
  }
  opt.preset = "flying";
  EXPECT_THROW(PlaceHuman(s, model, opt, 4), InputError);
  opt.preset.clear();
  opt.penetration_tolerance = 0;
  EXPECT_THROW(PlaceHuman(s, model, opt, 4), InputError);
}

}  // namespace
}  // namespace oanbv
