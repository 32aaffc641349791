#pragma once
// Analytic test meshes shared by the mesh and GPU fitting tests: icospheres, UV spheres, a torus,
// a bumpy (bunny-like) sphere, height-field grids, a lattice cube with face labels, deterministic
// Gaussian noise along normals, mean edge length.

#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <utility>
#include <vector>

#include "mesh/arrays.hpp"
#include "mesh/vec3.hpp"

namespace fusion::test {

using namespace mesh::vec;
using mesh::Arrays;
using mesh::Triangle;
using mesh::Vec3f;

// An icosahedron subdivided `level` times, on the sphere of `radius`; outward winding.
inline Arrays icosphere(int level, double radius) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<D3> p{{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (D3& v : p) v = scale(v, 1 / norm(v));
  std::vector<Triangle> f{{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                          {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                          {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                          {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
    auto midpoint = [&](std::uint32_t i, std::uint32_t j) {
      auto [it, fresh] = mid.try_emplace(std::minmax(i, j), static_cast<std::uint32_t>(p.size()));
      if (fresh) p.push_back(scale(add(p[i], p[j]), 1 / norm(add(p[i], p[j]))));
      return it->second;
    };
    std::vector<Triangle> g;
    for (const Triangle& t3 : f) {
      std::uint32_t a = midpoint(t3[0], t3[1]), b = midpoint(t3[1], t3[2]),
                    c = midpoint(t3[2], t3[0]);
      g.push_back({t3[0], a, c});
      g.push_back({t3[1], b, a});
      g.push_back({t3[2], c, b});
      g.push_back({a, b, c});
    }
    f = std::move(g);
  }
  Arrays m;
  for (const D3& u : p)
    m.positions.push_back({float(radius * u[0]), float(radius * u[1]), float(radius * u[2])});
  m.faces = std::move(f);
  return m;
}

// A latitude-longitude sphere of `radius` around `centre` with `segments` meridians and `rings`
// parallels (rings >= 1): its two poles have valence `segments`, every other vertex 6. Outward
// winding.
inline Arrays uv_sphere(int segments, int rings, double radius, D3 centre = {0, 0, 0}) {
  Arrays m;
  const double pi = std::acos(-1.0);
  auto put = [&](double theta, double phi) {
    m.positions.push_back({float(centre[0] + radius * std::sin(theta) * std::cos(phi)),
                           float(centre[1] + radius * std::sin(theta) * std::sin(phi)),
                           float(centre[2] + radius * std::cos(theta))});
  };
  put(0, 0);  // north pole: vertex 0
  for (int r = 1; r <= rings; ++r)
    for (int s = 0; s < segments; ++s)
      put(pi * r / (rings + 1), 2 * pi * (s + 0.5 * (r % 2)) / segments);
  put(pi, 0);  // south pole
  const auto south = static_cast<std::uint32_t>(m.positions.size() - 1);
  auto at = [&](int r, int s) {
    return static_cast<std::uint32_t>(1 + (r - 1) * segments + (s % segments));
  };
  for (int s = 0; s < segments; ++s) {
    m.faces.push_back({0, at(1, s), at(1, s + 1)});
    m.faces.push_back({south, at(rings, s + 1), at(rings, s)});
  }
  for (int r = 1; r < rings; ++r)
    for (int s = 0; s < segments; ++s) {
      // Rings alternate their half-segment offset, so the diagonals alternate too.
      if (r % 2) {
        m.faces.push_back({at(r, s), at(r + 1, s + 1), at(r, s + 1)});
        m.faces.push_back({at(r, s), at(r + 1, s), at(r + 1, s + 1)});
      } else {
        m.faces.push_back({at(r, s), at(r + 1, s), at(r, s + 1)});
        m.faces.push_back({at(r, s + 1), at(r + 1, s), at(r + 1, s + 1)});
      }
    }
  return m;
}

// A torus around the z axis: tube centre radius R, tube radius r, nu x nv vertices (u around the
// axis, v around the tube), two triangles per cell; outward winding.
inline Arrays torus(int nu, int nv, double R, double r) {
  Arrays m;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double u = 2 * std::acos(-1.0) * i / nu, v = 2 * std::acos(-1.0) * j / nv;
      m.positions.push_back({float((R + r * std::cos(v)) * std::cos(u)),
                             float((R + r * std::cos(v)) * std::sin(u)), float(r * std::sin(v))});
    }
  auto at = [&](int i, int j) { return static_cast<std::uint32_t>((i % nu) * nv + (j % nv)); };
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      m.faces.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.faces.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  return m;
}

// A bunny-like blob: the icosphere of `level` with its radius in direction d set to
// 1 + 0.45 d_x d_y + 0.1 sin(4 d_z) + 0.08 cos(3 d_x + 1) (lobes, a saddle, varying curvature).
inline Arrays bumpy_sphere(int level) {
  Arrays m = icosphere(level, 1.0);
  for (Vec3f& p : m.positions) {
    const D3 d = scale(to_d(p), 1 / norm(to_d(p)));
    const double r =
        1 + 0.45 * d[0] * d[1] + 0.1 * std::sin(4 * d[2]) + 0.08 * std::cos(3 * d[0] + 1);
    p = {float(r * d[0]), float(r * d[1]), float(r * d[2])};
  }
  return m;
}

// n x n vertices with unit spacing, z = height(x, y), two triangles per cell (same diagonal).
template <typename Height>
Arrays grid(int n, const Height& height, double spacing = 1.0) {
  Arrays m;
  const double c = 0.5 * (n - 1);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = (i - c) * spacing, y = (j - c) * spacing;
      m.positions.push_back({float(x), float(y), float(height(x, y))});
    }
  for (int j = 0; j + 1 < n; ++j)
    for (int i = 0; i + 1 < n; ++i) {
      std::uint32_t v = j * n + i;
      m.faces.push_back({v, v + 1, v + n + 1});
      m.faces.push_back({v, v + n + 1, v + n});
    }
  return m;
}
inline Arrays flat_grid(int n) {
  return grid(n, [](double, double) { return 0.0; });
}

// The unit cube's surface, n x n cells per side, outward winding; face_label[f] = 2 axis + (1 for
// the positive side), lattice[v] = the vertex's integer coordinates.
struct Cube {
  Arrays mesh;
  std::vector<int> face_label;
  std::vector<std::array<int, 3>> lattice;
  int n = 0;
};
inline Cube cube(int n) {
  Cube c;
  c.n = n;
  std::map<std::array<int, 3>, std::uint32_t> index;
  auto vertex = [&](std::array<int, 3> l) {
    auto [it, fresh] = index.try_emplace(l, static_cast<std::uint32_t>(c.lattice.size()));
    if (fresh) {
      c.lattice.push_back(l);
      c.mesh.positions.push_back({float(l[0]) / n, float(l[1]) / n, float(l[2]) / n});
    }
    return it->second;
  };
  for (int axis = 0; axis < 3; ++axis)
    for (int positive = 0; positive < 2; ++positive) {
      const int b = (axis + 1) % 3, cc = (axis + 2) % 3;
      for (int v = 0; v < n; ++v)
        for (int u = 0; u < n; ++u) {
          auto at = [&](int du, int dv) {
            std::array<int, 3> l{};
            l[axis] = positive ? n : 0;
            l[b] = u + du;
            l[cc] = v + dv;
            return vertex(l);
          };
          std::uint32_t p00 = at(0, 0), p10 = at(1, 0), p11 = at(1, 1), p01 = at(0, 1);
          if (positive) {
            c.mesh.faces.push_back({p00, p10, p11});
            c.mesh.faces.push_back({p00, p11, p01});
          } else {
            c.mesh.faces.push_back({p00, p11, p10});
            c.mesh.faces.push_back({p00, p01, p11});
          }
          c.face_label.push_back(2 * axis + positive);
          c.face_label.push_back(2 * axis + positive);
        }
    }
  return c;
}

constexpr double kShapesPi = 3.14159265358979323846;

// Deterministic standard normal deviates (Box-Muller over mt19937, whose output is specified).
class Gauss {
 public:
  explicit Gauss(std::uint32_t seed) : rng_(seed) {}
  double operator()() {
    const double u1 = (double(rng_()) + 1.0) / 4294967297.0, u2 = double(rng_()) / 4294967296.0;
    return std::sqrt(-2 * std::log(u1)) * std::cos(2 * kShapesPi * u2);
  }

 private:
  std::mt19937 rng_;
};

// Mean length of the mesh's (undirected) edges.
inline double mean_edge(const Arrays& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, double> edges;
  for (const Triangle& f : m.faces)
    for (int k = 0; k < 3; ++k)
      edges[std::minmax(f[k], f[(k + 1) % 3])] =
          std::sqrt(dist2(to_d(m.positions[f[k]]), to_d(m.positions[f[(k + 1) % 3]])));
  double s = 0;
  for (const auto& e : edges) s += e.second;
  return s / edges.size();
}

// Moves every vertex by sigma N(0, 1) along normals[v].
inline void add_noise(Arrays& m, const std::vector<std::array<float, 3>>& normals, double sigma,
                      std::uint32_t seed) {
  Gauss g(seed);
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    const double d = sigma * g();
    for (int k = 0; k < 3; ++k) m.positions[v][k] += float(d * normals[v][k]);
  }
}

}  // namespace fusion::test
