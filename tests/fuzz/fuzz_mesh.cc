// Mesh files through assimp: the first byte picks the extension (.obj,
// .ply, .gltf, .glb), the rest is the file.
#include "core/geometry/error.h"
#include "datasets/mesh_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  static const char* kExt[] = {".obj", ".ply", ".gltf", ".glb"};
  const std::string path = oanbv::fuzz::ScratchDir() + "/mesh" + kExt[data[0] % 4];
  oanbv::fuzz::WriteBytes(path, data + 1, size - 1);
  oanbv::MeshReadOptions options;
  options.max_vertices = 100'000;
  options.max_faces = 200'000;
  try {
    oanbv::LoadMesh(path, "mesh", options);
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
