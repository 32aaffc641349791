#pragma once
// Coloured grids and colour helpers shared by the equalization tests: HSI intensity, a grey
// grid, the unit square lit from one side, bitwise colour comparison.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "mesh/arrays.hpp"

namespace fusion::test {

using mesh::Arrays;
using mesh::Vec3f;

inline constexpr double kTwoPi = 2 * 3.14159265358979323846;

inline double intensity(const Vec3f& c) {
  return (static_cast<double>(c[0]) + c[1] + c[2]) / 3.0;
}

// A regular grid of nx x ny vertices over [x0, x0 + w] x [0, h], two triangles per cell, grey.
inline Arrays grid(int nx, int ny, double w, double h, double x0 = 0) {
  Arrays m;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i)
      m.positions.push_back(
          {static_cast<float>(x0 + w * i / (nx - 1)), static_cast<float>(h * j / (ny - 1)), 0.0f});
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const std::uint32_t a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
      m.faces.push_back({a, b, d});
      m.faces.push_back({a, d, c});
    }
  m.colors.assign(m.positions.size(), Vec3f{0.5f, 0.5f, 0.5f});
  return m;
}

// The unit square as a 101 x 101 grid with a smooth texture (two periods each way, albedo
// 0.25 .. 0.95) under light falling from 1 on the right to 0.12 on the left, in a warm tint.
inline Arrays lit_grid(int n = 101) {
  Arrays m = grid(n, n, 1, 1);
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    const double x = m.positions[v][0], y = m.positions[v][1];
    const double albedo = 0.6 + 0.35 * std::sin(2 * kTwoPi * x) * std::sin(2 * kTwoPi * y);
    const double light = 0.12 + 0.88 * x;
    const double k = albedo * light;
    m.colors[v] = {static_cast<float>(k), static_cast<float>(0.8 * k), static_cast<float>(0.6 * k)};
  }
  return m;
}

inline bool same_colours(const Arrays& a, const Arrays& b) {
  return a.colors.size() == b.colors.size() &&
         std::memcmp(a.colors.data(), b.colors.data(), a.colors.size() * sizeof(Vec3f)) == 0;
}

}  // namespace fusion::test
