#include "render/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "core/geometry/error.h"
#include "render/gl_functions.h"

namespace oanbv::render {
namespace {

using internal::GlFunctions;

// One program draws every primitive kind: gl_PointSize is ignored for
// triangles and lines, lighting is a uniform switch. Fewer programs means
// fewer llvmpipe JIT compiles and no program switches per object.
constexpr const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_pos_in_world;
layout(location = 1) in vec3 a_normal_in_world;
layout(location = 2) in vec4 a_color;
layout(location = 3) in float a_flag;
uniform mat4 u_cam_from_world;
uniform mat4 u_clip_from_cam;
uniform vec4 u_flag_color;
uniform float u_point_size_scale;  // 2 * radius * fx, px m
uniform vec2 u_point_size_range;   // px
out vec3 v_pos_in_cam;
out vec3 v_normal_in_cam;
out vec3 v_color;
void main() {
  vec4 p = u_cam_from_world * vec4(a_pos_in_world, 1.0);
  v_pos_in_cam = p.xyz;
  v_normal_in_cam = mat3(u_cam_from_world) * a_normal_in_world;
  v_color = a_flag > 0.5 ? u_flag_color.rgb : a_color.rgb;
  // +1 px: squares exactly one sample spacing wide leave 1-px cracks where
  // rasterisation rounds both neighbours away from the shared edge.
  gl_PointSize = clamp(u_point_size_scale / max(p.z, 1e-4) + 1.0, u_point_size_range.x,
                       u_point_size_range.y);
  gl_Position = u_clip_from_cam * p;
}
)";

constexpr const char* kFragmentShader = R"(#version 330 core
in vec3 v_pos_in_cam;
in vec3 v_normal_in_cam;
in vec3 v_color;
uniform float u_lighting;
uniform float u_ambient;
uniform uint u_instance_id;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_depth_m;
layout(location = 2) out uint o_instance_id;
void main() {
  vec3 c = v_color;
  if (u_lighting > 0.5) {
    // Headlight at the camera centre, two-sided.
    float nl = length(v_normal_in_cam);
    float lambert = nl > 0.0 ? abs(dot(v_normal_in_cam / nl, normalize(-v_pos_in_cam))) : 1.0;
    c *= u_ambient + (1.0 - u_ambient) * lambert;
  }
  o_color = vec4(c, 1.0);
  o_depth_m = v_pos_in_cam.z;
  o_instance_id = u_instance_id;
}
)";

enum Attrib : GLuint { kPos = 0, kNormal = 1, kColor = 2, kFlag = 3 };

void CheckGl(const GlFunctions& gl, const char* what) {
  const GLenum e = gl.GetError();
  if (e != GL_NO_ERROR) {
    std::ostringstream s;
    s << "OpenGL error 0x" << std::hex << e << " during " << what;
    throw RuntimeError(s.str());
  }
}

GLuint Compile(const GlFunctions& gl, GLenum type, const char* source) {
  const GLuint shader = gl.CreateShader(type);
  gl.ShaderSource(shader, 1, &source, nullptr);
  gl.CompileShader(shader);
  GLint ok = 0;
  gl.GetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048] = {0};
    gl.GetShaderInfoLog(shader, sizeof(log), nullptr, log);
    gl.DeleteShader(shader);
    throw RuntimeError(std::string("renderer shader does not compile: ") + log);
  }
  return shader;
}

std::array<float, 4> ToFloat(Color c) { return {c.r / 255.f, c.g / 255.f, c.b / 255.f, 1.f}; }

bool Finite(const Eigen::Vector3f& v) { return v.allFinite(); }

}  // namespace

// ---------------------------------------------------------------------------
// Helpers building line sets.

LineSet FrustumLines(const PinholeCamera& camera, const Rigid3d& world_from_camera, double depth,
                     Color color) {
  LineSet lines;
  const Eigen::Vector3d o = world_from_camera.translation();
  const double u0 = -0.5, v0 = -0.5, u1 = camera.width - 0.5, v1 = camera.height - 0.5;
  const Eigen::Vector2d corners[4] = {{u0, v0}, {u1, v0}, {u1, v1}, {u0, v1}};
  Eigen::Vector3f far[4];
  for (int i = 0; i < 4; ++i)
    far[i] = (world_from_camera * camera.Unproject(corners[i], depth)).cast<float>();
  for (int i = 0; i < 4; ++i) {
    lines.segments.push_back({o.cast<float>(), far[i], color});
    lines.segments.push_back({far[i], far[(i + 1) % 4], color});
  }
  return lines;
}

