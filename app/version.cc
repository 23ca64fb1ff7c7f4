#include "app/version.h"

#include <sstream>

#include <Eigen/Core>
#include <opencv2/core/version.hpp>
#include <pcl/pcl_config.h>
#include <sqlite3.h>

namespace oanbv::app {

std::string VersionText(bool verbose) {
  std::ostringstream s;
  s << "oanbv " << OANBV_VERSION << "\n";
  if (!verbose) return s.str();
  s << "  eigen   " << EIGEN_WORLD_VERSION << "." << EIGEN_MAJOR_VERSION << "."
    << EIGEN_MINOR_VERSION << "\n";
  s << "  pcl     " << PCL_VERSION_PRETTY << "\n";
  s << "  opencv  " << CV_VERSION << "\n";
  s << "  sqlite  " << sqlite3_libversion() << "\n";
  return s.str();
}

}  // namespace oanbv::app
