// Quadric surface fitting with MIC projection (mesh/fit.hpp, mesh/fit_kernel.hpp): the kernel's
// pieces against hand-made polygons and exact quadrics, the host's CSR arrays on a known grid, and
// the whole loop on noisy analytic surfaces (sphere, plane, cap, cube) against their truth.

#include "mesh/fit.hpp"
#include "mesh/fit_kernel.hpp"
#include "mesh/metrics.hpp"
#include "mesh/vec3.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "tests/mesh/samples.hpp"
#include "tests/mesh/shapes.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;
constexpr double kPi = 3.14159265358979323846;

using test::add_noise;
using test::Cube;
using test::cube;
using test::flat_grid;
using test::Gauss;
using test::grid;
using test::icosphere;
using test::mean_edge;

bool all_finite(const Arrays& m) {
  for (const Vec3f& p : m.positions)
    for (float x : p)
      if (!std::isfinite(x)) return false;
  return true;
}

double mean_radius_error(const Arrays& m, double r,
                         const std::vector<std::uint8_t>* only = nullptr) {
  double s = 0;
  std::size_t n = 0;
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    if (only && !(*only)[v]) continue;
    s += std::fabs(norm(to_d(m.positions[v])) - r);
    ++n;
  }
  return s / n;
}

double max_displacement(const Arrays& a, const Arrays& b) {
  double d = 0;
  for (std::size_t v = 0; v < a.positions.size(); ++v)
    d = std::max(d, std::sqrt(dist2(to_d(a.positions[v]), to_d(b.positions[v]))));
  return d;
}

// --- MIC ------------------------------------------------------------------------------------

struct Polygon {
  float x[fitk::kMaxRing] = {}, y[fitk::kMaxRing] = {};
  std::uint32_t n = 0;
  void add(double px, double py) {
    x[n] = float(px);
    y[n] = float(py);
    ++n;
  }
};

// min over edges of the signed distance of (cx, cy) to the edge's line (positive inside).
double inscribed(const Polygon& p, double cx, double cy) {
  double r = 1e30;
  for (std::uint32_t i = 0; i < p.n; ++i) {
    const std::uint32_t j = (i + 1) % p.n;
    const double dx = p.x[j] - p.x[i], dy = p.y[j] - p.y[i], len = std::hypot(dx, dy);
    r = std::min(r, (-dy * (cx - p.x[i]) + dx * (cy - p.y[i])) / len);
  }
  return r;
}

// Brute force over a grid of step 2e-3 in [-1.5, 1.5]^2: r*, and the distances from (px, py) to
// the nearest grid point with inscribed radius at least rho - tol and at least rho + tol,
// rho = (1 - slack) r* (a lower and an upper bound on the distance to {inscribed >= rho}).
struct GridOracle {
  std::vector<std::array<double, 3>> inside;  // x, y, inscribed radius > 0
  double best = -1e30;
  explicit GridOracle(const Polygon& p) {
    for (int i = -750; i <= 750; ++i)
      for (int j = -750; j <= 750; ++j) {
        const double x = i * 2e-3, y = j * 2e-3, r = inscribed(p, x, y);
        best = std::max(best, r);
        if (r > 0) inside.push_back({x, y, r});
      }
  }
  std::pair<double, double> nearest(double px, double py, double slack, double tol) const {
    const double rho = best * (1 - slack);
    double liberal = 1e30, strict = 1e30;
    for (const auto& [x, y, r] : inside) {
      const double d = std::hypot(x - px, y - py);
      if (r >= rho - tol) liberal = std::min(liberal, d);
      if (r >= rho + tol) strict = std::min(strict, d);
    }
    return {liberal, strict};
  }
};

TEST(FitMic, RegularHexagonCentreIsItsCentroid) {
  Polygon p;
  const double r_star = 1.2 * std::cos(kPi / 6);
  for (int i = 0; i < 6; ++i)
    p.add(0.3 + 1.2 * std::cos(i * kPi / 3), -0.2 + 1.2 * std::sin(i * kPi / 3));
  float cx, cy, r;
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.3f, -0.2f, &cx, &cy, &r));
  EXPECT_NEAR(cx, 0.3, 1e-5);
  EXPECT_NEAR(cy, -0.2, 1e-5);
  EXPECT_NEAR(r, r_star, 1e-5);
  // From elsewhere: the nearest centre within kMicSlack of the best radius, which lies within
  // the hexagon of inradius kMicSlack r* about the centroid (circumradius / cos 30 deg).
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.0f, 0.0f, &cx, &cy, &r));
  EXPECT_GE(r, (1 - fitk::kMicSlack) * r_star - 1e-5);
  EXPECT_LE(std::hypot(cx - 0.3, cy + 0.2), fitk::kMicSlack * r_star / std::cos(kPi / 6) + 1e-4);
  EXPECT_GT(std::hypot(cx - 0.3, cy + 0.2), 0.5 * fitk::kMicSlack * r_star);  // it stops short
}

TEST(FitMic, TriangleGivesItsIncircle) {
  Polygon p;  // right triangle 3-4-5: inradius (3 + 4 - 5) / 2 = 1 at (1, 1)
  p.add(0, 0);
  p.add(4, 0);
  p.add(0, 3);
  float cx, cy, r;
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 1.0f, 1.0f, &cx, &cy, &r));
  EXPECT_NEAR(cx, 1.0, 1e-5);
  EXPECT_NEAR(cy, 1.0, 1e-5);
  EXPECT_NEAR(r, 1.0, 1e-5);
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.2f, 0.3f, &cx, &cy, &r));
  EXPECT_NEAR(r, 1 - fitk::kMicSlack, 1e-4);  // on the boundary of the near-optimal set
  // That set is the triangle similar to it of inradius kMicSlack about (1, 1); its farthest
  // corner is kMicSlack / sin(half the smallest angle) away.
  EXPECT_LE(std::hypot(cx - 1, cy - 1), fitk::kMicSlack / std::sin(0.5 * std::atan2(3, 4)) + 1e-4);
}

