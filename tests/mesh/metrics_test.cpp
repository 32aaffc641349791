// Mesh metrics against analytic truth (concentric spheres, planes, known triangles and colours)
// and the nearest-triangle index against an independent brute force.

#include "mesh/metrics.hpp"
#include "mesh/vec3.hpp"

#include <gtest/gtest.h>

#include "tests/support/expect_invalid.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace fusion::mesh {
namespace {

using namespace vec;

constexpr double kPi = 3.14159265358979323846;

// An icosahedron subdivided `level` times (each triangle into four), projected onto the sphere of
// `radius` about the origin; faces wound counter-clockwise seen from outside.
Arrays icosphere(int level, double radius) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<D3> unit{{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                       {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (D3& v : unit) v = scale(v, 1 / norm(v));
  std::vector<Triangle> faces{{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                              {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                              {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                              {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> midpoints;
    auto midpoint = [&](std::uint32_t i, std::uint32_t j) {
      auto key = std::minmax(i, j);
      auto [it, inserted] = midpoints.try_emplace(key, static_cast<std::uint32_t>(unit.size()));
      if (inserted) {
        D3 m = add(unit[i], unit[j]);
        unit.push_back(scale(m, 1 / norm(m)));
      }
      return it->second;
    };
    std::vector<Triangle> finer;
    finer.reserve(faces.size() * 4);
    for (const Triangle& f : faces) {
      std::uint32_t ab = midpoint(f[0], f[1]), bc = midpoint(f[1], f[2]), ca = midpoint(f[2], f[0]);
      finer.push_back({f[0], ab, ca});
      finer.push_back({f[1], bc, ab});
      finer.push_back({f[2], ca, bc});
      finer.push_back({ab, bc, ca});
    }
    faces = std::move(finer);
  }
  Arrays m;
  for (const D3& u : unit) {
    m.positions.push_back({static_cast<float>(radius * u[0]), static_cast<float>(radius * u[1]),
                           static_cast<float>(radius * u[2])});
  }
  m.faces = std::move(faces);
  return m;
}

// A square grid of n x n vertices over [0, 1]^2 at height z, two triangles per cell.
Arrays grid_plane(std::uint32_t n, float z) {
  Arrays m;
  for (std::uint32_t j = 0; j < n; ++j) {
    for (std::uint32_t i = 0; i < n; ++i) {
      m.positions.push_back({static_cast<float>(i) / (n - 1), static_cast<float>(j) / (n - 1), z});
    }
  }
  for (std::uint32_t j = 0; j + 1 < n; ++j) {
    for (std::uint32_t i = 0; i + 1 < n; ++i) {
      std::uint32_t v = j * n + i;
      m.faces.push_back({v, v + 1, v + n + 1});
      m.faces.push_back({v, v + n + 1, v + n});
    }
  }
  return m;
}

// How far the flat faces of a mesh inscribed in the sphere of `radius` (about the origin) dip
// below it: each face lies in the disc cut from the sphere by its plane, whose radius is the face's
// circumradius rho, so no point of it is nearer the centre than sqrt(r^2 - rho^2). (The sagitta of
// the longest edge, r (1 - cos(theta / 2)), is not enough: an equilateral face's centre dips 4/3
// as deep as its edges' midpoints.)
double max_dip(const Arrays& m, double radius) {
  double dip = 0;
  for (const Triangle& f : m.faces) {
    D3 a = to_d(m.positions[f[0]]), b = to_d(m.positions[f[1]]), c = to_d(m.positions[f[2]]);
    double twice_area = norm(cross(sub(b, a), sub(c, a)));
    double rho = norm(sub(b, a)) * norm(sub(c, b)) * norm(sub(a, c)) / (2 * twice_area);
    dip = std::max(dip, radius - std::sqrt(radius * radius - rho * rho));
  }
  return dip;
}

// Distance from p to segment ab by the clamped projection.
double segment_distance(const D3& p, const D3& a, const D3& b) {
  D3 d = sub(b, a);
  double dd = dot(d, d);
  double t = dd > 0 ? std::clamp(dot(sub(p, a), d) / dd, 0.0, 1.0) : 0.0;
  return norm(sub(p, add(a, scale(d, t))));
}

// Distance from p to triangle abc another way than the index: the distance to the plane where p
// projects inside the triangle, else the nearest edge.
double brute_distance(const D3& p, const D3& a, const D3& b, const D3& c) {
  double best =
      std::min({segment_distance(p, a, b), segment_distance(p, b, c), segment_distance(p, c, a)});
  D3 n = cross(sub(b, a), sub(c, a));
  double nn = dot(n, n);
  if (nn > 0) {
    D3 q = sub(p, scale(n, dot(sub(p, a), n) / nn));
    bool inside = dot(cross(sub(b, a), sub(q, a)), n) >= 0 &&
                  dot(cross(sub(c, b), sub(q, b)), n) >= 0 &&
                  dot(cross(sub(a, c), sub(q, c)), n) >= 0;
    if (inside) best = std::min(best, std::abs(dot(sub(p, a), n)) / std::sqrt(nn));
  }
  return best;
}

double brute_nearest(const Arrays& m, const D3& p) {
  double best = std::numeric_limits<double>::infinity();
  for (const Triangle& f : m.faces) {
    best = std::min(best, brute_distance(p, to_d(m.positions[f[0]]), to_d(m.positions[f[1]]),
                                         to_d(m.positions[f[2]])));
  }
  return best;
}

double face_distance(const Arrays& m, std::uint32_t face, const D3& p) {
  const Triangle& f = m.faces[face];
  return brute_distance(p, to_d(m.positions[f[0]]), to_d(m.positions[f[1]]),
                        to_d(m.positions[f[2]]));
}

using test::expect_invalid;

// m rotated by `angle` radians about the unit axis `u` (Rodrigues).
Arrays rotated(Arrays m, const D3& u, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  for (Vec3f& p : m.positions) {
    const D3 v = to_d(p);
    const D3 r = add(add(scale(v, c), scale(cross(u, v), s)), scale(u, dot(u, v) * (1 - c)));
    p = {static_cast<float>(r[0]), static_cast<float>(r[1]), static_cast<float>(r[2])};
  }
  return m;
}

Arrays reversed(Arrays m) {
  for (Triangle& f : m.faces) std::swap(f[1], f[2]);
  return m;
}

// 2000 random triangles in [-1.15, 1.15]^3 and a few degenerate ones (a repeated vertex, exactly
// collinear vertices, all three at one point).
Arrays triangle_soup(std::mt19937_64& rng) {
  std::uniform_real_distribution<float> centre(-1, 1), offset(-0.15f, 0.15f);
  Arrays m;
  for (std::uint32_t t = 0; t < 2000; ++t) {
    Vec3f c{centre(rng), centre(rng), centre(rng)};
    for (int k = 0; k < 3; ++k) {
      m.positions.push_back({c[0] + offset(rng), c[1] + offset(rng), c[2] + offset(rng)});
    }
    m.faces.push_back({3 * t, 3 * t + 1, 3 * t + 2});
  }
  auto v = static_cast<std::uint32_t>(m.positions.size());
  m.positions.push_back({0.25f, 0.5f, 0.75f});
  m.positions.push_back({0.375f, 0.5f, 0.8125f});
  m.positions.push_back({0.5f, 0.5f, 0.875f});  // collinear with the two before
  m.positions.push_back({-0.5f, 0.25f, 0.125f});
  m.faces.push_back({v, v + 1, v + 2});
  m.faces.push_back({v + 2, v, v + 1});
  m.faces.push_back({v + 3, v + 3, v});
  m.faces.push_back({v + 3, v + 3, v + 3});
  return m;
}

TEST(TriangleIndex, MatchesBruteForceOnRandomSoup) {
  std::mt19937_64 rng(7);
  const Arrays soup = triangle_soup(rng);
  const TriangleIndex index(soup);
  EXPECT_EQ(index.face_count(), soup.faces.size());

  std::uniform_real_distribution<double> box(-1.5, 1.5), unit(0, 1), far(50, 200);
  std::normal_distribution<double> gauss;
  std::uniform_int_distribution<std::size_t> pick_vertex(0, soup.positions.size() - 1);
  std::uniform_int_distribution<std::size_t> pick_face(0, soup.faces.size() - 1);
  std::vector<D3> queries;
  for (int i = 0; i < 200; ++i) queries.push_back({box(rng), box(rng), box(rng)});
  for (int i = 0; i < 100; ++i) {
    D3 dir{gauss(rng), gauss(rng), gauss(rng)};
    queries.push_back(scale(dir, far(rng) / norm(dir)));
  }
  std::vector<D3> on_vertices;
  for (int i = 0; i < 100; ++i) on_vertices.push_back(to_d(soup.positions[pick_vertex(rng)]));
  for (int i = 0; i < 100; ++i) {
    const Triangle& f = soup.faces[pick_face(rng)];
    int e = i % 3;
    D3 a = to_d(soup.positions[f[e]]), b = to_d(soup.positions[f[(e + 1) % 3]]);
    queries.push_back(add(a, scale(sub(b, a), unit(rng))));
  }

  for (const D3& p : queries) {
    const TriangleIndex::Hit hit = index.nearest(p);
    EXPECT_NEAR(hit.distance, brute_nearest(soup, p), 1e-9);
    EXPECT_NEAR(norm(sub(hit.point, p)), hit.distance, 1e-12);
    ASSERT_LT(hit.face, soup.faces.size());
    EXPECT_LT(face_distance(soup, hit.face, hit.point), 1e-9);
  }
  for (const D3& p : on_vertices) {
    const TriangleIndex::Hit hit = index.nearest(p);
    EXPECT_EQ(hit.distance, 0.0);
    EXPECT_EQ(hit.point, p);
  }
}

TEST(TriangleIndex, DegenerateTrianglesAreTheirEdges) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 1, 0}, {3, 3, 3}};
  m.faces = {{0, 1, 2}, {3, 3, 0}, {4, 4, 4}, {1, 2, 0}};
  const TriangleIndex index(m);
  for (const D3& p : std::vector<D3>{{0.5, 1, 0},
                                     {-1, -1, 0},
                                     {2.5, 0.2, 0},
                                     {0, 0.5, 0},
                                     {3, 3, 4},
                                     {1, 0, 0},
                                     {10, 0, 0}}) {
    const TriangleIndex::Hit hit = index.nearest(p);
    ASSERT_TRUE(std::isfinite(hit.distance));
    EXPECT_NEAR(hit.distance, brute_nearest(m, p), 1e-12);
    EXPECT_NEAR(norm(sub(hit.point, p)), hit.distance, 1e-12);
  }
}

TEST(TriangleIndex, CoincidentTrianglesAndSinglePoint) {
  // 1000 copies of one triangle (every centre coincides) and 200 triangles collapsed to a point.
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {5, 5, 5}};
  for (int i = 0; i < 1000; ++i) m.faces.push_back({0, 1, 2});
  for (int i = 0; i < 200; ++i) m.faces.push_back({3, 3, 3});
  const TriangleIndex index(m);
  const TriangleIndex::Hit above = index.nearest({0.25, 0.25, 2});
  EXPECT_DOUBLE_EQ(above.distance, 2.0);
  EXPECT_LT(above.face, 1000u);
  const TriangleIndex::Hit near_point = index.nearest({5, 5, 6});
  EXPECT_DOUBLE_EQ(near_point.distance, 1.0);
  EXPECT_GE(near_point.face, 1000u);
  EXPECT_EQ(near_point.point, (D3{5, 5, 5}));
}

TEST(Metrics, EmptyMeshes) {
  const Arrays sphere = icosphere(1, 1.0);
  EXPECT_TRUE(vertex_normals(Arrays{}).empty());
  EXPECT_TRUE(face_normals(Arrays{}).empty());
  const SurfaceDistance d = surface_distance(Arrays{}, sphere);
  EXPECT_EQ(d.a_to_b.samples, 0u);  // no vertices to measure
  EXPECT_EQ(d.b_to_a.samples, 0u);  // no surface to measure against
  EXPECT_EQ(normal_error(Arrays{}, sphere).samples, 0u);
  expect_invalid([] { surface_distance(Arrays{}, Arrays{}); }, {"neither"});
  expect_invalid([] { intensity_histogram(Arrays{}); }, {"no colours"});
}

TEST(TriangleIndex, RejectsBadInput) {
  Arrays cloud;
  cloud.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  expect_invalid([&] { TriangleIndex index(cloud); }, {"TriangleIndex", "no faces"});
  expect_invalid([] { TriangleIndex index(Arrays{}); }, {"no faces"});

  Arrays bad = cloud;
  bad.faces = {{0, 1, 2}, {0, 1, 7}};
  expect_invalid([&] { TriangleIndex index(bad); }, {"face 1", "7", "out of range"});

  Arrays nan = cloud;
  nan.positions[2][1] = std::numeric_limits<float>::quiet_NaN();
  nan.faces = {{0, 1, 2}};
  expect_invalid([&] { TriangleIndex index(nan); }, {"face 0", "vertex 2", "non-finite"});

  Arrays ok = cloud;
  ok.faces = {{0, 1, 2}};
  const TriangleIndex index(ok);
  expect_invalid([&] { (void)index.nearest({0, std::nan(""), 0}); }, {"non-finite"});
  expect_invalid(
      [&] {
        (void)index.nearest({0, 0, std::numeric_limits<double>::infinity()});
      },
      {"non-finite"});
}

TEST(SurfaceDistance, ConcentricSpheres) {
  // Turned so that the outer vertices do not sit on the rays through the inner ones (nor through
  // the midpoints of the inner edges).
  const D3 axis = scale(D3{1, 2, 3}, 1 / std::sqrt(14.0));
  const Arrays inner = icosphere(4, 1.0), outer = rotated(icosphere(5, 1.1), axis, 0.3);
  const double dip_inner = max_dip(inner, 1.0), dip_outer = max_dip(outer, 1.1);
  const double bound = std::max(dip_inner, dip_outer);
  ASSERT_GT(bound, 0);
  ASSERT_LT(bound, 0.01);
  const double slack = 1e-6;  // float vertices

  // An inner vertex (radius 1) lies inside the outer polyhedron, which holds the ball of radius
  // 1.1 - dip_outer and lies within that of 1.1; an outer vertex (radius 1.1) lies outside the
  // inner one, between the balls of radius 1 - dip_inner and 1.
  const SurfaceDistance d = surface_distance(inner, outer);
  EXPECT_EQ(d.a_to_b.samples, inner.positions.size());
  EXPECT_EQ(d.b_to_a.samples, outer.positions.size());
  for (const DistanceStats* s : {&d.a_to_b, &d.b_to_a}) {
    EXPECT_NEAR(s->mean, 0.1, bound + slack);
    EXPECT_NEAR(s->rms, 0.1, bound + slack);
    EXPECT_LE(s->max, 0.1 + bound + slack);
    EXPECT_GE(s->rms, s->mean);
    EXPECT_GE(s->max, s->rms);
  }
  EXPECT_GE(d.a_to_b.mean, 0.1 - dip_outer - slack);
  EXPECT_LE(d.a_to_b.max, 0.1 + slack);
  EXPECT_GE(d.b_to_a.mean, 0.1 - slack);
  EXPECT_LE(d.b_to_a.max, 0.1 + dip_inner + slack);
  EXPECT_EQ(d.hausdorff(), std::max(d.a_to_b.max, d.b_to_a.max));
}

TEST(SurfaceDistance, MeshToItselfIsExactlyZero) {
  const Arrays sphere = icosphere(4, 1.0);
  const SurfaceDistance d = surface_distance(sphere, sphere);
  EXPECT_EQ(d.a_to_b.samples, sphere.positions.size());
  EXPECT_EQ(d.a_to_b.max, 0.0);
  EXPECT_EQ(d.b_to_a.max, 0.0);
  EXPECT_EQ(d.a_to_b.rms, 0.0);
  EXPECT_EQ(d.hausdorff(), 0.0);
}

TEST(SurfaceDistance, TranslatedPlane) {
  const Arrays a = grid_plane(41, 0.0f), b = grid_plane(41, 0.05f);
  const SurfaceDistance d = surface_distance(a, b);
  for (const DistanceStats* s : {&d.a_to_b, &d.b_to_a}) {
    EXPECT_EQ(s->samples, a.positions.size());
    EXPECT_NEAR(s->mean, 0.05, 1e-7);
    EXPECT_NEAR(s->rms, 0.05, 1e-7);
    EXPECT_NEAR(s->max, 0.05, 1e-7);
  }
}

TEST(SurfaceDistance, PointCloudIsASourceOnly) {
  Arrays cloud = icosphere(3, 1.05);
  cloud.faces.clear();
  const Arrays sphere = icosphere(3, 1.0);

  const SurfaceDistance d = surface_distance(cloud, sphere);
  EXPECT_EQ(d.a_to_b.samples, cloud.positions.size());
  EXPECT_NEAR(d.a_to_b.mean, 0.05, 1e-6);  // the same vertex directions, 0.05 further out
  EXPECT_EQ(d.b_to_a.samples, 0u);
  EXPECT_EQ(d.b_to_a.max, 0.0);
  EXPECT_EQ(d.hausdorff(), d.a_to_b.max);

  const SurfaceDistance r = surface_distance(sphere, cloud);
  EXPECT_EQ(r.a_to_b.samples, 0u);
  EXPECT_EQ(r.b_to_a.samples, cloud.positions.size());
  EXPECT_EQ(r.b_to_a.mean, d.a_to_b.mean);

  expect_invalid([&] { surface_distance(cloud, cloud); }, {"surface_distance", "neither"});
}

TEST(SurfaceDistance, DeterministicAndMatchesSerialSum) {
  const Arrays a = icosphere(5, 1.02), b = icosphere(3, 1.0);
  const SurfaceDistance first = surface_distance(a, b), second = surface_distance(a, b);
  EXPECT_EQ(first.a_to_b.mean, second.a_to_b.mean);
  EXPECT_EQ(first.a_to_b.rms, second.a_to_b.rms);
  EXPECT_EQ(first.a_to_b.max, second.a_to_b.max);
  EXPECT_EQ(first.b_to_a.mean, second.b_to_a.mean);

  const TriangleIndex index(b);
  const DistanceStats direct = distance_to_surface(a.positions, index);
  EXPECT_EQ(direct.mean, first.a_to_b.mean);
  EXPECT_EQ(direct.rms, first.a_to_b.rms);
  EXPECT_EQ(direct.max, first.a_to_b.max);

  double sum = 0, sum2 = 0, max = 0;
  for (const Vec3f& p : a.positions) {
    double d = index.nearest(to_d(p)).distance;
    sum += d;
    sum2 += d * d;
    max = std::max(max, d);
  }
  const auto n = static_cast<double>(a.positions.size());
  EXPECT_NEAR(direct.mean, sum / n, 1e-12);
  EXPECT_NEAR(direct.rms, std::sqrt(sum2 / n), 1e-12);
  EXPECT_EQ(direct.max, max);

  const DistanceStats none = distance_to_surface({}, index);
  EXPECT_EQ(none.samples, 0u);
  EXPECT_EQ(none.mean, 0.0);
}

TEST(SurfaceDistance, RejectsBadInput) {
  const Arrays sphere = icosphere(1, 1.0);
  Arrays bad = sphere;
  bad.faces[3][2] = 1000;
  expect_invalid([&] { surface_distance(sphere, bad); }, {"surface_distance: b", "face 3", "1000"});
  expect_invalid([&] { surface_distance(bad, sphere); }, {"surface_distance: a", "face 3"});

  Arrays nan = sphere;
  nan.positions.push_back({0, std::numeric_limits<float>::infinity(), 0});  // used by no face
  expect_invalid([&] { surface_distance(nan, sphere); },
                 {"surface_distance: a", "vertex " + std::to_string(sphere.positions.size())});

  const TriangleIndex index(sphere);
  std::vector<Vec3f> points{{0, 0, 0}, {std::nanf(""), 0, 0}};
  expect_invalid([&] { distance_to_surface(points, index); }, {"distance_to_surface", "point 1"});
}

TEST(Normals, SphereVertexNormalsAreRadial) {
  const Arrays sphere = icosphere(4, 1.0);
  const std::vector<Vec3f> normals = vertex_normals(sphere);
  ASSERT_EQ(normals.size(), sphere.positions.size());
  double worst = 0;
  for (std::size_t v = 0; v < normals.size(); ++v) {
    EXPECT_NEAR(norm(to_d(normals[v])), 1.0, 1e-6);
    worst = std::max(worst, angle_deg(to_d(normals[v]), to_d(sphere.positions[v])));
  }
  // Each face normal is within asin(rho / r) of its vertices' radii (rho: its circumradius), so
  // any positive combination of them is too: 2.7 degrees at level 4. The nearly symmetric fans
  // do far better (0.34 degrees).
  EXPECT_LT(worst, 0.5);

  const std::vector<Vec3f> faces = face_normals(sphere);
  ASSERT_EQ(faces.size(), sphere.faces.size());
  for (std::size_t f = 0; f < faces.size(); ++f) {
    const Triangle& t = sphere.faces[f];
    const D3 a = to_d(sphere.positions[t[0]]), b = to_d(sphere.positions[t[1]]),
             c = to_d(sphere.positions[t[2]]), n = to_d(faces[f]);
    EXPECT_NEAR(norm(n), 1.0, 1e-6);
    EXPECT_NEAR(dot(n, sub(b, a)) / norm(sub(b, a)), 0.0, 1e-6);
    EXPECT_NEAR(dot(n, sub(c, a)) / norm(sub(c, a)), 0.0, 1e-6);
    EXPECT_LT(angle_deg(n, add(add(a, b), c)), 1.0);  // outward
  }
}

TEST(Normals, KnownAndDegenerateFaces) {
  Arrays m;
  m.positions = {{0, 0, 0}, {2, 0, 0}, {0, 3, 0}, {1, 0, 0}, {5, 5, 5}};
  m.faces = {{0, 1, 2}, {0, 3, 1}, {0, 0, 2}};  // one proper, one collinear, one repeated index
  const std::vector<Vec3f> faces = face_normals(m);
  ASSERT_EQ(faces.size(), 3u);
  EXPECT_EQ(faces[0], (Vec3f{0, 0, 1}));
  EXPECT_EQ(faces[1], (Vec3f{0, 0, 0}));
  EXPECT_EQ(faces[2], (Vec3f{0, 0, 0}));

  const std::vector<Vec3f> vertices = vertex_normals(m);
  ASSERT_EQ(vertices.size(), 5u);
  EXPECT_EQ(vertices[0], (Vec3f{0, 0, 1}));
  EXPECT_EQ(vertices[2], (Vec3f{0, 0, 1}));
  EXPECT_EQ(vertices[3], (Vec3f{0, 0, 0}));  // only in a degenerate face
  EXPECT_EQ(vertices[4], (Vec3f{0, 0, 0}));  // in no face

  // Two faces folded onto each other cancel.
  Arrays fold;
  fold.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  fold.faces = {{0, 1, 2}, {0, 2, 1}};
  for (const Vec3f& n : vertex_normals(fold)) EXPECT_EQ(n, (Vec3f{0, 0, 0}));

  m.faces.push_back({0, 1, 9});
  expect_invalid([&] { vertex_normals(m); }, {"vertex_normals", "face 3", "9"});
  expect_invalid([&] { face_normals(m); }, {"face_normals", "face 3"});
}

TEST(NormalError, SphereAgainstFinerSphere) {
  const Arrays coarse = icosphere(3, 1.0), fine = icosphere(5, 1.0);
  const NormalError e = normal_error(coarse, fine);
  EXPECT_EQ(e.samples, coarse.positions.size());
  EXPECT_LT(e.mean_deg, 2.0);
  EXPECT_LE(e.mean_deg, e.rms_deg);
  EXPECT_LE(e.rms_deg, e.max_deg);
  EXPECT_LE(e.p95_deg, e.max_deg);
  EXPECT_LT(e.max_deg, 3.0);  // a level-5 face spans under 2.5 degrees of arc

  // The mesh's own normals take precedence: the analytic ones, one zeroed (skipped).
  Arrays with_normals = coarse;
  for (const Vec3f& p : coarse.positions) {
    D3 u = scale(to_d(p), 1 / norm(to_d(p)));
    with_normals.normals.push_back(
        {static_cast<float>(u[0]), static_cast<float>(u[1]), static_cast<float>(u[2])});
  }
  with_normals.normals[5] = {0, 0, 0};
  with_normals.faces.clear();  // a point cloud with normals is measurable too
  const NormalError analytic = normal_error(with_normals, fine);
  EXPECT_EQ(analytic.samples, coarse.positions.size() - 1);
  EXPECT_LT(analytic.mean_deg, 2.0);

  with_normals.normals.pop_back();
  expect_invalid([&] { normal_error(with_normals, fine); }, {"normal_error", "normals"});
}

TEST(NormalError, FlippedReference) {
  const Arrays coarse = icosphere(3, 1.0), flipped = reversed(icosphere(5, 1.0));
  const NormalError e = normal_error(coarse, flipped);
  EXPECT_EQ(e.samples, coarse.positions.size());
  EXPECT_GT(e.mean_deg, 178.0);
  EXPECT_GT(e.p95_deg, 177.0);
  const NormalError folded = normal_error(coarse, flipped, true);
  EXPECT_LT(folded.mean_deg, 2.0);
  EXPECT_LT(folded.max_deg, 3.0);
  const NormalError straight = normal_error(coarse, icosphere(5, 1.0));
  EXPECT_NEAR(folded.mean_deg, straight.mean_deg, 1e-9);
}

TEST(NormalError, FaceNormalsAgainstAFinerAndAFlippedSphere) {
  const Arrays coarse = icosphere(3, 1.0), fine = icosphere(5, 1.0);
  const NormalError e = face_normal_error(coarse, fine);
  EXPECT_EQ(e.samples, coarse.faces.size());
  // A level-3 face's normal is the sphere's at its centroid; the level-5 faces there differ from
  // it by about a level-5 face's angular size (~1.2 degrees).
  EXPECT_LT(e.mean_deg, 2.0);
  EXPECT_LT(e.max_deg, 3.0);
  EXPECT_GT(face_normal_error(coarse, reversed(fine)).mean_deg, 178.0);
  EXPECT_NEAR(face_normal_error(coarse, reversed(fine), true).mean_deg, e.mean_deg, 1e-9);
  EXPECT_EQ(face_normal_error(fine, fine).max_deg, 0.0);
  Arrays cloud = fine;
  cloud.faces.clear();
  EXPECT_EQ(face_normal_error(cloud, fine).samples, 0u);  // nothing to measure
  expect_invalid([&] { face_normal_error(fine, cloud); }, {"face_normal_error", "no faces"});
}

TEST(NormalError, RejectsBadInput) {
  const Arrays sphere = icosphere(1, 1.0);
  Arrays cloud = sphere;
  cloud.faces.clear();
  expect_invalid([&] { normal_error(sphere, cloud); }, {"normal_error", "reference", "no faces"});
  Arrays bad = sphere;
  bad.faces[2][0] = 99;
  expect_invalid([&] { normal_error(sphere, bad); }, {"normal_error: reference", "face 2"});
  expect_invalid([&] { normal_error(bad, sphere); }, {"normal_error: mesh", "face 2"});
}

TEST(AngleStats, KnownTriangles) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0.5f, static_cast<float>(std::sqrt(3.0) / 2), 0},
                 {0, 1, 0}, {2, 0, 0}, {1, 0, 0}};
  m.faces = {
      {0, 1, 2},  // equilateral
      {0, 1, 3},  // right isosceles
      {0, 1, 4},  // collinear
      {0, 0, 1},  // repeated index
      {1, 5, 3},  // vertices 1 and 5 coincide
  };
  const AngleStats s = angle_stats(m);
  EXPECT_EQ(s.triangles, 2u);
  EXPECT_EQ(s.degenerate, 3u);
  EXPECT_NEAR(s.min_deg, 45.0, 1e-12);
  EXPECT_NEAR(s.max_deg, 90.0, 1e-12);
  EXPECT_NEAR(s.mean_min_deg, 52.5, 1e-5);
  EXPECT_NEAR(s.p5_min_deg, 45.0, 1e-12);  // rank ceil(0.05 * 2) = 1
  std::array<std::size_t, 12> expected{};
  expected[9] = 1;   // 45 in [45, 50)
  expected[11] = 1;  // 60 in [55, 60]
  EXPECT_EQ(s.min_angle_histogram, expected);
}

