// Internal to render/: the GL entry points the renderer uses, loaded through
// the active backend's GetProcAddress (OSMesaGetProcAddress or
// eglGetProcAddress). Nothing outside render/*.cc includes this header, so GL
// headers never leak into public headers.
//
// Why a table instead of calling gl* directly: libOSMesa exports its own gl*
// symbols bound to OSMesa's dispatch. With the EGL backend those symbols
// would silently talk to no context; going through the backend's
// GetProcAddress makes every call reach the context that is current.
#pragma once

// Include this before any other GL header (glext.h is guarded: seen once
// without GL_GLEXT_PROTOTYPES, the declarations used by decltype are lost).
#if defined(__gl_h_) && !defined(GL_GLEXT_PROTOTYPES)
#error "include render/gl_functions.h before other GL headers"
#endif
#ifndef GL_GLEXT_PROTOTYPES
#define GL_GLEXT_PROTOTYPES 1  // only for decltype below; nothing links to them
#endif
#include <GL/gl.h>
#include <GL/glext.h>

namespace oanbv::render::internal {

// X(name) expands for every function glName we call.
// clang-format off
#define OANBV_GL_FUNCTIONS(X)                                                                 \
  X(GetError) X(GetString) X(GetIntegerv) X(Enable) X(Disable) X(Viewport) X(Finish)          \
  X(Flush) X(DepthFunc) X(DepthMask) X(BlendFunc) X(LineWidth) X(PixelStorei) X(ReadPixels)   \
  X(DrawArrays) X(MultiDrawArrays) X(DrawElements) X(GenBuffers) X(DeleteBuffers) X(BindBuffer) X(BufferData)    \
  X(BufferSubData) X(GenVertexArrays) X(DeleteVertexArrays) X(BindVertexArray)                \
  X(EnableVertexAttribArray) X(DisableVertexAttribArray) X(VertexAttribPointer)                \
  X(VertexAttrib1f) X(VertexAttrib4f) X(CreateShader) X(ShaderSource) X(CompileShader)        \
  X(GetShaderiv) X(GetShaderInfoLog) X(DeleteShader) X(CreateProgram) X(AttachShader)         \
  X(LinkProgram) X(GetProgramiv) X(GetProgramInfoLog) X(DeleteProgram) X(UseProgram)          \
  X(GetUniformLocation) X(Uniform1f) X(Uniform1i) X(Uniform1ui) X(Uniform2f) X(Uniform3f)     \
  X(Uniform4f) X(UniformMatrix4fv) X(GenFramebuffers) X(DeleteFramebuffers)                   \
  X(BindFramebuffer) X(FramebufferRenderbuffer) X(CheckFramebufferStatus)                     \
  X(GenRenderbuffers) X(DeleteRenderbuffers) X(BindRenderbuffer) X(RenderbufferStorage)       \
  X(DrawBuffers) X(ReadBuffer) X(ClearBufferfv) X(ClearBufferuiv)
// clang-format on

struct GlFunctions {
#define OANBV_GL_DECLARE(name) decltype(&::gl##name) name = nullptr;
  OANBV_GL_FUNCTIONS(OANBV_GL_DECLARE)
#undef OANBV_GL_DECLARE
};

}  // namespace oanbv::render::internal
