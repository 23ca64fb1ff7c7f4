#include "datasets/mesh_io.h"

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <assimp/Exporter.hpp>
#include <assimp/Importer.hpp>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <memory>

#include "core/geometry/error.h"
#include "datasets/cloud_io.h"

namespace oanbv {
namespace {

std::string Extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext;
}

// assimp exporter ids by extension.
const char* ExporterId(const std::string& ext) {
  if (ext == ".obj") return "obj";
  if (ext == ".ply") return "ply";  // ASCII: assimp 5.2 misreads its own binary PLY with colours
  if (ext == ".gltf") return "gltf2";
  if (ext == ".glb") return "glb2";
  return nullptr;
}

}  // namespace

bool IsSupportedMeshExtension(const std::string& path) {
  return ExporterId(Extension(path)) != nullptr;
}

void SaveMesh(const std::string& path, const MeshData& mesh) {
  const char* format = ExporterId(Extension(path));
  if (!format)
    throw InputError(
        "mesh", "path",
        "'" + path + "' has an unsupported extension (expected .obj, .ply, .gltf or .glb)");
  const int n = static_cast<int>(mesh.vertices.rows());
  if (n == 0 || mesh.faces.rows() == 0) throw InputError("mesh", "faces", "the mesh is empty");
  if (mesh.faces.minCoeff() < 0 || mesh.faces.maxCoeff() >= n)
    throw InputError("mesh", "faces", "vertex index outside [0, " + std::to_string(n) + ")");
  if (mesh.colors.rows() != 0 && mesh.colors.rows() != n)
    throw InputError("mesh", "colors",
                     "has " + std::to_string(mesh.colors.rows()) + " rows for " +
                         std::to_string(n) + " vertices");

  // The scene owns everything allocated below (aiScene's destructor frees it).
  auto scene = std::make_unique<aiScene>();
  scene->mRootNode = new aiNode();
  scene->mRootNode->mName = "body";
  scene->mMaterials = new aiMaterial*[1];
  scene->mMaterials[0] = new aiMaterial();
  scene->mNumMaterials = 1;
  scene->mMeshes = new aiMesh*[1];
  scene->mMeshes[0] = new aiMesh();
  scene->mNumMeshes = 1;
  scene->mRootNode->mMeshes = new unsigned int[1]{0};
  scene->mRootNode->mNumMeshes = 1;

  aiMesh* out = scene->mMeshes[0];
  out->mName = "body";
  out->mMaterialIndex = 0;
  out->mPrimitiveTypes = aiPrimitiveType_TRIANGLE;
  out->mNumVertices = n;
  out->mVertices = new aiVector3D[n];
  for (int i = 0; i < n; ++i)
    out->mVertices[i] = aiVector3D(static_cast<ai_real>(mesh.vertices(i, 0)),
                                   static_cast<ai_real>(mesh.vertices(i, 1)),
                                   static_cast<ai_real>(mesh.vertices(i, 2)));
  if (mesh.colors.rows() == n) {
    out->mColors[0] = new aiColor4D[n];
    for (int i = 0; i < n; ++i)
      out->mColors[0][i] = aiColor4D(mesh.colors(i, 0), mesh.colors(i, 1), mesh.colors(i, 2), 1.0f);
  }
  const int nf = static_cast<int>(mesh.faces.rows());
  out->mNumFaces = nf;
  out->mFaces = new aiFace[nf];
  for (int f = 0; f < nf; ++f) {
    out->mFaces[f].mNumIndices = 3;
    out->mFaces[f].mIndices = new unsigned int[3];
    for (int c = 0; c < 3; ++c)
      out->mFaces[f].mIndices[c] = static_cast<unsigned int>(mesh.faces(f, c));
  }

  Assimp::Exporter exporter;
  if (exporter.Export(scene.get(), format, path) != AI_SUCCESS)
    throw RuntimeError("cannot write mesh '" + path + "': " + exporter.GetErrorString());
}

