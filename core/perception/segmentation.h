// Person segmentation providers (Alg. 1, line 5: mask_2D <- SAM2Segment(I, b*)).
//
// SAM 2 cannot run here, so the tool consumes a stored mask when the capture
// has one and otherwise uses real classical fallbacks:
//   capture    — the mask stored in the capture (e.g. SAM 2's output)
//   grabcut    — box-prompted GrabCut (OpenCV) from the estimator's bbox,
//                refined with depth
//   silhouette — the estimated mesh projected into the image used as the
//                GrabCut prompt (probable foreground), refined with depth
// Every result names the provider that ran.
#pragma once

#include <array>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace oanbv {

enum class SegmentationProvider { kAuto, kCapture, kGrabCut, kSilhouette };
const char* ToString(SegmentationProvider p);  // "auto", "capture", "grabcut", "silhouette"
bool SegmentationProviderFromString(const std::string& s, SegmentationProvider* p);

struct SegmentationOptions {
  // kAuto: capture mask if present, else grabcut if a bbox is given, else silhouette.
  SegmentationProvider provider = SegmentationProvider::kAuto;
  int grabcut_iterations = 4;  // GrabCut EM iterations
  double bbox_margin = 0.08;   // bbox grown by this share of its size on each side
  // Depth refinement: foreground pixels farther than this from the median
  // foreground depth are dropped (a person is at most ~1 m deep), m.
  double depth_band = 0.8;
  int min_pixels = 20;  // fewer foreground pixels than this = "no person found"

  bool IsValid(std::string* error) const;
};

struct SegmentationInput {
  cv::Mat rgb;                                // CV_8UC3, required
  cv::Mat depth;                              // CV_16UC1 mm, optional
  cv::Mat capture_mask;                       // CV_8UC1, optional (stored mask)
  std::optional<std::array<double, 4>> bbox;  // x0, y0, x1, y1 px, optional
  cv::Mat silhouette;                         // CV_8UC1 projected estimate, optional
};

struct SegmentationResult {
  bool ok = false;  // a non-trivial mask was produced
  cv::Mat mask;     // CV_8UC1, 255 = person (rgb size), zeros when !ok
  SegmentationProvider provider = SegmentationProvider::kAuto;  // the one that ran
  int pixels = 0;                                               // foreground pixel count
  double bbox_fill = 0;    // foreground share of the (prompt) bbox, [0, 1]
  int depth_rejected = 0;  // pixels removed by the depth refinement
  std::string message;     // human summary, or why it failed
};

// Runs the chosen provider. Throws InputError when the chosen provider's
// input is missing (e.g. "capture" without a stored mask, "grabcut" without
// a bbox) or images have mismatched sizes; an empty result is data (ok=false).
SegmentationResult Segment(const SegmentationInput& input, const SegmentationOptions& options);

}  // namespace oanbv
