// The 24-part vocabulary of the common SMPL vertex segmentation, shared by
// the capture format ("human.parts"), the body model's labelling and the
// part-aware alignment.
#pragma once

#include <array>
#include <string>

namespace oanbv {

inline constexpr int kNumBodyParts = 24;

inline const std::array<std::string, kNumBodyParts>& BodyPartNames() {
  static const std::array<std::string, kNumBodyParts> names = {
      "hips",        "leftUpLeg",    "rightUpLeg",     "spine",          "leftLeg",
      "rightLeg",    "spine1",       "leftFoot",       "rightFoot",      "spine2",
      "leftToeBase", "rightToeBase", "neck",           "leftShoulder",   "rightShoulder",
      "head",        "leftArm",      "rightArm",       "leftForeArm",    "rightForeArm",
      "leftHand",    "rightHand",    "leftHandIndex1", "rightHandIndex1"};
  return names;
}

// Index of a part name in BodyPartNames(), or -1.
inline int BodyPartIndex(const std::string& name) {
  const auto& names = BodyPartNames();
  for (int i = 0; i < kNumBodyParts; ++i)
    if (names[i] == name) return i;
  return -1;
}

}  // namespace oanbv
