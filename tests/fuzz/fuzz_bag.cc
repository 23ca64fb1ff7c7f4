// ROS 2 bags and their messages. The first byte picks what the rest is:
// even, an MCAP file, opened, read whole, and every message of a known
// type decoded and converted as the importer would; odd, one CDR message
// given to the decoder that byte selects. The bag readers and decoders
// promise InputError for every bad input (datasets/bag/bag.h,
// ros_messages.h).
#include "core/geometry/error.h"
#include "datasets/bag/bag.h"
#include "datasets/bag/ros_messages.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

using namespace oanbv::bag;

// Decodes and converts one message as the importer does; `type` picks the
// decoder (an index into the types below for CDR inputs).
void DecodeAs(const std::string& type, const uint8_t* d, size_t n) {
  const std::string where = "fuzz";
  if (type == "sensor_msgs/msg/Image") {
    const RosImage m = DecodeImage(d, n, where);
    ImageToMat(m, where);
  } else if (type == "sensor_msgs/msg/CompressedImage") {
    CompressedImageToMat(DecodeCompressedImage(d, n, where), where);
  } else if (type == "sensor_msgs/msg/CameraInfo") {
    CameraFromInfo(DecodeCameraInfo(d, n, where), where);
  } else if (type == "sensor_msgs/msg/PointCloud2") {
    PointCloudXyz(DecodePointCloud2(d, n, where), where);
  } else if (type == "tf2_msgs/msg/TFMessage") {
    DecodeTfMessage(d, n, where);
  } else if (type == "grid_map_msgs/msg/GridMap") {
    ElevationFromGridMap(DecodeGridMap(d, n, where), "elevation", where);
  } else if (type == "unitree_go/msg/HeightMap") {
    ElevationFromHeightMap(DecodeHeightMap(d, n, where), where);
  } else if (type == "std_msgs/msg/String") {
    DecodeString(d, n, where);
  } else if (type == "vision_msgs/msg/Detection2DArray") {
    DecodeDetection2DArray(d, n, where);
  }
}

const char* const kTypes[] = {"sensor_msgs/msg/Image",           "sensor_msgs/msg/CompressedImage",
                              "sensor_msgs/msg/CameraInfo",      "sensor_msgs/msg/PointCloud2",
                              "tf2_msgs/msg/TFMessage",          "grid_map_msgs/msg/GridMap",
                              "unitree_go/msg/HeightMap",        "std_msgs/msg/String",
                              "vision_msgs/msg/Detection2DArray"};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 2) return 0;
  try {
    if ((data[0] & 1) == 0) {
      const std::string path = oanbv::fuzz::ScratchDir() + "/bag.mcap";
      oanbv::fuzz::WriteBytes(path, data + 1, size - 1);
      BagReadOptions o;
      o.max_message_bytes = 64 << 20;  // keeps each run fast; the checks are the same
      o.max_chunk_bytes = 64 << 20;
      auto bag = OpenBag(path, o);
      bag->Read(ReadFilter(), [](const BagMessage& m) {
        try {
          DecodeAs(m.topic->type, m.data, m.size);
        } catch (const oanbv::InputError&) {
        }
        return true;
      });
    } else {
      const size_t which = (data[0] >> 1) % (sizeof kTypes / sizeof kTypes[0]);
      DecodeAs(kTypes[which], data + 1, size - 1);
    }
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
