// The procedural simulator (paper Sec. IV-A): scene + person +
// Go2-like robot -> occluded initial views -> captures in format v1 with
// simulated estimator outputs and ground truth, and re-observation of the
// same scene from a new robot pose (how the robot "moves" in the benchmark).
//
// Pipeline of SimulateCapture (numbered as in the code):
//   1. GenerateScene(family, env, seed)                     datasets/sim_scene.h
//   2. PlaceHuman(scene, body model, seed)                  datasets/sim_human.h
//   3. SampleInitialView: traversable robot poses within a distance band of
//      the person, facing it, until the share of visible COCO keypoints
//      (ground-truth oracle, datasets/sim_oracle.h) is in [min, max]
//   4. Observe: render RGB-D, scan the elevation map        datasets/sim_sensor.h
//   5. Simulated estimator outputs (below) and truth/ files; the Capture.
//
// Simulated estimator outputs (DESIGN.md "Perception providers"):
//   human  provider "sim-noisy-gt", frame "camera": SMPL parameters from the
//          ground truth expressed in the OpenCV camera frame (SMPL output +
//          transl = camera coordinates, so global_orient includes the camera
//          rotation), with the errors a monocular mesh regressor makes
//          (EstimatorNoiseOptions has the magnitudes and their units):
//          a. occlusion-dependent joint error: joint j's axis-angle gets
//             N(0, sigma_j) per component, sigma_j = body_pose_sigma +
//             (occluded_pose_sigma - body_pose_sigma) * o_j, where o_j is the
//             share of part j's vertices the camera does not see (oracle).
//             A regressor sees a visible limb and guesses an occluded one.
//          b. global rotation error of the root, in a frame whose z is the
//             pelvis' viewing ray: global_orient_sigma about the ray (in the
//             image plane, well observed) and global_orient_depth_sigma
//             about the two axes across it (tilt towards or away from the
//             camera, poorly observed in one image).
//          c. size-depth ambiguity (SAT-HMR is poorly localised in depth,
//             paper Sec. III-A; one image fixes size / distance, not
//             either): the body's size (beta_0, uniform about the pelvis) is
//             off by a factor k ~ 1 + N(0, size_sigma_rel), and with
//             depth_follows_size the pelvis distance is scaled by the same
//             k (the mesh keeps its image size), times a residual
//             1 + N(depth_bias_rel, depth_error_rel); lateral_sigma across
//             the ray. Shape noise betas_sigma on every coefficient.
//          bbox = the visible person pixels' box with jitter; score from
//          the visible share.
//          parts: the ground-truth visible parts (>= part_min_visible_vertices
//          oracle-visible vertices) kept with parts_recall, plus invisible
//          parts (kinematic neighbours first) so that precision is
//          parts_precision (~71 %, the paper's part classifier) on average.
//   mask   the ground-truth instance mask with boundary noise (a smooth random
//          field of amplitude mask_boundary_px added to the signed distance to
//          the boundary), provider "sim-gt-boundary-noise" (provenance.json).
//
// Files of a simulated capture besides the v1 ones:
//   provenance.json       which provider produced the mask and the human block
//   truth/scene.json      everything needed to regenerate the scene and the
//                         person (seed, family, env, pose, betas, transforms,
//                         sensor and noise options) and the view's ground truth
//   truth/person.ply      ground-truth person mesh (world frame, binary PLY, colours)
//   truth/instance_mask.png  16-bit instance ids (person = 1000, ground = 1)
//   truth/keypoints.json  17 COCO keypoints: world, camera, pixel, in_view, visible
//   truth/scene.glb       the scene meshes (glTF 2 binary via assimp, one node
//                         per object, material colours) when write_scene_meshes
//
// Determinism: same options -> byte-identical capture directory (std::mt19937
// streams derived from the seed; stamp = kSimStampOrigin + view index).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/body/body_model.h"
#include "core/planning/elevation_map.h"
#include "datasets/capture.h"
#include "datasets/sim_human.h"
#include "datasets/sim_oracle.h"
#include "datasets/sim_scene.h"
#include "datasets/sim_sensor.h"

