#include "render/gl_context.h"

// First: it must define GL_GLEXT_PROTOTYPES before any GL header is seen.
#include "render/gl_functions.h"

#include <dlfcn.h>

#include <GL/osmesa.h>

#include <algorithm>
#include <cstdlib>
#include <sstream>
#include <thread>
#include <vector>

#include "core/geometry/error.h"

#if __has_include(<EGL/egl.h>)
#include <EGL/egl.h>
#include <EGL/eglext.h>
#define OANBV_HAVE_EGL_HEADERS 1
#else
#define OANBV_HAVE_EGL_HEADERS 0
#endif

namespace oanbv::render {

const char* ToString(GlBackend backend) { return backend == GlBackend::kEgl ? "egl" : "osmesa"; }

bool GlBackendFromString(const std::string& text, GlBackend* backend) {
  if (text == "osmesa") {
    *backend = GlBackend::kOsMesa;
  } else if (text == "egl") {
    *backend = GlBackend::kEgl;
  } else {
    return false;
  }
  return true;
}

GlContextOptions GlContextOptions::FromEnvironment() {
  GlContextOptions options;
  const char* env = std::getenv("OANBV_GL");
  if (env && *env && !GlBackendFromString(env, &options.backend))
    throw InputError("environment", "OANBV_GL",
                     std::string("expected 'osmesa' or 'egl', got '") + env + "'");
  return options;
}

std::string GlInfoText(const GlInfo& info) {
  std::ostringstream s;
  s << ToString(info.backend) << " | " << info.renderer << " | " << info.version;
  return s.str();
}

// ---------------------------------------------------------------------------
// Backends: create a context, make it current, resolve GL entry points.

struct GlContext::Backend {
  virtual ~Backend() = default;
  virtual void MakeCurrent() = 0;
  virtual void* GetProc(const char* name) = 0;
};

namespace {

class OsMesaBackend : public GlContext::Backend {
 public:
  OsMesaBackend() {
    const int attribs[] = {OSMESA_FORMAT,
                           OSMESA_RGBA,
                           OSMESA_DEPTH_BITS,
                           0,
                           OSMESA_STENCIL_BITS,
                           0,
                           OSMESA_ACCUM_BITS,
                           0,
                           OSMESA_PROFILE,
                           OSMESA_CORE_PROFILE,
                           OSMESA_CONTEXT_MAJOR_VERSION,
                           3,
                           OSMESA_CONTEXT_MINOR_VERSION,
                           3,
                           0};
    context_ = OSMesaCreateContextAttribs(attribs, nullptr);
    if (!context_)
      throw RuntimeError(
          "OSMesa: could not create an OpenGL 3.3 core-profile context "
          "(OSMesaCreateContextAttribs returned NULL; libOSMesa must be Mesa's gallium build "
          "with llvmpipe, Debian package libosmesa6)");
  }
  ~OsMesaBackend() override {
    if (OSMesaGetCurrentContext() == context_) OSMesaMakeCurrent(nullptr, nullptr, 0, 0, 0);
    OSMesaDestroyContext(context_);
  }
  void MakeCurrent() override {
    if (OSMesaGetCurrentContext() == context_) return;
    // The drawable is a 1x1 dummy; all rendering goes to FBOs.
    if (!OSMesaMakeCurrent(context_, dummy_, GL_UNSIGNED_BYTE, 1, 1))
      throw RuntimeError("OSMesa: OSMesaMakeCurrent failed");
  }
  void* GetProc(const char* name) override {
    return reinterpret_cast<void*>(OSMesaGetProcAddress(name));
  }

