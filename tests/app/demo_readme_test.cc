// The figures README.md quotes for the demo are what `oanbv demo --headless`
// prints and writes: the README is read, its numbers are parsed and compared
// with a fresh run, at the precision the README states them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <regex>
#include <string>

#include <nlohmann/json.hpp>

#include "tests/test_util.h"

namespace oanbv {
namespace {

// The first match of `pattern` in `text`; fails the test when there is none.
std::smatch Find(const std::string& text, const std::string& pattern, const std::string& what) {
  std::smatch m;
  EXPECT_TRUE(std::regex_search(text, m, std::regex(pattern)))
      << what << ": no match for " << pattern;
  return m;
}

// `printed` rounded to the decimals `quoted` is written with equals `quoted`.
void ExpectSameAtQuotedPrecision(const std::string& quoted, double printed,
                                 const std::string& what) {
  const size_t dot = quoted.find('.');
  const int decimals = dot == std::string::npos ? 0 : static_cast<int>(quoted.size() - dot - 1);
  const double scale = std::pow(10.0, decimals);
  EXPECT_DOUBLE_EQ(std::round(printed * scale) / scale, std::stod(quoted))
      << what << ": README says " << quoted << ", the demo gives " << printed;
}

TEST(DemoReadme, TheReadmeQuotesWhatTheDemoDoes) {
  const std::string readme = test::ReadText(test::SourceDir() + "/README.md");
  const std::string out = test::TempDir() + "/demo";
  const test::CliResult r = test::RunCli("demo --headless --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;

  // Alignment: "696 → 56 mm MPVPE" in the README; "MPVPE 696 mm unaligned -> 56 mm aligned".
  const std::smatch rm = Find(readme, R"((\d+) → (\d+) mm\s+MPVPE)", "README MPVPE");
  const std::smatch dm =
      Find(r.out, R"(MPVPE\s+(\d+) mm unaligned -> (\d+) mm aligned)", "demo MPVPE");
  if (rm.size() == 3 && dm.size() == 3) {
    EXPECT_EQ(rm[1].str(), dm[1].str()) << "unaligned MPVPE";
    EXPECT_EQ(rm[2].str(), dm[2].str()) << "aligned MPVPE";
  }

  // Before and after the move: keypoints visible and the normalized area A.
  const std::smatch rk =
      Find(readme, R"((\d+)% → (\d+)% of COCO\s+keypoints visible, A ([0-9.]+) → ([0-9.]+))",
           "README keypoints");
  const std::smatch dk =
      Find(r.out, R"((\d+)% -> (\d+)%, normalized target area A ([0-9.]+) -> ([0-9.]+))",
           "demo keypoints");
  if (rk.size() == 5 && dk.size() == 5) {
    EXPECT_EQ(rk[1].str(), dk[1].str()) << "keypoints visible before";
    EXPECT_EQ(rk[2].str(), dk[2].str()) << "keypoints visible after";
    ExpectSameAtQuotedPrecision(rk[3].str(), std::stod(dk[3].str()), "A before");
    ExpectSameAtQuotedPrecision(rk[4].str(), std::stod(dk[4].str()), "A after");
  }

  // The prediction beside what came true: "11 of 17 keypoints predicted
  // visible, 10 seen after the move"; "keypoints predicted visible 11 of
  // 17, seen after the move 10 of 17".
  const std::smatch rq =
      Find(readme, R"((\d+) of 17 keypoints predicted visible,\s+(\d+) seen after the move)",
           "README prediction");
  const std::smatch dq =
      Find(r.out, R"(keypoints predicted visible (\d+) of 17, seen after the move (\d+) of 17)",
           "demo prediction");
  if (rq.size() == 3 && dq.size() == 3) {
    EXPECT_EQ(rq[1].str(), dq[1].str()) << "keypoints predicted";
    EXPECT_EQ(rq[2].str(), dq[2].str()) << "keypoints seen after the move";
  }

  // The plan: its id, candidate count and recommendation.
  const nlohmann::json plan =
      nlohmann::json::parse(test::ReadText(out + "/plan/plan.json"), nullptr, false);
  ASSERT_TRUE(plan.is_object());
  const std::smatch rc = Find(readme, R"(([0-9,]+) elevation-map candidates)", "README candidates");
  if (rc.size() == 2) {
    std::string n = rc[1].str();
    n.erase(std::remove(n.begin(), n.end(), ','), n.end());
    EXPECT_EQ(std::stoul(n), plan["candidates"].size());
  }
  const std::smatch rp =
      Find(readme, R"(plan `([0-9a-f]{16})`, recommending candidate (\d+))", "README plan id");
  if (rp.size() == 3) {
    EXPECT_EQ(rp[1].str(), plan["plan_id"].get<std::string>());
    EXPECT_EQ(std::stoi(rp[2].str()), plan["recommended_id"].get<int>());
  }

  // How stable the choice is: "a toss-up: 32 other base positions within
  // 0.01 of candidate 912, the runner-up 0.0003 behind, and a weight change
  // of 0.006 recommends candidate 522".
  const std::smatch rs = Find(
      readme,
      R"(a toss-up: (\d+) other base positions\s+within 0.01 of candidate (\d+),\s+the runner-up ([0-9.]+) behind, and a weight change of ([0-9.]+)\s+recommends\s+candidate (\d+))",
      "README stability");
  const nlohmann::json& st = plan["stability"];
  if (rs.size() == 6 && st.is_object()) {
    EXPECT_TRUE(st["toss_up"].get<bool>());
    EXPECT_EQ(std::stoi(rs[1].str()), st["near_positions"].get<int>() - 1);
    EXPECT_EQ(std::stoi(rs[2].str()), st["recommended_id"].get<int>());
    ExpectSameAtQuotedPrecision(rs[3].str(), st["margin"].get<double>(), "margin");
    ExpectSameAtQuotedPrecision(rs[4].str(), st["flip"]["distance"].get<double>(), "flip");
    EXPECT_EQ(std::stoi(rs[5].str()), st["flip"]["candidate_id"].get<int>());
  }
  EXPECT_NE(r.out.find("Toss-up: " + rs[1].str() + " other base positions"), std::string::npos)
      << "the demo prints the verdict";
}

}  // namespace
}  // namespace oanbv
