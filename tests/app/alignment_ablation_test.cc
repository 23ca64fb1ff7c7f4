// The alignment ablation (`oanbv bench align`): its rows carry the true pose
// preset and the template fit of the capture with its estimate removed; the
// CSV round-trips (both layouts) and the markdown's groups and paired
// difference are computed from the rows.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "app/experiments/benchmark.h"
#include "core/body/body_presets.h"
#include "core/geometry/error.h"
#include "tests/test_util.h"

namespace oanbv {
namespace {

// NaN stays NaN; else equal within `relative` (the CSV keeps 6 significant
// digits, 4 for times).
void ExpectNear(double expected, double actual, const std::string& what, double relative = 1e-5) {
  if (std::isnan(expected)) {
    EXPECT_TRUE(std::isnan(actual)) << what;
    return;
  }
  EXPECT_NEAR(actual, expected, relative * std::max(1.0, std::abs(expected))) << what;
}

const std::vector<AlignmentAblationRow>& SimulatedRows() {
  static const std::vector<AlignmentAblationRow> rows = [] {
    AlignmentAblationOptions o;
    o.trials = 4;
    o.seed = 3;
    return RunAlignmentAblation(o);
  }();
  return rows;
}

TEST(AlignmentAblation, RowsCarryTheTruePresetAndTheTemplateFit) {
  const auto& rows = SimulatedRows();
  ASSERT_FALSE(rows.empty());
  int fitted = 0;
  for (const auto& r : rows) {
    BodyPreset preset;
    std::string name = r.preset;
    if (name.rfind("random(", 0) == 0) name = name.substr(7, name.size() - 8);
    EXPECT_TRUE(BodyPresetFromString(name, &preset)) << "trial " << r.trial << ": " << r.preset;
    if (r.template_failed()) {
      EXPECT_TRUE(r.template_preset.empty());
      continue;
    }
    ++fitted;
    EXPECT_GT(r.mpvpe_template_mm, 0) << "trial " << r.trial;
    EXPECT_GT(r.mpvpe_template_fit_mm, 0) << "trial " << r.trial;
    EXPECT_TRUE(BodyPresetFromString(r.template_preset, &preset)) << r.template_preset;
    // The oracle over the kept hypotheses includes the best one.
    EXPECT_LE(r.mpvpe_template_kept_min_mm, r.mpvpe_template_fit_mm) << "trial " << r.trial;
    EXPECT_GT(r.mpvpe_template_kept_min_mm, 0) << "trial " << r.trial;
    EXPECT_GT(r.seconds_template, 0);
    EXPECT_LT(r.seconds_template, 30);
    // The fit knows nothing of the estimate, so it cannot land on the
    // part-aware result.
    EXPECT_NE(r.mpvpe_template_mm, r.mpvpe_part_mm) << "trial " << r.trial;
  }
  EXPECT_GT(fitted, 0) << "no capture got a template fit";
}

TEST(AlignmentAblation, CsvRoundTripsTheTemplateColumns) {
  std::vector<AlignmentAblationRow> rows = SimulatedRows();
  ASSERT_FALSE(rows.empty());
  AlignmentAblationRow failed = rows.front();  // a fit that found no points
  failed.trial = 99;
  failed.mpvpe_template_mm = failed.mpvpe_template_fit_mm = failed.seconds_template =
      failed.mpvpe_template_kept_min_mm = AlignmentAblationRow::kNone;
  failed.template_preset.clear();
  rows.push_back(failed);
  const std::string path = test::TempDir("align_csv") + "/alignment.csv";
  test::WriteText(path, AlignmentAblationCsv(rows));
  const auto back = ReadAlignmentAblationCsv(path);
  ASSERT_EQ(back.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    const auto &a = rows[i], &b = back[i];
    EXPECT_EQ(a.trial, b.trial);
    EXPECT_EQ(a.seed, b.seed);
    EXPECT_EQ(a.preset, b.preset);
    EXPECT_EQ(a.template_preset, b.template_preset);
    EXPECT_EQ(a.template_failed(), b.template_failed());
    ExpectNear(a.mpvpe_part_mm, b.mpvpe_part_mm, "part");
    ExpectNear(a.mpvpe_template_mm, b.mpvpe_template_mm, "template");
    ExpectNear(a.mpvpe_template_fit_mm, b.mpvpe_template_fit_mm, "template fit");
    ExpectNear(a.mpvpe_template_kept_min_mm, b.mpvpe_template_kept_min_mm, "kept min");
    ExpectNear(a.seconds_template, b.seconds_template, "seconds", 1e-3);
  }
  EXPECT_TRUE(back.back().template_failed());
  EXPECT_TRUE(std::isnan(back.back().seconds_template));
}

TEST(AlignmentAblation, ReadsTheLayoutWithoutTemplateColumns) {
  const std::string path = test::SourceDir() + "/docs/results/align2/alignment.csv";
  const auto rows = ReadAlignmentAblationCsv(path);
  ASSERT_EQ(rows.size(), 99u);
  EXPECT_GT(rows.front().mpvpe_part_mm, 0);
  EXPECT_TRUE(rows.front().preset.empty());
  EXPECT_TRUE(rows.front().template_failed());
}

TEST(AlignmentAblation, RejectsARowWithTheWrongColumnCount) {
  const std::string path = test::TempDir("align_bad") + "/alignment.csv";
  std::string csv = AlignmentAblationCsv({AlignmentAblationRow()});
  csv.pop_back();  // the newline
  test::WriteText(path, csv + ",extra\n");
  EXPECT_THROW(ReadAlignmentAblationCsv(path), InputError);
}

TEST(AlignmentAblation, VisibleShareBands) {
  EXPECT_EQ(VisibleShareBand(0.10), "0.10-0.20");
  EXPECT_EQ(VisibleShareBand(3.0 / 17), "0.10-0.20");
  EXPECT_EQ(VisibleShareBand(0.20), "0.20-0.30");
  EXPECT_EQ(VisibleShareBand(5.0 / 17), "0.20-0.30");
  EXPECT_EQ(VisibleShareBand(6.0 / 17), "0.30-0.40");
}

AlignmentAblationRow Row(const std::string& preset, double visible, double part, double tmpl) {
  AlignmentAblationRow r;
  r.preset = preset;
  r.keypoint_visibility = visible;
  r.mpvpe_unaligned_mm = 500;
  r.mpvpe_part_mm = part;
  if (!std::isnan(tmpl)) {
    r.mpvpe_template_mm = tmpl;
    r.mpvpe_template_fit_mm = tmpl + 50;
    r.template_preset = "sitting";
    r.seconds_template = 0.25;
  }
  return r;
}

TEST(AlignmentAblation, MarkdownGroupsByPresetAndBandWithAPairedDifference) {
  const double none = AlignmentAblationRow::kNone;
  const std::vector<AlignmentAblationRow> rows = {
      Row("sitting", 2.0 / 17, 100, 110), Row("sitting", 4.0 / 17, 200, 230),
      Row("random(lying_side)", 6.0 / 17, 150, 120), Row("lying_side", 3.0 / 17, 150, none)};
  const std::string md = AlignmentAblationMarkdown(rows);
  // sitting: differences +10 and +30 -> mean +20, sd 14.14, half-width 19.6.
  EXPECT_NE(md.find("| sitting | 2 | 500.0 | 150.0 | 2 | 170.0 | 220.0 | +20.0 [+0.4, +39.6] | "
                    "2/2 |"),
            std::string::npos)
      << md;
  // "random(lying_side)" fitted as "sitting": not the true preset.
  EXPECT_NE(md.find("| random(lying_side) | 1 | 500.0 | 150.0 | 1 | 120.0 | 170.0 | -30.0 "
                    "[-30.0, -30.0] | 0/1 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| lying_side | 1 | 500.0 | 150.0 | 0 | - |"), std::string::npos) << md;
  // Bands: 0.10-0.20 holds 2/17 and 3/17 (one fitted); 0.20-0.30 holds 4/17.
  EXPECT_NE(md.find("| 0.10-0.20 | 2 | 500.0 | 125.0 | 1 | 110.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 0.20-0.30 | 1 | 500.0 | 200.0 | 1 | 230.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("no one or no points in 1/4"), std::string::npos) << md;
  EXPECT_NE(md.find("template fit + ICP < part-mesh ICP in 1/3"), std::string::npos) << md;
}

}  // namespace
}  // namespace oanbv
