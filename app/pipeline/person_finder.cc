#include "app/pipeline/person_finder.h"

#include <algorithm>
#include <cmath>

#include "core/geometry/error.h"

namespace oanbv {
using json = nlohmann::json;

namespace {

std::string BoxText(const std::array<double, 4>& b) {
  char s[96];
  std::snprintf(s, sizeof s, "[%.0f, %.0f, %.0f, %.0f]", b[0], b[1], b[2], b[3]);
  return s;
}

// The box clipped to the image; nullopt when nothing of it is inside.
std::optional<std::array<double, 4>> Clip(const std::array<double, 4>& b, int w, int h) {
  const std::array<double, 4> c = {std::max(0.0, b[0]), std::max(0.0, b[1]),
                                   std::min(w - 1.0, b[2]), std::min(h - 1.0, b[3])};
  if (c[2] - c[0] < 2 || c[3] - c[1] < 2) return std::nullopt;
  return c;
}

// GrabCut of the box (with the depth refinement); "" when it found a
// person, else why not.
std::string SegmentBox(const Capture& c, const std::array<double, 4>& box,
                       const PersonFinderOptions& o, cv::Mat* mask) {
  SegmentationInput in;
  in.rgb = c.rgb;
  in.depth = c.depth;
  in.bbox = box;
  SegmentationOptions so = o.segmentation;
  so.provider = SegmentationProvider::kGrabCut;
  const SegmentationResult r = Segment(in, so);
  if (!r.ok) return "GrabCut in box " + BoxText(box) + " found no person (" + r.message + ")";
  *mask = r.mask;
  return "";
}

// The best "person" (or unlabelled) box of the detection topic the
// importer recorded in the capture's provenance.
std::optional<std::array<double, 4>> DetectionTopicBox(const Capture& c, double min_score,
                                                       std::string* why) {
  const json& p = c.provenance;
  if (!p.is_object() || !p.contains("inputs") || !p["inputs"].contains("detections")) {
    *why = "no detection topic in the capture";
    return std::nullopt;
  }
  const json& boxes = p["inputs"]["detections"].value("boxes", json::array());
  std::optional<std::array<double, 4>> best;
  double best_score = -1;
  for (const json& b : boxes) {
    if (!b.contains("bbox") || !b["bbox"].is_array() || b["bbox"].size() != 4) continue;
    double score = 1;  // a box with no hypotheses counts as a person
    bool person = true;
    if (b.contains("results") && b["results"].is_array() && !b["results"].empty()) {
      person = false;
      for (const json& r : b["results"]) {
        const std::string cls = r.value("class_id", std::string());
        if (cls == "person" || cls == "human" || cls == "0" || cls == "1") {
          person = true;
          score = r.value("score", 1.0);
        }
      }
    }
    if (!person || score < min_score || score <= best_score) continue;
    best = std::array<double, 4>{b["bbox"][0].get<double>(), b["bbox"][1].get<double>(),
                                 b["bbox"][2].get<double>(), b["bbox"][3].get<double>()};
    best_score = score;
  }
  if (!best)
    *why = std::to_string(boxes.size()) +
           " detection(s), none a person with score >= " + std::to_string(min_score);
  return best;
}

}  // namespace

PersonHint PersonHint::FromJson(const json& j, const std::string& where) {
  PersonHint h;
  if (j.is_null()) return h;
  if (!j.is_object()) throw InputError(where, "", "must be an object {\"box\", \"points\"}");
  for (const auto& [k, v] : j.items())
    if (k != "box" && k != "points")
      throw InputError(where, k, "unknown key (a person hint has \"box\" and \"points\")");
  auto number = [&](const json& v, const std::string& field) {
    if (!v.is_number() || !std::isfinite(v.get<double>()))
      throw InputError(where, field, "must be a finite number of pixels");
    return v.get<double>();
  };
  if (j.contains("box")) {
    const json& b = j["box"];
    if (!b.is_array() || b.size() != 4)
      throw InputError(where, "box", "must be [x0, y0, x1, y1] in pixels");
    h.box = std::array<double, 4>{number(b[0], "box"), number(b[1], "box"), number(b[2], "box"),
                                  number(b[3], "box")};
  }
  if (j.contains("points")) {
    const json& ps = j["points"];
    if (!ps.is_array() || ps.size() > 64)
      throw InputError(where, "points", "must be a list of at most 64 [u, v] pixels");
    for (const json& p : ps) {
      if (!p.is_array() || p.size() != 2)
        throw InputError(where, "points", "each point must be [u, v] in pixels");
      h.points.emplace_back(number(p[0], "points"), number(p[1], "points"));
    }
  }
  return h;
}

json PersonHint::ToJson() const {
  if (empty()) return nullptr;
  json j = json::object();
  if (box) j["box"] = *box;
  if (!points.empty()) {
    json ps = json::array();
    for (const auto& p : points) ps.push_back({p.x(), p.y()});
    j["points"] = ps;
  }
  return j;
}

bool PersonHint::IsValidFor(int width, int height, std::string* error) const {
  auto fail = [&](const std::string& e) {
    if (error) *error = e;
    return false;
  };
  if (box) {
    const auto& b = *box;
    if (!(b[2] > b[0] && b[3] > b[1]))
      return fail("box " + BoxText(b) + " must have x1 > x0 and y1 > y0");
    if (!Clip(b, width, height))
      return fail("box " + BoxText(b) + " lies outside the " + std::to_string(width) + "x" +
                  std::to_string(height) + " camera image");
  }
  for (const auto& p : points)
    if (p.x() < 0 || p.y() < 0 || p.x() > width - 1 || p.y() > height - 1)
      return fail("click (" + std::to_string(p.x()) + ", " + std::to_string(p.y()) +
                  ") lies outside the " + std::to_string(width) + "x" + std::to_string(height) +
                  " camera image");
  return true;
}

PersonLocation LocatePerson(const Capture& c, const PersonHint& hint,
                            const PersonFinderOptions& o) {
  PersonLocation loc;
  const int w = c.rgb.cols, h = c.rgb.rows;
  std::string error;
  if (!hint.IsValidFor(w, h, &error)) throw InputError(c.directory, "person", error);
  auto found = [&](cv::Mat mask, std::optional<std::array<double, 4>> box,
                   const std::string& provider, const std::string& message) {
    loc.mask = std::move(mask);
    loc.box = box;
    loc.provider = provider;
    loc.message = message;
    return loc;
  };
  // The operator's box or clicks (3. above), tried first when given: the operator
  // sees the person, so their mark overrides what the capture holds.
  cv::Mat mask;
  if (!hint.empty())
    loc.tried.push_back("capture mask and box: not used (the operator marked the person)");
  if (hint.box) {
    const auto b = *Clip(*hint.box, w, h);
    const std::string why = SegmentBox(c, b, o, &mask);
    if (why.empty())
      return found(mask, b, "operator box", "GrabCut in the operator's box " + BoxText(b));
    throw InputError(
        c.directory, "person",
        "the operator's box " + BoxText(b) + ": " + why + "; draw the box around the person");
  }
  if (!hint.points.empty()) {
    double x0 = w, y0 = h, x1 = 0, y1 = 0;
    for (const auto& p : hint.points) {
      x0 = std::min(x0, p.x());
      y0 = std::min(y0, p.y());
      x1 = std::max(x1, p.x());
      y1 = std::max(y1, p.y());
    }
    const double m = o.click_margin_px;
    const auto b = *Clip({x0 - m, y0 - m, x1 + m, y1 + m}, w, h);
    const std::string why = SegmentBox(c, b, o, &mask);
    if (why.empty())
      return found(mask, b, "operator clicks",
                   "GrabCut in " + BoxText(b) + " around " + std::to_string(hint.points.size()) +
                       " click(s)");
    throw InputError(c.directory, "person",
                     "the operator's clicks: " + why + "; click on the person, or draw a box");
  }
  // 1. A mask in the capture.
  if (!c.mask.empty()) {
    const int pixels = cv::countNonZero(c.mask);
    if (pixels >= o.segmentation.min_pixels)
      return found(c.mask > 0, std::nullopt, "capture mask",
                   std::to_string(pixels) + " person pixels in " + c.files.mask);
    loc.tried.push_back("capture mask: " + std::to_string(pixels) + " person pixels (fewer than " +
                        std::to_string(o.segmentation.min_pixels) + ")");
  } else {
    loc.tried.push_back("capture mask: none");
  }
  // 2. A box in the capture.
  if (c.human && c.human->bbox) {
    if (const auto b = Clip(*c.human->bbox, w, h)) {
      const std::string why = SegmentBox(c, *b, o, &mask);
      if (why.empty())
        return found(mask, b, "capture box",
                     "GrabCut in human.json's box " + BoxText(*b) + " (" + c.human->provider + ")");
      loc.tried.push_back("capture box: " + why);
    } else {
      loc.tried.push_back("capture box: " + BoxText(*c.human->bbox) + " lies outside the image");
    }
  } else {
    std::string why;
    if (const auto box = DetectionTopicBox(c, o.min_detection_score, &why)) {
      if (const auto b = Clip(*box, w, h)) {
        why = SegmentBox(c, *b, o, &mask);
        if (why.empty())
          return found(mask, b, "detection topic",
                       "GrabCut in the detection topic's box " + BoxText(*b));
      } else {
        why = "box " + BoxText(*box) + " lies outside the image";
      }
    }
    loc.tried.push_back("capture box: none in human.json; detection topic: " + why);
  }
  loc.tried.push_back("operator box or clicks: none given");
  // 4. The HOG people detector.
  const HogDetectionResult hog = DetectPersonHog(c.rgb, cv::Mat(), o.hog);
  if (!hog.boxes.empty()) {
    const HogBox& best =
        *std::max_element(hog.boxes.begin(), hog.boxes.end(),
                          [](const HogBox& a, const HogBox& b) { return a.weight < b.weight; });
    const std::array<double, 4> raw = {best.box.x, best.box.y, best.box.x + best.box.width,
                                       best.box.y + best.box.height};
    if (const auto b = Clip(raw, w, h)) {
      const std::string why = SegmentBox(c, *b, o, &mask);
      if (why.empty())
        return found(mask, b, "hog people detector",
                     "GrabCut in the HOG detector's strongest box " + BoxText(*b) + " (score " +
                         std::to_string(best.weight) + ")");
      loc.tried.push_back("HOG people detector: " + why);
    }
  } else {
    loc.tried.push_back("HOG people detector: no upright person found");
  }
  std::string list;
  for (const auto& t : loc.tried) list += (list.empty() ? "" : "; ") + t;
  throw InputError(c.directory, "person",
                   "no person found: the capture has no mesh estimate, and " + list +
                       ". Mark the person on the camera image (a box or clicks)");
}

}  // namespace oanbv
