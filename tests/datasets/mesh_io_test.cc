// Mesh export/import through assimp (OBJ, PLY, glTF, GLB).
#include "datasets/mesh_io.h"

#include <gtest/gtest.h>

#include <set>

#include "core/body/body_template.h"
#include "core/geometry/error.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

constexpr double kFloatTol = 1e-6;                // m; files store float32
constexpr double kColorTol = 1.0 / 255.0 + 1e-6;  // PLY/OBJ may quantise colours to 8 bits

// A closed octahedron with a colour per vertex.
MeshData Octahedron() {
  MeshData m;
  m.vertices.resize(6, 3);
  m.vertices << 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1;
  m.vertices *= 0.5;
  m.faces.resize(8, 3);
  m.faces << 0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5;
  m.colors.resize(6, 3);
  for (int i = 0; i < 6; ++i) m.colors.row(i) << i / 5.0f, 1.0f - i / 5.0f, 0.5f;
  return m;
}

// Index of the loaded vertex at each original vertex (nearest, must be close).
std::vector<int> MatchVertices(const MeshData& original, const MeshData& loaded) {
  std::vector<int> match(original.vertices.rows(), -1);
  for (int i = 0; i < original.vertices.rows(); ++i) {
    double best = 1e9;
    for (int j = 0; j < loaded.vertices.rows(); ++j) {
      const double d = (original.vertices.row(i) - loaded.vertices.row(j)).norm();
      if (d < best) {
        best = d;
        match[i] = j;
      }
    }
    EXPECT_LE(best, kFloatTol) << "vertex " << i;
  }
  return match;
}

class MeshIoFormat : public ::testing::TestWithParam<std::string> {};

TEST_P(MeshIoFormat, RoundTripsGeometryOrientationAndColour) {
  const MeshData original = Octahedron();
  const std::string path = test::TempDir() + "/octahedron" + GetParam();
  SaveMesh(path, original);
  const MeshData loaded = LoadMesh(path);
  ASSERT_EQ(loaded.vertices.rows(), 6);
  ASSERT_EQ(loaded.faces.rows(), 8);
  const std::vector<int> match = MatchVertices(original, loaded);
  EXPECT_EQ(std::set<int>(match.begin(), match.end()).size(), 6u);
  // Same faces with the same winding (as rotations of the index triple).
  std::set<std::array<int, 3>> faces;
  for (int f = 0; f < loaded.faces.rows(); ++f) {
    std::array<int, 3> t = {loaded.faces(f, 0), loaded.faces(f, 1), loaded.faces(f, 2)};
    std::rotate(t.begin(), std::min_element(t.begin(), t.end()), t.end());
    faces.insert(t);
  }
  for (int f = 0; f < original.faces.rows(); ++f) {
    std::array<int, 3> t = {match[original.faces(f, 0)], match[original.faces(f, 1)],
                            match[original.faces(f, 2)]};
    std::rotate(t.begin(), std::min_element(t.begin(), t.end()), t.end());
    EXPECT_TRUE(faces.count(t)) << "face " << f << " missing or reversed";
  }
  ASSERT_EQ(loaded.colors.rows(), 6) << "colours lost";
  for (int i = 0; i < 6; ++i)
    for (int c = 0; c < 3; ++c)
      EXPECT_NEAR(loaded.colors(match[i], c), original.colors(i, c), kColorTol);
}

INSTANTIATE_TEST_SUITE_P(Formats, MeshIoFormat, ::testing::Values(".obj", ".ply", ".gltf", ".glb"),
                         [](const auto& info) { return info.param.substr(1); });

TEST(MeshIo, BodyMeshWithoutColourKeepsCounts) {
  const BodyModel& model = OpenBodyModel();
  MeshData mesh;
  mesh.vertices = model.v_template;
  mesh.faces = model.faces;
  for (const std::string ext : {".glb", ".ply"}) {
    const std::string path = test::TempDir() + "/body" + ext;
    SaveMesh(path, mesh);
    const MeshData loaded = LoadMesh(path);
    EXPECT_EQ(loaded.vertices.rows(), mesh.vertices.rows()) << ext;
    EXPECT_EQ(loaded.faces.rows(), mesh.faces.rows()) << ext;
    EXPECT_EQ(loaded.colors.rows(), 0) << ext;
    EXPECT_NEAR(loaded.vertices.col(1).maxCoeff(), mesh.vertices.col(1).maxCoeff(), kFloatTol)
        << ext;
  }
}

TEST(MeshIo, BadInputIsRejected) {
  const MeshData good = Octahedron();
  EXPECT_THROW(SaveMesh(test::TempDir() + "/x.stl", good), InputError);
  EXPECT_FALSE(IsSupportedMeshExtension("a.fbx"));
  EXPECT_TRUE(IsSupportedMeshExtension("A.GLB"));
  MeshData bad = good;
  bad.faces(0, 0) = 6;
  EXPECT_THROW(SaveMesh(test::TempDir() + "/x.obj", bad), InputError);
  bad = good;
  bad.colors.resize(2, 3);
  EXPECT_THROW(SaveMesh(test::TempDir() + "/x.obj", bad), InputError);
  EXPECT_THROW(LoadMesh("/nonexistent/mesh.obj"), InputError);
  const std::string junk = test::TempDir() + "/junk.ply";
  test::WriteText(junk, "this is not a ply file\n");
  try {
    LoadMesh(junk, "truth.mesh");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), junk);
    EXPECT_EQ(e.field(), "truth.mesh");
  }
}

// A malformed ASCII PLY header on which assimp's PLY reader never returns,
// found by fuzz_mesh, named .gltf: assimp falls back to the PLY reader by
// the file's first bytes, so the PLY header check runs on the content, not
// the extension, and refuses it first.
TEST(MeshIo, APlyUnderAnotherExtensionIsCheckedAsAPly) {
  const std::string bytes("ply\nformat ascii \n\x01.l1pyformat as\0)\ncomi", 40);
  for (const char* name : {"/m.gltf", "/m.obj", "/m.ply"}) {
    const std::string path = test::TempDir() + name;
    test::WriteText(path, bytes);
    try {
      LoadMesh(path, "human.mesh");
      ADD_FAILURE() << name << ": no error";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("PLY header"), std::string::npos)
          << name << ": " << e.what();
    }
  }
}

}  // namespace
}  // namespace oanbv