void CheckMeshFileLimits(const std::string& path, const std::string& field,
                         const MeshReadOptions& options) {
  if (!std::filesystem::is_regular_file(path))
    throw InputError(path, field, "mesh file does not exist");
  const uint64_t size = std::filesystem::file_size(path);
  if (size > options.max_file_bytes)
    throw InputError(path, field,
                     "mesh file has " + std::to_string(size) + " bytes, more than the limit of " +
                         std::to_string(options.max_file_bytes) +
                         " (max_file_bytes, --max-mesh-bytes)");
  // assimp's PLY reader reserves what `element vertex/face N` declares,
  // and loops forever on some malformed headers. assimp picks its reader
  // by the file's first bytes when the extension's reader declines, so a
  // PLY named .gltf reaches the PLY reader too: the header is checked
  // whenever the file starts like a PLY.
  std::string head(4, '\0');
  {
    std::ifstream in(path, std::ios::binary);
    in.read(head.data(), 4);
    head.resize(static_cast<size_t>(std::max<std::streamsize>(in.gcount(), 0)));
  }
  if (Extension(path) == ".ply" || head.rfind("ply", 0) == 0)
    CheckPlyHeader(path, field, options.max_vertices, options.max_faces,
                   "max_vertices, --max-mesh-vertices", "max_faces, --max-mesh-faces");
}

MeshData LoadMesh(const std::string& path, const std::string& field,
                  const MeshReadOptions& options) {
  CheckMeshFileLimits(path, field, options);
  Assimp::Importer importer;
  // Join the per-corner vertex copies some formats (OBJ, glTF) produce.
  // assimp 5.2's Triangulate and JoinIdenticalVertices steps crash on a PLY
  // with vertex colours, and PLY is indexed already, so for PLY polygons are
  // fanned below instead.
  unsigned flags = aiProcess_PreTransformVertices;
  if (Extension(path) != ".ply") flags |= aiProcess_Triangulate | aiProcess_JoinIdenticalVertices;
  const aiScene* scene = importer.ReadFile(path, flags);
  if (!scene || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE) || scene->mNumMeshes == 0)
    throw InputError(path, field, std::string("cannot read mesh: ") + importer.GetErrorString());

  uint64_t total_vertices = 0, total_faces = 0;
  bool all_colored = true;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* in = scene->mMeshes[m];
    total_vertices += in->mNumVertices;
    for (unsigned f = 0; f < in->mNumFaces; ++f) {
      const aiFace& face = in->mFaces[f];
      if (face.mNumIndices > 2) total_faces += face.mNumIndices - 2;
      for (unsigned c = 0; c < face.mNumIndices; ++c)
        if (face.mIndices[c] >= in->mNumVertices)
          throw InputError(path, field,
                           "face " + std::to_string(f) + " of mesh " + std::to_string(m) +
                               " names vertex " + std::to_string(face.mIndices[c]) + " of " +
                               std::to_string(in->mNumVertices));
    }
    all_colored = all_colored && in->HasVertexColors(0);
  }
  if (total_vertices > options.max_vertices)
    throw InputError(
        path, field,
        "mesh has " + std::to_string(total_vertices) + " vertices, more than the limit of " +
            std::to_string(options.max_vertices) + " (max_vertices, --max-mesh-vertices)");
  if (total_faces > options.max_faces)
    throw InputError(path, field,
                     "mesh has " + std::to_string(total_faces) +
                         " triangles, more than the limit of " + std::to_string(options.max_faces) +
                         " (max_faces, --max-mesh-faces)");
  if (total_faces == 0) throw InputError(path, field, "the file holds no triangles");

  MeshData mesh;
  mesh.vertices.resize(static_cast<Eigen::Index>(total_vertices), 3);
  mesh.faces.resize(static_cast<Eigen::Index>(total_faces), 3);
  if (all_colored) mesh.colors.resize(static_cast<Eigen::Index>(total_vertices), 3);
  int v0 = 0, f0 = 0;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* in = scene->mMeshes[m];
    for (unsigned i = 0; i < in->mNumVertices; ++i) {
      mesh.vertices.row(v0 + i) << in->mVertices[i].x, in->mVertices[i].y, in->mVertices[i].z;
      if (all_colored)
        mesh.colors.row(v0 + i) << in->mColors[0][i].r, in->mColors[0][i].g, in->mColors[0][i].b;
    }
    for (unsigned f = 0; f < in->mNumFaces; ++f) {
      const aiFace& face = in->mFaces[f];
      // Points and lines are skipped; polygons become triangle fans.
      for (unsigned c = 2; c < face.mNumIndices; ++c) {
        mesh.faces.row(f0) << v0 + static_cast<int>(face.mIndices[0]),
            v0 + static_cast<int>(face.mIndices[c - 1]), v0 + static_cast<int>(face.mIndices[c]);
        ++f0;
      }
    }
    v0 += in->mNumVertices;
  }
  if (!mesh.vertices.allFinite())
    throw InputError(path, field, "mesh has non-finite vertex coordinates");
  return mesh;
}

}  // namespace oanbv
