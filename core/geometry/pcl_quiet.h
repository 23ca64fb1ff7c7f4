// Silences PCL's console for a scope: PCL reports problems by printing, the
// project reports them as InputError or in a Result instead.
#pragma once

#include <pcl/console/print.h>

namespace oanbv {

class QuietPcl {
 public:
  QuietPcl() : saved_(pcl::console::getVerbosityLevel()) {
    pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
  }
  ~QuietPcl() { pcl::console::setVerbosityLevel(saved_); }
  QuietPcl(const QuietPcl&) = delete;
  QuietPcl& operator=(const QuietPcl&) = delete;

 private:
  pcl::console::VERBOSITY_LEVEL saved_;
};

}  // namespace oanbv
