// The one plan path: a capture, the body model and the plan's options in,
// the plan run out. Every caller that makes or re-makes a plan calls it:
// `oanbv plan`, `serve` (first plan, replan, reload after an eviction or a
// restart), `review`, `report`, `demo` and the bench.
//
//   1. Algorithm 1 on the capture (ExtractFromCapture): mesh m*, mask,
//      P_tgt / P_bg, part-aware ICP -> M_aligned;
//   2. the elevation map's obstacle faces join P_bg (PlanOptions::map_occluders);
//   3. candidates (Eq. 1), OA-NBV scores (Eq. 2-3), the ranking rule
//      (core/planning/plan.h), notes and the provider of every input.
//
// A stored plan is re-made from the options it records (ReloadPlan) and
// checked against what was stored, candidate by candidate.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "app/pipeline/person_finder.h"
#include "core/body/body_model.h"
#include "core/geometry/cancel.h"
#include "core/perception/extraction.h"
#include "core/perception/template_fit.h"
#include "core/planning/plan.h"
#include "core/planning/robot.h"
#include "datasets/capture.h"

namespace oanbv {

struct PipelineOptions {
  ExtractionOptions extraction;
  PlanOptions plan;
  // Where the operator marked the person, for a capture without a mesh
  // estimate (person_finder.h); recorded in the plan as
  // extraction_options.person_hint.
  PersonHint person;
  // Which of the template fit's hypotheses (best first) becomes m*: 0 =
  // the best; the operator picks another on the page. Recorded as
  // extraction_options.template_hypothesis when not 0. In [0,
  // TemplateFitOptions::keep); ignored when the capture has a mesh estimate.
  int hypothesis = 0;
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
// capture has no mesh estimate (HasMeshEstimate).
EstimatedMesh EstimateFromCapture(const Capture& capture, const BodyModel& model);
bool HasMeshEstimate(const Capture& capture);

// When the capture has no mesh estimate: where the person was found and
// the body model fitted to the points there (the best hypothesis is m*).
struct TemplateFitReport {
  PersonLocation person;
  size_t target_points = 0;  // P_tgt the fit saw
  TemplateFitResult fit;
  std::string Describe() const;  // one line for plans and reports
};

// Without a mesh estimate, the person's points: LocatePerson with `person`,
// then the mask lifted from `cloud_in_world` (eroded, or whole when the
// erosion leaves nothing); `where` (optional) receives who found them.
// Throws InputError when no one is found or the person covers no depth.
LiftResult LocateAndLift(const Capture& capture, const Cloud& cloud_in_world,
                         const PersonHint& person, PersonLocation* where = nullptr);
// LocateAndLift on the capture's scene cloud, for checking an operator's
// mark before a decision that uses it is stored. Throws as LocateAndLift.
void CheckPersonHint(const Capture& capture, const PersonHint& person);

// Algorithm 1's input from a capture. `scene_cloud` (optional) is the
// capture's SceneCloud when the caller has it already; `cloud_source`
// (optional) receives SceneCloud's description of the cloud. Without a
// mesh estimate in the capture, the person is located (LocatePerson with
// `person`), their points lifted, and the body model fitted to them
// (FitTemplate); hypothesis number `hypothesis` (0 = the best) is m*;
// `fit` (optional) receives how. Throws InputError when no one is found,
// the person's region holds no depth, or the fit kept fewer hypotheses.
ExtractionInput ExtractionInputFromCapture(const Capture& capture, const BodyModel& model,
                                           std::string* cloud_source = nullptr,
                                           Cloud::ConstPtr scene_cloud = nullptr,
                                           const PersonHint& person = PersonHint(),
                                           TemplateFitReport* fit = nullptr,
                                           const CancelToken* cancel = nullptr, int hypothesis = 0);

// Step 1's output with its provenance.
struct TargetExtraction {
  ExtractionResult extraction;
  std::string cloud_source;     // SceneCloud's description of the cloud
  std::string estimate_source;  // EstimatedMesh::source ("smpl:<model>", "mesh:<file>",
                                // "template-fit:<preset>")
  Cloud::ConstPtr scene_cloud;  // the cloud the step ran on
  std::optional<TemplateFitReport> template_fit;  // set when the capture had no mesh estimate
  int hypothesis = 0;                             // which of template_fit's hypotheses is m*
  double seconds = 0;
};

// Step 1. `scene_cloud` as for ExtractionInputFromCapture. Throws
// InputError as ExtractionInputFromCapture and ExtractTarget do, and
// Cancelled when `cancel` is (core/geometry/cancel.h).
TargetExtraction ExtractFromCapture(const Capture& capture, const BodyModel& model,
                                    const ExtractionOptions& options,
                                    Cloud::ConstPtr scene_cloud = nullptr,
                                    const CancelToken* cancel = nullptr,
                                    const PersonHint& person = PersonHint(), int hypothesis = 0);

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
  // The template fit when the capture had no mesh estimate (its hypotheses'
  // meshes, for the page's and the report's overlays).
  std::optional<TemplateFitReport> template_fit;
  double seconds_extract = 0;
};

// Plan::template_fit for a plan made on `fit` with hypothesis `chosen` as
// m*: the person (provider, message, box), the image size, and per
// hypothesis its preset, yaw, height and costs with the recommendation's
// S_total under it (`under`, from the plan path; null entries when there
// is no recommendation), the view it would recommend, and the plan's top
// candidates' S_total under it.
struct HypothesisChoice {
  std::optional<double> recommendation_S_total;
  int best_candidate = -1;
  double best_S_total = 0;
  // The plan's top eligible candidates (at most 5, in the plan's order)
  // with their S_total under this hypothesis.
  std::vector<std::pair<int, double>> top;
};
nlohmann::json TemplateFitJson(const TemplateFitReport& fit, int chosen, int width, int height,
                               const std::vector<HypothesisChoice>& under,
                               std::optional<bool> depends_on_guess);

// Steps 2-3 on an extracted target. The bench plans on the latest estimate
// when the current view has none, so the target may come from an earlier
// capture of the same scene. `capture_hash` identifies the capture on disk
// (CaptureHash(dir); "" for an in-memory capture).
PlanRun PlanOnTarget(const Capture& capture, const std::string& capture_hash,
                     TargetExtraction target, const PipelineOptions& options,
                     const CancelToken* cancel = nullptr);

// Steps 1-3. The plan records the capture hash, the options (plan and
// extraction) and the providers of its inputs. `cancel` stops a plan that
// has taken too long or is no longer wanted (a server's job budget, a
// shutdown): every long loop of the steps polls it at bounded intervals and
// the run throws Cancelled with its reason. It is not an option of the
// plan: a plan that finishes is the same with or without it.
PlanRun PlanCapture(const Capture& capture, const std::string& capture_hash, const BodyModel& model,
                    const PipelineOptions& options, const CancelToken* cancel = nullptr);

// The options a stored plan was made with: its PlanOptions and recorded
// extraction options (defaults for what older plans did not record).
// Throws InputError for malformed recorded options.
PipelineOptions PipelineOptionsOf(const Plan& plan);

// Re-makes `stored` on `capture` with PipelineOptionsOf(stored) and checks
// that it is the same plan: the same plan id and, for every stored
// candidate, the same n_in and n_occ. Returns the run holding the stored
// plan (what the operator saw). Throws InputError naming the plan and the
// first difference when this build cannot reproduce it. `cancel` as for
// PlanCapture: a reload takes as long as the plan did.
PlanRun ReloadPlan(const Capture& capture, const Plan& stored, const BodyModel& model,
                   const CancelToken* cancel = nullptr);

}  // namespace oanbv