TEST(FitMic, GridHexagonWithParallelEdgesKeepsANearOptimalPosition) {
  // The 1-ring of a regular grid vertex: its Chebyshev centres form a segment along (1, 1), and
  // the result must not jump along it.
  Polygon p;
  for (auto [x, y] : {std::pair{1, 0}, {1, 1}, {0, 1}, {-1, 0}, {-1, -1}, {0, -1}}) p.add(x, y);
  float cx, cy, r;
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.0f, 0.0f, &cx, &cy, &r));
  EXPECT_NEAR(cx, 0.0, 1e-6);
  EXPECT_NEAR(cy, 0.0, 1e-6);
  EXPECT_NEAR(r, std::sqrt(0.5), 1e-5);
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.1f, 0.1f, &cx, &cy, &r));  // on the segment
  EXPECT_NEAR(cx, 0.1, 1e-6);
  EXPECT_NEAR(cy, 0.1, 1e-6);
  // A small perturbation of the ring moves the result a little, not to the segment's end.
  Polygon q = p;
  q.x[1] += 2e-3f;
  q.y[4] -= 1e-3f;
  float qx, qy, qr;
  ASSERT_TRUE(fitk::mic_center(q.x, q.y, q.n, 0.0f, 0.0f, &qx, &qy, &qr));
  EXPECT_LT(std::hypot(qx, qy), 1e-2);
}

TEST(FitMic, NonConvexStarUsesItsKernel) {
  // A five-pointed star, outer radius 1, inner 0.45: the kernel is the inner pentagon region,
  // symmetric about the origin, so the centre is the origin and r the distance to an edge line.
  Polygon p;
  for (int i = 0; i < 10; ++i) {
    const double a = kPi / 2 + i * kPi / 5, rr = i % 2 ? 0.45 : 1.0;
    p.add(rr * std::cos(a), rr * std::sin(a));
  }
  float cx, cy, r;
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.0f, 0.0f, &cx, &cy, &r));
  EXPECT_NEAR(cx, 0.0, 1e-5);
  EXPECT_NEAR(cy, 0.0, 1e-5);
  const double r_star = inscribed(p, 0, 0);
  EXPECT_NEAR(r, r_star, 1e-5);
  EXPECT_GT(r, 0.1);
  // From a point in an arm (inside the polygon but outside its kernel) it comes back inside.
  ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, 0.0f, 0.7f, &cx, &cy, &r));
  EXPECT_NEAR(r, (1 - fitk::kMicSlack) * r_star, 1e-4);
  EXPECT_LT(std::hypot(cx, cy), 0.1);
}

TEST(FitMic, AsymmetricStarMatchesBruteForceAndKeepsTrianglesPositive) {
  // A lopsided star-shaped ring, as a vertex's projected neighbours after noise.
  Polygon p;
  const double radii[9] = {1.0, 0.35, 1.4, 0.6, 0.9, 0.3, 1.2, 0.8, 0.5};
  for (int i = 0; i < 9; ++i) {
    const double a = 0.3 + i * 2 * kPi / 9 + 0.15 * std::sin(3.0 * i);
    p.add(0.2 + radii[i] * std::cos(a), -0.1 + radii[i] * std::sin(a));
  }
  const GridOracle o(p);
  ASSERT_GT(o.best, 0.05);
  for (auto [px, py] : {std::pair{0.0, 0.0}, {0.5, 0.3}, {0.2, -0.1}}) {
    float cx, cy, r;
    ASSERT_TRUE(fitk::mic_center(p.x, p.y, p.n, float(px), float(py), &cx, &cy, &r));
    EXPECT_NEAR(r, inscribed(p, cx, cy), 1e-5);
    EXPECT_GE(r, (1 - fitk::kMicSlack) * o.best - 3e-3);
    const auto [liberal, strict] = o.nearest(px, py, fitk::kMicSlack, 3e-3);
    const double d = std::hypot(cx - px, cy - py);
    EXPECT_GE(d, liberal - 3e-3) << px << " " << py;
    EXPECT_LE(d, strict + 3e-3) << px << " " << py;
    for (std::uint32_t i = 0; i < p.n; ++i) {
      const std::uint32_t j = (i + 1) % p.n;
      const double area = (p.x[i] - cx) * (p.y[j] - cy) - (p.x[j] - cx) * (p.y[i] - cy);
      EXPECT_GT(area, 0) << "triangle " << i;
    }
  }
}

TEST(FitMic, DegenerateAndTangledPolygonsStayFinite) {
  float cx = 9, cy = 9, r = 9;
  Polygon same;  // every point the same: no usable edge
  for (int i = 0; i < 5; ++i) same.add(0.5, 0.5);
  EXPECT_FALSE(fitk::mic_center(same.x, same.y, same.n, 0, 0, &cx, &cy, &r));
  EXPECT_EQ(cx, 0.0f);
  EXPECT_EQ(cy, 0.0f);
  Polygon line;  // collinear: only parallel edges
  for (int i = 0; i < 4; ++i) line.add(i, 2 * i);
  EXPECT_FALSE(fitk::mic_center(line.x, line.y, line.n, 0, 0, &cx, &cy, &r));
  Polygon twice;  // a hexagon wound twice: the same half-planes, the same circle
  for (int i = 0; i < 12; ++i) twice.add(std::cos(i * 2 * kPi / 6), std::sin(i * 2 * kPi / 6));
  ASSERT_TRUE(fitk::mic_center(twice.x, twice.y, twice.n, 0, 0, &cx, &cy, &r));
  EXPECT_NEAR(r, std::cos(kPi / 6), 1e-5);
  Polygon bow;  // self-intersecting bowtie: the half-planes have no common point
  bow.add(0, 0);
  bow.add(1, 1);
  bow.add(1, 0);
  bow.add(0, 1);
  const bool ok = fitk::mic_center(bow.x, bow.y, bow.n, 0, 0, &cx, &cy, &r);
  EXPECT_TRUE(std::isfinite(cx) && std::isfinite(cy) && std::isfinite(r));
  if (ok) {
    EXPECT_LE(r, 0.0f);
  }
}

// --- least squares --------------------------------------------------------------------------

