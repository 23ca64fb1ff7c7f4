// Where the person is when the mesh estimator gave no mesh
// (app/pipeline/person_finder.h): each provider in its order, the
// operator's hint, and the error that lists what was tried.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "app/pipeline/person_finder.h"
#include "core/geometry/error.h"
#include "datasets/fixture_scene.h"

namespace oanbv {
namespace {
using json = nlohmann::json;

// The box of the fixture person's pixels (its true mask).
std::array<double, 4> PersonBox() {
  const Capture c = MakeFixtureCapture(FixtureOptions());
  const cv::Rect r = cv::boundingRect(c.mask);
  return {static_cast<double>(r.x), static_cast<double>(r.y), static_cast<double>(r.x + r.width),
          static_cast<double>(r.y + r.height)};
}

// The fixture (160 x 120) without its mesh estimate: with `box`, its
// human.json holds the person's box alone (a detector's output); without,
// there is no human.json. `mask` keeps the stored mask.
Capture Fixture(bool mask, bool box) {
  Capture c = MakeFixtureCapture(FixtureOptions());
  if (!mask) c.mask.release();
  if (box) {
    c.human->smpl.reset();
    c.human->mesh_file.reset();
    c.human->bbox = PersonBox();
  } else {
    c.human.reset();
  }
  return c;
}

// Share of the found mask's pixels inside the true person mask.
double Precision(const cv::Mat& found) {
  const cv::Mat truth = MakeFixtureCapture(FixtureOptions()).mask;
  const int n = cv::countNonZero(found);
  return n == 0 ? 0 : static_cast<double>(cv::countNonZero(found & truth)) / n;
}

TEST(PersonFinder, TheCaptureMaskComesFirst) {
  const PersonLocation p = LocatePerson(Fixture(true, true), PersonHint());
  EXPECT_EQ(p.provider, "capture mask");
  EXPECT_GT(Precision(p.mask), 0.99);
}

TEST(PersonFinder, ABoxWithoutAMeshIsSegmentedByGrabCut) {
  const PersonLocation p = LocatePerson(Fixture(false, true), PersonHint());
  EXPECT_EQ(p.provider, "capture box") << p.message;
  EXPECT_GT(cv::countNonZero(p.mask), 20);
  EXPECT_GT(Precision(p.mask), 0.5) << p.message;
  ASSERT_EQ(p.tried.size(), 1u);
  EXPECT_EQ(p.tried[0], "capture mask: none");
}

TEST(PersonFinder, ADetectionTopicBoxFromABag) {
  Capture c = Fixture(false, false);
  const auto b = PersonBox();
  c.provenance = {
      {"inputs",
       {{"detections",
         {{"boxes",
           {{{"bbox", {0, 0, 10, 10}}, {"results", {{{"class_id", "car"}, {"score", 0.99}}}}},
            {{"bbox", b}, {"results", {{{"class_id", "person"}, {"score", 0.8}}}}}}}}}}}};
  const PersonLocation p = LocatePerson(c, PersonHint());
  EXPECT_EQ(p.provider, "detection topic") << p.message;
  ASSERT_TRUE(p.box.has_value());
  EXPECT_DOUBLE_EQ((*p.box)[0], std::max(0.0, b[0]));
  EXPECT_GT(Precision(p.mask), 0.5);
}

TEST(PersonFinder, TheOperatorsBoxOrClicks) {
  const Capture c = Fixture(false, false);
  const auto b = PersonBox();
  PersonHint box;
  box.box = b;
  PersonLocation p = LocatePerson(c, box);
  EXPECT_EQ(p.provider, "operator box");
  EXPECT_GT(Precision(p.mask), 0.5);
  PersonHint clicks;
  clicks.points = {{(b[0] + b[2]) / 2, (b[1] + b[3]) / 2}};
  p = LocatePerson(c, clicks);
  EXPECT_EQ(p.provider, "operator clicks");
  EXPECT_GT(cv::countNonZero(p.mask), 20);
}

// The operator sees the person: their mark is used before the capture's
// own mask and box, and the result says those were not used.
TEST(PersonFinder, TheOperatorsMarkComesBeforeTheCapturesMaskAndBox) {
  const Capture c = Fixture(true, true);
  PersonHint box;
  box.box = PersonBox();
  const PersonLocation p = LocatePerson(c, box);
  EXPECT_EQ(p.provider, "operator box");
  ASSERT_TRUE(p.box.has_value());
  EXPECT_GT(Precision(p.mask), 0.5);
  ASSERT_EQ(p.tried.size(), 1u);
  EXPECT_EQ(p.tried[0], "capture mask and box: not used (the operator marked the person)");
  // A mark on nobody is an error, not a silent fall back to the mask.
  PersonHint sky;
  sky.box = std::array<double, 4>{0, 0, 30, 6};
  EXPECT_THROW(LocatePerson(c, sky), InputError);
}

TEST(PersonFinder, AHintOutsideTheImageIsAnError) {
  const Capture c = Fixture(false, false);
  PersonHint h;
  h.box = std::array<double, 4>{500, 500, 600, 600};
  try {
    LocatePerson(c, h);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("lies outside the 160x120 camera image"),
              std::string::npos)
        << e.what();
  }
  h.box = std::array<double, 4>{50, 50, 40, 60};
  EXPECT_THROW(LocatePerson(c, h), InputError);
  h = PersonHint();
  h.points = {{-1, 5}};
  EXPECT_THROW(LocatePerson(c, h), InputError);
}

TEST(PersonFinder, NobodyFoundListsWhatWasTried) {
  Capture c = Fixture(false, false);
  c.rgb.setTo(cv::Scalar(90, 90, 90));  // nothing for HOG to find
  try {
    LocatePerson(c, PersonHint());
    FAIL() << "no error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    for (const char* s : {"no person found", "capture mask: none", "capture box: none",
                          "operator box or clicks: none given", "HOG people detector"})
      EXPECT_NE(m.find(s), std::string::npos) << s << " in " << m;
  }
}

TEST(PersonFinder, HintJson) {
  const PersonHint h =
      PersonHint::FromJson(json{{"box", {1, 2, 30, 40}}, {"points", {{5, 6}, {7.5, 8}}}}, "hint");
  ASSERT_TRUE(h.box.has_value());
  EXPECT_EQ(h.points.size(), 2u);
  EXPECT_EQ(PersonHint::FromJson(h.ToJson(), "again").ToJson(), h.ToJson());
  EXPECT_TRUE(PersonHint::FromJson(nullptr, "hint").empty());
  EXPECT_THROW(PersonHint::FromJson(json{{"box", {1, 2, 3}}}, "hint"), InputError);
  EXPECT_THROW(PersonHint::FromJson(json{{"points", {{1, "a"}}}}, "hint"), InputError);
  EXPECT_THROW(PersonHint::FromJson(json{{"boxx", {1, 2, 3, 4}}}, "hint"), InputError);
}

}  // namespace
}  // namespace oanbv
