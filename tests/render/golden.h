// Golden-image harness (docs/RENDERING.md, "Golden images").
//
// Goldens are small PNGs under tests/golden/ (found through the compiled-in
// source dir, never the working directory). Metric, per pixel: the largest
// absolute difference over the B, G, R channels. A pixel "differs" when that
// exceeds `pixel_threshold` (default 24 of 255). A comparison passes when
//   - sizes and types match,
//   - at most `max_differing_share` of the pixels differ (default 0.5 %),
//   - the mean per-pixel difference is at most `max_mean_diff` (default 1.5).
// llvmpipe is deterministic, so on one Mesa version renders match exactly;
// the tolerance absorbs edge and anti-aliased-text changes across Mesa/LLVM
// or OpenCV versions, while a moved object, a flipped image or a wrong
// colour fails.
//
// On failure the actual image, the golden and an amplified diff (x4, red where
// a pixel differs) are written to ArtifactDir()/golden/<name>.{actual,
// expected,diff}.png.
//
// Regenerate on purpose:  OANBV_UPDATE_GOLDEN=1 build/bin/oanbv_render_tests
//                         --gtest_filter='Golden*'
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "tests/test_util.h"

namespace oanbv::test {

struct GoldenTolerance {
  int pixel_threshold = 24;            // 0..255, per-pixel max channel difference
  double max_differing_share = 0.005;  // share of pixels allowed above the threshold
  double max_mean_diff = 1.5;          // mean of the per-pixel max channel difference
};

inline std::string GoldenPath(const std::string& name) {
  return SourceDir() + "/tests/golden/" + name + ".png";
}

// Compares `actual` with `expected` by the metric above; on failure writes
// ArtifactDir()/golden/<name>.{actual,expected,diff}.png.
inline ::testing::AssertionResult MatchesImage(const std::string& name, const cv::Mat& expected,
                                               const cv::Mat& actual,
                                               const GoldenTolerance& tol = GoldenTolerance()) {
  namespace fs = std::filesystem;
  const std::string out_dir = ArtifactDir() + "/golden";
  fs::create_directories(out_dir);
  const std::string actual_path = out_dir + "/" + name + ".actual.png";
  if (expected.size() != actual.size() || expected.type() != actual.type()) {
    cv::imwrite(actual_path, actual);
    return ::testing::AssertionFailure()
           << "golden " << name << ": expected " << expected.cols << "x" << expected.rows
           << " type " << expected.type() << ", got " << actual.cols << "x" << actual.rows
           << " type " << actual.type() << " (actual: " << actual_path << ")";
  }
  cv::Mat diff;
  cv::absdiff(expected, actual, diff);
  cv::Mat per_pixel(diff.rows, diff.cols, CV_8UC1);
  for (int r = 0; r < diff.rows; ++r)
    for (int c = 0; c < diff.cols; ++c) {
      const uchar* p = diff.ptr<uchar>(r) + c * diff.channels();
      uchar m = 0;
      for (int k = 0; k < diff.channels(); ++k) m = std::max(m, p[k]);
      per_pixel.at<uchar>(r, c) = m;
    }
  const double mean = cv::mean(per_pixel)[0];
  const cv::Mat over = per_pixel > tol.pixel_threshold;
  const int differing = cv::countNonZero(over);
  const double share = static_cast<double>(differing) / per_pixel.total();
  double max_diff = 0;
  cv::minMaxLoc(per_pixel, nullptr, &max_diff);
  if (share <= tol.max_differing_share && mean <= tol.max_mean_diff)
    return ::testing::AssertionSuccess();
  const cv::Mat amplified = per_pixel * 4;
  cv::Mat vis;
  cv::merge(std::vector<cv::Mat>{amplified, amplified, cv::max(amplified, over)}, vis);
  cv::imwrite(actual_path, actual);
  cv::imwrite(out_dir + "/" + name + ".expected.png", expected);
  cv::imwrite(out_dir + "/" + name + ".diff.png", vis);
  std::ostringstream s;
  s << "golden " << name << " differs: " << differing << " pixels (" << 100.0 * share
    << " %, allowed " << 100.0 * tol.max_differing_share << " %) above " << tol.pixel_threshold
    << ", mean " << mean << " (allowed " << tol.max_mean_diff << "), max " << max_diff
    << "; actual/expected/diff in " << out_dir;
  return ::testing::AssertionFailure() << s.str();
}

// Compares with tests/golden/<name>.png, or rewrites it when
// OANBV_UPDATE_GOLDEN=1.
inline ::testing::AssertionResult MatchesGolden(const std::string& name, const cv::Mat& actual,
                                                const GoldenTolerance& tol = GoldenTolerance()) {
  namespace fs = std::filesystem;
  const std::string path = GoldenPath(name);
  const char* update = std::getenv("OANBV_UPDATE_GOLDEN");
  if (update && std::string(update) == "1") {
    fs::create_directories(fs::path(path).parent_path());
    if (!cv::imwrite(path, actual, {cv::IMWRITE_PNG_COMPRESSION, 9}))
      return ::testing::AssertionFailure() << "cannot write golden " << path;
    std::cout << "[golden] updated " << path << "\n";
    return ::testing::AssertionSuccess();
  }
  const cv::Mat expected = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (expected.empty()) {
    const std::string out_dir = ArtifactDir() + "/golden";
    fs::create_directories(out_dir);
    cv::imwrite(out_dir + "/" + name + ".actual.png", actual);
    return ::testing::AssertionFailure() << "missing golden " << path << " (actual written to "
                                         << out_dir << "; create it with OANBV_UPDATE_GOLDEN=1)";
  }
  return MatchesImage(name, expected, actual, tol);
}

}  // namespace oanbv::test
