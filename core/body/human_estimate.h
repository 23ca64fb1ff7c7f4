// The mesh estimator's output as stored in a capture ("human", DESIGN.md):
// SMPL parameters or a mesh file, bbox, score, visible parts, and the
// estimator's own camera when it assumed one (SAT-HMR: a virtual 60 deg FOV).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

namespace oanbv {

struct SmplParams {
  std::array<double, 3> global_orient{};  // axis-angle of the root joint, rad
  std::array<double, 69> body_pose{};     // 23 joints x axis-angle, rad, SMPL order
  std::vector<double> betas;              // shape coefficients, at most 10
  std::array<double, 3> transl{};         // root translation, m, in `frame`
};

struct HumanEstimate {
  enum class Frame { kCamera, kWorld };
  Frame frame = Frame::kCamera;
  // At most one of smpl / mesh_file; neither when a detector found the
  // person but no mesh was estimated (bbox set): planning then fits the
  // body model to the observed points (app/pipeline/person_finder.h).
  std::optional<SmplParams> smpl;
  std::optional<std::string> mesh_file;               // relative to the capture directory
  std::optional<std::array<double, 4>> bbox;          // x0, y0, x1, y1 in pixels
  std::optional<double> score;                        // detector confidence in [0, 1]
  std::vector<std::string> parts;                     // visible part names (core/body/body_parts.h)
  std::optional<std::array<double, 9>> hmr_camera_K;  // row-major K the estimator assumed
  std::string provider = "unknown";  // who produced it (e.g. "sat-hmr", "sim-noisy-gt")
};

inline const char* ToString(HumanEstimate::Frame f) {
  return f == HumanEstimate::Frame::kCamera ? "camera" : "world";
}

}  // namespace oanbv
