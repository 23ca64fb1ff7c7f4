#include "app/pipeline/app_util.h"

#include <filesystem>

#include "datasets/mesh_io.h"

#include <unistd.h>

#include <cstdio>
#include <ctime>
#include <filesystem>
#include <random>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "core/geometry/error.h"

namespace oanbv::app {
namespace fs = std::filesystem;

StagedDir::StagedDir(const std::string& final_dir) {
  const fs::path f = fs::absolute(final_dir).lexically_normal();
  final_ = (f.filename().empty() ? f.parent_path() : f).string();
  const fs::path parent = fs::path(final_).parent_path();
  fs::create_directories(parent);
  std::random_device rd;
  staging_ =
      (parent / ("." + fs::path(final_).filename().string() + ".staging-" + std::to_string(rd())))
          .string();
  fs::create_directories(staging_);
}

StagedDir::~StagedDir() {
  if (!committed_) {
    std::error_code ec;
    fs::remove_all(staging_, ec);
  }
}

std::string StagedDir::Path(const std::string& name) const {
  return (fs::path(staging_) / name).string();
}

void StagedDir::Commit() {
  if (fs::exists(final_)) {
    std::random_device rd;
    const fs::path old =
        fs::path(final_).parent_path() /
        ("." + fs::path(final_).filename().string() + ".old-" + std::to_string(rd()));
    fs::rename(final_, old);
    fs::rename(staging_, final_);
    fs::remove_all(old);
  } else {
    fs::rename(staging_, final_);
  }
  committed_ = true;
}

std::vector<double> ParseNumberList(const std::string& text, const std::string& flag,
                                    size_t count) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      const double v = std::stod(item, &used);
      if (used != item.size() || !std::isfinite(v)) throw std::invalid_argument(item);
      out.push_back(v);
    } catch (const std::exception&) {
      throw InputError(flag, "", "'" + item + "' is not a finite number");
    }
  }
  if (count && out.size() != count)
    throw InputError(flag, "",
                     "expected " + std::to_string(count) + " comma-separated numbers, got " +
                         std::to_string(out.size()));
  return out;
}

render::TriangleMesh ToRenderMesh(const MeshVertices& v, const MeshFaces& f) {
  render::TriangleMesh m;
  m.vertices.reserve(v.rows());
  for (Eigen::Index i = 0; i < v.rows(); ++i)
    m.vertices.push_back(v.row(i).transpose().cast<float>());
  m.triangles.reserve(f.rows());
  for (Eigen::Index i = 0; i < f.rows(); ++i) m.triangles.push_back(f.row(i).transpose());
  return m;
}

Cloud ToCloud(const std::vector<Eigen::Vector3f>& points, uint8_t grey) {
  Cloud c;
  c.reserve(points.size());
  for (const auto& p : points) {
    PointT q;
    q.x = p.x(), q.y = p.y(), q.z = p.z();
    q.r = q.g = q.b = grey;
    c.push_back(q);
  }
  return c;
}

std::optional<TruthMpvpe> MpvpeAgainstTruth(const std::string& capture_dir, const Capture& capture,
                                            const ExtractionResult& r) {
  if (!capture.truth) return std::nullopt;
  const std::filesystem::path gt =
      std::filesystem::path(capture_dir) / *capture.truth / "person.ply";
  if (!std::filesystem::is_regular_file(gt)) return std::nullopt;
  const MeshData truth = LoadMesh(gt.string());
  if (truth.vertices.rows() != r.aligned_in_world.rows()) return std::nullopt;
  return TruthMpvpe{Mpvpe(r.aligned_in_world, truth.vertices),
                    Mpvpe(r.estimate_in_world, truth.vertices)};
}

std::string TodayUtc() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%d", &tm);
  return b;
}

std::string EncodePng(const cv::Mat& image) {
  std::vector<uchar> buf;
  if (!cv::imencode(".png", image, buf)) throw RuntimeError("PNG encoding failed");
  return std::string(buf.begin(), buf.end());
}

void WritePng(const std::string& path, const cv::Mat& image) {
  if (!cv::imwrite(path, image)) throw RuntimeError(path + ": could not write PNG");
}

Progress::Progress(std::string label, size_t total, bool force)
    : label_(std::move(label)), total_(total), enabled_(force || isatty(STDERR_FILENO)) {}

void Progress::Update(size_t done) {
  if (!enabled_ || total_ == 0) return;
  constexpr int kWidth = 30;
  const int filled = static_cast<int>(kWidth * done / total_);
  std::fprintf(stderr, "\r%s [%.*s%.*s] %zu/%zu", label_.c_str(), filled,
               "##############################", kWidth - filled, "..............................",
               done, total_);
  std::fflush(stderr);
}

void Progress::Finish() {
  if (enabled_) std::fprintf(stderr, "\n");
}

}  // namespace oanbv::app
