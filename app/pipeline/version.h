#pragma once
#include <string>
namespace oanbv::app {
// "oanbv X.Y.Z\n"; verbose adds library versions and the active GL renderer.
std::string VersionText(bool verbose);
}  // namespace oanbv::app
