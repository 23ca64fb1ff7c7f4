// The .npz / .npy reader: the first byte picks a bare .npy (even) or a zip
// archive whose every member is then read (odd).
#include "core/body/npz.h"
#include "core/geometry/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
  oanbv::NpzReadOptions options;
  options.max_member_bytes = 64 << 20;  // below -malloc_limit_mb; the checks are the same
  try {
    if ((data[0] & 1) == 0) {
      oanbv::ParseNpy(bytes, "fuzz.npy");
    } else {
      const auto npz = oanbv::NpzArchive::FromBytes(bytes, "fuzz.npz", options);
      for (const auto& key : npz.Keys()) {
        try {
          npz.Read(key);
        } catch (const oanbv::InputError&) {
        }
      }
    }
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
