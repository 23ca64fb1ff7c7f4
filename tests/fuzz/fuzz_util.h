// Shared helpers of the libFuzzer targets (scripts/fuzz.sh runs them).
//
// A target feeds its input to one reader and accepts exactly one outcome
// besides success: the reader's InputError. Any other exception escapes and
// libFuzzer reports it, because the readers promise a typed, one-line error
// for every bad input (DESIGN.md, "Errors").
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

namespace oanbv::fuzz {

// A private scratch directory for this process, made once.
inline const std::string& ScratchDir() {
  static const std::string dir = [] {
    const auto base = std::filesystem::temp_directory_path() /
                      ("oanbv-fuzz-" + std::to_string(static_cast<long>(getpid())));
    std::filesystem::create_directories(base);
    static const std::string path = base.string();
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    });
    return path;
  }();
  return dir;
}

inline void WriteBytes(const std::string& path, const uint8_t* data, size_t size) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
}

inline void WriteBytes(const std::string& path, const std::string& bytes) {
  WriteBytes(path, reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
}

inline std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

}  // namespace oanbv::fuzz
