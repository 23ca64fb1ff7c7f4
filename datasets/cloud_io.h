// Point cloud files (PCD, PLY) through PCL, with validation. Kept in its own
// translation unit so PCL's I/O templates compile once.
#pragma once

#include <string>

#include "core/geometry/point_cloud.h"

namespace oanbv {

// Loads a .pcd or .ply file (chosen by extension) holding x, y, z and
// optionally rgb. Throws InputError naming `field` on a missing, corrupt or
// truncated file. Non-finite points are removed and counted in `*dropped`.
Cloud::Ptr LoadCloudFile(const std::string& path, const std::string& field, size_t* dropped);

// Writes binary PCD or binary little-endian PLY (by extension), exact floats.
// Throws RuntimeError on failure.
void SaveCloudFile(const std::string& path, const Cloud& cloud);

}  // namespace oanbv
