#pragma once
#include <string>
namespace oanbv::app {
// "oanbv X.Y.Z\n"; verbose adds library versions and the active GL renderer.
std::string VersionText(bool verbose);
// The code version a result was made with: "X.Y.Z+<git commit>" (the
// commit checked out when CMake last configured), "X.Y.Z" outside git.
std::string CodeVersion();
}  // namespace oanbv::app
