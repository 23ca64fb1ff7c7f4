// The robot as the planner sees it: standing height, step limit, pitch working
// range, footprint and the fixed camera mount (paper Sec. III-B).
//
// datasets/ converts its capture "robot" block and frames into this struct;
// core never includes datasets.
#pragma once

#include <array>
#include <cmath>
#include <sstream>
#include <string>

#include "core/geometry/rigid.h"

namespace oanbv {

struct RobotModel {
  double standing_height = 0.30;                   // h: base origin above the terrain, m
  double step_height = 0.15;                       // h_step: largest traversable local step, m
  std::array<double, 2> pitch_range{-0.75, 0.75};  // alpha range of T_y(alpha), rad
  double footprint_radius = 0.35;                  // disc that must fit on traversable cells, m
  // Fixed camera mount (OpenCV optical camera in the REP-103 base frame).
  Rigid3d base_from_camera = Rigid3d::Identity();

  // All finite; standing_height, step_height, footprint_radius in (0, 5] m;
  // -pi/2 <= pitch_range[0] <= pitch_range[1] <= pi/2; base_from_camera a
  // rigid transform. Fills `error` (naming the field) on failure.
  bool IsValid(std::string* error) const {
    constexpr double kHalfPi = 1.57079632679489661923;
    std::ostringstream s;
    auto in_range = [](double v) { return std::isfinite(v) && v > 0 && v <= 5.0; };
    if (!in_range(standing_height)) {
      s << "standing_height must be in (0, 5] m (got " << standing_height << ")";
    } else if (!in_range(step_height)) {
      s << "step_height must be in (0, 5] m (got " << step_height << ")";
    } else if (!in_range(footprint_radius)) {
      s << "footprint_radius must be in (0, 5] m (got " << footprint_radius << ")";
    } else if (!std::isfinite(pitch_range[0]) || !std::isfinite(pitch_range[1]) ||
               pitch_range[0] > pitch_range[1] || pitch_range[0] < -kHalfPi ||
               pitch_range[1] > kHalfPi) {
      s << "pitch_range must satisfy -pi/2 <= lo <= hi <= pi/2 rad (got [" << pitch_range[0] << ", "
        << pitch_range[1] << "])";
    } else {
      std::string rigid_error;
      if (IsValidRigid(base_from_camera.matrix(), &rigid_error)) return true;
      s << "base_from_camera: " << rigid_error;
    }
    if (error) *error = s.str();
    return false;
  }
};

}  // namespace oanbv