TEST(AngleStats, PercentileAndBinsOnAFan) {
  // Isosceles triangles with apex angles 0.5, 1.5, ..., 39.5 degrees: those are their minima.
  Arrays m;
  m.positions.push_back({0, 0, 0});
  m.positions.push_back({1, 0, 0});
  for (std::uint32_t k = 0; k < 40; ++k) {
    double apex = (k + 0.5) * kPi / 180;
    m.positions.push_back(
        {static_cast<float>(std::cos(apex)), static_cast<float>(std::sin(apex)), 0});
    m.faces.push_back({0, 1, k + 2});
  }
  const AngleStats s = angle_stats(m);
  EXPECT_EQ(s.triangles, 40u);
  EXPECT_EQ(s.degenerate, 0u);
  EXPECT_NEAR(s.min_deg, 0.5, 1e-4);
  EXPECT_NEAR(s.max_deg, 89.75, 1e-4);
  EXPECT_NEAR(s.mean_min_deg, 20.0, 1e-4);
  EXPECT_NEAR(s.p5_min_deg, 1.5, 1e-4);  // rank ceil(0.05 * 40) = 2
  std::array<std::size_t, 12> expected{5, 5, 5, 5, 5, 5, 5, 5, 0, 0, 0, 0};
  EXPECT_EQ(s.min_angle_histogram, expected);

  const AngleStats empty = angle_stats(Arrays{});
  EXPECT_EQ(empty.triangles, 0u);
  EXPECT_EQ(empty.min_deg, 0.0);

  m.faces.push_back({0, 100, 1});
  expect_invalid([&] { angle_stats(m); }, {"angle_stats", "face 40", "100"});
}

