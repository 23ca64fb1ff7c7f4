// Triangle mesh files through assimp: OBJ, PLY, glTF 2 (.gltf) and GLB,
// chosen by extension, with optional per-vertex colour. Coordinates are
// written as given (no axis conversion): a body mesh in the SMPL frame is
// y-up, which is also glTF's convention.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>

#include "core/body/body_model.h"

namespace oanbv {

struct MeshData {
  VertexMatrix vertices;  // N x 3, m
  FaceMatrix faces;       // F x 3, counter-clockwise seen from outside
  // N x 3 linear RGB in [0, 1], or empty (0 rows) for no colour.
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> colors;
};

// The extensions SaveMesh/LoadMesh accept: ".obj", ".ply", ".gltf", ".glb".
bool IsSupportedMeshExtension(const std::string& path);

// Writes `mesh`. Throws InputError("mesh", "path", ...) for an unsupported
// extension or an invalid mesh (index out of range, colour rows that do not
// match), RuntimeError when assimp fails to write.
void SaveMesh(const std::string& path, const MeshData& mesh);

// What a mesh file may hold before it is read. assimp allocates what a
// header declares, so the file size and a PLY header's counts are checked
// first; the totals of the decoded scene are checked again afterwards.
struct MeshReadOptions {
  uint64_t max_vertices = 5'000'000;    // SMPL has 6,890; a dense scan a few million
  uint64_t max_faces = 10'000'000;      // triangles after fanning polygons
  uint64_t max_file_bytes = 512 << 20;  // bytes of the file itself (512 MiB)
};

// Checks the file size and, for PLY, the header's declared element counts
// against `options` and the file size, without reading the body. Throws
// InputError(path, field, ...) naming the count and the limit.
void CheckMeshFileLimits(const std::string& path, const std::string& field,
                         const MeshReadOptions& options = MeshReadOptions());

// Reads every triangle of every mesh in the file (node transforms applied,
// identical vertices joined). Throws InputError(path, field, ...) if the file
// is missing, unreadable, over the limits or holds no triangles. Colours are
// read when every mesh has them.
MeshData LoadMesh(const std::string& path, const std::string& field = "mesh",
                  const MeshReadOptions& options = MeshReadOptions());

}  // namespace oanbv