namespace oanbv {

inline constexpr double kSimStampOrigin = 1765580000.0;  // s, stamp of view 0
inline constexpr const char* kSimHumanProvider = "sim-noisy-gt";
inline constexpr const char* kSimMaskProvider = "sim-gt-boundary-noise";
inline constexpr int kSimSceneDescriptionVersion = 1;

struct EstimatorNoiseOptions {
  // Magnitudes (a-c in the comment above) are chosen, not fitted to a
  // particular estimator. Joint errors: HMR-family regressors are reported
  // at roughly 45-80 mm PA-MPJPE on 3DPW and clearly worse on occluded
  // people; 0.08 rad per component (~8 deg per joint) visible and 0.30
  // (~30 deg) occluded give errors of that order. Root and depth: chosen so
  // that the total relative depth error stays ~13 % (sqrt(0.08^2 +
  // 0.10^2)), the order of the paper's "poorly localized" SAT-HMR.
  // Root, rad 1-sigma about the pelvis' viewing ray (in the image plane).
  double global_orient_sigma = 0.08;
  // Root, rad 1-sigma about each of the two axes across the viewing ray.
  double global_orient_depth_sigma = 0.20;
  double body_pose_sigma = 0.08;      // rad, per joint component, the joint's part fully visible
  double occluded_pose_sigma = 0.30;  // rad, per joint component, the joint's part fully occluded
  double betas_sigma = 0.30;          // per shape coefficient
  double size_sigma_rel = 0.08;       // 1-sigma relative error of the body's size (via beta_0)
  bool depth_follows_size = true;     // the pelvis distance is scaled by the same size factor
  double depth_error_rel = 0.10;      // 1-sigma relative pelvis-distance error beyond the size's
  double depth_bias_rel = 0.0;        // mean relative depth error
  double lateral_sigma = 0.03;        // m, across the viewing ray
  double bbox_jitter = 0.03;          // share of the box size, per edge
  double score_sigma = 0.05;
  double parts_precision = 0.71;       // expected share of reported parts that are visible
  double parts_recall = 0.85;          // share of visible parts reported
  int part_min_visible_vertices = 15;  // a part is visible with at least this many
  double mask_boundary_px = 2.5;       // boundary noise amplitude, px at 640 wide
  double mask_noise_scale_px = 16.0;   // its correlation length, px at 640 wide
  bool IsValid(std::string* error) const;
};

struct InitialViewOptions {
  double min_visible = 0.10;  // share of the 17 COCO keypoints visible, lower bound
  double max_visible = 0.60;  // upper bound
  // Share of the body's mesh vertices visible to the oracle, upper bound
  // (1 = no bound). Keypoints are 17 samples; this bounds how much of the
  // body's surface the view shows, so "heavily occluded" is not met by a
  // view that hides the joints but shows most of the torso.
  double max_visible_surface = 1.0;
  double min_distance = 1.2;  // m, horizontal camera -> person centroid
  double max_distance = 5.0;  // m (the person stays inside the 6 m depth range)
  // All 17 keypoints inside the image and depth range, so invisibility is
  // occlusion, not framing.
  bool require_in_view = true;
  double yaw_jitter = 0.12;    // rad, sigma about the heading to the person
  double pitch_jitter = 0.08;  // rad, sigma about the pitch that centres the person
  int max_tries = 3000;
  bool IsValid(std::string* error) const;
};

// Named initial-view rules (enum <-> string "hard" | "moderate"):
//   hard      the paper's "occluded initial views" taken as heavily occluded:
//             1 to 3 of the 17 COCO keypoints visible (share 0.05-0.20) and
//             at most 25 % of the body's surface (mesh vertices) visible,
//             with all 17 keypoints inside the image, so what is hidden is
//             hidden by the scene, not by framing. `oanbv bench` and `oanbv
//             sweep` use it by default (docs/RESULTS.md, "Protocol").
//   moderate  10-60 % of the keypoints visible, no surface bound: the
//             simulator's own default (the demo scene, `oanbv simulate`).
enum class InitialViewRule { kHard, kModerate };
const char* ToString(InitialViewRule rule);
bool FromString(const std::string& text, InitialViewRule* rule);
// Sets min_visible, max_visible and max_visible_surface of `options` to the
// rule's values; the other fields are left as they are.
void ApplyInitialViewRule(InitialViewRule rule, InitialViewOptions* options);

struct SimulatorOptions {
  SceneOptions scene;
  HumanPlacementOptions human;
  SensorOptions sensor;
  EstimatorNoiseOptions estimator;
  InitialViewOptions initial_view;
  std::string body_model_path;     // "" = SelectBodyModel("") (open model or $OANBV_BODY_MODEL)
  bool write_scene_meshes = true;  // truth/scene.glb
  bool IsValid(std::string* error) const;
};

struct InitialView {
  bool found = false;
  RobotPose pose;
  KeypointVisibility keypoints;
  double visible_surface = -1;  // oracle-visible share of the body's vertices; -1: not computed
  double distance = 0;          // m, horizontal camera -> person centroid
  int tries = 0;
  int candidate_cells = 0;  // traversable cells within the distance band
  std::string message;
};

// What one observation produced, besides the capture itself.
struct SimObservation {
  Capture capture;
  RobotPose pose;
  int view_index = 0;
  uint32_t view_seed = 0;
  KeypointVisibility keypoints;             // oracle, this view
  double normalized_area = 0;               // A: person pixels / image pixels
  double visible_vertex_fraction = 0;       // oracle-visible person vertices / all
  std::vector<std::string> visible_parts;   // ground truth
  std::vector<std::string> reported_parts;  // simulated classifier output
  OracleAgreement agreement;                // oracle vs rendered instance mask
  bool person_detected = false;             // the human block and mask were written
  bool pose_in_collision = false;           // the base or camera is inside a solid
  LidarStats lidar;
  double seconds = 0;  // wall time of the observation
};

class Simulator {
 public:
  // Steps 1-2: generates the scene and places the person. Throws InputError
  // for invalid options.
  explicit Simulator(const SimulatorOptions& options);
  // Rebuilds a simulator from a capture's truth/scene.json (same scene, same
  // person, same sensor and noise options). Throws InputError naming the
  // file and field when it is missing or malformed.
  static std::unique_ptr<Simulator> FromSceneDescription(const nlohmann::json& description,
                                                         const std::string& where);
  ~Simulator();

