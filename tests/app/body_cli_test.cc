// `oanbv body export|info` through the built binary.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/body/body_template.h"
#include "datasets/mesh_io.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

TEST(BodyCli, HelpListsSubcommands) {
  const auto r = test::RunCli("body --help");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("export"), std::string::npos);
  EXPECT_NE(r.out.find("info"), std::string::npos);
  const auto e = test::RunCli("body export --help");
  EXPECT_EQ(e.exit_code, 0);
  EXPECT_NE(e.out.find("lying_side"), std::string::npos);
  EXPECT_NE(e.out.find("--betas"), std::string::npos);
}

TEST(BodyCli, ExportsLyingSideGlbWithBetas) {
  const std::string out = test::TempDir() + "/person.glb";
  const auto r =
      test::RunCli("body export --pose lying_side --betas 0.5,-0.3 --out " + out + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["pose"], "lying_side");
  EXPECT_EQ(j["betas"], nlohmann::json({0.5, -0.3}));
  EXPECT_EQ(j["vertices"], OpenBodyModel().num_vertices());
  EXPECT_NEAR(j["bbox_min"][1].get<double>(), 0.0, 1e-6);  // on the ground
  const MeshData mesh = LoadMesh(out);
  EXPECT_EQ(mesh.vertices.rows(), OpenBodyModel().num_vertices());
  EXPECT_EQ(mesh.faces.rows(), OpenBodyModel().num_faces());
  EXPECT_LT(mesh.vertices.col(1).maxCoeff(), 0.7);  // lying, not standing
}

TEST(BodyCli, ExportFormatsFramesAndColours) {
  const std::string dir = test::TempDir();
  for (const std::string ext : {".obj", ".ply", ".gltf"}) {
    const auto r = test::RunCli("body export --pose standing --frame world --color parts --out " +
                                dir + "/p" + ext);
    ASSERT_EQ(r.exit_code, 0) << ext << ": " << r.err;
    EXPECT_NE(r.out.find("wrote"), std::string::npos);
    const MeshData mesh = LoadMesh(dir + "/p" + ext);
    EXPECT_EQ(mesh.colors.rows(), mesh.vertices.rows()) << ext;
    EXPECT_GT(mesh.vertices.col(2).maxCoeff(), 1.6) << ext;  // world frame: z up
  }
  // Random poses are reproducible from the seed.
  const auto a = test::RunCli("body export --pose random --seed 11 --out " + dir + "/a.ply --json");
  const auto b = test::RunCli("body export --pose random --seed 11 --out " + dir + "/b.ply --json");
  ASSERT_EQ(a.exit_code, 0) << a.err;
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_EQ(nlohmann::json::parse(a.out)["bbox_max"], nlohmann::json::parse(b.out)["bbox_max"]);
  EXPECT_EQ(nlohmann::json::parse(a.out)["seed"], 11);
  EXPECT_EQ(test::ReadText(dir + "/a.ply"), test::ReadText(dir + "/b.ply"));
}

TEST(BodyCli, BadInputExitsTwoWithAMessage) {
  const std::string dir = test::TempDir();
  struct Case {
    std::string args, message;
  };
  for (const Case& c :
       {Case{"--pose flying --out " + dir + "/x.glb", "unknown pose 'flying'"},
        Case{"--pose standing --out " + dir + "/x.stl", "must end in .obj, .ply, .gltf or .glb"},
        Case{"--betas 1,nan --out " + dir + "/x.glb", "--betas"},
        Case{"--frame up --out " + dir + "/x.glb", "--frame"},
        Case{"--body-model /nonexistent.npz --out " + dir + "/x.glb", "cannot open file"}}) {
    const auto r = test::RunCli("body export " + c.args);
    EXPECT_EQ(r.exit_code, 2) << c.args;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << ": " << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir + "/x.glb"));
  }
  const std::string corrupt = dir + "/corrupt.npz";
  test::WriteText(corrupt, "PK this is not really a zip");
  const auto r = test::RunCli("body info --body-model " + corrupt);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("corrupt.npz"), std::string::npos) << r.err;
  // The environment variable (inherited by the child process) names itself in the error.
  setenv("OANBV_BODY_MODEL", corrupt.c_str(), 1);
  const auto e = test::RunCli("body info");
  unsetenv("OANBV_BODY_MODEL");
  EXPECT_EQ(e.exit_code, 2) << e.err;
  EXPECT_NE(e.err.find("OANBV_BODY_MODEL"), std::string::npos) << e.err;
}

TEST(BodyCli, InfoJsonDescribesTheModel) {
  const auto r = test::RunCli("body info --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["model"], "oanbv-open-v1");
  EXPECT_EQ(j["vertices"], OpenBodyModel().num_vertices());
  EXPECT_EQ(j["faces"], OpenBodyModel().num_faces());
  ASSERT_EQ(j["joints"].size(), 24u);
  EXPECT_EQ(j["joints"][15]["name"], "head");
  EXPECT_EQ(j["joints"][15]["parent"], 12);
  ASSERT_EQ(j["parts"].size(), 24u);
  int total = 0;
  for (const auto& p : j["parts"]) total += p["vertices"].get<int>();
  EXPECT_EQ(total, OpenBodyModel().num_vertices());  // a partition
  ASSERT_EQ(j["keypoints"].size(), 17u);
  EXPECT_EQ(j["keypoints"][0]["name"], "nose");
  EXPECT_EQ(j["keypoints"][0]["source"], "vertex");
  EXPECT_EQ(j["presets"].size(), 9u);
  EXPECT_EQ(j["groups"].size(), 8u);
  const auto text = test::RunCli("body info");
  EXPECT_EQ(text.exit_code, 0);
  EXPECT_NE(text.out.find("leftHandIndex1"), std::string::npos);
}

}  // namespace
}  // namespace oanbv
