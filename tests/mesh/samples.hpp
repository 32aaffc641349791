#pragma once
// Small meshes with known topology for the mesh tests.

#include <cmath>

#include "mesh/arrays.hpp"

namespace fusion::test {

/// A closed unit cube, 8 vertices, 12 outward-facing triangles, vertex colours from position.
inline mesh::Arrays cube() {
  mesh::Arrays m;
  for (int i = 0; i < 8; ++i) {
    float x = float(i & 1), y = float((i >> 1) & 1), z = float((i >> 2) & 1);
    m.positions.push_back({x, y, z});
    m.colors.push_back({x * 0.8f + 0.1f, y * 0.6f + 0.2f, z * 0.4f + 0.3f});
  }
  // Outward (counter-clockwise seen from outside).
  m.faces = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
             {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

/// Two triangles touching at one vertex only (a bowtie): vertex 0 is non-manifold.
inline mesh::Arrays bowtie() {
  mesh::Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {-1, 0, 0}, {-1, -1, 0}};
  m.faces = {{0, 1, 2}, {0, 3, 4}};
  return m;
}

/// Three triangles sharing the edge (0, 1): a non-manifold edge.
inline mesh::Arrays fin() {
  mesh::Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0.5f, 1, 0}, {0.5f, -1, 0}, {0.5f, 0, 1}};
  m.faces = {{0, 1, 2}, {1, 0, 3}, {0, 1, 4}};
  return m;
}

/// A Moebius strip of n quads (2n triangles): not orientable.
inline mesh::Arrays moebius(int n = 12) {
  mesh::Arrays m;
  for (int i = 0; i < n; ++i) {
    float t = 2 * 3.14159265f * float(i) / float(n);
    for (float s : {-0.3f, 0.3f}) {
      float r = 1 + s * std::cos(t / 2);
      m.positions.push_back({r * std::cos(t), r * std::sin(t), s * std::sin(t / 2)});
    }
  }
  for (int i = 0; i < n; ++i) {
    std::uint32_t a = 2 * i, b = 2 * i + 1;
    std::uint32_t c = 2 * ((i + 1) % n), d = c + 1;
    if (i == n - 1) std::swap(c, d);  // the half twist joins the strip's ends crosswise
    m.faces.push_back({a, c, b});
    m.faces.push_back({b, c, d});
  }
  return m;
}

}  // namespace fusion::test
