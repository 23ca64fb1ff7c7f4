// Numbers as text for people: reports, plan tables, the operator's sentences.
#pragma once

#include <cstdio>
#include <string>

namespace oanbv {

// `v` with exactly `decimals` digits after the point ("%.*f").
inline std::string Fixed(double v, int decimals = 3) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

}  // namespace oanbv
