#include "app/pipeline/version.h"

#include <sstream>

#include <pcl/pcl_config.h>
#include <sqlite3.h>
#include <Eigen/Core>
#include <opencv2/core/version.hpp>

#include "render/gl_context.h"

namespace oanbv::app {

std::string CodeVersion() {
  const std::string commit = OANBV_GIT_COMMIT;
  return commit.empty() ? std::string(OANBV_VERSION) : std::string(OANBV_VERSION) + "+" + commit;
}

std::string VersionText(bool verbose) {
  std::ostringstream s;
  s << "oanbv " << CodeVersion() << "\n";
  if (!verbose) return s.str();
  s << "  eigen   " << EIGEN_WORLD_VERSION << "." << EIGEN_MAJOR_VERSION << "."
    << EIGEN_MINOR_VERSION << "\n";
  s << "  pcl     " << PCL_VERSION_PRETTY << "\n";
  s << "  opencv  " << CV_VERSION << "\n";
  s << "  sqlite  " << sqlite3_libversion() << "\n";
  // Only verbose mode creates the GL context (tens of ms on llvmpipe).
  try {
    const render::GlInfo& gl = render::GlContext::Instance().info();
    s << "  gl      " << render::ToString(gl.backend) << ": " << gl.renderer << ", OpenGL "
      << gl.version << "\n";
  } catch (const std::exception& e) {
    s << "  gl      unavailable: " << e.what() << "\n";
  }
  return s.str();
}

}  // namespace oanbv::app
