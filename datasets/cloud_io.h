// Point cloud files (PCD, PLY) through PCL, with validation. Kept in its own
// translation unit so PCL's I/O templates compile once.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry/point_cloud.h"

namespace oanbv {

// What a cloud file may declare before anything is allocated for it. PCL's
// readers allocate what the header declares, so the header is read and
// checked here first: the declared count against this limit, and the bytes
// that count needs against the file size.
struct CloudReadOptions {
  // Largest declared point count (PCD POINTS and WIDTH x HEIGHT, PLY
  // `element vertex`). 20 million: a 4K depth image is 8.3 million points;
  // a cloud this size costs about 1 GB in memory while it is converted.
  uint64_t max_points = 20'000'000;
};

// Loads a .pcd or .ply file (chosen by extension) holding x, y, z and
// optionally rgb. Throws InputError naming `field` on a missing, corrupt or
// truncated file, or one whose header declares more than `options` allow.
// Non-finite points are removed and counted in `*dropped`.
Cloud::Ptr LoadCloudFile(const std::string& path, const std::string& field, size_t* dropped,
                         const CloudReadOptions& options = CloudReadOptions());

// Writes binary PCD or binary little-endian PLY (by extension), exact floats.
// Throws RuntimeError on failure.
void SaveCloudFile(const std::string& path, const Cloud& cloud);

// A PLY header's declared element counts, checked before any reader
// allocates: each element's count times the fewest bytes one element can
// take (its binary size, or two characters per ASCII value) must fit in the
// bytes after the header. Throws InputError(path, field, ...) naming the
// element, the declared count and the limit.
struct PlyCounts {
  uint64_t vertices = 0;                       // `element vertex N`
  uint64_t faces = 0;                          // `element face N`
  std::vector<std::string> vertex_properties;  // names of the vertex element's properties, in order
};
// `limit_name` names the option the limits come from in the message.
PlyCounts CheckPlyHeader(const std::string& path, const std::string& field, uint64_t max_vertices,
                         uint64_t max_faces, const std::string& vertex_limit_name = "max_vertices",
                         const std::string& face_limit_name = "max_faces");

}  // namespace oanbv