LineSet AxesLines(const Rigid3d& world_from_frame, double length) {
  LineSet lines;
  const Eigen::Vector3f o = world_from_frame.translation().cast<float>();
  const Color colors[3] = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}};
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d tip = world_from_frame * (Eigen::Vector3d::Unit(i) * length);
    lines.segments.push_back({o, tip.cast<float>(), colors[i]});
  }
  return lines;
}

// ---------------------------------------------------------------------------
// RenderScene

struct RenderScene::Object {
  enum class Kind { kMesh, kCloud, kLines } kind = Kind::kMesh;
  GLuint vao = 0;
  GLuint buffers[4] = {0, 0, 0, 0};  // kind-specific
  GLsizei count = 0;                 // indices (mesh) or vertices
  size_t num_vertices = 0;
  bool visible = true;
  bool has_vertex_colors = false;
  Color color;
  Color flag_color;
  bool lighting = false;
  uint16_t instance_id = 0;
  // Points, sorted into spatial chunks so views cull what they cannot see.
  struct Chunk {
    GLint first = 0;
    GLsizei count = 0;
    Eigen::Vector3f lo, hi;  // bounds in world, m
  };
  std::vector<Chunk> chunks;
  double point_radius = 0;
  double min_point_px = 1, max_point_px = 1;
  float line_width = 1;
};

RenderScene::RenderScene(GlContext& context) : context_(context) {}

RenderScene::~RenderScene() {
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  for (auto& o : objects_) {
    gl.DeleteBuffers(4, o->buffers);
    gl.DeleteVertexArrays(1, &o->vao);
  }
}

int RenderScene::num_objects() const { return static_cast<int>(objects_.size()); }

const RenderScene::Object& RenderScene::object(int index) const {
  if (index < 0 || index >= num_objects())
    throw InputError("render scene", "object",
                     "no object " + std::to_string(index) + " (scene has " +
                         std::to_string(num_objects()) + ")");
  return *objects_[index];
}
RenderScene::Object& RenderScene::object(int index) {
  return const_cast<Object&>(static_cast<const RenderScene*>(this)->object(index));
}

uint16_t RenderScene::instance_id(int index) const { return object(index).instance_id; }