TEST(IntensityHistogram, KnownColours) {
  Arrays m;
  m.positions.resize(7, Vec3f{0, 0, 0});
  m.colors = {{0.5f, 0.5f, 0.5f}, {1, 1, 1},     {0, 0, 0},         {1, 0, 0},
              {1.5f, 2, 1},       {-0.2f, 0, 0}, {0.2f, 0.4f, 0.6f}};
  const std::array<std::uint64_t, 256> h = intensity_histogram(m);
  EXPECT_EQ(h[128], 1u);  // round(127.5)
  EXPECT_EQ(h[255], 2u);  // white, and an over-bright colour clamped
  EXPECT_EQ(h[0], 2u);    // black, and a negative one clamped
  EXPECT_EQ(h[85], 1u);   // pure red: I = 1/3
  EXPECT_EQ(h[102], 1u);  // I = 0.4, 255 * 0.4 = 102
  std::uint64_t total = 0;
  for (std::uint64_t c : h) total += c;
  EXPECT_EQ(total, 7u);
}

TEST(IntensityHistogram, AreaWeighted) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {2, 1, 0}, {0, 3, 0}};
  m.faces = {{0, 1, 2}, {2, 3, 4}};  // areas 0.5 and 2
  m.colors = {{0, 0, 0}, {0, 0, 0}, {0.5f, 0.5f, 0.5f}, {1, 1, 1}, {1, 1, 1}};
  const std::array<double, 256> h = intensity_histogram_weighted(m);
  EXPECT_NEAR(h[0], 1.0 / 3, 1e-12);
  EXPECT_NEAR(h[128], 0.5 / 3 + 2.0 / 3, 1e-12);
  EXPECT_NEAR(h[255], 4.0 / 3, 1e-12);
  double total = 0;
  for (double w : h) total += w;
  EXPECT_NEAR(total, 2.5, 1e-12);
}