TEST(FitQuadric, RecoversAnExactParaboloid) {
  const double c[6] = {0.3, -0.2, 0.5, 0.1, -0.05, 0.02};
  float M[36] = {}, b[6] = {}, beta[6];
  std::uint32_t n = 0;
  for (int j = -2; j <= 2; ++j)
    for (int i = -2; i <= 2; ++i) {
      const double x = 0.7 * i + 0.05 * j, y = 0.6 * j;
      const double z = c[0] * x * x + c[1] * x * y + c[2] * y * y + c[3] * x + c[4] * y + c[5];
      fitk::add_sample(M, b, float(x), float(y), float(z));
      ++n;
    }
  ASSERT_EQ(fitk::solve_height_field(M, b, n, beta), fitk::kStatusQuadric);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(beta[k], c[k], 2e-5) << "coefficient " << k;
}

TEST(FitQuadric, FallsBackToAPlaneThenToNothing) {
  // Points on one line x = y: x^2, xy, y^2 are collinear columns; the plane's are too.
  float M[36] = {}, b[6] = {}, beta[6];
  for (int i = -4; i <= 4; ++i) fitk::add_sample(M, b, float(i), float(i), 0.1f * i);
  EXPECT_EQ(fitk::solve_height_field(M, b, 9, beta), fitk::kStatusTangent);
  for (float x : beta) EXPECT_EQ(x, 0.0f);
  // A tilted plane sampled on a 3x3 grid: the quadric terms are determined too (9 >= 6 points),
  // so check the plane block alone.
  float P[36] = {}, pb[6] = {};
  for (int j = -1; j <= 1; ++j)
    for (int i = -1; i <= 1; ++i)
      fitk::add_sample(P, pb, float(i), float(j), 0.2f * i - 0.1f * j + 0.3f);
  ASSERT_TRUE(fitk::solve_block(P, pb, 3, beta));
  EXPECT_NEAR(beta[3], 0.2, 1e-6);
  EXPECT_NEAR(beta[4], -0.1, 1e-6);
  EXPECT_NEAR(beta[5], 0.3, 1e-6);
  EXPECT_EQ(beta[0], 0.0f);
  // Four points in a line plus nothing else: too few for the plane (< 6): tangent.
  float Q[36] = {}, qb[6] = {};
  for (int i = 0; i < 4; ++i) fitk::add_sample(Q, qb, float(i), 1.0f, 1.0f);
  EXPECT_EQ(fitk::solve_height_field(Q, qb, 4, beta), fitk::kStatusTangent);
}

// Smallest distance in the xy plane from (x, y) to the lines of a grid vertex's 1-ring edges.
double ring_inscribed_xy(const FitInputs& in, const Arrays& m, std::uint32_t v, double x,
                         double y) {
  Polygon p;
  const fitk::FitVertex& fv = in.vertices[v];
  for (std::uint32_t i = 0; i < fv.ring_count; ++i) {
    const Vec3f& q = m.positions[in.ring[fv.ring_begin + i]];
    p.add(q[0], q[1]);
  }
  return inscribed(p, x, y);
}

TEST(FitKernel, MovesAShiftedVertexBackOntoAParaboloid) {
  // z = 0.04 x^2 + 0.03 xy + 0.02 y^2 + 0.1 x on a 9x9 grid; the centre vertex shifted sideways
  // along the surface, off its ring's MIC centre: one step moves it back towards that centre,
  // enlarging its inscribed circle, and keeps it on the surface.
  auto f = [](double x, double y) { return 0.04 * x * x + 0.03 * x * y + 0.02 * y * y + 0.1 * x; };
  Arrays m = grid(9, f);
  const std::uint32_t centre = 4 * 9 + 4;
  m.positions[centre] = {0.45f, -0.35f, float(f(0.45, -0.35))};
  FitInputs in = build_fit_inputs(m, FitOptions{});
  const std::vector<Vec3f> pos = to_fit_space(in, m.positions);
  float out[3];
  const std::uint32_t st = fitk::fit_vertex(centre, in.params, in.vertices.data(), in.ring.data(),
                                            in.fit.data(), nullptr, pos[0].data(), out);
  EXPECT_TRUE(st & fitk::kStatusQuadric) << st;
  EXPECT_FALSE(st & (fitk::kStatusTangled | fitk::kStatusClamped)) << st;
  const Vec3f w = from_fit_space(in, {Vec3f{out[0], out[1], out[2]}})[0];
  EXPECT_NEAR(w[2], f(w[0], w[1]), 2e-3);  // on the surface (h ~ 1.2)
  const double r0 = ring_inscribed_xy(in, m, centre, 0.45, -0.35);
  const double r1 = ring_inscribed_xy(in, m, centre, w[0], w[1]);
  std::printf(
      "shifted paraboloid vertex: (0.45, -0.35) -> (%.3f, %.3f), off the surface %.1e, "
      "inscribed radius %.3f -> %.3f\n",
      w[0], w[1], w[2] - f(w[0], w[1]), r0, r1);
  EXPECT_LT(std::hypot(w[0], w[1]), 0.8 * std::hypot(0.45, 0.35));
  EXPECT_GT(r1, r0 + 0.05);
}

TEST(FitKernel, GuardShortensOrUndoesMovesThatFlipTriangles) {
  // Vertex 0 at the origin inside a unit hexagon (vertices 1..6) in z = 0.
  std::vector<float> pos = {0, 0, 0};
  std::vector<std::uint32_t> ring;
  for (int i = 0; i < 6; ++i) {
    pos.push_back(float(std::cos(i * kPi / 3)));
    pos.push_back(float(std::sin(i * kPi / 3)));
    pos.push_back(0);
    ring.push_back(i + 1);
  }
  fitk::FitVertex V{};
  V.ring_begin = 0;
  V.ring_count = 6;
  const float p[3] = {0, 0, 0}, up[3] = {0, 0, 1};
  for (bool use_ref : {true, false}) {
    float delta[3] = {1.5f, 0, 0}, out[3] = {9, 9, 9};  // across the ring: halved once
    std::uint32_t st =
        fitk::commit_move(V, ring.data(), pos.data(), p, 1.0f, 10.0f, up, use_ref, delta, out);
    EXPECT_EQ(st, fitk::kStatusGuarded);
    EXPECT_FLOAT_EQ(out[0], 0.75f);
    EXPECT_FLOAT_EQ(out[1], 0.0f);
    float far[3] = {40, 0, 0};  // still outside after every halving: undone
    out[0] = 9;
    st = fitk::commit_move(V, ring.data(), pos.data(), p, 1.0f, 100.0f, up, use_ref, far, out);
    EXPECT_EQ(st, fitk::kStatusGuarded);
    EXPECT_FLOAT_EQ(out[0], 9.0f);        // not written: the caller's copy of p stays
    float small[3] = {0.2f, 0.1f, 0.3f};  // inside: taken, shortened to max_move first
    st = fitk::commit_move(V, ring.data(), pos.data(), p, 1.0f, 0.1f, up, use_ref, small, out);
    EXPECT_EQ(st, fitk::kStatusClamped);
    EXPECT_NEAR(std::sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2]), 0.1, 1e-6);
  }
}