int RenderScene::AddMesh(const TriangleMesh& mesh, const MeshStyle& style) {
  const size_t n = mesh.vertices.size();
  if (n == 0 || mesh.triangles.empty())
    throw InputError("mesh", n == 0 ? "vertices" : "triangles",
                     "empty mesh (" + std::to_string(n) + " vertices, " +
                         std::to_string(mesh.triangles.size()) + " triangles); nothing to draw");
  for (size_t i = 0; i < n; ++i)
    if (!Finite(mesh.vertices[i]))
      throw InputError("mesh", "vertices",
                       "vertex " + std::to_string(i) + " is NaN or Inf; meshes must be finite");
  for (size_t t = 0; t < mesh.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k)
      if (mesh.triangles[t][k] < 0 || static_cast<size_t>(mesh.triangles[t][k]) >= n)
        throw InputError("mesh", "triangles",
                         "triangle " + std::to_string(t) + " uses vertex " +
                             std::to_string(mesh.triangles[t][k]) + ", mesh has " +
                             std::to_string(n));
  if (!mesh.vertex_colors.empty() && mesh.vertex_colors.size() != n)
    throw InputError("mesh", "vertex_colors",
                     "expected " + std::to_string(n) + " colours (one per vertex), got " +
                         std::to_string(mesh.vertex_colors.size()));

  // Area-weighted vertex normals (the cross product's length is twice the area).
  std::vector<Eigen::Vector3f> pos_normal(2 * n, Eigen::Vector3f::Zero());
  for (size_t i = 0; i < n; ++i) pos_normal[2 * i] = mesh.vertices[i];
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3f fn = (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                                   .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    for (int k = 0; k < 3; ++k) pos_normal[2 * t[k] + 1] += fn;
  }
  for (size_t i = 0; i < n; ++i) {
    auto& nrm = pos_normal[2 * i + 1];
    const float len = nrm.norm();
    nrm = len > 0 ? Eigen::Vector3f(nrm / len) : Eigen::Vector3f::Zero();
  }

  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  auto o = std::make_unique<Object>();
  o->kind = Object::Kind::kMesh;
  o->num_vertices = n;
  o->count = static_cast<GLsizei>(3 * mesh.triangles.size());
  o->color = style.color;
  o->flag_color = style.flag_color;
  o->lighting = style.lighting;
  o->has_vertex_colors = !mesh.vertex_colors.empty();
  o->instance_id = style.instance_id ? style.instance_id : static_cast<uint16_t>(num_objects() + 1);
  gl.GenVertexArrays(1, &o->vao);
  gl.GenBuffers(4, o->buffers);
  gl.BindVertexArray(o->vao);
  // buffers: 0 = position+normal, 1 = colour, 2 = flags, 3 = indices.
  gl.BindBuffer(GL_ARRAY_BUFFER, o->buffers[0]);
  gl.BufferData(GL_ARRAY_BUFFER, pos_normal.size() * sizeof(Eigen::Vector3f), pos_normal.data(),
                GL_STATIC_DRAW);
  gl.EnableVertexAttribArray(kPos);
  gl.VertexAttribPointer(kPos, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), nullptr);
  gl.EnableVertexAttribArray(kNormal);
  gl.VertexAttribPointer(kNormal, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float),
                         reinterpret_cast<void*>(3 * sizeof(float)));
  if (o->has_vertex_colors) {
    gl.BindBuffer(GL_ARRAY_BUFFER, o->buffers[1]);
    gl.BufferData(GL_ARRAY_BUFFER, n * sizeof(Color), mesh.vertex_colors.data(), GL_STATIC_DRAW);
    gl.EnableVertexAttribArray(kColor);
    gl.VertexAttribPointer(kColor, 3, GL_UNSIGNED_BYTE, GL_TRUE, sizeof(Color), nullptr);
  }
  std::vector<uint8_t> zeros(n, 0);
  gl.BindBuffer(GL_ARRAY_BUFFER, o->buffers[2]);
  gl.BufferData(GL_ARRAY_BUFFER, n, zeros.data(), GL_DYNAMIC_DRAW);
  gl.EnableVertexAttribArray(kFlag);
  gl.VertexAttribPointer(kFlag, 1, GL_UNSIGNED_BYTE, GL_FALSE, 1, nullptr);
  gl.BindBuffer(GL_ELEMENT_ARRAY_BUFFER, o->buffers[3]);
  gl.BufferData(GL_ELEMENT_ARRAY_BUFFER, mesh.triangles.size() * sizeof(Eigen::Vector3i),
                mesh.triangles.data(), GL_STATIC_DRAW);
  gl.BindVertexArray(0);
  CheckGl(gl, "mesh upload");
  objects_.push_back(std::move(o));
  return num_objects() - 1;
}

