// Small helpers shared by subcommands.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry/point_cloud.h"
#include "core/perception/alignment.h"
#include "core/perception/extraction.h"
#include "datasets/capture.h"
#include "render/renderer.h"

namespace oanbv::app {

// Output directory written all-or-nothing: files go into a hidden staging
// sibling; Commit() swaps it into place (replacing an earlier run's output);
// if Commit() is never reached the staging directory is removed and the old
// output is untouched.
class StagedDir {
 public:
  explicit StagedDir(const std::string& final_dir);
  ~StagedDir();
  StagedDir(const StagedDir&) = delete;
  StagedDir& operator=(const StagedDir&) = delete;
  std::string Path(const std::string& name) const;  // path inside the staging dir
  void Commit();

 private:
  std::string final_, staging_;
  bool committed_ = false;
};

// "a,b,c" -> numbers; throws InputError naming `flag` when malformed.
std::vector<double> ParseNumberList(const std::string& text, const std::string& flag, size_t count);

// A mesh for the renderer (vertices to float; faces as triangles).
render::TriangleMesh ToRenderMesh(const MeshVertices& vertices, const MeshFaces& faces);
// Points as a PCL cloud, all one grey (overlays colour them themselves).
Cloud ToCloud(const std::vector<Eigen::Vector3f>& points, uint8_t grey = 160);

// MPVPE of an extraction against `truth/person.ply` of a simulated capture
// stored at `capture_dir` (metrics only: the planner never reads truth/).
// No value when the capture has no truth mesh or its vertex count differs.
struct TruthMpvpe {
  double aligned_m = 0, unaligned_m = 0;
};
std::optional<TruthMpvpe> MpvpeAgainstTruth(const std::string& capture_dir, const Capture& capture,
                                            const ExtractionResult& extraction);

// Today's date in UTC, "YYYY-MM-DD" (default session names).
std::string TodayUtc();

// PNG bytes of an image (throws RuntimeError on encoder failure).
std::string EncodePng(const cv::Mat& image);
void WritePng(const std::string& path, const cv::Mat& image);

// Progress bar on stderr ("label [#####.....] 12/40"), only when stderr is a
// terminal or force is set; Finish() ends the line.
class Progress {
 public:
  Progress(std::string label, size_t total, bool force = false);
  void Update(size_t done);
  void Finish();

 private:
  std::string label_;
  size_t total_;
  bool enabled_;
};

}  // namespace oanbv::app