  const SimulatorOptions& options() const { return options_; }
  const SimScene& scene() const { return scene_; }
  const PlacedHuman& human() const { return human_; }
  const BodyModel& body_model() const { return model_; }
  const VisibilityOracle& oracle() const { return *oracle_; }
  PinholeCamera camera() const { return options_.sensor.camera.Camera(); }

  // Height the robot stands on at (x, y): the terrain or the top of a solid
  // that reaches below the robot's clearance (m).
  double SupportHeight(double x, double y) const;
  // Ground-truth height map around the person (m, world frame; scene solids
  // and the person), for sampling and tests. Never written into captures.
  const ElevationMap& GroundTruthMap() const;

  // Height the robot's feet are at when it stands at (x, y): the support
  // height when it is within a step of the ground (it climbs onto a low
  // solid), else the ground's (a pose in collision; Observe flags it).
  double StandingHeight(double x, double y) const;
  // Whether the robot standing at `pose` collides: its feet on a solid more
  // than a step above the ground, its base centre inside a solid, or its
  // camera within 5 cm of one (the footprint disc itself is not tested).
  // SampleInitialView never returns such a pose; Observe flags it.
  bool RobotPoseCollides(const RobotPose& pose) const;
  // The camera of the robot standing at `pose` (StandingHeight); Observe
  // renders from it.
  Rigid3d WorldFromCamera(const RobotPose& pose) const;

  // Step 3.
  InitialView SampleInitialView(uint32_t seed) const;
  // Steps 4-5 from `pose`. `view_index` sets the stamp; `view_seed` the noise.
  SimObservation Observe(const RobotPose& pose, int view_index, uint32_t view_seed) const;
  // A free camera (the paper's simulated shell viewpoints: Blender's camera
  // flies there). The capture's base frame is the one the camera mount
  // implies, world_from_base = world_from_camera * camera_from_base, so
  // frames stay consistent; `pose` in the result is that base's x, y, yaw.
  SimObservation ObserveCamera(const Rigid3d& world_from_camera, int view_index,
                               uint32_t view_seed) const;

  // The scene description written to truth/scene.json.
  nlohmann::ordered_json SceneDescription() const;

 private:
  Simulator(const SimulatorOptions& options, BodyModel model, SimScene scene, PlacedHuman human);
  void Init();
  SimObservation ObserveImpl(const RobotPose& pose, int view_index, uint32_t view_seed,
                             const Rigid3d* world_from_base) const;

  SimulatorOptions options_;
  BodyModel model_;
  SimScene scene_;
  PlacedHuman human_;
  std::unique_ptr<VisibilityOracle> oracle_;
  mutable std::unique_ptr<SensorRig> rig_;
  mutable std::optional<ElevationMap> gt_map_;
  nlohmann::ordered_json initial_view_json_;
};

struct SimulateResult {
  bool ok = false;  // an initial view within the band was found
  InitialView initial_view;
  SimObservation observation;  // valid when ok
  std::string message;
};

// Steps 1-5. No view within the band is an outcome (ok = false), not an error.
SimulateResult SimulateCapture(const SimulatorOptions& options);

// Re-observation: the scene of the capture in `capture_dir` (its
// truth/scene.json) seen from `pose`. view_index = the stored one + 1 unless
// given; the noise seed derives from the scene seed and the view index.
struct ReobserveOptions {
  RobotPose pose;
  std::optional<int> view_index;
};
SimObservation Reobserve(const std::string& capture_dir, const ReobserveOptions& options);

// One-line summary of an observation for logs and the CLI.
std::string ObservationSummary(const SimObservation& observation);

}  // namespace oanbv