int RenderScene::AddCloud(const Cloud& cloud, const CloudStyle& style) {
  if (!(style.point_radius > 0) || !std::isfinite(style.point_radius) ||
      !(style.min_point_px >= 1) || !(style.max_point_px >= style.min_point_px))
    throw InputError("cloud style", "point_radius",
                     "need point_radius > 0 and 1 <= min_point_px <= max_point_px");
  // Interleaved x, y, z (float) + r, g, b, pad (uint8): 16 bytes per point.
  struct Vertex {
    float x, y, z;
    uint8_t r, g, b, a;
  };
  std::vector<Vertex> vertices;
  vertices.reserve(cloud.size());
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  Eigen::Vector3f hi = -lo;
  for (const auto& p : cloud.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      ++dropped_points_;
      continue;
    }
    vertices.push_back({p.x, p.y, p.z, p.r, p.g, p.b, 255});
    lo = lo.cwiseMin(p.getVector3fMap());
    hi = hi.cwiseMax(p.getVector3fMap());
  }
  // Sort points into a coarse grid (at most kCells per axis, cells no
  // smaller than 0.25 m) so each render can skip chunks outside the view:
  // llvmpipe shades every submitted vertex on the calling thread, so
  // culling is the main saving for large clouds seen in part.
  std::vector<Object::Chunk> chunks;
  if (!vertices.empty()) {
    constexpr int kCells = 32;
    const Eigen::Vector3f extent = hi - lo;
    const float cell = std::max(0.25f, extent.maxCoeff() / kCells);
    auto key = [&](const Vertex& v) {
      const auto c = [&](float x, float l) {
        return std::min(kCells * 4 - 1, static_cast<int>((x - l) / cell));
      };
      return (c(v.x, lo.x()) * (kCells * 4) + c(v.y, lo.y())) * (kCells * 4) + c(v.z, lo.z());
    };
    std::vector<std::pair<int, uint32_t>> order(vertices.size());
    for (size_t i = 0; i < vertices.size(); ++i) order[i] = {key(vertices[i]), uint32_t(i)};
    std::sort(order.begin(), order.end());
    std::vector<Vertex> sorted(vertices.size());
    for (size_t i = 0; i < order.size(); ++i) {
      const Vertex& v = vertices[order[i].second];
      sorted[i] = v;
      const Eigen::Vector3f x(v.x, v.y, v.z);
      if (i == 0 || order[i].first != order[i - 1].first) {
        chunks.push_back({static_cast<GLint>(i), 0, x, x});
      }
      Object::Chunk& ch = chunks.back();
      ++ch.count;
      ch.lo = ch.lo.cwiseMin(x);
      ch.hi = ch.hi.cwiseMax(x);
    }
    vertices.swap(sorted);
  }
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  auto o = std::make_unique<Object>();
  o->kind = Object::Kind::kCloud;
  o->num_vertices = vertices.size();
  o->count = static_cast<GLsizei>(vertices.size());
  o->color = style.color;
  o->has_vertex_colors = style.use_point_colors;
  o->chunks = std::move(chunks);
  o->point_radius = style.point_radius;
  o->min_point_px = style.min_point_px;
  o->max_point_px = style.max_point_px;
  o->instance_id = style.instance_id ? style.instance_id : static_cast<uint16_t>(num_objects() + 1);
  gl.GenVertexArrays(1, &o->vao);
  gl.GenBuffers(1, o->buffers);
  gl.BindVertexArray(o->vao);
  gl.BindBuffer(GL_ARRAY_BUFFER, o->buffers[0]);
  gl.BufferData(GL_ARRAY_BUFFER, vertices.size() * sizeof(Vertex), vertices.data(), GL_STATIC_DRAW);
  gl.EnableVertexAttribArray(kPos);
  gl.VertexAttribPointer(kPos, 3, GL_FLOAT, GL_FALSE, sizeof(Vertex), nullptr);
  if (o->has_vertex_colors) {
    gl.EnableVertexAttribArray(kColor);
    gl.VertexAttribPointer(kColor, 3, GL_UNSIGNED_BYTE, GL_TRUE, sizeof(Vertex),
                           reinterpret_cast<void*>(offsetof(Vertex, r)));
  }
  gl.BindVertexArray(0);
  CheckGl(gl, "cloud upload");
  objects_.push_back(std::move(o));
  return num_objects() - 1;
}

int RenderScene::AddLines(const LineSet& lines, const LineStyle& style) {
  if (!(style.width_px > 0) || !std::isfinite(style.width_px))
    throw InputError("line style", "width_px", "must be > 0");
  struct Vertex {
    Eigen::Vector3f p;
    Color c;
    uint8_t pad;
  };
  std::vector<Vertex> vertices;
  vertices.reserve(2 * lines.segments.size());
  for (size_t i = 0; i < lines.segments.size(); ++i) {
    const auto& s = lines.segments[i];
    if (!Finite(s.a) || !Finite(s.b))
      throw InputError("lines", "segments",
                       "segment " + std::to_string(i) + " has a NaN or Inf endpoint");
    vertices.push_back({s.a, s.color, 0});
    vertices.push_back({s.b, s.color, 0});
  }
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  auto o = std::make_unique<Object>();
  o->kind = Object::Kind::kLines;
  o->num_vertices = vertices.size();
  o->count = static_cast<GLsizei>(vertices.size());
  o->has_vertex_colors = true;
  o->line_width = style.width_px;
  o->instance_id = style.instance_id ? style.instance_id : static_cast<uint16_t>(num_objects() + 1);
  gl.GenVertexArrays(1, &o->vao);
  gl.GenBuffers(1, o->buffers);
  gl.BindVertexArray(o->vao);
  gl.BindBuffer(GL_ARRAY_BUFFER, o->buffers[0]);
  gl.BufferData(GL_ARRAY_BUFFER, vertices.size() * sizeof(Vertex), vertices.data(), GL_STATIC_DRAW);
  gl.EnableVertexAttribArray(kPos);
  gl.VertexAttribPointer(kPos, 3, GL_FLOAT, GL_FALSE, sizeof(Vertex), nullptr);
  gl.EnableVertexAttribArray(kColor);
  gl.VertexAttribPointer(kColor, 3, GL_UNSIGNED_BYTE, GL_TRUE, sizeof(Vertex),
                         reinterpret_cast<void*>(offsetof(Vertex, c)));
  gl.BindVertexArray(0);
  CheckGl(gl, "line upload");
  objects_.push_back(std::move(o));
  return num_objects() - 1;
}

