// The capture reader: a small valid capture is written once; the first byte
// picks which of its files the rest of the input replaces (capture.json,
// elevation.json, human.json, rgb.png, depth.png, mask.png), then the whole
// directory is read and the original file put back.
#include <vector>

#include "core/geometry/error.h"
#include "datasets/capture.h"
#include "datasets/fixture_scene.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

const std::vector<std::string> kFiles = {"capture.json", "elevation.json", "human.json",
                                         "rgb.png",      "depth.png",      "mask.png"};

struct Base {
  std::string dir;
  std::vector<std::string> originals;
};

const Base& GetBase() {
  static const Base base = [] {
    Base b;
    b.dir = oanbv::fuzz::ScratchDir() + "/capture";
    oanbv::FixtureOptions fo;
    fo.width = 32;
    fo.height = 24;
    fo.with_truth = false;
    oanbv::WriteOptions wo;
    wo.overwrite = true;
    oanbv::WriteCapture(oanbv::MakeFixtureCapture(fo), b.dir, wo);
    for (const auto& f : kFiles) b.originals.push_back(oanbv::fuzz::ReadBytes(b.dir + "/" + f));
    return b;
  }();
  return base;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const Base& base = GetBase();
  const size_t which = data[0] % kFiles.size();
  const std::string path = base.dir + "/" + kFiles[which];
  oanbv::fuzz::WriteBytes(path, data + 1, size - 1);
  oanbv::CaptureReadOptions options;
  options.max_pixels = 1'000'000;
  options.max_json_bytes = 1 << 20;
  try {
    oanbv::ReadCapture(base.dir, options);
  } catch (const oanbv::InputError&) {
  }
  oanbv::fuzz::WriteBytes(path, base.originals[which]);
  return 0;
}
