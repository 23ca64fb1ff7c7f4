// Deterministic geometry made by code for the render tests and benchmarks.
#pragma once

#include <cmath>
#include <random>

#include "core/geometry/point_cloud.h"
#include "render/renderer.h"

namespace oanbv::test {

// A UV sphere (stacks x slices quads, 2 triangles each) of `radius` m at
// `centre_in_world`, coloured by height when `colored`.
inline render::TriangleMesh MakeSphere(const Eigen::Vector3f& centre_in_world, float radius,
                                       int stacks, int slices, bool colored = true) {
  render::TriangleMesh mesh;
  for (int i = 0; i <= stacks; ++i) {
    const float theta = static_cast<float>(M_PI) * i / stacks;
    for (int j = 0; j < slices; ++j) {
      const float phi = 2.f * static_cast<float>(M_PI) * j / slices;
      mesh.vertices.push_back(centre_in_world +
                              radius * Eigen::Vector3f(std::sin(theta) * std::cos(phi),
                                                       std::sin(theta) * std::sin(phi),
                                                       std::cos(theta)));
      if (colored)
        mesh.vertex_colors.push_back({static_cast<uint8_t>(255 * i / stacks), 120,
                                      static_cast<uint8_t>(255 - 255 * i / stacks)});
    }
  }
  for (int i = 0; i < stacks; ++i)
    for (int j = 0; j < slices; ++j) {
      const int a = i * slices + j, b = i * slices + (j + 1) % slices;
      const int c = a + slices, d = b + slices;
      mesh.triangles.emplace_back(a, c, b);
      mesh.triangles.emplace_back(b, c, d);
    }
  return mesh;
}

// A quad (two triangles) with corners o, o + e1, o + e1 + e2, o + e2.
inline render::TriangleMesh MakeQuad(const Eigen::Vector3f& o, const Eigen::Vector3f& e1,
                                     const Eigen::Vector3f& e2) {
  render::TriangleMesh mesh;
  mesh.vertices = {o, o + e1, o + e1 + e2, o + e2};
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  return mesh;
}

// A grid of points sampling the rectangle o + s e1 + t e2, s, t in [0, 1],
// with `n1` x `n2` samples, coloured in a checker pattern.
inline Cloud::Ptr MakeGridCloud(const Eigen::Vector3f& o, const Eigen::Vector3f& e1,
                                const Eigen::Vector3f& e2, int n1, int n2) {
  Cloud::Ptr cloud(new Cloud);
  cloud->reserve(static_cast<size_t>(n1) * n2);
  for (int i = 0; i < n1; ++i)
    for (int j = 0; j < n2; ++j) {
      const Eigen::Vector3f p = o + e1 * (i / float(n1 - 1)) + e2 * (j / float(n2 - 1));
      PointT q;
      q.x = p.x();
      q.y = p.y();
      q.z = p.z();
      const bool dark = ((i / 16) + (j / 16)) % 2;
      q.r = dark ? 60 : 220;
      q.g = dark ? 90 : 200;
      q.b = dark ? 60 : 160;
      cloud->push_back(q);
    }
  return cloud;
}

}  // namespace oanbv::test
