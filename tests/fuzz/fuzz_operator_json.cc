// The server's JSON bodies, through the parse functions the handlers call:
// the first byte picks DecisionRequestFromJson, CustomViewpointFromJson or
// WeightsFromJson; the rest is the body.
#include <nlohmann/json.hpp>

#include "app/pipeline/operator.h"
#include "core/geometry/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const auto j = nlohmann::json::parse(data + 1, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  try {
    switch (data[0] % 3) {
      case 0:
        oanbv::app::DecisionRequestFromJson(j);
        break;
      case 1:
        oanbv::app::CustomViewpointFromJson(j, "body");
        break;
      default:
        oanbv::app::WeightsFromJson(j, "body");
        break;
    }
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
