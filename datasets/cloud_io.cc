#include "datasets/cloud_io.h"

#include <filesystem>
#include <fstream>

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>

#include "core/geometry/error.h"
#include "core/geometry/pcl_quiet.h"

namespace oanbv {
namespace fs = std::filesystem;

namespace {

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool HasField(const pcl::PCLPointCloud2& blob, const std::string& name) {
  for (const auto& f : blob.fields)
    if (f.name == name) return true;
  return false;
}

}  // namespace

Cloud::Ptr LoadCloudFile(const std::string& path, const std::string& field, size_t* dropped) {
  if (!fs::is_regular_file(path)) throw InputError(path, field, "file does not exist");
  const std::string ext = Lower(fs::path(path).extension().string());
  const auto file_size = fs::file_size(path);
  if (file_size == 0) throw InputError(path, field, "file is empty");
  QuietPcl quiet;
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  try {
    if (ext == ".pcd") {
      pcl::PCDReader reader;
      // Check the header and the body length before PCL touches the body:
      // a truncated binary body must be an error, not a short cloud.
      Eigen::Vector4f origin;
      Eigen::Quaternionf orientation;
      int pcd_version = 0, data_type = 0;
      unsigned int data_idx = 0;
      pcl::PCLPointCloud2 header;
      if (reader.readHeader(path, header, origin, orientation, pcd_version, data_type, data_idx) <
          0)
        throw InputError(path, field, "not a valid PCD file (header could not be parsed)");
      if (data_type == 1) {
        const uint64_t need =
            static_cast<uint64_t>(data_idx) +
            static_cast<uint64_t>(header.width) * header.height * header.point_step;
        if (need > file_size)
          throw InputError(path, field,
                           "PCD file is truncated (" + std::to_string(file_size) +
                               " bytes, header promises " + std::to_string(need) + ")");
      }
      rc = reader.read(path, blob);
      if (rc >= 0 && data_type == 0 && blob.width * blob.height != header.width * header.height)
        throw InputError(path, field, "PCD file is truncated (fewer points than its header says)");
    } else if (ext == ".ply") {
      pcl::PLYReader reader;
      rc = reader.read(path, blob);
    } else {
      throw InputError(path, field,
                       "unsupported cloud file extension '" + ext + "' (expected .pcd or .ply)");
    }
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(path, field, std::string("corrupt cloud file: ") + e.what());
  }
  if (rc < 0)
    throw InputError(path, field, "corrupt or truncated cloud file (PCL could not read it)");
  if (!HasField(blob, "x") || !HasField(blob, "y") || !HasField(blob, "z"))
    throw InputError(path, field, "cloud has no x, y, z fields");
  const size_t expected = static_cast<size_t>(blob.width) * blob.height;
  if (blob.data.size() < expected * blob.point_step)
    throw InputError(path, field, "cloud data is shorter than its declared point count");

  auto cloud = std::make_shared<Cloud>();
  const bool has_rgb = HasField(blob, "rgb") || HasField(blob, "rgba");
  if (has_rgb) {
    pcl::fromPCLPointCloud2(blob, *cloud);
  } else {
    pcl::PointCloud<pcl::PointXYZ> xyz;
    pcl::fromPCLPointCloud2(blob, xyz);
    cloud->resize(xyz.size());
    for (size_t i = 0; i < xyz.size(); ++i) {
      PointT& p = (*cloud)[i];
      p.x = xyz[i].x;
      p.y = xyz[i].y;
      p.z = xyz[i].z;
      p.r = p.g = p.b = 128;
    }
  }
  const size_t removed = RemoveNonFinite(cloud.get());
  if (dropped) *dropped = removed;
  if (cloud->empty())
    throw InputError(path, field,
                     removed ? "cloud holds no finite points" : "cloud holds no points");
  cloud->width = static_cast<uint32_t>(cloud->size());
  cloud->height = 1;
  cloud->is_dense = true;
  return cloud;
}

void SaveCloudFile(const std::string& path, const Cloud& cloud_in) {
  const std::string ext = Lower(fs::path(path).extension().string());
  Cloud cloud = cloud_in;
  cloud.width = static_cast<uint32_t>(cloud.size());
  cloud.height = 1;
  QuietPcl quiet;
  int rc = -1;
  if (cloud.empty()) throw RuntimeError(path + ": refusing to write an empty cloud");
  if (ext == ".pcd") {
    rc = pcl::io::savePCDFileBinary(path, cloud);
  } else if (ext == ".ply") {
    rc = pcl::io::savePLYFileBinary(path, cloud);
  } else {
    throw RuntimeError(path + ": unsupported cloud extension (expected .pcd or .ply)");
  }
  if (rc < 0) throw RuntimeError(path + ": could not write the cloud file");
}

}  // namespace oanbv