void RenderScene::SetVertexFlags(int index, const std::vector<uint8_t>& flags) {
  Object& o = object(index);
  if (o.kind != Object::Kind::kMesh)
    throw InputError("render scene", "object", "vertex flags apply to meshes only");
  if (!flags.empty() && flags.size() != o.num_vertices)
    throw InputError("render scene", "flags",
                     "expected " + std::to_string(o.num_vertices) + " vertex flags, got " +
                         std::to_string(flags.size()));
  std::vector<uint8_t> data(o.num_vertices, 0);
  for (size_t i = 0; i < flags.size(); ++i) data[i] = flags[i] ? 1 : 0;
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  gl.BindBuffer(GL_ARRAY_BUFFER, o.buffers[2]);
  gl.BufferSubData(GL_ARRAY_BUFFER, 0, data.size(), data.data());
  gl.BindBuffer(GL_ARRAY_BUFFER, 0);
  CheckGl(gl, "vertex flag upload");
}

void RenderScene::SetVisible(int index, bool visible) { object(index).visible = visible; }

void RenderScene::SetColor(int index, Color color) { object(index).color = color; }

// ---------------------------------------------------------------------------
// Renderer

bool RenderOptions::IsValid(std::string* error) const {
  std::ostringstream s;
  if (!std::isfinite(near_m) || !std::isfinite(far_m) || !(near_m > 0) || !(far_m > near_m))
    s << "need 0 < near_m < far_m, finite (got near_m=" << near_m << ", far_m=" << far_m << ")";
  else if (!(ambient >= 0 && ambient <= 1))
    s << "ambient must be in [0, 1] (got " << ambient << ")";
  else
    return true;
  if (error) *error = s.str();
  return false;
}

Eigen::Matrix4d ClipFromCamera(const PinholeCamera& camera, double n, double f) {
  const double w = camera.width, h = camera.height;
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  // ndc_x = 2 (u + 0.5) / w - 1 with u = fx x / z + cx; clip = ndc * z.
  m(0, 0) = 2.0 * camera.fx / w;
  m(0, 2) = 2.0 * (camera.cx + 0.5) / w - 1.0;
  // Image rows go down and GL window rows up; mapping v straight to window y
  // makes GL's first row in memory image row 0, so no flip on read-back.
  m(1, 1) = 2.0 * camera.fy / h;
  m(1, 2) = 2.0 * (camera.cy + 0.5) / h - 1.0;
  m(2, 2) = (f + n) / (f - n);
  m(2, 3) = -2.0 * f * n / (f - n);
  m(3, 2) = 1.0;
  return m;
}

