// Butterfly subdivision against hand-computed stencils (8-point, 4-point, reflected tails, the
// Zorin-Schroeder-Sweldens rules), analytic truth (planes, the unit sphere, linear colours), the
// topological invariants of a four-way split, and OpenMesh's ModifiedButterflyT as an independent
// oracle for the positions.

#include "mesh/subdivide.hpp"

#include <gtest/gtest.h>

#include <OpenMesh/Tools/Subdivider/Uniform/ModifiedButterFlyT.hh>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "mesh/check.hpp"
#include "mesh/metrics.hpp"
#include "mesh/model.hpp"
#include "mesh/vec3.hpp"
#include "tests/mesh/samples.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;

constexpr double kPi = 3.14159265358979323846;

// Deterministic pseudo-random value in [-1, 1] for an integer key.
double noise(std::uint32_t k) {
  std::uint32_t x = k * 2654435761u + 12345u;
  x ^= x >> 13;
  x *= 0x5bd1e995u;
  x ^= x >> 15;
  return double(x % 20001u) / 10000.0 - 1.0;
}

Vec3f f3(const D3& p) {
  return {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2])};
}

// A regular icosahedron inscribed in the unit sphere, faces counter-clockwise from outside.
Arrays icosahedron() {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<D3> unit{{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                       {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  Arrays m;
  for (const D3& v : unit) m.positions.push_back(f3(scale(v, 1 / norm(v))));
  m.faces = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
             {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
             {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  return m;
}

// Ring r_0..r_K-1 on the unit circle at z = 0, apexes top = K (z = 1) and bottom = K + 1 (z = -1):
// apex valence K, ring valence 4. Closed, outward.
Arrays bipyramid(std::uint32_t K) {
  Arrays m;
  for (std::uint32_t i = 0; i < K; ++i) {
    double a = 2 * kPi * i / K;
    m.positions.push_back(f3({std::cos(a), std::sin(a), 0}));
  }
  m.positions.push_back({0, 0, 1});
  m.positions.push_back({0, 0, -1});
  for (std::uint32_t i = 0; i < K; ++i) {
    m.faces.push_back({i, (i + 1) % K, K});
    m.faces.push_back({(i + 1) % K, i, K + 1});
  }
  return m;
}

// nx x ny vertices at (x, y, z(x, y)), vertex y * nx + x; every cell split along the same diagonal,
// so interior vertices have valence 6.
Arrays grid(std::uint32_t nx, std::uint32_t ny, double bump) {
  Arrays m;
  for (std::uint32_t y = 0; y < ny; ++y)
    for (std::uint32_t x = 0; x < nx; ++x)
      m.positions.push_back(f3({double(x), double(y), bump * noise(y * nx + x)}));
  for (std::uint32_t y = 0; y + 1 < ny; ++y)
    for (std::uint32_t x = 0; x + 1 < nx; ++x) {
      std::uint32_t a = y * nx + x;
      m.faces.push_back({a, a + 1, a + nx + 1});
      m.faces.push_back({a, a + nx + 1, a + nx});
    }
  return m;
}

// Planar disks in z = 0, one per centre valence K = 3..12: a centre, a ring of K vertices at
// radius 0.1 and a boundary ring of M = K + 3 + K % 4 vertices at radius 0.2, the annulus zipped
// by angle, so that the inner ring's valences vary too. All within [-1, 1]^2.
Arrays planar_disks() {
  Arrays m;
  for (std::uint32_t K = 3; K <= 12; ++K) {
    const std::uint32_t M = K + 3 + K % 4, i0 = K - 3;
    const double cx = double(i0 % 4) * 0.5 - 0.75, cy = double(i0 / 4) * 0.5 - 0.5;
    const auto c = static_cast<std::uint32_t>(m.positions.size());
    m.positions.push_back(f3({cx, cy, 0}));
    for (std::uint32_t i = 0; i < K; ++i) {
      double a = 2 * kPi * i / K;
      m.positions.push_back(f3({cx + 0.1 * std::cos(a), cy + 0.1 * std::sin(a), 0}));
    }
    const double offset = kPi / M * 0.5;
    for (std::uint32_t j = 0; j < M; ++j) {
      double a = 2 * kPi * j / M + offset;
      m.positions.push_back(f3({cx + 0.2 * std::cos(a), cy + 0.2 * std::sin(a), 0}));
    }
    auto inner = [&](std::uint32_t i) { return c + 1 + i % K; };
    auto outer = [&](std::uint32_t j) { return c + 1 + K + j % M; };
    for (std::uint32_t i = 0; i < K; ++i) m.faces.push_back({c, inner(i), inner(i + 1)});
    std::uint32_t i = 0, j = 0;
    while (i < K || j < M) {
      double next_inner = 2 * kPi * (i + 1) / K, next_outer = 2 * kPi * (j + 1) / M + offset;
      if (j == M || (i < K && next_inner <= next_outer)) {
        m.faces.push_back({inner(i), outer(j), inner(i + 1)});
        ++i;
      } else {
        m.faces.push_back({inner(i), outer(j), outer(j + 1)});
        ++j;
      }
    }
  }
  return m;
}

D3 pos(const Arrays& m, std::uint32_t v) {
  return to_d(m.positions[v]);
}

// The new vertex of the input edge (a, b): found through the documented output layout.
std::uint32_t new_vertex(const Arrays& in, const Arrays& out, std::uint32_t a, std::uint32_t b) {
  for (std::size_t f = 0; f < in.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t u = in.faces[f][k], w = in.faces[f][(k + 1) % 3];
      if ((u == a && w == b) || (u == b && w == a)) return out.faces[4 * f + 3][k];
    }
  ADD_FAILURE() << "no edge (" << a << ", " << b << ")";
  return 0;
}

// Distinct neighbours of each vertex, and whether every edge at it has two faces.
struct Valences {
  std::vector<std::size_t> valence;
  std::vector<bool> interior;
};
Valences valences(const Arrays& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> edges;
  for (const Triangle& f : m.faces)
    for (int k = 0; k < 3; ++k) ++edges[std::minmax(f[k], f[(k + 1) % 3])];
  Valences r{std::vector<std::size_t>(m.positions.size(), 0),
             std::vector<bool>(m.positions.size(), true)};
  for (const auto& [e, n] : edges)
    for (std::uint32_t v : {e.first, e.second}) {
      ++r.valence[v];
      if (n != 2) r.interior[v] = false;
    }
  return r;
}

double signed_volume(const Arrays& m) {
  double v = 0;
  for (const Triangle& f : m.faces) v += dot(pos(m, f[0]), cross(pos(m, f[1]), pos(m, f[2]))) / 6;
  return v;
}

void expect_throws_with(const Arrays& m, const SubdivisionOptions& o, const std::string& part) {
  try {
    butterfly_subdivide(m, o);
    ADD_FAILURE() << "no exception, expected one mentioning \"" << part << "\"";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
  }
}

SubdivisionOptions with(int iterations, double omega = 1.0 / 16) {
  SubdivisionOptions o;
  o.iterations = iterations;
  o.omega = omega;
  return o;
}

TEST(ButterflySubdivide, VertexWeightsAreTheTablesAndSumToOne) {
  EXPECT_EQ(butterfly_vertex_weights(3), (std::vector<double>{5.0 / 12, -1.0 / 12, -1.0 / 12}));
  EXPECT_EQ(butterfly_vertex_weights(4), (std::vector<double>{3.0 / 8, 0, -1.0 / 8, 0}));
  std::vector<double> s5 = butterfly_vertex_weights(5);
  ASSERT_EQ(s5.size(), 5u);
  EXPECT_NEAR(s5[0], (0.25 + 1 + 0.5) / 5, 1e-15);
  EXPECT_NEAR(s5[1], (0.25 + std::cos(2 * kPi / 5) + 0.5 * std::cos(4 * kPi / 5)) / 5, 1e-15);
  for (int K : {3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 30, 31, 64, 1000}) {
    std::vector<double> s = butterfly_vertex_weights(K);
    ASSERT_EQ(s.size(), std::size_t(K));
    double sum = 0.75;
    for (double w : s) sum += w;
    EXPECT_NEAR(sum, 1.0, 1e-12) << "K = " << K;
    for (int j = 1; j < K; ++j) EXPECT_NEAR(s[j], s[K - j], 1e-14) << "K = " << K;
  }
  EXPECT_THROW(butterfly_vertex_weights(2), std::invalid_argument);
  EXPECT_THROW(butterfly_vertex_weights(0), std::invalid_argument);
  EXPECT_THROW(butterfly_vertex_weights(-5), std::invalid_argument);
}

TEST(ButterflySubdivide, ZeroIterationsReturnTheInputUnchanged) {
  Arrays m = test::cube();
  m.normals = vertex_normals(m);
  SubdivisionReport r;
  Arrays out = butterfly_subdivide(m, with(0), &r);
  EXPECT_EQ(out.positions, m.positions);
  EXPECT_EQ(out.faces, m.faces);
  EXPECT_EQ(out.colors, m.colors);
  EXPECT_EQ(out.normals, m.normals);
  EXPECT_EQ(r.vertices_before, 8u);
  EXPECT_EQ(r.vertices_after, 8u);
  EXPECT_EQ(r.faces_after, 12u);
  EXPECT_EQ(r.edges_before, 18u);
  EXPECT_EQ(r.iterations, 0);
}

TEST(ButterflySubdivide, ClosedMeshesSplitIntoFourAndStayClosedManifold) {
  for (const Arrays& in : {test::cube(), icosahedron(), bipyramid(7), bipyramid(3)}) {
    const CheckReport before = check(in);
    for (int n : {1, 2}) {
      SubdivisionReport r;
      Arrays out = butterfly_subdivide(in, with(n), &r);
      // V' = V + E, E' = 2E + 3F, F' = 4F per level.
      std::size_t v = before.vertices, e = before.edges, f = before.faces;
      for (int i = 0; i < n; ++i) v += e, e = 2 * e + 3 * f, f *= 4;
      EXPECT_EQ(out.positions.size(), v);
      EXPECT_EQ(out.faces.size(), f);
      EXPECT_EQ(r.vertices_after, v);
      EXPECT_EQ(r.faces_after, f);
      EXPECT_EQ(r.edges_before, before.edges);
      EXPECT_EQ(r.boundary_edges, 0u);
      const CheckReport after = check(out);
      EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
      EXPECT_TRUE(after.closed());
      EXPECT_EQ(after.edges, e);
      EXPECT_EQ(after.components, 1u);
      EXPECT_EQ(after.unreferenced_vertices, 0u);
      EXPECT_EQ(long(after.vertices) - long(after.edges) + long(after.faces), 2);
      EXPECT_GT(signed_volume(out), 0.5 * signed_volume(in));  // still outward
      // The input's vertices, bit for bit, first; colours too.
      for (std::size_t i = 0; i < in.positions.size(); ++i) {
        EXPECT_EQ(out.positions[i], in.positions[i]);
        if (in.has_colors()) {
          EXPECT_EQ(out.colors[i], in.colors[i]);
        }
      }
      EXPECT_EQ(out.colors.size(), in.has_colors() ? v : 0u);
      EXPECT_TRUE(out.normals.empty());
      // One level's layout: child k of face f starts at corner k.
      if (n == 1) {
        for (std::size_t fi = 0; fi < in.faces.size(); ++fi)
          for (int k = 0; k < 3; ++k) EXPECT_EQ(out.faces[4 * fi + k][0], in.faces[fi][k]);
      }
    }
  }
}

TEST(ButterflySubdivide, UnreferencedVerticesAreKeptAndGetNothingNew) {
  Arrays m = test::cube();
  m.positions.push_back({5, 5, 5});
  m.colors.push_back({0.1f, 0.2f, 0.3f});
  SubdivisionReport r;
  const Arrays out = butterfly_subdivide(m, with(2), &r);
  EXPECT_EQ(out.positions.size(), 9u + 18u + 72u);  // E: 18 -> 2 * 18 + 3 * 12
  EXPECT_EQ(out.positions[8], m.positions[8]);
  EXPECT_EQ(out.colors[8], m.colors[8]);
  EXPECT_EQ(
      r.extraordinary_vertices, check(test::cube()).vertices - [] {
        const Valences v = valences(test::cube());
        return std::size_t(std::count(v.valence.begin(), v.valence.end(), 6u));
      }());
  for (const Triangle& f : out.faces)
    for (std::uint32_t v : f) EXPECT_NE(v, 8u);
}

TEST(ButterflySubdivide, ReportCountsExtraordinaryVerticesAndBoundaryEdges) {
  const Arrays disks = planar_disks();
  const Valences val = valences(disks);
  std::size_t extraordinary = 0;
  for (std::size_t v = 0; v < disks.positions.size(); ++v)
    extraordinary += val.interior[v] && val.valence[v] != 6;
  SubdivisionReport r;
  butterfly_subdivide(disks, with(1), &r);
  EXPECT_EQ(r.extraordinary_vertices, extraordinary);
  EXPECT_EQ(r.boundary_edges, check(disks).boundary_edges);
  EXPECT_GT(r.boundary_edges, 100u);

  butterfly_subdivide(icosahedron(), with(1), &r);
  EXPECT_EQ(r.extraordinary_vertices, 12u);
  butterfly_subdivide(grid(6, 5, 0.1), with(1), &r);
  EXPECT_EQ(r.extraordinary_vertices, 0u);  // every interior vertex has valence 6
  EXPECT_EQ(r.boundary_edges, 2u * 5 + 2u * 4);
}

TEST(ButterflySubdivide, OmegaZeroGivesExactMidpoints) {
  for (const Arrays& in : {icosahedron(), planar_disks(), grid(7, 6, 0.3), bipyramid(9)}) {
    Arrays out = butterfly_subdivide(in, with(1, 0.0));
    for (std::size_t f = 0; f < in.faces.size(); ++f)
      for (int k = 0; k < 3; ++k) {
        D3 a = pos(in, in.faces[f][k]), b = pos(in, in.faces[f][(k + 1) % 3]);
        EXPECT_EQ(out.positions[out.faces[4 * f + 3][k]], f3(scale(add(a, b), 0.5)));
      }
  }
}

TEST(ButterflySubdivide, RegularPatchMatchesTheHandComputedEightPointRule) {
  const std::uint32_t nx = 9, ny = 8;
  const Arrays in = grid(nx, ny, 0.4);
  auto id = [&](std::uint32_t x, std::uint32_t y) { return y * nx + x; };
  for (double omega : {1.0 / 16, 0.1}) {
    const Arrays out = butterfly_subdivide(in, with(1, omega));
    int checked = 0;
    for (std::uint32_t y = 2; y + 2 < ny; ++y)
      for (std::uint32_t x = 2; x + 3 < nx; ++x) {
        // Horizontal edge (x, y)-(x+1, y): wings (x+1, y+1) and (x, y-1); tails (x, y+1),
        // (x+2, y+1), (x-1, y-1), (x+1, y-1) (the lattice's neighbours are the 4-connected ones
        // and the diagonal (1, 1)).
        const D3 a1 = pos(in, id(x, y)), a2 = pos(in, id(x + 1, y));
        const D3 b = add(pos(in, id(x + 1, y + 1)), pos(in, id(x, y - 1)));
        const D3 c = add(add(pos(in, id(x, y + 1)), pos(in, id(x + 2, y + 1))),
                         add(pos(in, id(x - 1, y - 1)), pos(in, id(x + 1, y - 1))));
        D3 expected = add(scale(add(a1, a2), 0.5), add(scale(b, 2 * omega), scale(c, -omega)));
        if (omega == 1.0 / 16) {
          D3 classic = add(scale(add(a1, a2), 0.5), add(scale(b, 1.0 / 8), scale(c, -1.0 / 16)));
          EXPECT_NEAR(norm(sub(classic, expected)), 0, 1e-15);
        }
        const D3 got = pos(out, new_vertex(in, out, id(x, y), id(x + 1, y)));
        EXPECT_NEAR(norm(sub(got, expected)), 0, 1e-6) << x << ", " << y;
        // The z's are noise, so this is far from the midpoint.
        if (omega == 0.1) {
          EXPECT_GT(std::abs(got[2] - 0.5 * (a1[2] + a2[2])), 1e-4);
        }
        ++checked;
      }
    EXPECT_EQ(checked, 16);
  }
}

TEST(ButterflySubdivide, IcosahedronEndsCloserToTheSphereThanMidpointSubdivision) {
  auto radial_error = [](const Arrays& m) {
    double mean = 0, max = 0;
    for (const Vec3f& p : m.positions) {
      double e = std::abs(norm(to_d(p)) - 1);
      mean += e;
      max = std::max(max, e);
    }
    return std::pair{mean / double(m.positions.size()), max};
  };
  const Arrays in = icosahedron();
  const auto [bf_mean, bf_max] = radial_error(butterfly_subdivide(in, with(2)));
  const auto [mid_mean, mid_max] = radial_error(butterfly_subdivide(in, with(2, 0.0)));
  // Midpoints of the flat faces: the face centres' region sits ~0.2 inside the sphere.
  EXPECT_GT(mid_max, 0.15);
  EXPECT_LT(bf_mean, 0.5 * mid_mean) << bf_mean << " vs " << mid_mean;
  EXPECT_LT(bf_max, 0.5 * mid_max) << bf_max << " vs " << mid_max;
  std::printf(
      "icosahedron, 2 levels: |r - 1| mean %.4f max %.4f (butterfly), %.4f %.4f (midpoint)\n",
      bf_mean, bf_max, mid_mean, mid_max);
}

TEST(ButterflySubdivide, PlanarMeshWithValencesThreeToTwelveStaysOnItsPlane) {
  const Arrays flat = planar_disks();
  const Valences val = valences(flat);
  std::set<std::size_t> interior_valences;
  for (std::size_t v = 0; v < flat.positions.size(); ++v)
    if (val.interior[v]) interior_valences.insert(val.valence[v]);
  for (std::size_t K = 3; K <= 12; ++K) EXPECT_TRUE(interior_valences.count(K)) << K;

  for (double omega : {1.0 / 16, 0.125}) {
    Arrays out = butterfly_subdivide(flat, with(2, omega));
    for (const Vec3f& p : out.positions) ASSERT_EQ(p[2], 0.0f);
    // And in-plane it must do something: new vertices leave the edges' midpoints.
    Arrays one = butterfly_subdivide(flat, with(1, omega));
    double moved = 0;
    for (std::size_t f = 0; f < flat.faces.size(); ++f)
      for (int k = 0; k < 3; ++k) {
        D3 mid =
            scale(add(pos(flat, flat.faces[f][k]), pos(flat, flat.faces[f][(k + 1) % 3])), 0.5);
        moved = std::max(moved, norm(sub(pos(one, one.faces[4 * f + 3][k]), mid)));
      }
    EXPECT_GT(moved, 1e-3);
  }

  // The same on a tilted plane: n . x = d for a unit n.
  const D3 n = scale(D3{1, 2, 3}, 1 / std::sqrt(14.0));
  const D3 u = scale(cross(n, D3{0, 0, 1}), 1 / norm(cross(n, D3{0, 0, 1})));
  const D3 w = cross(n, u);
  const double d = 0.25;
  Arrays tilted = flat;
  for (Vec3f& p : tilted.positions) p = f3(add(scale(n, d), add(scale(u, p[0]), scale(w, p[1]))));
  Arrays out = butterfly_subdivide(tilted, with(2));
  double worst = 0;
  for (const Vec3f& p : out.positions) worst = std::max(worst, std::abs(dot(n, to_d(p)) - d));
  EXPECT_LT(worst, 1e-6);
}

TEST(ButterflySubdivide, OpenGridBoundaryFollowsTheFourPointRule) {
  const std::uint32_t nx = 7, ny = 5;
  const Arrays in = grid(nx, ny, 0.5);
  // The boundary loop in order.
  std::vector<std::uint32_t> loop;
  for (std::uint32_t x = 0; x < nx; ++x) loop.push_back(x);
  for (std::uint32_t y = 1; y < ny; ++y) loop.push_back(y * nx + nx - 1);
  for (std::uint32_t x = nx - 1; x-- > 0;) loop.push_back((ny - 1) * nx + x);
  for (std::uint32_t y = ny - 1; y-- > 1;) loop.push_back(y * nx);
  ASSERT_EQ(loop.size(), 2u * (nx - 1) + 2u * (ny - 1));
  for (double omega : {1.0 / 16, 0.0, 0.125}) {
    SubdivisionReport r;
    const Arrays out = butterfly_subdivide(in, with(1, omega), &r);
    EXPECT_EQ(r.boundary_edges, loop.size());
    const std::size_t L = loop.size();
    for (std::size_t i = 0; i < L; ++i) {
      const D3 p0 = pos(in, loop[(i + L - 1) % L]), a1 = pos(in, loop[i]),
               a2 = pos(in, loop[(i + 1) % L]), p3 = pos(in, loop[(i + 2) % L]);
      const D3 expected = add(scale(add(a1, a2), 0.5 + omega), scale(add(p0, p3), -omega));
      const D3 got = pos(out, new_vertex(in, out, loop[i], loop[(i + 1) % L]));
      EXPECT_NEAR(norm(sub(got, expected)), 0, 1e-6) << "boundary edge " << i;
    }
    const CheckReport after = check(out);
    EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
    EXPECT_EQ(after.boundary_edges, 2 * L);
  }
}

TEST(ButterflySubdivide, SingleTriangle) {
  Arrays tri;
  tri.positions = {{0, 0, 0}, {1, 0, 0.5f}, {0.2f, 1, -0.25f}};
  tri.faces = {{0, 1, 2}};
  const Arrays out = butterfly_subdivide(tri, with(1));
  ASSERT_EQ(out.positions.size(), 6u);
  ASSERT_EQ(out.faces.size(), 4u);
  // Each edge's boundary neighbours on both sides are the third corner c.
  for (int k = 0; k < 3; ++k) {
    const D3 a = pos(tri, k), b = pos(tri, (k + 1) % 3), c = pos(tri, (k + 2) % 3);
    const D3 expected = add(scale(add(a, b), 9.0 / 16), scale(c, -1.0 / 8));
    EXPECT_NEAR(norm(sub(pos(out, out.faces[3][k]), expected)), 0, 1e-7);
  }
  SubdivisionReport r;
  const Arrays three = butterfly_subdivide(tri, with(3), &r);
  EXPECT_EQ(three.positions.size(), 45u);  // 3 -> 6 -> 15 -> 45
  EXPECT_EQ(three.faces.size(), 64u);
  EXPECT_EQ(r.boundary_edges, 3u);
  for (const Vec3f& p : three.positions)
    for (float c : p) EXPECT_TRUE(std::isfinite(c));
  const CheckReport after = check(three);
  EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
  EXPECT_EQ(after.boundary_edges, 24u);
}

TEST(ButterflySubdivide, StripUsesReflectedTailsOnItsInteriorEdges) {
  // Bottom b_i = 2i at (i, 0), top t_i = 2i + 1 at (i, 1), z from noise; quads split b_i-t_i+1.
  const std::uint32_t n = 6;
  Arrays strip;
  for (std::uint32_t i = 0; i <= n; ++i) {
    strip.positions.push_back(f3({double(i), 0, 0.3 * noise(2 * i)}));
    strip.positions.push_back(f3({double(i), 1, 0.3 * noise(2 * i + 1)}));
  }
  auto b = [](std::uint32_t i) { return 2 * i; };
  auto t = [](std::uint32_t i) { return 2 * i + 1; };
  for (std::uint32_t i = 0; i < n; ++i) {
    strip.faces.push_back({b(i), b(i + 1), t(i + 1)});
    strip.faces.push_back({b(i), t(i + 1), t(i)});
  }
  const double w = 1.0 / 16;
  const Arrays out = butterfly_subdivide(strip, with(1, w));
  for (std::uint32_t i = 1; i + 2 <= n; ++i) {
    // Diagonal (b_i, t_i+1), both ends on the boundary: the 8-point rule with wings b_i+1, t_i.
    // Its tails: across (b_i, b_i+1) and (t_i+1, t_i), boundary edges, reflected; across
    // (b_i+1, t_i+1) t_i+2; across (t_i, b_i) b_i-1.
    auto P = [&](std::uint32_t v) { return pos(strip, v); };
    const D3 c1 = sub(add(P(b(i)), P(b(i + 1))), P(t(i + 1)));
    const D3 c2 = sub(add(P(t(i + 1)), P(t(i))), P(b(i)));
    const D3 tails = add(add(c1, c2), add(P(t(i + 2)), P(b(i - 1))));
    const D3 expected = add(scale(add(P(b(i)), P(t(i + 1))), 0.5),
                            add(scale(add(P(b(i + 1)), P(t(i))), 2 * w), scale(tails, -w)));
    const D3 got = pos(out, new_vertex(strip, out, b(i), t(i + 1)));
    EXPECT_NEAR(norm(sub(got, expected)), 0, 1e-6) << i;
    EXPECT_GT(std::abs(got[2] - 0.5 * (P(b(i))[2] + P(t(i + 1))[2])), 1e-4);
  }
  // The bottom boundary follows the 4-point rule.
  for (std::uint32_t i = 1; i + 2 <= n; ++i) {
    const D3 expected = add(scale(add(pos(strip, b(i)), pos(strip, b(i + 1))), 9.0 / 16),
                            scale(add(pos(strip, b(i - 1)), pos(strip, b(i + 2))), -1.0 / 16));
    EXPECT_NEAR(norm(sub(pos(out, new_vertex(strip, out, b(i), b(i + 1))), expected)), 0, 1e-6);
  }
  const Arrays two = butterfly_subdivide(strip, with(2));
  const CheckReport after = check(two);
  EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
  EXPECT_EQ(after.faces, 16u * strip.faces.size());
  EXPECT_EQ(after.components, 1u);
}

TEST(ButterflySubdivide, BipyramidsOfValenceThreeToTwelveAndBeyondFollowTheVertexRules) {
  for (std::uint32_t K : {3u, 4u, 5u, 6u, 7u, 8u, 9u, 10u, 11u, 12u, 31u, 100u}) {
    const Arrays in = bipyramid(K);
    const std::uint32_t top = K, bottom = K + 1;
    const Arrays out = butterfly_subdivide(in, with(1));
    auto P = [&](std::uint32_t v) { return pos(in, v); };
    auto r = [&](int i) { return P(std::uint32_t((i % int(K) + int(K)) % int(K))); };
    // Edge (top, r_0): the apex's rule (unless K = 6) averaged with r_0's valence-4 rule
    // 3/4 r_0 + 3/8 top + 0 r_1 - 1/8 bottom + 0 r_-1.
    const std::vector<double> s = butterfly_vertex_weights(int(K));
    D3 apex = scale(P(top), 0.75);
    for (std::uint32_t j = 0; j < K; ++j) apex = add(apex, scale(r(int(j)), s[j]));
    const D3 ring = add(scale(r(0), 0.75), add(scale(P(top), 3.0 / 8), scale(P(bottom), -1.0 / 8)));
    const D3 expected = K == 6 ? ring : scale(add(apex, ring), 0.5);
    EXPECT_NEAR(norm(sub(pos(out, new_vertex(in, out, top, 0)), expected)), 0, 1e-6) << K;
    // Another omega blends the rule with the midpoint: mid + 16 omega (x - mid).
    const Arrays tense = butterfly_subdivide(in, with(1, 0.1));
    const D3 mid = scale(add(P(top), r(0)), 0.5);
    EXPECT_NEAR(norm(sub(pos(tense, new_vertex(in, tense, top, 0)),
                         add(mid, scale(sub(expected, mid), 1.6)))),
                0, 1e-6)
        << K;
    // Edge (r_0, r_1), both ring vertices of valence 4: the average of both ends' rules.
    const D3 from0 = add(scale(r(0), 0.75), add(scale(r(1), 3.0 / 8), scale(r(-1), -1.0 / 8)));
    const D3 from1 = add(scale(r(1), 0.75), add(scale(r(0), 3.0 / 8), scale(r(2), -1.0 / 8)));
    EXPECT_NEAR(norm(sub(pos(out, new_vertex(in, out, 0, 1)), scale(add(from0, from1), 0.5))), 0,
                1e-6)
        << K;
    // Two levels: finite, closed, manifold.
    const Arrays two = butterfly_subdivide(in, with(2));
    for (const Vec3f& p : two.positions)
      for (float c : p) ASSERT_TRUE(std::isfinite(c)) << K;
    const CheckReport after = check(two);
    EXPECT_TRUE(after.manifold() && after.oriented() && after.closed()) << K;
  }
}

TEST(ButterflySubdivide, ValenceOfAHundredThousandIsLinearNotQuadratic) {
  // Every per-vertex step is O(K) or O(K log K): at K = 1e5 an O(K^2) one would take minutes.
  const std::uint32_t K = 100000;
  const Arrays in = bipyramid(K);
  SubdivisionReport r;
  const Arrays out = butterfly_subdivide(in, with(1), &r);
  EXPECT_EQ(r.extraordinary_vertices, K + 2);
  EXPECT_EQ(out.positions.size(), std::size_t(K) + 2 + 3 * K);
  const std::vector<double> s = butterfly_vertex_weights(int(K));
  D3 apex = scale(pos(in, K), 0.75);
  for (std::uint32_t j = 0; j < K; ++j) apex = add(apex, scale(pos(in, j), s[j]));
  const D3 ring = add(scale(pos(in, 0), 0.75),
                      add(scale(pos(in, K), 3.0 / 8), scale(pos(in, K + 1), -1.0 / 8)));
  EXPECT_NEAR(norm(sub(pos(out, new_vertex(in, out, K, 0)), scale(add(apex, ring), 0.5))), 0, 1e-6);
  for (const Vec3f& p : out.positions)
    for (float c : p) ASSERT_TRUE(std::isfinite(c));
}

TEST(ButterflySubdivide, ColoursUseThePositionStencilAndAreClamped) {
  // Colours that are an affine function of the position must stay that function of it: the same
  // weights, whatever the rule (the icosahedron's vertices are all extraordinary).
  Arrays ico = icosahedron();
  for (const Vec3f& p : ico.positions)
    ico.colors.push_back(f3(add(D3{0.5, 0.5, 0.5}, scale(to_d(p), 0.25))));
  const Arrays out = butterfly_subdivide(ico, with(2));
  ASSERT_EQ(out.colors.size(), out.positions.size());
  for (std::size_t v = 0; v < out.positions.size(); ++v)
    for (int c = 0; c < 3; ++c)
      EXPECT_NEAR(out.colors[v][c], 0.5 + 0.25 * out.positions[v][c], 1e-6) << v;

  // A constant colour stays constant.
  Arrays disks = planar_disks();
  disks.colors.assign(disks.positions.size(), Vec3f{0.3f, 0.6f, 0.9f});
  for (const Vec3f& c : butterfly_subdivide(disks, with(2)).colors) {
    EXPECT_NEAR(c[0], 0.3, 1e-6);
    EXPECT_NEAR(c[1], 0.6, 1e-6);
    EXPECT_NEAR(c[2], 0.9, 1e-6);
  }

  // A sharp step in red (1 for x < 5, 0 beyond) on the regular grid: the horizontal edge
  // (3, y)-(4, y) has one tail (5, y+1) on the far side, so its raw value is 1 + 1/16; the edge
  // (5, y)-(6, y) has the tail (4, y-1) on the near side: -1/16. Both are clamped.
  const std::uint32_t nx = 10, ny = 6;
  Arrays step = grid(nx, ny, 0);
  for (const Vec3f& p : step.positions) {
    float red = p[0] < 5 ? 1.0f : 0.0f;
    step.colors.push_back({red, 1 - red, 0.5f});
  }
  const Arrays stepped = butterfly_subdivide(step, with(1));
  for (const Vec3f& c : stepped.colors)
    for (float x : c) EXPECT_TRUE(x >= 0.0f && x <= 1.0f) << x;
  for (std::uint32_t y = 2; y + 2 < ny; ++y) {
    const Vec3f& near = stepped.colors[new_vertex(step, stepped, y * nx + 3, y * nx + 4)];
    EXPECT_EQ(near[0], 1.0f);
    EXPECT_EQ(near[1], 0.0f);
    EXPECT_NEAR(near[2], 0.5f, 1e-7);
    const Vec3f& far = stepped.colors[new_vertex(step, stepped, y * nx + 5, y * nx + 6)];
    EXPECT_EQ(far[0], 0.0f);
    EXPECT_EQ(far[1], 1.0f);
    // And at the step itself the edge (4, y)-(5, y) is in between.
    const Vec3f& mid = stepped.colors[new_vertex(step, stepped, y * nx + 4, y * nx + 5)];
    EXPECT_NEAR(mid[0], 0.5, 1e-6);
  }
}

TEST(ButterflySubdivide, NormalsAreRecomputedOnlyWhenTheInputHasThem) {
  Arrays with_normals = icosahedron();
  with_normals.normals = vertex_normals(with_normals);
  const Arrays out = butterfly_subdivide(with_normals, with(1));
  ASSERT_EQ(out.normals.size(), out.positions.size());
  const auto expected = vertex_normals(out);
  for (std::size_t v = 0; v < out.normals.size(); ++v) {
    EXPECT_EQ(out.normals[v], expected[v]);
    EXPECT_NEAR(norm(to_d(out.normals[v])), 1, 1e-6);
    EXPECT_GT(dot(to_d(out.normals[v]), to_d(out.positions[v])), 0.9);  // outward on the sphere
  }
  EXPECT_TRUE(butterfly_subdivide(icosahedron(), with(1)).normals.empty());
}

TEST(ButterflySubdivide, TwoIterationsEqualOneIterationTwiceBitForBit) {
  // The second level's topology is derived from the first's; built afresh it must be the same.
  Arrays bumpy = planar_disks();
  for (std::size_t v = 0; v < bumpy.positions.size(); ++v) {
    bumpy.positions[v][2] = static_cast<float>(0.05 * noise(std::uint32_t(v)));
    bumpy.colors.push_back(f3({0.5 + 0.5 * noise(std::uint32_t(3 * v)), 0.5, v % 2 ? 1.0 : 0.0}));
  }
  for (const Arrays& in : {bumpy, bipyramid(5), test::cube()}) {
    const Arrays twice = butterfly_subdivide(butterfly_subdivide(in, with(1)), with(1));
    const Arrays both = butterfly_subdivide(in, with(2));
    EXPECT_EQ(both.positions, twice.positions);
    EXPECT_EQ(both.colors, twice.colors);
    EXPECT_EQ(both.faces, twice.faces);
  }
}

TEST(ButterflySubdivide, AgreesWithOpenMeshModifiedButterfly) {
  Arrays bumpy_ico = icosahedron();
  for (std::size_t v = 0; v < bumpy_ico.positions.size(); ++v)
    for (int c = 0; c < 3; ++c)
      bumpy_ico.positions[v][c] += static_cast<float>(0.05 * noise(std::uint32_t(3 * v + c)));
  Arrays bumpy_disks = planar_disks();
  for (std::size_t v = 0; v < bumpy_disks.positions.size(); ++v)
    bumpy_disks.positions[v][2] = static_cast<float>(0.05 * noise(std::uint32_t(v)));
  Arrays bumpy_grid = grid(8, 7, 0.3);
  for (const Arrays& in : {bumpy_ico, bipyramid(7), bipyramid(4), bumpy_disks, bumpy_grid}) {
    TriMesh om = to_openmesh(in);
    OpenMesh::Subdivider::Uniform::ModifiedButterflyT<TriMesh> butterfly;
    butterfly.attach(om);
    butterfly(1);
    butterfly.detach();
    // OpenMesh numbers its new vertices its own way: match them by their two old neighbours.
    const auto V = static_cast<int>(in.positions.size());
    std::map<std::pair<std::uint32_t, std::uint32_t>, D3> theirs;
    for (auto vh : om.vertices()) {
      if (vh.idx() < V) continue;
      std::vector<std::uint32_t> old;
      for (auto nb : om.vv_range(vh))
        if (nb.idx() < V) old.push_back(std::uint32_t(nb.idx()));
      ASSERT_EQ(old.size(), 2u);
      const auto& p = om.point(vh);
      theirs[std::minmax(old[0], old[1])] = {p[0], p[1], p[2]};
    }
    const Arrays ours = butterfly_subdivide(in, with(1));
    ASSERT_EQ(theirs.size() + in.positions.size(), ours.positions.size());
    double worst = 0;
    for (std::size_t f = 0; f < in.faces.size(); ++f)
      for (int k = 0; k < 3; ++k) {
        auto key = std::minmax(in.faces[f][k], in.faces[f][(k + 1) % 3]);
        ASSERT_TRUE(theirs.count(key));
        worst = std::max(worst, norm(sub(pos(ours, ours.faces[4 * f + 3][k]), theirs[key])));
      }
    EXPECT_LT(worst, 2e-6);
  }
}

TEST(ButterflySubdivide, BadInputIsRefusedWithAMessage) {
  expect_throws_with(test::fin(), with(1), "non-manifold edge (0, 1): 3 faces");
  expect_throws_with(test::fin(), with(0), "non-manifold edge");  // checked even for 0 levels
  expect_throws_with(test::bowtie(), with(1), "non-manifold vertex 0");
  // Two closed tetrahedra sharing vertex 3: each fan is closed, but there are two.
  Arrays cones;
  cones.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 2}, {1, 0, 2}, {0, 1, 2}};
  cones.faces = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {2, 0, 3},
                 {4, 5, 6}, {4, 3, 5}, {5, 3, 6}, {6, 3, 4}};
  ASSERT_EQ(check(cones).non_manifold_vertices, 1u);
  expect_throws_with(cones, with(1), "non-manifold vertex 3");
  Arrays m = test::cube();
  m.faces[3][1] = 99;
  expect_throws_with(m, with(1), "face 3 refers to vertex 99, but the mesh has 8 vertices");
  m = test::cube();
  m.faces[2] = {4, 6, 4};
  expect_throws_with(m, with(1), "face 2 is degenerate: it repeats vertex 4");
  m = test::cube();
  std::swap(m.faces[5][1], m.faces[5][2]);
  expect_throws_with(m, with(1), "not consistently oriented");
  m = test::cube();
  m.colors.pop_back();
  expect_throws_with(m, with(1), "7 colours for 8 vertices");
  m = test::cube();
  m.normals.assign(3, Vec3f{0, 0, 1});
  expect_throws_with(m, with(1), "3 normals for 8 vertices");
  m = test::cube();
  m.positions[5][1] = std::numeric_limits<float>::quiet_NaN();
  expect_throws_with(m, with(1), "vertex 5 has a non-finite coordinate");
  m = test::cube();
  m.colors[6][2] = std::numeric_limits<float>::infinity();
  expect_throws_with(m, with(1), "the colour of vertex 6 is not finite");
  for (double omega : {-0.01, 0.126, 1.0, std::numeric_limits<double>::quiet_NaN(),
                       std::numeric_limits<double>::infinity()})
    expect_throws_with(test::cube(), with(1, omega), "omega must be finite and in [0, 1/8]");
  expect_throws_with(test::cube(), with(-1), "iterations must be >= 0, got -1");
  Arrays cloud;
  cloud.positions = {{0, 0, 0}, {1, 0, 0}};
  expect_throws_with(cloud, with(1), "no faces");
  EXPECT_EQ(butterfly_subdivide(cloud, with(0)).positions, cloud.positions);
  // Two faces with the same corners, wound oppositely: a closed surface of two faces.
  Arrays pillow;
  pillow.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  pillow.faces = {{0, 1, 2}, {0, 2, 1}};
  expect_throws_with(pillow, with(1), "vertex 0 is interior with only 2 faces");
  // Output size: 12 * 4^20 faces is far over the default; a tight limit is honoured.
  expect_throws_with(test::cube(), with(20), "max_output_faces");
  SubdivisionOptions tight = with(2);
  tight.max_output_faces = 100;
  expect_throws_with(test::cube(), tight, "would give more than 100 faces");
  tight.iterations = 1;
  EXPECT_EQ(butterfly_subdivide(test::cube(), tight).faces.size(), 48u);
  // A new vertex beyond float range: (9/16) (a + b) - (1/8) c with a, b at 3e38, c at -3e38.
  Arrays huge;
  huge.positions = {{3e38f, 0, 0}, {3e38f, 1, 0}, {-3e38f, 0, 0}};
  huge.faces = {{0, 1, 2}};
  expect_throws_with(huge, with(1), "does not fit in a float");
}

}  // namespace
}  // namespace fusion::mesh