 private:
  OSMesaContext context_ = nullptr;
  unsigned char dummy_[4] = {0, 0, 0, 0};
};

#if OANBV_HAVE_EGL_HEADERS
class EglBackend : public GlContext::Backend {
 public:
  EglBackend() {
    lib_ = dlopen("libEGL.so.1", RTLD_NOW | RTLD_LOCAL);
    if (!lib_)
      throw RuntimeError(std::string("EGL backend unavailable: cannot load libEGL.so.1 (") +
                         dlerror() + "); install libegl1 and libegl-mesa0, or use OANBV_GL=osmesa");
    get_proc_ = reinterpret_cast<PFNEGLGETPROCADDRESSPROC>(dlsym(lib_, "eglGetProcAddress"));
    if (!get_proc_) Fail("libEGL.so.1 has no eglGetProcAddress");
    Load(&initialize_, "eglInitialize");
    Load(&terminate_, "eglTerminate");
    Load(&bind_api_, "eglBindAPI");
    Load(&choose_config_, "eglChooseConfig");
    Load(&create_context_, "eglCreateContext");
    Load(&destroy_context_, "eglDestroyContext");
    Load(&make_current_, "eglMakeCurrent");
    Load(&get_current_context_, "eglGetCurrentContext");
    Load(&query_string_, "eglQueryString");
    Load(&get_error_, "eglGetError");
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display = nullptr;
    Load(&get_platform_display, "eglGetPlatformDisplayEXT");

    const char* client_ext = query_string_(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    if (!client_ext ||
        std::string(client_ext).find("EGL_MESA_platform_surfaceless") == std::string::npos)
      Fail("the EGL client does not offer EGL_MESA_platform_surfaceless");
    display_ = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (display_ == EGL_NO_DISPLAY) Fail("eglGetPlatformDisplayEXT(surfaceless) failed");
    EGLint major = 0, minor = 0;
    if (!initialize_(display_, &major, &minor)) Fail("eglInitialize failed");
    initialized_ = true;
    if (!bind_api_(EGL_OPENGL_API)) Fail("eglBindAPI(EGL_OPENGL_API) failed");
    const EGLint config_attribs[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig config = nullptr;
    EGLint n = 0;
    if (!choose_config_(display_, config_attribs, &config, 1, &n) || n < 1) {
      // Surfaceless software displays may expose no configs at all; a
      // context without one is fine for FBO-only rendering.
      const char* display_ext = query_string_(display_, EGL_EXTENSIONS);
      if (!display_ext ||
          std::string(display_ext).find("EGL_KHR_no_config_context") == std::string::npos)
        Fail("no EGL config supports desktop OpenGL and EGL_KHR_no_config_context is missing");
      config = EGL_NO_CONFIG_KHR;
    }
    const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION,
                                      3,
                                      EGL_CONTEXT_MINOR_VERSION,
                                      3,
                                      EGL_CONTEXT_OPENGL_PROFILE_MASK,
                                      EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                                      EGL_NONE};
    context_ = create_context_(display_, config, EGL_NO_CONTEXT, context_attribs);
    if (context_ == EGL_NO_CONTEXT) Fail("eglCreateContext(OpenGL 3.3 core) failed");
  }
  ~EglBackend() override {
    if (context_ != EGL_NO_CONTEXT) {
      make_current_(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
      destroy_context_(display_, context_);
    }
    if (initialized_) terminate_(display_);
    // libEGL stays loaded: Mesa registers atexit handlers inside it.
  }
  void MakeCurrent() override {
    if (get_current_context_() == context_) return;
    if (!make_current_(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_))
      Fail("eglMakeCurrent(surfaceless) failed");
  }
  void* GetProc(const char* name) override { return reinterpret_cast<void*>(get_proc_(name)); }

 private:
  template <typename F>
  void Load(F* f, const char* name) {
    *f = reinterpret_cast<F>(get_proc_(name));
    if (!*f) Fail(std::string("libEGL has no ") + name);
  }
  [[noreturn]] void Fail(const std::string& what) {
    std::ostringstream s;
    s << "EGL backend unavailable: " << what;
    if (get_error_) s << " (EGL error 0x" << std::hex << get_error_() << ")";
    s << "; use OANBV_GL=osmesa (the default)";
    if (initialized_) terminate_(display_);
    initialized_ = false;
    throw RuntimeError(s.str());
  }

  void* lib_ = nullptr;
  PFNEGLGETPROCADDRESSPROC get_proc_ = nullptr;
  PFNEGLINITIALIZEPROC initialize_ = nullptr;
  PFNEGLTERMINATEPROC terminate_ = nullptr;
  PFNEGLBINDAPIPROC bind_api_ = nullptr;
  PFNEGLCHOOSECONFIGPROC choose_config_ = nullptr;
  PFNEGLCREATECONTEXTPROC create_context_ = nullptr;
  PFNEGLDESTROYCONTEXTPROC destroy_context_ = nullptr;
  PFNEGLMAKECURRENTPROC make_current_ = nullptr;
  PFNEGLGETCURRENTCONTEXTPROC get_current_context_ = nullptr;
  PFNEGLQUERYSTRINGPROC query_string_ = nullptr;
  PFNEGLGETERRORPROC get_error_ = nullptr;
  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
  bool initialized_ = false;
};
#endif

std::unique_ptr<GlContext::Backend> MakeBackend(GlBackend backend) {
  if (backend == GlBackend::kOsMesa) return std::make_unique<OsMesaBackend>();
#if OANBV_HAVE_EGL_HEADERS
  return std::make_unique<EglBackend>();
#else
  throw RuntimeError(
      "EGL backend unavailable: oanbv was built without EGL headers (install libegl-dev and "
      "rebuild); use OANBV_GL=osmesa (the default)");
#endif
}

int ApplyLpNumThreads(int requested) {
  if (requested > 0) {
    setenv("LP_NUM_THREADS", std::to_string(requested).c_str(), 1);
    return requested;
  }
  if (const char* env = std::getenv("LP_NUM_THREADS"); env && *env) return std::atoi(env);
  const int n = std::max(1u, std::thread::hardware_concurrency());
  setenv("LP_NUM_THREADS", std::to_string(n).c_str(), 1);
  return n;
}

std::mutex& InstanceMutex() {
  static auto* m = new std::mutex();  // never destroyed, like the slot below
  return *m;
}
std::unique_ptr<GlContext>& InstanceSlot() {
  // Never destroyed: static objects elsewhere (cached renderers, scenes) may
  // still release GL objects during exit, after this slot's destructor
  // would have run; tearing the context down first crashed test processes
  // at exit now and then (seen as a SEGFAULT after "[  PASSED  ]"). The OS
  // frees it with the process.
  static auto* slot = new std::unique_ptr<GlContext>();
  return *slot;
}

}  // namespace

GlContext::GlContext(const GlContextOptions& options) : gl_(new internal::GlFunctions) {
  info_.backend = options.backend;
  info_.lp_num_threads = ApplyLpNumThreads(options.lp_num_threads);
  backend_ = MakeBackend(options.backend);
  backend_->MakeCurrent();
  std::string missing;
#define OANBV_GL_LOAD(name)                                                         \
  gl_->name = reinterpret_cast<decltype(gl_->name)>(backend_->GetProc("gl" #name)); \
  if (!gl_->name) missing += std::string(missing.empty() ? "" : ", ") + "gl" #name;
  OANBV_GL_FUNCTIONS(OANBV_GL_LOAD)
#undef OANBV_GL_LOAD
  if (!missing.empty())
    throw RuntimeError(std::string(ToString(options.backend)) +
                       ": the GL driver lacks required functions: " + missing);
  auto str = [this](GLenum e) {
    const auto* p = reinterpret_cast<const char*>(gl_->GetString(e));
    return std::string(p ? p : "");
  };
  info_.vendor = str(GL_VENDOR);
  info_.renderer = str(GL_RENDERER);
  info_.version = str(GL_VERSION);
  info_.glsl_version = str(GL_SHADING_LANGUAGE_VERSION);
  GLint major = 0, minor = 0;
  gl_->GetIntegerv(GL_MAJOR_VERSION, &major);
  gl_->GetIntegerv(GL_MINOR_VERSION, &minor);
  if (major * 10 + minor < 33)
    throw RuntimeError(std::string(ToString(options.backend)) + ": need OpenGL 3.3, driver gives " +
                       info_.version);
}

GlContext::~GlContext() = default;

GlContext& GlContext::Instance() {
  {
    std::lock_guard<std::mutex> lock(InstanceMutex());
    if (InstanceSlot()) return *InstanceSlot();
  }
  return Instance(GlContextOptions::FromEnvironment());
}

GlContext& GlContext::Instance(const GlContextOptions& options) {
  std::lock_guard<std::mutex> lock(InstanceMutex());
  auto& slot = InstanceSlot();
  if (slot) {
    if (slot->info_.backend != options.backend)
      throw InputError("GL context", "backend",
                       std::string("this process already runs the ") +
                           ToString(slot->info_.backend) + " backend; cannot switch to " +
                           ToString(options.backend));
    return *slot;
  }
  slot.reset(new GlContext(options));
  return *slot;
}

bool GlContext::Exists() {
  std::lock_guard<std::mutex> lock(InstanceMutex());
  return InstanceSlot() != nullptr;
}

void GlContext::MakeCurrent() { backend_->MakeCurrent(); }

GlContext::Scope::Scope(GlContext& context) : lock_(context.mutex_), context_(context) {
  context_.MakeCurrent();
}

}  // namespace oanbv::render
