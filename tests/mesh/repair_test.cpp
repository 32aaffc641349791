// Repair that keeps meshes whole: duplicate faces, fins and small flaps hanging from an edge, and
// spheres touching at a vertex or along an edge, each on an icosphere. Components and boundary
// edges may grow only where a manifold split is really needed.

#include "mesh/repair.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <utility>

#include "mesh/check.hpp"
#include "tests/mesh/shapes.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;

struct Outcome {
  Arrays mesh;
  RepairReport report;
  CheckReport check;
};

Outcome repaired(const Arrays& in) {
  Outcome o;
  o.mesh = repair(in, &o.report);
  o.check = check(o.mesh);
  EXPECT_TRUE(o.check.clean()) << ::testing::PrintToString(o.check.problems());
  EXPECT_EQ(o.report.components_after, o.check.components);
  EXPECT_EQ(o.report.boundary_edges_after, o.check.boundary_edges);
  return o;
}

Vec3f to_f(const D3& p) {
  return {float(p[0]), float(p[1]), float(p[2])};
}

// The outward unit normal of the sphere at the midpoint of edge (a, b).
D3 out_at(const Arrays& m, std::uint32_t a, std::uint32_t b) {
  const D3 mid = scale(add(to_d(m.positions[a]), to_d(m.positions[b])), 0.5);
  return scale(mid, 1 / norm(mid));
}

// Hangs a strip one cell wide and `cells` cells long off edge (a, b) of a sphere, along the
// outward normal (2 cells faces per strip): a fin for cells = 1 is one triangle.
void hang_strip(Arrays& m, std::uint32_t a, std::uint32_t b, int cells, double cell) {
  const D3 n = out_at(m, a, b);
  if (cells == 0) {
    const D3 mid = scale(add(to_d(m.positions[a]), to_d(m.positions[b])), 0.5);
    m.positions.push_back(to_f(add(mid, scale(n, cell))));
    m.faces.push_back({a, b, static_cast<std::uint32_t>(m.positions.size() - 1)});
    return;
  }
  std::uint32_t lo = a, hi = b;
  for (int j = 1; j <= cells; ++j) {
    const auto base = static_cast<std::uint32_t>(m.positions.size());
    m.positions.push_back(to_f(add(to_d(m.positions[a]), scale(n, j * cell))));
    m.positions.push_back(to_f(add(to_d(m.positions[b]), scale(n, j * cell))));
    m.faces.push_back({lo, hi, base + 1});
    m.faces.push_back({lo, base + 1, base});
    lo = base, hi = base + 1;
  }
}

TEST(Repair, DuplicateFacesGoAndTheSphereStaysClosed) {
  const Arrays sphere = test::icosphere(3, 1.0);  // 1280 faces
  Arrays m = sphere;
  std::mt19937 rng(5);
  for (int i = 0; i < 60; ++i) {
    Triangle t = sphere.faces[rng() % sphere.faces.size()];
    if (i % 3 == 1) std::swap(t[1], t[2]);  // reversed copy
    if (i % 3 == 2) {                       // unwelded copy, as STL stores it
      for (auto& v : t) {
        m.positions.push_back(m.positions[v]);
        v = static_cast<std::uint32_t>(m.positions.size() - 1);
      }
    }
    m.faces.push_back(t);
  }
  const Outcome o = repaired(m);
  EXPECT_EQ(o.mesh.faces.size(), sphere.faces.size());
  EXPECT_EQ(o.mesh.positions.size(), sphere.positions.size());
  EXPECT_GE(o.report.dropped_duplicate_faces, 50u);  // some draws repeat a face
  EXPECT_EQ(o.report.split_vertices, 0u);
  EXPECT_EQ(o.report.components_before, 1u);
  EXPECT_EQ(o.report.components_after, 1u);
  EXPECT_EQ(o.report.boundary_edges_after, 0u);
  EXPECT_TRUE(o.check.closed());
}

TEST(Repair, FinsAndSmallFlapsAreDroppedLargeFlapsSplitOff) {
  const Arrays sphere = test::icosphere(3, 1.0);
  const double h = test::mean_edge(sphere);
  // Fins (one triangle) and flaps of 2 x 1, 2 x 4 and 2 x 8 triangles on distinct edges.
  Arrays m = sphere;
  int e = 0;
  std::size_t dangling = 0;
  for (int cells : {0, 0, 0, 1, 2, 4, 8}) {
    const Triangle& f = sphere.faces[97 * e++];
    hang_strip(m, f[0], f[1], cells, h);
    dangling += cells == 0 ? 1 : 2 * cells;
  }
  Outcome o = repaired(m);
  EXPECT_EQ(o.report.components_before, 1u);
  EXPECT_EQ(o.report.boundary_edges_before, 3u * 2 + (3 + 5 + 9 + 17));  // 2 cells + 1 each
  EXPECT_EQ(o.report.dropped_dangling_faces, dangling);
  EXPECT_EQ(o.report.split_vertices, 0u);
  EXPECT_EQ(o.report.components_after, 1u);
  EXPECT_EQ(o.report.boundary_edges_after, 0u);
  EXPECT_EQ(o.mesh.faces.size(), sphere.faces.size());
  EXPECT_EQ(o.mesh.positions.size(), sphere.positions.size());

  // A flap of 2 x 20 = 40 triangles is a surface of its own: split off along its hinge, the
  // sphere untouched. One more component, its perimeter (2 + 2 x 20 edges) the only boundary.
  Arrays big = sphere;
  hang_strip(big, sphere.faces[3][0], sphere.faces[3][1], 20, h);
  o = repaired(big);
  EXPECT_EQ(o.report.dropped_dangling_faces, 0u);
  EXPECT_EQ(o.report.split_vertices, 2u);
  EXPECT_EQ(o.report.components_after, 2u);
  EXPECT_EQ(o.report.boundary_edges_after, 42u);
  EXPECT_EQ(o.mesh.faces.size(), sphere.faces.size() + 40);
}

