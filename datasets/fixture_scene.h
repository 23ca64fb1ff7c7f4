// A small analytic test scene made by code: a ground plane, a box occluder
// and a person built from spheres lying behind it, seen by a Go2-like robot.
// Rendering is exact ray casting (no GL), so the fixture is available to
// every layer's tests and to the demo before the simulator is involved.
#pragma once

#include <cstdint>

#include "datasets/capture.h"

namespace oanbv {

struct FixtureOptions {
  uint32_t seed = 1;         // seeds the depth noise
  int width = 160;           // image width, px
  int height = 120;          // image height, px
  double hfov = 0.9617;      // horizontal FOV, rad (2 atan(320/615): fx = 615 px at 640 wide)
  double depth_noise = 0.0;  // sigma of depth noise at 1 m, m (grows with z^2)
  double max_range = 6.0;    // depth beyond this is no data, m
  bool with_depth = true;
  bool with_cloud = true;
  bool with_mask = true;
  bool with_elevation = true;
  bool with_human = true;
  bool with_truth = true;
};

// Builds the fixture capture in memory (source "sim"). Same options, same
// bytes on disk after WriteCapture.
Capture MakeFixtureCapture(const FixtureOptions& options = FixtureOptions());

}  // namespace oanbv
