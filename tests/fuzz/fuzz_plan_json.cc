// Plan::FromJson on any JSON document (plans come back from the session
// store and from plan.json files).
#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "core/planning/plan.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  try {
    const oanbv::Plan plan = oanbv::Plan::FromJson(j);
    // What was read must write again.
    (void)plan.ToJson().dump();
  } catch (const oanbv::InputError&) {
  }
  return 0;
}
