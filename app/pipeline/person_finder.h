// Where the person is when the mesh estimator gave no mesh: the first of
// these that finds someone, each named as the provider in plans and
// reports:
//   1. a mask in the capture (e.g. SAM 2's output, or a bag's mask topic);
//   2. a box in the capture: human.json's bbox, or the best "person" box of
//      a bag's detection topic (the capture's provenance), turned into a
//      mask by box-prompted GrabCut (core/perception/segmentation.h);
//   3. the operator's box, or clicks on the person, on the camera image
//      (a box around the clicks, grown by `click_margin_px`), likewise;
//   4. OpenCV's HOG people detector (app/pipeline/hog_detector.h) as the
//      last automatic fallback: its strongest box, likewise.
// When none finds anyone, LocatePerson throws InputError naming each one
// tried and why it found no one. An operator's mark is a correction: when
// one is given it is used first (the capture's mask and box are then not
// consulted, and `tried` says so), and when it covers no one the error
// says so rather than falling back to another provider.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "app/pipeline/hog_detector.h"
#include "core/perception/segmentation.h"
#include "datasets/capture.h"

namespace oanbv {

// What the operator marked on the camera image (pixels, OpenCV convention).
struct PersonHint {
  std::optional<std::array<double, 4>> box;  // x0, y0, x1, y1
  std::vector<Eigen::Vector2d> points;       // clicks on the person
  bool empty() const { return !box && points.empty(); }
  // {"box": [x0, y0, x1, y1]} and/or {"points": [[u, v], ...]} (at most
  // 64); every number finite. Throws InputError naming `where`.
  static PersonHint FromJson(const nlohmann::json& j, const std::string& where);
  nlohmann::json ToJson() const;  // null when empty
  // The hint fits an image of that size: the box has x1 > x0, y1 > y0 and
  // meets the image, every click lies inside it. Fills `error`.
  bool IsValidFor(int width, int height, std::string* error) const;
};

struct PersonFinderOptions {
  SegmentationOptions segmentation;  // GrabCut of a box
  HogDetectorOptions hog;            // the detector's defaults (bench-measured)
  double click_margin_px = 40;       // a box around clicks grows by this on each side
  double min_detection_score = 0.2;  // a detection topic's box below this is ignored
};

struct PersonLocation {
  cv::Mat mask;                              // CV_8UC1, 255 = person (rgb size)
  std::optional<std::array<double, 4>> box;  // the box the mask came from, if any
  std::string provider;  // "capture mask", "capture box", "detection topic", "operator box",
                         // "operator clicks", "hog people detector"
  std::string message;   // how it was found, in words
  std::vector<std::string> tried;  // each provider tried before, with why it found no one
};

// Throws InputError (the capture directory, field "person") when no
// provider finds anyone, listing what was tried; and for a hint that does
// not fit the image.
PersonLocation LocatePerson(const Capture& capture, const PersonHint& hint,
                            const PersonFinderOptions& options = PersonFinderOptions());

}  // namespace oanbv
