// Plan::FromJson on hostile documents: numbers outside the range of the
// field they fill are an InputError naming the field, not a conversion with
// undefined behaviour.
#include <gtest/gtest.h>

#include <functional>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/geometry/error.h"
#include "core/planning/plan.h"

namespace oanbv {
namespace {
using json = nlohmann::json;

json SmallPlanJson() {
  Plan p;
  p.plan_id = p.inputs_hash = "0123456789abcdef";
  p.capture_hash = "fedcba9876543210";
  p.capture_dir = "captures/demo";
  RankedCandidate r;
  r.rank = 1;
  r.candidate.id = 7;
  r.candidate.reachable = true;
  r.candidate.world_from_camera = Rigid3d::Identity();
  r.score.n_in = 100;
  r.score.n_occ = 20;
  p.ranked.push_back(r);
  p.recommended_id = 7;
  return p.ToJson();
}

std::string ErrorOf(const json& j) {
  try {
    Plan::FromJson(j);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(PlanJson, RoundTrips) {
  const Plan p = Plan::FromJson(SmallPlanJson());
  ASSERT_EQ(p.ranked.size(), 1u);
  EXPECT_EQ(p.ranked[0].candidate.id, 7);
  EXPECT_EQ(p.ranked[0].score.n_in, 100u);
  EXPECT_EQ(p.recommended_id, 7);
}

TEST(PlanJson, OutOfRangeNumbersNameTheField) {
  struct Case {
    std::function<void(json&)> edit;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {[](json& j) { j["schema_version"] = 1e300; }, "field 'schema_version': must be an integer"},
      {[](json& j) { j["recommended_id"] = 4294967296ll; }, "field 'recommended_id': must be in"},
      {[](json& j) { j["options"]["seed"] = -1; },
       "field 'options.seed': must be in 0..4294967295"},
      {[](json& j) { j["options"]["top_k"] = 1e10; }, "field 'top_k': must be an integer"},
      {[](json& j) { j["candidates"][0]["n_in"] = -5; }, "field 'n_in': must be in 0.."},
      {[](json& j) { j["candidates"][0]["n_occ"] = 1e300; }, "field 'n_occ': must be an integer"},
      {[](json& j) { j["candidates"][0]["n_front"] = 2.5; }, "field 'n_front': must be an integer"},
      {[](json& j) { j["candidates"][0]["rank"] = 18446744073709551615ull; }, "field 'rank'"},
  };
  for (const Case& c : cases) {
    json j = SmallPlanJson();
    c.edit(j);
    const std::string e = ErrorOf(j);
    EXPECT_NE(e.find(c.needle), std::string::npos) << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

}  // namespace
}  // namespace oanbv