TEST(VertexAreas, ThirdsOfIncidentFaces) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {2, 1, 0}, {0, 3, 0}, {5, 5, 5}};
  m.faces = {{0, 1, 2}, {2, 3, 4}, {0, 0, 1}};  // areas 0.5, 2 and a degenerate one
  const std::vector<double> a = vertex_areas(m);
  ASSERT_EQ(a.size(), 6u);
  const std::array<double, 6> expected{0.5 / 3, 0.5 / 3, 0.5 / 3 + 2.0 / 3, 2.0 / 3, 2.0 / 3, 0};
  for (int v = 0; v < 6; ++v) EXPECT_NEAR(a[v], expected[v], 1e-12) << "vertex " << v;
  m.faces.push_back({0, 1, 6});
  expect_invalid([&] { vertex_areas(m); }, {"vertex_areas", "face 3", "6"});
  EXPECT_EQ(vertex_areas(Arrays{}).size(), 0u);
}

TEST(IntensityHistogram, RejectsBadInput) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.faces = {{0, 1, 2}};
  expect_invalid([&] { intensity_histogram(m); }, {"intensity_histogram", "no colours"});
  expect_invalid([&] { intensity_histogram_weighted(m); }, {"no colours"});
  m.colors = {{0, 0, 0}, {1, 1, 1}};
  expect_invalid([&] { intensity_histogram(m); }, {"2 colours for 3 vertices"});
  m.colors.push_back({0, std::nanf(""), 0});
  expect_invalid([&] { intensity_histogram(m); }, {"vertex 2", "not finite"});
  m.colors.back() = {0, 0, 0};
  m.faces.push_back({0, 1, 3});
  expect_invalid([&] { intensity_histogram_weighted(m); }, {"face 1", "3"});
}

}  // namespace
}  // namespace fusion::mesh
