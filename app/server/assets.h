// The operator page's files: the app/web assets embedded at build time
// (web_assets.h), index.html with the 3D view's availability filled in and
// its Content-Security-Policy, and three.js served from a node_modules
// directory so the page needs no internet (docs/API.md, "Page assets").
// None of them holds data or the token, so none needs the token.
#pragma once

#include <string>

namespace httplib {
struct Response;
}  // namespace httplib

namespace oanbv::app {

// The first node_modules holding three/build/three.module.js: `explicit_dir`,
// $OANBV_NODE_MODULES, next to the binary (bin/../share/oanbv/node_modules,
// bin/../node_modules, bin/../../node_modules), then the source tree unless
// the binary is installed (bin/../share/oanbv exists); "" if none.
std::string FindVendorDir(const std::string& explicit_dir);

class PageAssets {
 public:
  // `vendor_dir` as found by FindVendorDir ("" = no 3D view).
  explicit PageAssets(std::string vendor_dir);

  bool has_three() const { return !vendor_dir_.empty(); }
  // The node_modules three.js is served from ("" = none).
  const std::string& vendor_dir() const { return vendor_dir_; }

  // GET / and /index.html: the page with its Content-Security-Policy (no
  // inline script but the import map, allowed by its SHA-256), no-cache.
  // Throws HttpError 500 if the build embedded no index.html.
  void ServePage(httplib::Response& res) const;
  // The policy ServePage sends.
  const std::string& ContentSecurityPolicy() const { return csp_; }
  // GET /assets/NAME: an embedded file other than index.html (400 for an
  // unsafe name, 404 for an unknown one).
  void ServeEmbedded(const std::string& name, httplib::Response& res) const;
  // GET /vendor/three/REL: a JavaScript module inside three/ (400 for a
  // path leaving it, 404 when three.js is not installed or the file is not there).
  void ServeVendor(const std::string& rel, httplib::Response& res) const;

 private:
  std::string vendor_dir_, html_, csp_;
};

}  // namespace oanbv::app
