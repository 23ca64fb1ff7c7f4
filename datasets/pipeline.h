// One planning step on a capture: Capture -> Algorithm 1 (extraction) ->
// candidates (Eq. 1) -> OA-NBV scores (Eq. 2-3) -> a ranked Plan. The glue
// between the capture format (datasets) and the algorithms (core).
#pragma once

#include <string>

#include "core/body_model.h"
#include "core/extraction.h"
#include "core/plan.h"
#include "core/robot.h"
#include "datasets/capture.h"

namespace oanbv {

struct PipelineOptions {
  ExtractionOptions extraction;
  PlanOptions plan;
  bool IsValid(std::string* error) const;
};

// The planner's view of the capture's robot block and camera mount.
RobotModel RobotFromCapture(const Capture& capture);

// The scene cloud in world: the capture's cloud file, else lifted from depth.
// `source` says which. Throws InputError when the capture has neither.
Cloud::Ptr SceneCloud(const Capture& capture, std::string* source);

// m* from the capture's human block: SMPL parameters posed with `model`, or
// the mesh file (read by assimp) in the given frame; moved to the real K
// when the estimator assumed its own camera. Throws InputError when the
// capture has no human estimate ("person not found" upstream).
EstimatedMesh EstimateFromCapture(const Capture& capture, const BodyModel& model);

// `cloud_source` (optional) receives SceneCloud's description of the cloud.
ExtractionInput ExtractionInputFromCapture(const Capture& capture, const BodyModel& model,
                                           std::string* cloud_source = nullptr);

struct PlanRun {
  ExtractionResult extraction;
  Plan plan;
  std::string cloud_source;
  // The cloud the step ran on (previews reuse it), with the map occluder
  // points appended in grey when there are any.
  Cloud::ConstPtr scene_cloud;
  // Elevation-map occluder points appended to extraction.state's P_bg
  // (PlanOptions::map_occluders); they are its last n_map_occluders points.
  size_t n_map_occluders = 0;
  double seconds_extract = 0;
};

// Runs the whole step. `capture_hash` identifies the capture on disk
// (CaptureHash(dir)); the plan records it and the providers of its inputs.
PlanRun PlanCapture(const Capture& capture, const std::string& capture_hash, const BodyModel& model,
                    const PipelineOptions& options);

}  // namespace oanbv