// --- host inputs ------------------------------------------------------------------------------

TEST(FitInputs, RingsAndFitSetsOfAGrid) {
  Arrays m = flat_grid(9);
  FitInputs in = build_fit_inputs(m, FitOptions{});
  ASSERT_EQ(in.vertex_count(), 81u);
  EXPECT_EQ(in.boundary_vertices, 32u);
  EXPECT_NEAR(in.scale, mean_edge(m), 1e-6);
  const fitk::FitVertex& c = in.vertices[40];  // the centre: hexagonal rings of 6, 12, 18
  EXPECT_EQ(c.flags, fitk::kFlagRingLeads);    // free; its fit set starts with its 1-ring
  EXPECT_EQ(c.ring_count, 6u);
  EXPECT_EQ(c.fit_end0 - c.fit_begin, 6u);
  EXPECT_EQ(c.fit_end1 - c.fit_begin, 18u);
  EXPECT_EQ(c.fit_end2 - c.fit_begin, 36u);
  // The ring runs counter-clockwise around +z (the faces' winding).
  double area = 0;
  for (std::uint32_t i = 0; i < c.ring_count; ++i) {
    const Vec3f& a = m.positions[in.ring[c.ring_begin + i]];
    const Vec3f& b = m.positions[in.ring[c.ring_begin + (i + 1) % c.ring_count]];
    area += a[0] * b[1] - b[0] * a[1];
  }
  EXPECT_GT(area, 0);
  EXPECT_TRUE(in.vertices[0].flags & fitk::kFlagBoundary);
  EXPECT_TRUE(in.vertices[4].flags & fitk::kFlagBoundary);
  // Each fit set is free of duplicates and of the vertex itself.
  for (std::uint32_t v = 0; v < 81; ++v) {
    const fitk::FitVertex& fv = in.vertices[v];
    std::vector<std::uint32_t> s(in.fit.begin() + fv.fit_begin, in.fit.begin() + fv.fit_end2);
    EXPECT_EQ(std::count(s.begin(), s.end(), v), 0);
    std::sort(s.begin(), s.end());
    EXPECT_EQ(std::adjacent_find(s.begin(), s.end()), s.end());
  }
  FitOptions two;
  two.max_rings = 2;
  FitInputs in2 = build_fit_inputs(m, two);
  EXPECT_EQ(in2.vertices[40].fit_end2 - in2.vertices[40].fit_begin, 18u);
}

// kFlagRingLeads (the GPU kernel's hint to reuse the 1-ring it fetched as the first fit points)
// is set exactly where the fit set starts with the 1-ring in ring order: every free vertex of an
// isotropic cube, and in anisotropic mode not where the filter dropped a 1-ring neighbour (the
// vertices next to the cube's edges).
TEST(FitInputs, RingLeadsFlagsExactlyTheFitSetsThatStartWithTheRing) {
  const Cube c = cube(6);
  Arrays noisy = c.mesh;
  add_noise(noisy, vertex_normals(c.mesh), 0.3 * mean_edge(c.mesh), 3);
  auto leads = [](const FitInputs& in, const fitk::FitVertex& fv) {
    if (fv.fit_end0 - fv.fit_begin < fv.ring_count) return false;
    for (std::uint32_t i = 0; i < fv.ring_count; ++i)
      if ((in.fit[fv.fit_begin + i] & fitk::kIndexMask) != in.ring[fv.ring_begin + i]) return false;
    return true;
  };
  FitOptions aniso;
  aniso.mode = FitMode::Anisotropic;
  for (const FitOptions& o : {FitOptions{}, aniso}) {
    const FitInputs in = build_fit_inputs(noisy, o);
    std::size_t flagged = 0, not_flagged = 0;
    for (const fitk::FitVertex& fv : in.vertices) {
      const bool flag = (fv.flags & fitk::kFlagRingLeads) != 0;
      EXPECT_EQ(flag, leads(in, fv));
      ++(flag ? flagged : not_flagged);
    }
    std::printf("%s: %zu flagged, %zu not\n", o.mode == FitMode::Isotropic ? "iso" : "aniso",
                flagged, not_flagged);
    EXPECT_GT(flagged, in.vertex_count() / 2);
    if (o.mode == FitMode::Isotropic)
      EXPECT_EQ(not_flagged, 0u);
    else
      EXPECT_GT(not_flagged, 0u);
  }
}