namespace {

// True when the box lies entirely outside one side of the view frustum
// (widened by `margin_px` for point sprites): conservative, never culls
// anything that could touch the image.
bool OutsideFrustum(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi,
                    const PinholeCamera& camera, const Eigen::Matrix4f& cam_from_world,
                    float near_m, float margin_px) {
  const float u0 = -0.5f - margin_px, u1 = camera.width - 0.5f + margin_px;
  const float v0 = -0.5f - margin_px, v1 = camera.height - 0.5f + margin_px;
  const float fx = static_cast<float>(camera.fx), fy = static_cast<float>(camera.fy);
  const float cx = static_cast<float>(camera.cx), cy = static_cast<float>(camera.cy);
  int out_near = 0, out_l = 0, out_r = 0, out_t = 0, out_b = 0;
  for (int k = 0; k < 8; ++k) {
    const Eigen::Vector4f x_in_world(k & 1 ? hi.x() : lo.x(), k & 2 ? hi.y() : lo.y(),
                                     k & 4 ? hi.z() : lo.z(), 1.f);
    const Eigen::Vector4f x = cam_from_world * x_in_world;
    // u = fx x / z + cx < u0  <=>  fx x < (u0 - cx) z (for z > 0; the near
    // test handles z <= near, and for z <= 0 these tests are skipped).
    if (x.z() < near_m) {
      ++out_near;
      continue;
    }
    out_l += fx * x.x() < (u0 - cx) * x.z();
    out_r += fx * x.x() > (u1 - cx) * x.z();
    out_t += fy * x.y() < (v0 - cy) * x.z();
    out_b += fy * x.y() > (v1 - cy) * x.z();
  }
  if (out_near == 8) return true;
  if (out_near > 0) return false;  // straddles the near plane: keep
  return out_l == 8 || out_r == 8 || out_t == 8 || out_b == 8;
}

void DrawVisibleChunks(const GlFunctions& gl, const RenderScene::Object& o,
                       const PinholeCamera& camera, const Rigid3d& cam_from_world, double near_m) {
  const Eigen::Matrix4f cam_from_world_f = cam_from_world.matrix().cast<float>();
  const float margin_px = static_cast<float>(0.5 * o.max_point_px + 1.0);
  // Visible chunks front to back (nearest box centre first): llvmpipe tests
  // depth before shading, so points hidden behind nearer ones cost less.
  thread_local std::vector<std::pair<float, int>> visible;
  thread_local std::vector<GLint> firsts;
  thread_local std::vector<GLsizei> counts;
  visible.clear();
  firsts.clear();
  counts.clear();
  for (size_t i = 0; i < o.chunks.size(); ++i) {
    const auto& ch = o.chunks[i];
    if (OutsideFrustum(ch.lo, ch.hi, camera, cam_from_world_f, static_cast<float>(near_m),
                       margin_px))
      continue;
    const Eigen::Vector3f c = 0.5f * (ch.lo + ch.hi);
    const float z =
        (cam_from_world_f.topLeftCorner<3, 3>() * c + cam_from_world_f.topRightCorner<3, 1>()).z();
    visible.emplace_back(z, static_cast<int>(i));
  }
  std::sort(visible.begin(), visible.end());
  for (const auto& [z, i] : visible) {
    const auto& ch = o.chunks[i];
    if (!firsts.empty() && firsts.back() + counts.back() == ch.first) {
      counts.back() += ch.count;  // contiguous with the previous range
    } else {
      firsts.push_back(ch.first);
      counts.push_back(ch.count);
    }
  }
  if (!firsts.empty())
    gl.MultiDrawArrays(GL_POINTS, firsts.data(), counts.data(),
                       static_cast<GLsizei>(firsts.size()));
}

}  // namespace

struct Renderer::Impl {
  GLuint program = 0;
  GLint u_cam_from_world = -1, u_clip_from_cam = -1, u_flag_color = -1, u_point_size_scale = -1,
        u_point_size_range = -1, u_lighting = -1, u_ambient = -1, u_instance_id = -1;
  GLuint fbo = 0;
  GLuint rbo[4] = {0, 0, 0, 0};  // colour RGBA8, depth R32F, ids R16UI, z-buffer
  int fbo_width = 0, fbo_height = 0;
  GLint max_size = 0;
};

Renderer::Renderer(GlContext& context) : context_(context), impl_(new Impl) {
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  const GLuint vs = Compile(gl, GL_VERTEX_SHADER, kVertexShader);
  const GLuint fs = Compile(gl, GL_FRAGMENT_SHADER, kFragmentShader);
  impl_->program = gl.CreateProgram();
  gl.AttachShader(impl_->program, vs);
  gl.AttachShader(impl_->program, fs);
  gl.LinkProgram(impl_->program);
  gl.DeleteShader(vs);
  gl.DeleteShader(fs);
  GLint ok = 0;
  gl.GetProgramiv(impl_->program, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048] = {0};
    gl.GetProgramInfoLog(impl_->program, sizeof(log), nullptr, log);
    gl.DeleteProgram(impl_->program);
    throw RuntimeError(std::string("renderer program does not link: ") + log);
  }
  auto loc = [&](const char* name) { return gl.GetUniformLocation(impl_->program, name); };
  impl_->u_cam_from_world = loc("u_cam_from_world");
  impl_->u_clip_from_cam = loc("u_clip_from_cam");
  impl_->u_flag_color = loc("u_flag_color");
  impl_->u_point_size_scale = loc("u_point_size_scale");
  impl_->u_point_size_range = loc("u_point_size_range");
  impl_->u_lighting = loc("u_lighting");
  impl_->u_ambient = loc("u_ambient");
  impl_->u_instance_id = loc("u_instance_id");
  gl.GetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &impl_->max_size);
  CheckGl(gl, "renderer setup");
}

