// Cloud files: the first byte picks the format (even: .pcd, odd: .ply), the
// rest is the file. LoadCloudFile checks the header before PCL reads it.
#include "core/geometry/error.h"
#include "datasets/cloud_io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string path =
      oanbv::fuzz::ScratchDir() + ((data[0] & 1) ? "/cloud.ply" : "/cloud.pcd");
  oanbv::fuzz::WriteBytes(path, data + 1, size - 1);
  oanbv::CloudReadOptions options;
  options.max_points = 1'000'000;  // keeps each run fast; the checks are the same
  try {
    size_t dropped = 0;
    oanbv::LoadCloudFile(path, "files.cloud", &dropped, options);
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
