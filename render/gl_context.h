// The offscreen OpenGL context: one per process, created on first use and
// reused by every renderer (creating an llvmpipe context costs ~10-30 ms and
// JIT-compiles shaders, so per-render contexts would dominate small renders).
//
// Backends:
//   osmesa (default)  OSMesa core profile 3.3 on llvmpipe; always available.
//   egl               EGL surfaceless platform (EGL_MESA_platform_surfaceless),
//                     libEGL loaded at run time with dlopen, so the build never
//                     depends on EGL; when it is missing or refuses, creation
//                     throws RuntimeError saying so.
// Choose with GlContextOptions::backend, or $OANBV_GL=osmesa|egl.
//
// Rendering draws into framebuffer objects owned by the renderer; the
// context's own drawable is a 1x1 dummy.
//
// Threading: the context is current on one thread at a time. Every GL user
// takes a GlContext::Scope, which locks the context's mutex and makes it
// current on the calling thread, so renders from several threads serialise
// instead of corrupting each other.
#pragma once

#include <memory>
#include <mutex>
#include <string>

namespace oanbv::render {

namespace internal {
struct GlFunctions;
}

enum class GlBackend { kOsMesa, kEgl };
const char* ToString(GlBackend backend);  // "osmesa" | "egl"
// Parses "osmesa" | "egl"; false on anything else.
bool GlBackendFromString(const std::string& text, GlBackend* backend);

struct GlContextOptions {
  GlBackend backend = GlBackend::kOsMesa;
  // llvmpipe rasteriser threads (LP_NUM_THREADS). 0 = keep $LP_NUM_THREADS
  // when the user set it, else use the number of hardware threads. Read by
  // Mesa when the context is created, so it only matters for the first one.
  int lp_num_threads = 0;

  // Defaults with backend from $OANBV_GL (unset or empty = osmesa). Throws
  // InputError naming OANBV_GL when it holds anything else.
  static GlContextOptions FromEnvironment();
};

// What the driver reports about the active context.
struct GlInfo {
  GlBackend backend = GlBackend::kOsMesa;
  std::string vendor;        // GL_VENDOR, e.g. "Mesa"
  std::string renderer;      // GL_RENDERER, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string version;       // GL_VERSION, e.g. "4.5 (Core Profile) Mesa 22.3.6"
  std::string glsl_version;  // GL_SHADING_LANGUAGE_VERSION
  int lp_num_threads = 0;    // LP_NUM_THREADS in effect when created (0 = unknown)
};
// One line: "osmesa | llvmpipe (...) | 4.5 (Core Profile) Mesa 22.3.6".
std::string GlInfoText(const GlInfo& info);

class GlContext {
 public:
  // The process-wide context, created on first call (from
  // GlContextOptions::FromEnvironment() when no options are given) and reused
  // afterwards. Throws RuntimeError when the backend cannot create a GL 3.3
  // core context; throws InputError when a later call asks for a different
  // backend than the one already running.
  static GlContext& Instance();
  static GlContext& Instance(const GlContextOptions& options);
  // True once Instance() has succeeded in this process.
  static bool Exists();

  ~GlContext();
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;

  const GlInfo& info() const { return info_; }

  struct Backend;  // implementation detail (gl_context.cc)

  // RAII: locks the context and makes it current on this thread.
  class Scope {
   public:
    explicit Scope(GlContext& context);
    const internal::GlFunctions& gl() const { return *context_.gl_; }

   private:
    std::unique_lock<std::recursive_mutex> lock_;
    GlContext& context_;
  };

 private:
  explicit GlContext(const GlContextOptions& options);
  void MakeCurrent();

  std::recursive_mutex mutex_;
  std::unique_ptr<Backend> backend_;
  std::unique_ptr<internal::GlFunctions> gl_;
  GlInfo info_;
};

}  // namespace oanbv::render
