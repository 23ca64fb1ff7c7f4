#include "app/server/assets.h"

#include <cstdlib>
#include <filesystem>
#include <utility>
#include <vector>

#include "app/server/auth.h"
#include "app/server/http_util.h"
#include "app/server/web_assets.h"
#include "sessions/html_report.h"

// Last: see http_util.h.
#include <httplib.h>

namespace oanbv::app {

namespace fs = std::filesystem;

namespace {

void ReplaceAll(std::string* text, const std::string& mark, const std::string& with) {
  for (size_t p = text->find(mark); p != std::string::npos; p = text->find(mark, p + with.size()))
    text->replace(p, mark.size(), with);
}

}  // namespace

std::string FindVendorDir(const std::string& explicit_dir) {
  std::vector<fs::path> candidates;
  if (!explicit_dir.empty()) candidates.push_back(explicit_dir);
  if (const char* env = std::getenv("OANBV_NODE_MODULES")) candidates.push_back(env);
  std::error_code ec;
  bool installed = false;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path bin = exe.parent_path();
    // An installed binary (`cmake --install`, the .deb) is PREFIX/bin/oanbv
    // with three.js in PREFIX/share/oanbv/node_modules (cmake/Packaging.cmake).
    const fs::path share = bin / "../share/oanbv";
    installed = fs::is_directory(share, ec);
    candidates.push_back(share / "node_modules");
    candidates.push_back(bin / "../node_modules");
    candidates.push_back(bin / "../../node_modules");
  }
#ifdef OANBV_SOURCE_DIR
  // The source tree the binary was built from, for a binary that is not
  // installed: an installed one must not depend on a tree that may be gone
  // (or be another version), so without its own three.js it has no 3D view.
  if (!installed) candidates.push_back(fs::path(OANBV_SOURCE_DIR) / "node_modules");
#endif
  for (const auto& c : candidates)
    if (fs::is_regular_file(c / "three/build/three.module.js", ec))
      return fs::weakly_canonical(c, ec).string();
  return "";
}

PageAssets::PageAssets(std::string vendor_dir) : vendor_dir_(std::move(vendor_dir)) {
  const WebAsset* a = FindWebAsset("index.html");
  if (!a) return;
  html_.assign(reinterpret_cast<const char*>(a->data), a->size);
  ReplaceAll(&html_, "__OANBV_THREE__", has_three() ? "true" : "false");
  // The import map cannot be a file (browsers read it inline only), so the
  // policy allows exactly its text by hash; every other script is a file.
  std::string script_src = "'self'";
  const std::string open = "<script type=\"importmap\">";
  const size_t begin = html_.find(open);
  const size_t end = begin == std::string::npos ? begin : html_.find("</script>", begin);
  if (end != std::string::npos) {
    const std::string map = html_.substr(begin + open.size(), end - begin - open.size());
    script_src += " 'sha256-" + Base64(Sha256(map)) + "'";
  }
  csp_ = "default-src 'self'; script-src " + script_src +
         "; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; "
         "base-uri 'none'; form-action 'none'; frame-ancestors 'none'";
}

void PageAssets::ServePage(httplib::Response& res) const {
  if (html_.empty()) throw HttpError(500, "index.html is not embedded in this build");
  res.set_header("Content-Security-Policy", csp_);
  res.set_header("Cache-Control", "no-cache");
  res.set_content(html_, "text/html; charset=utf-8");
}

void PageAssets::ServeEmbedded(const std::string& name, httplib::Response& res) const {
  if (!IsSafeRelativePath(name, 1))
    throw HttpError(400, "refusing asset path '" + name + "' (path traversal)");
  const WebAsset* a = FindWebAsset(name);
  if (!a || name == "index.html") throw HttpError(404, "no such asset: " + name);
  res.set_header("Cache-Control", "no-cache");
  res.set_content(std::string(reinterpret_cast<const char*>(a->data), a->size),
                  MimeOf(name).c_str());
}

void PageAssets::ServeVendor(const std::string& rel, httplib::Response& res) const {
  if (!IsSafeRelativePath(rel, 8))
    throw HttpError(400, "refusing asset path '" + rel + "' (path traversal)");
  if (vendor_dir_.empty())
    throw HttpError(
        404,
        "three.js is not installed: run `npm install` in the source tree (or pass --vendor-dir)");
  const std::string ext = fs::path(rel).extension().string();
  if (ext != ".js" && ext != ".mjs")
    throw HttpError(404, "only JavaScript modules are served from /vendor");
  const fs::path root = fs::path(vendor_dir_) / "three";
  std::error_code ec;
  const fs::path p = fs::weakly_canonical(root / rel, ec);
  const fs::path real_root = fs::weakly_canonical(root, ec);
  if (ec || p == real_root || !IsWithin(real_root, p))
    throw HttpError(400, "refusing asset path '" + rel + "' (outside three/)");
  if (!fs::is_regular_file(p, ec)) throw HttpError(404, "no such asset: three/" + rel);
  res.set_header("Cache-Control", "max-age=3600");
  res.set_content(ReadFileBytes(p), MimeOf(p.string()).c_str());
}

}  // namespace oanbv::app