// Point reflection of `m` through `c` (faces reversed to stay outward), appended to `m`.
void add_reflection(Arrays& m, const D3& c) {
  const Arrays a = m;
  const auto offset = static_cast<std::uint32_t>(a.positions.size());
  for (const Vec3f& p : a.positions) m.positions.push_back(to_f(sub(scale(c, 2), to_d(p))));
  for (const Triangle& t : a.faces)
    m.faces.push_back({t[0] + offset, t[2] + offset, t[1] + offset});
}

TEST(Repair, SpheresTouchingAtAVertexOrAnEdgeAreSplitThereOnly) {
  const Arrays sphere = test::icosphere(2, 1.0);  // 162 vertices, 320 faces
  const std::size_t nv = sphere.positions.size(), nf = sphere.faces.size();
  // At a vertex: the reflection through vertex 0 touches the sphere there (2c - c = c exactly).
  Arrays vertex = sphere;
  add_reflection(vertex, to_d(sphere.positions[0]));
  Outcome o = repaired(vertex);
  EXPECT_EQ(o.report.welded_vertices, 1u);
  EXPECT_EQ(o.report.split_vertices, 1u);
  EXPECT_EQ(o.report.dropped_dangling_faces, 0u);
  EXPECT_EQ(o.report.components_before, 2u);
  EXPECT_EQ(o.report.components_after, 2u);
  EXPECT_EQ(o.report.boundary_edges_after, 0u);
  EXPECT_EQ(o.mesh.positions.size(), 2 * nv);
  EXPECT_EQ(o.mesh.faces.size(), 2 * nf);

  // Along an edge: reflected through the midpoint of edge (a, b), the copy's b and a are snapped
  // onto a and b, so that four faces share the edge, two of each sphere.
  Arrays edge = sphere;
  const std::uint32_t a = sphere.faces[0][0], b = sphere.faces[0][1];
  add_reflection(edge, scale(add(to_d(sphere.positions[a]), to_d(sphere.positions[b])), 0.5));
  edge.positions[nv + a] = sphere.positions[b];
  edge.positions[nv + b] = sphere.positions[a];
  ASSERT_EQ(check(edge).non_manifold_edges, 0u);  // not yet welded
  o = repaired(edge);
  EXPECT_EQ(o.report.welded_vertices, 2u);
  EXPECT_EQ(o.report.components_before, 1u);  // joined through the shared edge
  EXPECT_EQ(o.report.split_vertices, 2u);
  EXPECT_EQ(o.report.dropped_dangling_faces, 0u);
  EXPECT_EQ(o.report.components_after, 2u);
  EXPECT_EQ(o.report.boundary_edges_after, 0u);
  EXPECT_EQ(o.mesh.faces.size(), 2 * nf);
}

// A scan-like mix on one sphere: duplicates, fins, small flaps and a bowtie neighbour at once.
TEST(Repair, ManyDefectsAtOnceStillOneClosedSurface) {
  const Arrays sphere = test::icosphere(4, 1.0);  // 2562 vertices, 5120 faces
  const double h = test::mean_edge(sphere);
  Arrays m = sphere;
  std::mt19937 rng(11);
  for (int i = 0; i < 200; ++i) {
    const Triangle t = sphere.faces[rng() % sphere.faces.size()];
    switch (i % 4) {
      case 0:
        m.faces.push_back(t);
        break;
      case 1:
        m.faces.push_back({t[0], t[2], t[1]});
        break;
      case 2:
        hang_strip(m, t[0], t[1], 0, 0.5 * h);
        break;
      default:
        hang_strip(m, t[1], t[2], 1 + static_cast<int>(rng() % 3), 0.5 * h);
        break;
    }
  }
  const Outcome o = repaired(m);
  EXPECT_EQ(o.report.components_before, 1u);
  EXPECT_GT(o.report.boundary_edges_before, 100u);
  EXPECT_EQ(o.report.components_after, 1u);
  EXPECT_EQ(o.report.boundary_edges_after, 0u);
  EXPECT_EQ(o.mesh.faces.size(), sphere.faces.size());
  EXPECT_EQ(o.mesh.positions.size(), sphere.positions.size());
  EXPECT_EQ(o.report.split_vertices, 0u);
  const nlohmann::json j = to_json(o.report);
  EXPECT_EQ(j["components_after"], 1);
  EXPECT_EQ(j["boundary_edges_after"], 0);
  EXPECT_EQ(j["dropped_dangling_faces"], o.report.dropped_dangling_faces);
  EXPECT_EQ(j["boundary_edges_before"], o.report.boundary_edges_before);
  const auto lines = o.report.changes();
  ASSERT_FALSE(lines.empty());
  EXPECT_EQ(lines.back(), "surface: components 1 -> 1, boundary edges " +
                              std::to_string(o.report.boundary_edges_before) + " -> 0");
}

}  // namespace
}  // namespace fusion::mesh
