// 64-bit FNV-1a: a small, stable, dependency-free hash used to identify
// inputs (captures, plans). Not cryptographic.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

namespace oanbv {

class Fnv1a {
 public:
  void Feed(const std::string& bytes) {
    for (unsigned char c : bytes) {
      h_ ^= c;
      h_ *= 1099511628211ULL;
    }
  }
  // 16 lowercase hex digits.
  std::string Hex() const {
    char buf[17];
    std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h_));
    return buf;
  }

 private:
  uint64_t h_ = 1469598103934665603ULL;
};

inline std::string Fnv1aHex(const std::string& bytes) {
  Fnv1a h;
  h.Feed(bytes);
  return h.Hex();
}

}  // namespace oanbv