TEST(FitInputs, RefusesBadInputWithClearMessages) {
  auto throws_with = [](auto&& fn, const std::string& what) {
    try {
      fn();
      ADD_FAILURE() << "no exception; expected one mentioning '" << what << "'";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  const Arrays sphere = icosphere(1, 1.0);
  auto with = [&](auto change) {
    FitOptions o;
    change(o);
    return [o, &sphere] { build_fit_inputs(sphere, o); };
  };
  throws_with(with([](FitOptions& o) { o.iterations = -1; }), "iterations");
  throws_with(with([](FitOptions& o) { o.tolerance = -1; }), "tolerance");
  throws_with(with([](FitOptions& o) { o.max_move = 0; }), "max_move");
  throws_with(with([](FitOptions& o) { o.max_move = NAN; }), "max_move");
  throws_with(with([](FitOptions& o) { o.max_rings = 4; }), "max_rings");
  throws_with(with([](FitOptions& o) { o.max_rings = 0; }), "max_rings");
  throws_with(with([](FitOptions& o) { o.points_per_unknown = 0; }), "points_per_unknown");
  throws_with(with([](FitOptions& o) { o.relaxation = 1.5; }), "relaxation");
  throws_with(with([](FitOptions& o) { o.mode = static_cast<FitMode>(7); }), "mode");
  throws_with(with([](FitOptions& o) { o.crease_angle_deg = 180; }), "crease_angle_deg");
  throws_with(with([](FitOptions& o) { o.aniso_radius = 0; }), "aniso_radius");
  throws_with(with([](FitOptions& o) { o.normal_filter_passes = 21; }), "normal_filter_passes");
  throws_with(with([](FitOptions& o) { o.normal_sigma_deg = -5; }), "normal_sigma_deg");

  Arrays empty;
  throws_with([&] { build_fit_inputs(empty, {}); }, "no faces");
  Arrays cloud;
  cloud.positions = {{0, 0, 0}, {1, 0, 0}};
  throws_with([&] { build_fit_inputs(cloud, {}); }, "no faces");
  Arrays nan = sphere;
  nan.positions[7][1] = NAN;
  throws_with([&] { build_fit_inputs(nan, {}); }, "vertex 7");
  Arrays inf = sphere;
  inf.positions[3][0] = INFINITY;
  Arrays tmp = inf;
  throws_with([&] { smooth_cpu(tmp, {}); }, "vertex 3");
  Arrays range = sphere;
  range.faces[5][2] = 999;
  throws_with([&] { build_fit_inputs(range, {}); }, "face 5");
  throws_with([&] { build_fit_inputs(test::fin(), {}); }, "has 3 faces");
  throws_with([&] { build_fit_inputs(test::bowtie(), {}); }, "vertex 0");
  Arrays flipped = sphere;
  std::swap(flipped.faces[2][0], flipped.faces[2][1]);
  throws_with([&] { build_fit_inputs(flipped, {}); }, "oriented");
  flipped.faces.insert(flipped.faces.begin(), Triangle{4, 4, 4});  // ignored, but counted
  throws_with([&] { build_fit_inputs(flipped, {}); }, "faces 3 and");
  Arrays repeated;
  repeated.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  repeated.faces = {{0, 0, 1}};
  throws_with([&] { build_fit_inputs(repeated, {}); }, "repeats a vertex");

  FitInputs in = build_fit_inputs(sphere, {});
  std::vector<Vec3f> out;
  std::vector<Vec3f> short_in(3);
  throws_with([&] { fit_step_cpu(in, short_in, out); }, "positions for");
  std::vector<Vec3f> bad = to_fit_space(in, sphere.positions);
  bad[1][2] = NAN;
  throws_with([&] { fit_step_cpu(in, bad, out); }, "position 1");
  FitOptions aniso;
  aniso.mode = FitMode::Anisotropic;
  FitInputs ia = build_fit_inputs(sphere, aniso);
  throws_with([&] { update_fit_inputs(ia, short_in); }, "positions for");
  throws_with([&] { update_fit_inputs(ia, bad); }, "position 1");
}

// --- whole loop -------------------------------------------------------------------------------

TEST(FitSmooth, NoisySphereGetsCloserAndNoWorseShaped) {
  const double R = 1.0;
  Arrays clean = icosphere(4, R);
  const double h = mean_edge(clean);
  Arrays m = clean;
  std::vector<std::array<float, 3>> radial;
  for (const Vec3f& p : clean.positions) {
    const double l = norm(to_d(p));
    radial.push_back({float(p[0] / l), float(p[1] / l), float(p[2] / l)});
  }
  add_noise(m, radial, 0.3 * h, 12345);
  const double before = mean_radius_error(m, R);
  const AngleStats a0 = angle_stats(m);
  const FitReport rep = smooth_cpu(m, FitOptions{});
  ASSERT_TRUE(all_finite(m));
  const double after = mean_radius_error(m, R);
  const AngleStats a1 = angle_stats(m);
  EXPECT_LE(after, 0.5 * before) << "before " << before / h << " h, after " << after / h << " h";
  EXPECT_GE(a1.mean_min_deg, a0.mean_min_deg);
  EXPECT_GE(a1.p5_min_deg, a0.p5_min_deg);
  EXPECT_GE(a1.min_deg, a0.min_deg);
  EXPECT_EQ(rep.boundary_vertices, 0u);
  EXPECT_EQ(rep.fixed_vertices, 0u);
  EXPECT_GE(rep.iterations, 1);
  std::printf(
      "noisy sphere: mean |r - R| %.4f h -> %.4f h; mean min angle %.2f -> %.2f deg, "
      "p5 %.2f -> %.2f, min %.2f -> %.2f; %d iterations, last move %.4f h\n",
      before / h, after / h, a0.mean_min_deg, a1.mean_min_deg, a0.p5_min_deg, a1.p5_min_deg,
      a0.min_deg, a1.min_deg, rep.iterations, rep.last_max_move);
}

TEST(FitSmooth, CleanSphereStaysOnTheSphere) {
  const double R = 2.0;
  Arrays m = icosphere(4, R);
  const Arrays before = m;
  const double h = mean_edge(m);
  const FitReport rep = smooth_cpu(m, FitOptions{});
  const double err = mean_radius_error(m, R);
  const double moved = max_displacement(before, m);
  std::printf("clean sphere: mean |r - R| %.2e h, largest move %.3f h, %d iterations\n", err / h,
              moved / h, rep.iterations);
  EXPECT_LT(err, 3e-3 * h);    // the quadric's quartic error: ~2e-4 h outwards per step here
  EXPECT_LT(moved, 0.15 * h);  // tangential relaxation of the icosphere's uneven triangles
  const AngleStats a0 = angle_stats(before), a1 = angle_stats(m);
  EXPECT_GE(a1.mean_min_deg, a0.mean_min_deg - 0.1);
}

TEST(FitSmooth, NoisyPlaneBecomesFlatItsBoundaryToo) {
  Arrays noisy = flat_grid(40);
  std::vector<std::array<float, 3>> up(noisy.positions.size(), {0, 0, 1});
  add_noise(noisy, up, 0.3, 777);
  FitInputs in = build_fit_inputs(noisy, {});
  std::vector<std::uint8_t> interior(noisy.positions.size());
  for (std::size_t v = 0; v < interior.size(); ++v)
    interior[v] = !(in.vertices[v].flags & fitk::kFlagBoundary);
  auto rms = [&](const Arrays& a) {
    double s = 0;
    std::size_t n = 0;
    for (std::size_t v = 0; v < a.positions.size(); ++v)
      if (interior[v]) s += double(a.positions[v][2]) * a.positions[v][2], ++n;
    return std::sqrt(s / n);
  };
  const double before = rms(noisy);
  // The quadric fit is a gentle low-pass filter (it keeps every quadric, so long waves of the
  // noise fade slowly): unweighted 2-ring fits take out most of it, 3-ring fits (points per
  // unknown 4) flatten it; the default Gaussian weights (which keep curved surfaces in place)
  // give up a little of the flattening.
  Arrays weighted = noisy, two = noisy, three = noisy;
  const FitReport rep = smooth_cpu(weighted, FitOptions{});
  FitOptions plain;
  plain.weight_sigma = 0;
  smooth_cpu(two, plain);
  FitOptions wide = plain;
  wide.points_per_unknown = 4;
  smooth_cpu(three, wide);
  std::printf(
      "noisy plane: interior RMS height %.4f -> %.4f (x%.1f, weighted 2-ring fits), %.4f (x%.1f, "
      "2-ring), %.4f (x%.1f, 3-ring)\n",
      before, rms(weighted), before / rms(weighted), rms(two), before / rms(two), rms(three),
      before / rms(three));
  EXPECT_LE(rms(weighted), before / 3);
  EXPECT_LE(rms(two), before / 3.5);
  EXPECT_LE(rms(three), before / 5);
  EXPECT_EQ(rep.boundary_vertices, 156u);
  // Boundary vertices move along their fitted normal only: they flatten too, and stay nearly
  // where they were in the plane; fix_boundary pins them bit for bit.
  double boundary_before = 0, boundary_after = 0, sideways = 0;
  for (std::size_t v = 0; v < noisy.positions.size(); ++v) {
    if (interior[v]) continue;
    boundary_before += double(noisy.positions[v][2]) * noisy.positions[v][2];
    boundary_after += double(weighted.positions[v][2]) * weighted.positions[v][2];
    sideways =
        std::max(sideways, std::hypot(double(weighted.positions[v][0] - noisy.positions[v][0]),
                                      double(weighted.positions[v][1] - noisy.positions[v][1])));
  }
  std::printf("boundary: RMS height %.4f -> %.4f, largest in-plane move %.4f edges\n",
              std::sqrt(boundary_before / 156), std::sqrt(boundary_after / 156), sideways);
  EXPECT_LE(boundary_after, boundary_before / 2.25);  // RMS down by 1.5x at least (1.8x)
  EXPECT_LT(sideways, 0.15);
  Arrays pinned = noisy;
  FitOptions fix;
  fix.fix_boundary = true;
  const FitReport pinned_rep = smooth_cpu(pinned, fix);
  EXPECT_EQ(pinned_rep.fixed_vertices, 156u);
  for (std::size_t v = 0; v < noisy.positions.size(); ++v)
    if (!interior[v]) {
      EXPECT_EQ(pinned.positions[v], noisy.positions[v]) << "boundary vertex " << v;
    }
  EXPECT_LE(rms(pinned), before / 3);
  EXPECT_TRUE(all_finite(two));
  EXPECT_TRUE(all_finite(three));
  EXPECT_TRUE(all_finite(weighted));
}

TEST(FitSmooth, CleanPlaneBarelyMovesAndConvergesAtOnce) {
  Arrays m = flat_grid(20);
  const Arrays before = m;
  const FitReport rep = smooth_cpu(m, FitOptions{});
  EXPECT_EQ(rep.iterations, 1);
  EXPECT_LT(rep.last_max_move, 1e-3);
  EXPECT_LT(max_displacement(before, m), 1e-4);
  for (const Vec3f& p : m.positions) EXPECT_LT(std::fabs(p[2]), 1e-5);
}

TEST(FitSmooth, OpenCapImprovesInsideAndAlongItsBoundary) {
  // The part of a noisy icosphere above z = 0.2: an open cap with one boundary loop.
  const Arrays full = icosphere(4, 1.0);
  Arrays cap;
  std::vector<std::uint32_t> index(full.positions.size(), UINT32_MAX);
  for (const Triangle& f : full.faces) {
    if (full.positions[f[0]][2] < 0.2f || full.positions[f[1]][2] < 0.2f ||
        full.positions[f[2]][2] < 0.2f)
      continue;
    Triangle g;
    for (int k = 0; k < 3; ++k) {
      if (index[f[k]] == UINT32_MAX) {
        index[f[k]] = static_cast<std::uint32_t>(cap.positions.size());
        cap.positions.push_back(full.positions[f[k]]);
      }
      g[k] = index[f[k]];
    }
    cap.faces.push_back(g);
  }
  const double h = mean_edge(cap);
  std::vector<std::array<float, 3>> radial;
  for (const Vec3f& p : cap.positions) {
    const double l = norm(to_d(p));
    radial.push_back({float(p[0] / l), float(p[1] / l), float(p[2] / l)});
  }
  add_noise(cap, radial, 0.3 * h, 4242);
  const Arrays noisy = cap;
  FitInputs in = build_fit_inputs(cap, {});
  std::vector<std::uint8_t> interior(cap.positions.size());
  std::size_t boundary = 0;
  for (std::size_t v = 0; v < interior.size(); ++v) {
    interior[v] = !(in.vertices[v].flags & fitk::kFlagBoundary);
    boundary += !interior[v];
  }
  ASSERT_GT(boundary, 20u);
  const double before = mean_radius_error(cap, 1.0, &interior);
  const FitReport rep = smooth_cpu(cap, FitOptions{});
  const double after = mean_radius_error(cap, 1.0, &interior);
  std::printf("open cap: interior mean |r - R| %.4f h -> %.4f h\n", before / h, after / h);
  EXPECT_EQ(rep.boundary_vertices, boundary);
  EXPECT_LE(after, 0.6 * before);
  // The boundary loop: closer to the sphere, moved (nearly) only along the radius.
  std::vector<std::uint8_t> on_boundary(interior.size());
  for (std::size_t v = 0; v < interior.size(); ++v) on_boundary[v] = !interior[v];
  const double b_before = mean_radius_error(noisy, 1.0, &on_boundary);
  const double b_after = mean_radius_error(cap, 1.0, &on_boundary);
  double sideways = 0;
  for (std::size_t v = 0; v < cap.positions.size(); ++v) {
    if (interior[v]) continue;
    const D3 d = sub(to_d(cap.positions[v]), to_d(noisy.positions[v]));
    const D3 r = to_d(radial[v]);
    sideways = std::max(sideways, norm(sub(d, scale(r, dot(d, r)))) / h);
  }
  std::printf("open cap: boundary mean |r - R| %.4f h -> %.4f h, largest sideways move %.3f h\n",
              b_before / h, b_after / h, sideways);
  EXPECT_LE(b_after, 0.7 * b_before);
  EXPECT_LT(sideways, 0.25);
  Arrays pinned = noisy;
  FitOptions fix;
  fix.fix_boundary = true;
  smooth_cpu(pinned, fix);
  for (std::size_t v = 0; v < pinned.positions.size(); ++v)
    if (!interior[v]) {
      EXPECT_EQ(pinned.positions[v], noisy.positions[v]) << "boundary vertex " << v;
    }
}

// Per-face normal error against the cube's true face normals, split by distance from the edges.
struct CubeErrors {
  double near_mean = 0, near_max = 0, far_mean = 0;
};
CubeErrors cube_errors(const Cube& c, const Arrays& m) {
  auto on_edge = [&](std::uint32_t v) {
    int extreme = 0;
    for (int k = 0; k < 3; ++k) extreme += c.lattice[v][k] == 0 || c.lattice[v][k] == c.n;
    return extreme >= 2;
  };
  auto edge_distance = [&](std::uint32_t v) {  // in lattice units, to the nearest cube edge
    int best = c.n;
    for (int a = 0; a < 3; ++a)
      for (int b = a + 1; b < 3; ++b) {
        auto d = [&](int k) { return std::min(c.lattice[v][k], c.n - c.lattice[v][k]); };
        best = std::min(best, std::max(d(a), d(b)));
      }
    return best;
  };
  const auto normals = face_normals(m);
  CubeErrors e;
  std::size_t near = 0, far = 0;
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    const int label = c.face_label[f];
    D3 truth{0, 0, 0};
    truth[label / 2] = label % 2 ? 1 : -1;
    const double err = angle_deg(to_d(normals[f]), truth);
    const Triangle& t = m.faces[f];
    if (on_edge(t[0]) || on_edge(t[1]) || on_edge(t[2])) {
      e.near_mean += err;
      e.near_max = std::max(e.near_max, err);
      ++near;
    } else if (edge_distance(t[0]) >= 3 && edge_distance(t[1]) >= 3 && edge_distance(t[2]) >= 3) {
      e.far_mean += err;
      ++far;
    }
  }
  e.near_mean /= near;
  e.far_mean /= far;
  return e;
}

TEST(FitSmooth, AnisotropicKeepsTheCubesEdgesWhereIsotropicRoundsThem) {
  const Cube c = cube(12);
  const double h = mean_edge(c.mesh);
  Arrays noisy = c.mesh;
  add_noise(noisy, vertex_normals(c.mesh), 0.1 * h, 99);
  const CubeErrors e0 = cube_errors(c, noisy);

  // The plain quadric (no normal weights, no update along the filtered normals) rounds the
  // edges; the default isotropic fit, whose normal weights keep points across an edge out of
  // the quadric, keeps them better.
  Arrays iso = noisy;
  FitOptions plain;
  plain.normal_weight_deg = 0;
  plain.normal_update_passes = 0;
  smooth_cpu(iso, plain);
  const CubeErrors ei = cube_errors(c, iso);
  Arrays iso_default = noisy;
  smooth_cpu(iso_default, FitOptions{});
  const CubeErrors ed = cube_errors(c, iso_default);
  std::printf("cube near edges (mean deg): plain isotropic %.2f, default isotropic %.2f\n",
              ei.near_mean, ed.near_mean);
  EXPECT_LT(ed.near_mean, 0.8 * ei.near_mean);

  Arrays aniso = noisy;
  FitOptions o;
  o.mode = FitMode::Anisotropic;
  const FitReport rep = smooth_cpu(aniso, o);
  ASSERT_TRUE(all_finite(aniso));
  const CubeErrors ea = cube_errors(c, aniso);
  std::printf(
      "cube face normal error near edges (mean/max deg): noisy %.2f/%.2f, isotropic "
      "%.2f/%.2f, anisotropic %.2f/%.2f; far from edges (mean): %.2f, %.2f, %.2f; "
      "%zu crease, %zu corner vertices\n",
      e0.near_mean, e0.near_max, ei.near_mean, ei.near_max, ea.near_mean, ea.near_max, e0.far_mean,
      ei.far_mean, ea.far_mean, rep.crease_vertices, rep.corner_vertices);
  EXPECT_EQ(rep.corner_vertices, 8u);
  EXPECT_EQ(rep.crease_vertices, 12u * 11u);
  EXPECT_LT(ea.near_mean, 3.0);
  EXPECT_GT(ei.near_mean, 3 * ea.near_mean);
  EXPECT_LT(ea.far_mean, e0.far_mean);
}

TEST(FitSmooth, AnisotropicMatchesIsotropicAwayFromFeatures) {
  // On a smooth sphere no vertex is a feature; both modes denoise.
  Arrays clean = icosphere(3, 1.0);
  const double h = mean_edge(clean);
  Arrays m = clean;
  std::vector<std::array<float, 3>> radial;
  for (const Vec3f& p : clean.positions) {
    const double l = norm(to_d(p));
    radial.push_back({float(p[0] / l), float(p[1] / l), float(p[2] / l)});
  }
  add_noise(m, radial, 0.2 * h, 5);
  const double before = mean_radius_error(m, 1.0);
  FitOptions o;
  o.mode = FitMode::Anisotropic;
  const FitReport rep = smooth_cpu(m, o);
  EXPECT_EQ(rep.crease_vertices + rep.corner_vertices, 0u);
  EXPECT_LE(mean_radius_error(m, 1.0), 0.6 * before);
}

TEST(FitSmooth, StepIsIndependentOfThreadCount) {
  Arrays m = icosphere(3, 1.0);
  add_noise(m, vertex_normals(m), 0.02, 8);
  FitOptions one, many;
  one.threads = 1;
  many.threads = 7;
  for (FitMode mode : {FitMode::Isotropic, FitMode::Anisotropic}) {
    one.mode = many.mode = mode;
    const FitInputs a = build_fit_inputs(m, one), b = build_fit_inputs(m, many);
    EXPECT_EQ(a.fit, b.fit);
    std::vector<Vec3f> oa, ob;
    fit_step_cpu(a, to_fit_space(a, m.positions), oa);
    fit_step_cpu(b, to_fit_space(b, m.positions), ob);
    EXPECT_EQ(oa, ob);
  }
}

TEST(FitSmooth, DegenerateMeshesNeverProduceNaN) {
  std::vector<std::string> names;
  std::vector<Arrays> meshes;
  const auto add_case = [&](const char* name, const Arrays& mesh) {
    names.push_back(name);
    meshes.push_back(mesh);
  };
  Arrays tri;
  tri.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  tri.faces = {{0, 1, 2}};
  add_case("single triangle", tri);
  Arrays tet;
  tet.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  tet.faces = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  add_case("tetrahedron", tet);
  Arrays point = tet;  // every vertex in one place
  for (Vec3f& p : point.positions) p = {0.5f, 0.5f, 0.5f};
  add_case("collapsed tetrahedron", point);
  add_case("icosahedron", icosphere(0, 1.0));
  add_case("cube", test::cube());
  Arrays g = flat_grid(8);
  g.positions[27] = g.positions[28];  // duplicated point: zero-length edge
  g.positions[35] = {0.5f * (g.positions[34][0] + g.positions[36][0]), g.positions[34][1],
                     0.0f};     // collinear with its row neighbours
  g.positions[44][2] = 1e-30f;  // tiny values
  add_case("grid with degenerate triangles", g);
  Arrays spike = flat_grid(8);
  spike.positions[27][2] = 50.0f;  // a huge outlier
  add_case("grid with a spike", spike);
  Arrays repeated = icosphere(1, 1.0);
  repeated.faces.push_back({3, 3, 5});  // ignored
  add_case("repeated-index face", repeated);
  Arrays wild = icosphere(3, 1.0);  // noise of three edge lengths in random directions: tangled
  {
    Gauss g(31);
    for (Vec3f& p : wild.positions)
      for (float& x : p) x += float(0.6 * g());
  }
  add_case("tangled sphere", wild);
  Arrays far = icosphere(2, 1e-3);
  for (Vec3f& p : far.positions) p[0] += 1000.0f;  // millimetre object a kilometre away
  add_case("far small sphere", far);
  for (std::size_t c = 0; c < meshes.size(); ++c) {
    const std::string& name = names[c];
    const Arrays& mesh = meshes[c];
    for (FitMode mode : {FitMode::Isotropic, FitMode::Anisotropic}) {
      Arrays m = mesh;
      FitOptions o;
      o.mode = mode;
      o.iterations = 5;
      FitReport rep;
      ASSERT_NO_THROW(rep = smooth_cpu(m, o)) << name;
      EXPECT_TRUE(all_finite(m)) << name;
      EXPECT_TRUE(std::isfinite(rep.last_max_move)) << name;
      // Every step moves each vertex at most max_move times its mean spoke h.
      FitInputs in = build_fit_inputs(mesh, o);
      std::vector<Vec3f> pos = to_fit_space(in, mesh.positions), next;
      for (int step = 0; step < 3; ++step) {
        if (step > 0) update_fit_inputs(in, pos);
        fit_step_cpu(in, pos, next);
        for (std::size_t v = 0; v < pos.size(); ++v) {
          const auto& fv = in.vertices[v];
          double h = 0;
          for (std::uint32_t i = 0; i < fv.ring_count; ++i)
            h += std::sqrt(dist2(to_d(pos[in.ring[fv.ring_begin + i]]), to_d(pos[v])));
          h = fv.ring_count ? h / fv.ring_count : 0;
          ASSERT_LE(std::sqrt(dist2(to_d(next[v]), to_d(pos[v]))), o.max_move * h * 1.001 + 1e-6)
              << name << ", vertex " << v << ", step " << step;
        }
        pos.swap(next);
      }
    }
  }
  Arrays single = tri;
  const FitReport rep = smooth_cpu(single, FitOptions{});
  EXPECT_EQ(single.positions, tri.positions);
  EXPECT_EQ(rep.boundary_vertices, 3u);
  EXPECT_EQ(rep.fixed_vertices, 0u);  // free to move along their normal, but 3 points fit no curve
}

TEST(FitSmooth, KeepsNormalsAndColoursConsistent) {
  Arrays m = icosphere(2, 1.0);
  m.normals = vertex_normals(m);
  m.colors.assign(m.positions.size(), {0.2f, 0.4f, 0.6f});
  add_noise(m, m.normals, 0.02, 3);
  const auto colors = m.colors;
  FitOptions o;
  o.iterations = 0;
  Arrays unchanged = m;
  EXPECT_EQ(smooth_cpu(unchanged, o).iterations, 0);
  EXPECT_EQ(unchanged.positions, m.positions);
  smooth_cpu(m, FitOptions{});
  EXPECT_EQ(m.colors, colors);
  const auto fresh = vertex_normals(m);
  for (std::size_t v = 0; v < fresh.size(); ++v)
    for (int k = 0; k < 3; ++k) EXPECT_FLOAT_EQ(m.normals[v][k], fresh[v][k]);
}

}  // namespace
}  // namespace fusion::mesh
