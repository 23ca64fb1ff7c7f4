// Triangle mesh files through assimp: OBJ, PLY, glTF 2 (.gltf) and GLB,
// chosen by extension, with optional per-vertex colour. Coordinates are
// written as given (no axis conversion): a body mesh in the SMPL frame is
// y-up, which is also glTF's convention.
#pragma once

#include <Eigen/Core>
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

// Reads every triangle of every mesh in the file (node transforms applied,
// identical vertices joined). Throws InputError(path, field, ...) if the file
// is missing, unreadable or holds no triangles. Colours are read when every
// mesh has them.
MeshData LoadMesh(const std::string& path, const std::string& field = "mesh");

}  // namespace oanbv
