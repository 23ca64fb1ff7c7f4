// The operator page's files (app/web/*), embedded into the binary at build
// time by app/server/embed_files.cmake, so `oanbv serve` needs no asset directory.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace oanbv::app {

struct WebAsset {
  const char* name;           // file name under app/web/, e.g. "app.js"
  const unsigned char* data;  // bytes (not NUL-terminated text)
  size_t size;
};

// nullptr when no embedded file has this name.
const WebAsset* FindWebAsset(const std::string& name);
std::vector<std::string> WebAssetNames();

}  // namespace oanbv::app
