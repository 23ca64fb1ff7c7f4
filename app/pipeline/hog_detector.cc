#include "app/pipeline/hog_detector.h"

#include <chrono>
#include <cmath>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "core/geometry/error.h"

namespace oanbv {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// One descriptor per process: building it copies the 3,781 SVM weights;
// detectMultiScale is const and may run on several threads at once.
const cv::HOGDescriptor& PeopleDetector() {
  static const cv::HOGDescriptor* hog = [] {
    auto* h = new cv::HOGDescriptor();  // 64 x 128 window, Dalal & Triggs cells
    h->setSVMDetector(cv::HOGDescriptor::getDefaultPeopleDetector());
    return h;
  }();
  return *hog;
}

}  // namespace

bool HogDetectorOptions::IsValid(std::string* error) const {
  if (!(upscale >= 1 && upscale <= 8)) return Fail(error, "hog.upscale must be in [1, 8]");
  if (!(border >= 0 && border <= 1)) return Fail(error, "hog.border must be in [0, 1]");
  if (!std::isfinite(hit_threshold)) return Fail(error, "hog.hit_threshold must be finite");
  if (win_stride < 1 || win_stride > 64) return Fail(error, "hog.win_stride must be in [1, 64]");
  if (!(scale_step > 1 && scale_step <= 2)) return Fail(error, "hog.scale_step must be in (1, 2]");
  if (group_threshold < 0) return Fail(error, "hog.group_threshold must be >= 0");
  if (!(min_truth_coverage > 0 && min_truth_coverage <= 1))
    return Fail(error, "hog.min_truth_coverage must be in (0, 1]");
  if (!(min_box_fill >= 0 && min_box_fill <= 1))
    return Fail(error, "hog.min_box_fill must be in [0, 1]");
  return true;
}

HogDetectionResult DetectPersonHog(const cv::Mat& bgr, const cv::Mat& person_mask,
                                   const HogDetectorOptions& o) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("hog detector options", "", error);
  if (bgr.empty() || bgr.type() != CV_8UC3)
    throw InputError("hog detector", "rgb", "must be a CV_8UC3 image");
  if (!person_mask.empty() && (person_mask.type() != CV_8UC1 || person_mask.size() != bgr.size()))
    throw InputError("hog detector", "mask", "must be CV_8UC1 and the image's size");
  const auto t0 = std::chrono::steady_clock::now();
  HogDetectionResult r;

  // 1. Upscale so small people reach the 64 x 128 window.
  cv::Mat image = bgr;
  if (o.upscale > 1) cv::resize(bgr, image, cv::Size(), o.upscale, o.upscale, cv::INTER_LINEAR);
  const int pad = static_cast<int>(std::lround(o.border * image.rows));
  if (pad > 0) cv::copyMakeBorder(image, image, pad, pad, pad, pad, cv::BORDER_REPLICATE);

  // 2. The multi-scale sliding window.
  std::vector<cv::Rect> found;
  std::vector<double> weights;
  PeopleDetector().detectMultiScale(image, found, weights, o.hit_threshold,
                                    cv::Size(o.win_stride, o.win_stride), cv::Size(0, 0),
                                    o.scale_step, o.group_threshold);
  for (size_t i = 0; i < found.size(); ++i) {
    const cv::Rect& f = found[i];
    r.boxes.push_back({cv::Rect2d((f.x - pad) / o.upscale, (f.y - pad) / o.upscale,
                                  f.width / o.upscale, f.height / o.upscale),
                       i < weights.size() ? weights[i] : 0.0});
  }

  // 3. Match against the ground-truth person box.
  if (!person_mask.empty() && cv::countNonZero(person_mask) > 0) {
    r.has_truth = true;
    r.truth_box = cv::boundingRect(person_mask);
    // Pixel boxes: pixel (x, y) covers [x, x + 1) in both boxes.
    const cv::Rect2d g(r.truth_box.x, r.truth_box.y, r.truth_box.width, r.truth_box.height);
    for (size_t i = 0; i < r.boxes.size(); ++i) {
      const cv::Rect2d& d = r.boxes[i].box;
      const double inter = (d & g).area();
      const double coverage = inter / g.area();
      const double fill = d.area() > 0 ? inter / d.area() : 0.0;
      const bool match = coverage >= o.min_truth_coverage && fill >= o.min_box_fill;
      // Keep the best match, or (none yet) the best-covering box for the report.
      if ((match && (r.matched < 0 || coverage > r.coverage)) ||
          (r.matched < 0 && coverage > r.coverage)) {
        r.coverage = coverage;
        r.fill = fill;
        if (match) r.matched = static_cast<int>(i);
      }
    }
    r.success = r.matched >= 0;
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace oanbv
