#include "core/perception/segmentation.h"

#include <algorithm>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/geometry/error.h"

namespace oanbv {

const char* ToString(SegmentationProvider p) {
  switch (p) {
    case SegmentationProvider::kAuto:
      return "auto";
    case SegmentationProvider::kCapture:
      return "capture";
    case SegmentationProvider::kGrabCut:
      return "grabcut";
    case SegmentationProvider::kSilhouette:
      return "silhouette";
  }
  return "?";
}

bool SegmentationProviderFromString(const std::string& s, SegmentationProvider* p) {
  for (auto v : {SegmentationProvider::kAuto, SegmentationProvider::kCapture,
                 SegmentationProvider::kGrabCut, SegmentationProvider::kSilhouette})
    if (s == ToString(v)) {
      *p = v;
      return true;
    }
  return false;
}

bool SegmentationOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (grabcut_iterations < 1 || grabcut_iterations > 50)
    s << "grabcut_iterations must be in 1..50";
  else if (!(bbox_margin >= 0 && bbox_margin <= 1))
    s << "bbox_margin must be in [0, 1]";
  else if (!(depth_band > 0 && depth_band < 20))
    s << "depth_band must be in (0, 20) m";
  else if (min_pixels < 1)
    s << "min_pixels must be >= 1";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

namespace {

cv::Rect BoxRect(const std::array<double, 4>& b, double margin, const cv::Size& size) {
  const double w = b[2] - b[0], h = b[3] - b[1];
  const int x0 = std::max(0, static_cast<int>(std::floor(b[0] - margin * w)));
  const int y0 = std::max(0, static_cast<int>(std::floor(b[1] - margin * h)));
  const int x1 = std::min(size.width, static_cast<int>(std::ceil(b[2] + margin * w)));
  const int y1 = std::min(size.height, static_cast<int>(std::ceil(b[3] + margin * h)));
  return cv::Rect(x0, y0, std::max(0, x1 - x0), std::max(0, y1 - y0));
}

// Drops foreground pixels far from the median foreground depth, then keeps
// the largest connected component. Returns how many pixels were removed.
int RefineWithDepth(const cv::Mat& depth, double band, cv::Mat* mask) {
  int removed = 0;
  if (!depth.empty()) {
    std::vector<uint16_t> ds;
    for (int r = 0; r < mask->rows; ++r)
      for (int c = 0; c < mask->cols; ++c)
        if (mask->at<uint8_t>(r, c) && depth.at<uint16_t>(r, c))
          ds.push_back(depth.at<uint16_t>(r, c));
    if (!ds.empty()) {
      std::nth_element(ds.begin(), ds.begin() + ds.size() / 2, ds.end());
      const double median = ds[ds.size() / 2] * 1e-3;
      for (int r = 0; r < mask->rows; ++r)
        for (int c = 0; c < mask->cols; ++c) {
          uint8_t& m = mask->at<uint8_t>(r, c);
          const uint16_t d = depth.at<uint16_t>(r, c);
          if (m && d && std::abs(d * 1e-3 - median) > band) {
            m = 0;
            ++removed;
          }
        }
    }
  }
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(*mask, labels, stats, centroids, 8, CV_32S);
  if (n > 2) {
    int best = 1;
    for (int i = 2; i < n; ++i)
      if (stats.at<int>(i, cv::CC_STAT_AREA) > stats.at<int>(best, cv::CC_STAT_AREA)) best = i;
    for (int r = 0; r < mask->rows; ++r)
      for (int c = 0; c < mask->cols; ++c)
        if (mask->at<uint8_t>(r, c) && labels.at<int>(r, c) != best) {
          mask->at<uint8_t>(r, c) = 0;
          ++removed;
        }
  }
  return removed;
}

cv::Mat RunGrabCut(const cv::Mat& rgb, cv::Mat gc_mask, const cv::Rect& roi, int iterations,
                   bool init_with_rect) {
  cv::Mat bgd, fgd;
  if (init_with_rect)
    cv::grabCut(rgb, gc_mask, roi, bgd, fgd, iterations, cv::GC_INIT_WITH_RECT);
  else
    cv::grabCut(rgb, gc_mask, roi, bgd, fgd, iterations, cv::GC_INIT_WITH_MASK);
  cv::Mat fg = (gc_mask == cv::GC_FGD) | (gc_mask == cv::GC_PR_FGD);
  return fg;
}

}  // namespace

SegmentationResult Segment(const SegmentationInput& in, const SegmentationOptions& opt) {
  std::string err;
  if (!opt.IsValid(&err)) throw InputError("segmentation options", "", err);
  if (in.rgb.empty() || in.rgb.type() != CV_8UC3)
    throw InputError("segmentation", "rgb", "an 8-bit 3-channel image is required");
  auto check_size = [&](const cv::Mat& m, const char* name) {
    if (!m.empty() && m.size() != in.rgb.size())
      throw InputError("segmentation", name, "size differs from the rgb image");
  };
  check_size(in.depth, "depth");
  check_size(in.capture_mask, "mask");
  check_size(in.silhouette, "silhouette");

  SegmentationProvider p = opt.provider;
  if (p == SegmentationProvider::kAuto) {
    if (!in.capture_mask.empty())
      p = SegmentationProvider::kCapture;
    else if (in.bbox)
      p = SegmentationProvider::kGrabCut;
    else if (!in.silhouette.empty())
      p = SegmentationProvider::kSilhouette;
    else
      throw InputError("segmentation", "provider",
                       "no stored mask, no estimator bbox and no projected estimate: nothing to "
                       "segment from");
  }
  SegmentationResult r;
  r.provider = p;
  cv::Mat mask(in.rgb.size(), CV_8UC1, cv::Scalar(0));
  cv::Rect prompt(0, 0, in.rgb.cols, in.rgb.rows);

  if (p == SegmentationProvider::kCapture) {
    if (in.capture_mask.empty())
      throw InputError("segmentation", "provider",
                       "'capture' needs a mask stored in the capture (files.mask); try 'grabcut'");
    mask = in.capture_mask > 0;
    if (in.bbox) prompt = BoxRect(*in.bbox, 0.0, in.rgb.size());
  } else if (p == SegmentationProvider::kGrabCut) {
    if (!in.bbox)
      throw InputError("segmentation", "provider",
                       "'grabcut' needs the estimator's bbox (human.bbox); try 'silhouette'");
    prompt = BoxRect(*in.bbox, opt.bbox_margin, in.rgb.size());
    if (prompt.width < 3 || prompt.height < 3) {
      r.message = "bbox is empty after clipping to the image";
      r.mask = mask;
      return r;
    }
    cv::Mat gc(in.rgb.size(), CV_8UC1, cv::Scalar(cv::GC_BGD));
    mask = RunGrabCut(in.rgb, gc, prompt, opt.grabcut_iterations, true);
    r.depth_rejected = RefineWithDepth(in.depth, opt.depth_band, &mask);
  } else {
    if (in.silhouette.empty())
      throw InputError("segmentation", "provider",
                       "'silhouette' needs the projected mesh estimate");
    const cv::Mat sil = in.silhouette > 0;
    const cv::Rect sbox = cv::boundingRect(sil);
    if (sbox.area() == 0) {
      r.message = "the projected estimate does not fall inside the image";
      r.mask = mask;
      return r;
    }
    prompt = BoxRect(
        {double(sbox.x), double(sbox.y), double(sbox.x + sbox.width), double(sbox.y + sbox.height)},
        opt.bbox_margin * 2, in.rgb.size());
    // Prompt: inside the silhouette probable foreground, its surroundings
    // within the grown box probable background, outside the box background.
    cv::Mat gc(in.rgb.size(), CV_8UC1, cv::Scalar(cv::GC_BGD));
    gc(prompt).setTo(cv::GC_PR_BGD);
    gc.setTo(cv::GC_PR_FGD, sil);
    if (cv::countNonZero(gc == cv::GC_PR_BGD) == 0) {
      // GrabCut needs both classes; without a background sample keep the silhouette.
      mask = sil.clone();
    } else {
      mask = RunGrabCut(in.rgb, gc, prompt, opt.grabcut_iterations, false);
    }
    r.depth_rejected = RefineWithDepth(in.depth, opt.depth_band, &mask);
  }

  r.pixels = cv::countNonZero(mask);
  r.mask = mask;
  r.bbox_fill = prompt.area() > 0 ? cv::countNonZero(mask(prompt)) / double(prompt.area()) : 0.0;
  r.ok = r.pixels >= opt.min_pixels;
  std::ostringstream s;
  s << "provider " << ToString(p) << ": " << r.pixels << " person pixels";
  if (r.depth_rejected) s << " (" << r.depth_rejected << " removed by depth refinement)";
  if (!r.ok) s << "; fewer than " << opt.min_pixels << ", no person found";
  r.message = s.str();
  if (!r.ok) r.mask = cv::Mat(in.rgb.size(), CV_8UC1, cv::Scalar(0));
  return r;
}

}  // namespace oanbv
