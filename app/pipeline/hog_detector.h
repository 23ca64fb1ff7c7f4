// OpenCV's HOG people detector (Dalal & Triggs 2005; cv::HOGDescriptor with
// getDefaultPeopleDetector(), built into OpenCV's objdetect module, no model
// file): the last automatic way to find the person when the capture has no
// estimate, mask or box (app/pipeline/person_finder.h), and an optional
// success metric of `oanbv bench`.
//
// One call: DetectPersonHog(rendered BGR, ground-truth person mask, options).
//   1. The image is upscaled by `upscale` (bilinear). The detector's window is
//      64 x 128 px with the person about 96 px tall inside it, so at 320 x 240
//      a person shorter than ~96 px (a standing person beyond ~5.5 m) is never
//      found at scale 1; 1.5 reaches ~64 px (~8 m, beyond the depth camera's
//      6 m). docs/RESULTS.md ("HOG people detector") has the measurement
//      behind the defaults (upscale 1.5, border 0.25).
//      A border of `border` x the image height (edge pixels replicated) goes
//      round it, so a person who fills the image height still fits a window
//      (the window is 4/3 of the person's height).
//   2. detectMultiScale over the pyramid (scale_step, win_stride,
//      hit_threshold, group_threshold as OpenCV names them); boxes are mapped
//      back to the original image's pixels.
//   3. Matching against the ground truth: G = the bounding box of the person
//      mask's pixels. A box D matches when
//          |D ∩ G| / |G| >= min_truth_coverage   (D covers most of the person) and
//          |D ∩ G| / |D| >= min_box_fill         (and is not mostly background).
//      Not IoU: the HOG window carries a fixed margin around the body (a
//      tight person box fills ~35-40 % of it, so a perfect detection has IoU
//      < 0.4), and under occlusion G is only the visible part while HOG boxes
//      the whole upright body it hypothesises. success = some box matches.
//      No person pixels -> success = false whatever the boxes are.
//
// Expected limitation, not a bug: the detector was trained on upright
// pedestrians. Lying people (the simulator's floor and under-table
// placements) are essentially never detected, sitting people rarely.
//
// OpenCV's objdetect header is included only in hog_detector.cc.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace oanbv {

struct HogDetectorOptions {
  double upscale = 1.5;  // image scale before detection; [1, 8]
  // Border added above and below (and as much left and right), as a share of
  // the image height, replicating the edge pixels: a person who fills the
  // image height needs a window taller than the image (the window's margin).
  double border = 0.25;             // [0, 1]
  double hit_threshold = 0.0;       // SVM decision threshold (OpenCV hitThreshold)
  int win_stride = 8;               // px (upscaled image); 1..64
  double scale_step = 1.05;         // pyramid scale step; (1, 2]
  int group_threshold = 2;          // OpenCV groupThreshold; >= 0
  double min_truth_coverage = 0.5;  // |D ∩ G| / |G| for a match; (0, 1]
  double min_box_fill = 0.15;       // |D ∩ G| / |D| for a match; [0, 1]
  bool IsValid(std::string* error) const;
};

struct HogBox {
  cv::Rect2d box;     // original image pixels
  double weight = 0;  // SVM score of the grouped detection
};

struct HogDetectionResult {
  std::vector<HogBox> boxes;  // every detection, wherever it is
  bool has_truth = false;     // the mask had person pixels
  cv::Rect truth_box;         // G
  int matched = -1;           // index into boxes of the best match, -1 = none
  double coverage = 0;        // |D ∩ G| / |G| of the best-covering box
  double fill = 0;            // |D ∩ G| / |D| of that box
  bool success = false;
  double seconds = 0;  // wall time of the detection
};

// `bgr`: CV_8UC3; `person_mask`: CV_8UC1 (> 0 = person) of the same size, or
// empty (no person). Throws InputError on invalid options or images.
HogDetectionResult DetectPersonHog(const cv::Mat& bgr, const cv::Mat& person_mask,
                                   const HogDetectorOptions& options = HogDetectorOptions());

}  // namespace oanbv