Renderer::~Renderer() {
  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  if (impl_->fbo) {
    gl.DeleteFramebuffers(1, &impl_->fbo);
    gl.DeleteRenderbuffers(4, impl_->rbo);
  }
  gl.DeleteProgram(impl_->program);
}

RenderResult Renderer::Render(const RenderScene& scene, const PinholeCamera& camera,
                              const Rigid3d& cam_from_world, const RenderOptions& options) {
  RenderResult out;
  Render(scene, camera, cam_from_world, options, &out);
  return out;
}

void Renderer::Render(const RenderScene& scene, const PinholeCamera& camera,
                      const Rigid3d& cam_from_world, const RenderOptions& options,
                      RenderResult* out) {
  std::string error;
  if (!camera.IsValid(&error)) throw InputError("camera", "K", error);
  if (camera.width > impl_->max_size || camera.height > impl_->max_size)
    throw InputError("camera", "size",
                     "image " + std::to_string(camera.width) + "x" + std::to_string(camera.height) +
                         " exceeds the GL limit of " + std::to_string(impl_->max_size) + " px");
  if (!IsValidRigid(cam_from_world.matrix(), &error)) throw InputError("cam_from_world", "", error);
  if (!options.IsValid(&error)) throw InputError("render options", "", error);
  if (&scene.context_ != &context_)
    throw InputError("render scene", "", "scene belongs to another GL context");

  GlContext::Scope scope(context_);
  const auto& gl = scope.gl();
  Impl& im = *impl_;
  const int w = camera.width, h = camera.height;

  // 1. Framebuffer of the requested size (reused while the size holds).
  if (im.fbo == 0 || im.fbo_width != w || im.fbo_height != h) {
    if (im.fbo == 0) {
      gl.GenFramebuffers(1, &im.fbo);
      gl.GenRenderbuffers(4, im.rbo);
    }
    gl.BindFramebuffer(GL_FRAMEBUFFER, im.fbo);
    const GLenum formats[4] = {GL_RGBA8, GL_R32F, GL_R16UI, GL_DEPTH_COMPONENT32F};
    const GLenum attachments[4] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2,
                                   GL_DEPTH_ATTACHMENT};
    for (int i = 0; i < 4; ++i) {
      gl.BindRenderbuffer(GL_RENDERBUFFER, im.rbo[i]);
      gl.RenderbufferStorage(GL_RENDERBUFFER, formats[i], w, h);
      gl.FramebufferRenderbuffer(GL_FRAMEBUFFER, attachments[i], GL_RENDERBUFFER, im.rbo[i]);
    }
    const GLenum status = gl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    if (status != GL_FRAMEBUFFER_COMPLETE) {
      std::ostringstream s;
      s << "renderer framebuffer " << w << "x" << h << " incomplete (status 0x" << std::hex
        << status << ")";
      throw RuntimeError(s.str());
    }
    im.fbo_width = w;
    im.fbo_height = h;
  }
  gl.BindFramebuffer(GL_FRAMEBUFFER, im.fbo);
  const GLenum draw_buffers[3] = {
      options.want_rgb ? GLenum(GL_COLOR_ATTACHMENT0) : GLenum(GL_NONE),
      options.want_depth ? GLenum(GL_COLOR_ATTACHMENT1) : GLenum(GL_NONE),
      options.want_ids ? GLenum(GL_COLOR_ATTACHMENT2) : GLenum(GL_NONE)};
  gl.DrawBuffers(3, draw_buffers);
  gl.Viewport(0, 0, w, h);

  // 2. Clear: background colour, depth 0 (no data), id 0, z-buffer far.
  const std::array<float, 4> bg = ToFloat(options.background);
  const float zero[4] = {0, 0, 0, 0};
  const GLuint zero_id[4] = {0, 0, 0, 0};
  const float one = 1.0f;
  gl.Enable(GL_DEPTH_TEST);
  gl.DepthFunc(GL_LESS);
  gl.DepthMask(GL_TRUE);
  gl.Disable(GL_BLEND);
  gl.Enable(GL_PROGRAM_POINT_SIZE);
  gl.ClearBufferfv(GL_COLOR, 0, bg.data());
  gl.ClearBufferfv(GL_COLOR, 1, zero);
  gl.ClearBufferuiv(GL_COLOR, 2, zero_id);
  gl.ClearBufferfv(GL_DEPTH, 0, &one);

  // 3. Draw every visible object with the one program.
  gl.UseProgram(im.program);
  const Eigen::Matrix4f cam_from_world_f = cam_from_world.matrix().cast<float>();
  const Eigen::Matrix4f clip_from_cam_f =
      ClipFromCamera(camera, options.near_m, options.far_m).cast<float>();
  // Eigen is column-major, as GL expects with transpose = GL_FALSE.
  gl.UniformMatrix4fv(im.u_cam_from_world, 1, GL_FALSE, cam_from_world_f.data());
  gl.UniformMatrix4fv(im.u_clip_from_cam, 1, GL_FALSE, clip_from_cam_f.data());
  gl.Uniform1f(im.u_ambient, static_cast<float>(options.ambient));
  // Meshes first, then clouds, then lines: surfaces drawn early let the
  // depth test reject hidden points before they are shaded.
  std::vector<const RenderScene::Object*> order;
  for (auto kind : {RenderScene::Object::Kind::kMesh, RenderScene::Object::Kind::kCloud,
                    RenderScene::Object::Kind::kLines})
    for (const auto& op : scene.objects_)
      if (op->kind == kind) order.push_back(op.get());
  for (const RenderScene::Object* op : order) {
    const RenderScene::Object& o = *op;
    if (!o.visible || o.count == 0) continue;
    gl.BindVertexArray(o.vao);
    if (!o.has_vertex_colors) {
      const auto c = ToFloat(o.color);
      gl.VertexAttrib4f(kColor, c[0], c[1], c[2], 1.f);
    }
    gl.Uniform1ui(im.u_instance_id, o.instance_id);
    gl.Uniform1f(im.u_lighting, o.lighting ? 1.f : 0.f);
    switch (o.kind) {
      case RenderScene::Object::Kind::kMesh: {
        const auto fc = ToFloat(o.flag_color);
        gl.Uniform4f(im.u_flag_color, fc[0], fc[1], fc[2], 1.f);
        gl.DrawElements(GL_TRIANGLES, o.count, GL_UNSIGNED_INT, nullptr);
        break;
      }
      case RenderScene::Object::Kind::kCloud:
        gl.VertexAttrib1f(kFlag, 0.f);
        gl.VertexAttrib4f(kNormal, 0.f, 0.f, 0.f, 0.f);
        gl.Uniform1f(im.u_point_size_scale,
                     static_cast<float>(2.0 * o.point_radius * std::max(camera.fx, camera.fy)));
        gl.Uniform2f(im.u_point_size_range, static_cast<float>(o.min_point_px),
                     static_cast<float>(o.max_point_px));
        DrawVisibleChunks(gl, o, camera, cam_from_world, options.near_m);
        break;
      case RenderScene::Object::Kind::kLines:
        gl.VertexAttrib1f(kFlag, 0.f);
        gl.LineWidth(o.line_width);
        gl.GetError();  // a width the driver refuses falls back to 1 px
        gl.DrawArrays(GL_LINES, 0, o.count);
        break;
    }
  }
  gl.BindVertexArray(0);
  CheckGl(gl, "render");

  // 4. Read back. Rows come out bottom-up in GL terms, which the projection
  // made equal to image rows top-down.
  gl.PixelStorei(GL_PACK_ALIGNMENT, 1);
  for (cv::Mat* m : {&out->rgb, &out->depth_m, &out->ids})
    if (!m->empty() && !m->isContinuous()) m->release();  // ReadPixels needs packed rows
  if (options.want_rgb) {
    out->rgb.create(h, w, CV_8UC3);
    gl.ReadBuffer(GL_COLOR_ATTACHMENT0);
    gl.ReadPixels(0, 0, w, h, GL_BGR, GL_UNSIGNED_BYTE, out->rgb.data);
  } else {
    out->rgb.release();
  }
  if (options.want_depth) {
    out->depth_m.create(h, w, CV_32FC1);
    gl.ReadBuffer(GL_COLOR_ATTACHMENT1);
    gl.ReadPixels(0, 0, w, h, GL_RED, GL_FLOAT, out->depth_m.data);
  } else {
    out->depth_m.release();
  }
  if (options.want_ids) {
    out->ids.create(h, w, CV_16UC1);
    gl.ReadBuffer(GL_COLOR_ATTACHMENT2);
    gl.ReadPixels(0, 0, w, h, GL_RED_INTEGER, GL_UNSIGNED_SHORT, out->ids.data);
  } else {
    out->ids.release();
  }
  gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
  CheckGl(gl, "read-back");
}

}  // namespace oanbv::render
