// Mesh checks, repair and the OpenMesh model.

#include <gtest/gtest.h>

#include <stdexcept>

#include "mesh/check.hpp"
#include "mesh/model.hpp"
#include "mesh/repair.hpp"
#include "tests/mesh/samples.hpp"

namespace fusion::mesh {
namespace {

double signed_volume(const Arrays& m) {
  double v = 0;
  for (const Triangle& f : m.faces) {
    const Vec3f &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
    v += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
          a[2] * (b[0] * c[1] - b[1] * c[0])) /
         6.0;
  }
  return v;
}

void expect_repaired_clean(const Arrays& in, RepairReport* out_report = nullptr) {
  RepairReport rep;
  Arrays fixed = repair(in, &rep);
  CheckReport after = check(fixed);
  EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
  EXPECT_EQ(after.unreferenced_vertices, 0u);
  EXPECT_NO_THROW(to_openmesh(fixed));
  if (out_report) *out_report = rep;
}

TEST(Check, CleanCubeIsCleanAndClosed) {
  CheckReport r = check(test::cube());
  EXPECT_TRUE(r.clean());
  EXPECT_TRUE(r.closed());
  EXPECT_EQ(r.edges, 18u);
  EXPECT_EQ(r.components, 1u);
  EXPECT_TRUE(r.problems().empty());
  RepairReport rep;
  Arrays same = repair(test::cube(), &rep);
  EXPECT_FALSE(rep.changed());
  EXPECT_EQ(same.faces, test::cube().faces);
}

TEST(Check, BowtieVertexIsNonManifoldAndRepairSplitsIt) {
  CheckReport r = check(test::bowtie());
  EXPECT_EQ(r.non_manifold_vertices, 1u);
  EXPECT_EQ(r.first_non_manifold_vertex, 0u);
  EXPECT_FALSE(r.manifold());
  RepairReport rep;
  expect_repaired_clean(test::bowtie(), &rep);
  EXPECT_EQ(rep.split_vertices, 1u);
}

TEST(Check, FinEdgeIsNonManifoldAndRepairDropsTheFin) {
  CheckReport r = check(test::fin());
  EXPECT_EQ(r.non_manifold_edges, 1u);
  EXPECT_FALSE(r.manifold());
  RepairReport rep;
  expect_repaired_clean(test::fin(), &rep);
  // Faces 0 and 1 continue each other across the edge (flat); face 2 stands up from it.
  EXPECT_EQ(rep.dropped_dangling_faces, 1u);
  EXPECT_EQ(rep.split_vertices, 0u);
  EXPECT_EQ(rep.dropped_non_manifold_faces, 0u);
  EXPECT_EQ(rep.components_before, 1u);
  EXPECT_EQ(rep.components_after, 1u);
  EXPECT_EQ(rep.boundary_edges_before, 6u);
  EXPECT_EQ(rep.boundary_edges_after, 4u);
}

TEST(Check, FlippedFaceIsInconsistentAndRepairTurnsItBackOutward) {
  Arrays m = test::cube();
  std::swap(m.faces[3][1], m.faces[3][2]);
  CheckReport r = check(m);
  EXPECT_EQ(r.inconsistent_edges, 3u);
  EXPECT_EQ(r.first_inconsistent_edge_face, 2u);  // face 2 shares edge (5, 6) with face 3
  EXPECT_FALSE(r.oriented());
  EXPECT_EQ(r.non_orientable_components, 0u);
  // Flip the whole cube inward too: repair must also make it face outward again.
  for (auto& f : m.faces) std::swap(f[1], f[2]);
  RepairReport rep;
  Arrays fixed = repair(m, &rep);
  EXPECT_TRUE(check(fixed).clean());
  EXPECT_NEAR(signed_volume(fixed), 1.0, 1e-6);
  EXPECT_EQ(rep.flipped_faces, 11u);  // all but the one that was already outward
}

TEST(Check, RepairKeepsAMeaningfulOrientationWhenAsked) {
  Arrays inward = test::cube();
  for (auto& f : inward.faces) std::swap(f[1], f[2]);  // consistently inward, like a cavity
  RepairReport rep;
  Arrays kept = repair(inward, &rep, {.outward = false});
  EXPECT_EQ(rep.flipped_faces, 0u);
  EXPECT_NEAR(signed_volume(kept), -1.0, 1e-6);
  EXPECT_NEAR(signed_volume(repair(inward)), 1.0, 1e-6);
}

TEST(Check, MoebiusStripIsNotOrientableAndRepairCutsIt) {
  Arrays m = test::moebius();
  CheckReport r = check(m);
  EXPECT_EQ(r.non_orientable_components, 1u);
  EXPECT_TRUE(r.manifold());
  EXPECT_FALSE(r.clean());
  RepairReport rep;
  expect_repaired_clean(m, &rep);
  EXPECT_GE(rep.split_vertices, 1u);
}

TEST(Check, SoupDuplicatesDegeneratesAndStrays) {
  Arrays m = test::cube();
  // Unweld face 0 (as STL stores it), add a degenerate, a duplicate and an unreferenced vertex.
  for (int k = 0; k < 3; ++k) {
    m.positions.push_back(m.positions[m.faces[0][k]]);
    m.colors.push_back(m.colors[m.faces[0][k]]);
    m.faces[0][k] = std::uint32_t(m.positions.size() - 1);
  }
  m.faces.push_back({1, 1, 2});
  m.faces.push_back({0, 1, 3});  // collinear? no: a real triangle on the bottom, then duplicated
  m.faces.push_back({3, 0, 1});
  m.positions.push_back({9, 9, 9});
  m.colors.push_back({0, 0, 0});
  CheckReport r = check(m);
  EXPECT_EQ(r.duplicate_vertices, 3u);
  EXPECT_EQ(r.first_duplicate_vertex, 8u);
  EXPECT_EQ(r.degenerate_faces, 1u);
  EXPECT_EQ(r.first_degenerate_face, 12u);
  EXPECT_EQ(r.duplicate_faces, 1u);
  EXPECT_EQ(r.first_duplicate_face, 14u);
  EXPECT_EQ(r.unreferenced_vertices, 1u);
  EXPECT_EQ(r.first_unreferenced_vertex, 11u);

  RepairReport rep;
  Arrays fixed = repair(m, &rep);
  EXPECT_EQ(rep.welded_vertices, 3u);
  EXPECT_EQ(rep.dropped_degenerate_faces, 1u);
  EXPECT_EQ(rep.dropped_duplicate_faces, 1u);
  EXPECT_EQ(rep.removed_unreferenced_vertices, 1u);
  // The extra bottom triangle (0, 1, 3) overlaps the cube's bottom, so after welding edges (0, 1)
  // and (1, 3) carry three faces each: it dangles from the closed cube and is dropped.
  EXPECT_EQ(rep.dropped_dangling_faces, 1u);
  EXPECT_EQ(rep.split_vertices, 0u);
  EXPECT_EQ(fixed.positions.size(), 8u);
  EXPECT_EQ(fixed.colors.size(), fixed.positions.size());
  EXPECT_EQ(fixed.faces.size(), 12u);
  CheckReport after = check(fixed);
  EXPECT_TRUE(after.clean()) << ::testing::PrintToString(after.problems());
  EXPECT_TRUE(after.closed());
  EXPECT_EQ(rep.components_after, 1u);
}

TEST(Check, ZeroAreaFacesAreDegenerate) {
  Arrays m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  m.faces = {{0, 1, 2}};
  EXPECT_EQ(check(m).degenerate_faces, 1u);
}

TEST(Model, OpenMeshRoundTripKeepsColoursAndRefusesNonManifold) {
  Arrays c = test::cube();
  TriMesh om = to_openmesh(c);
  EXPECT_EQ(om.n_vertices(), 8u);
  EXPECT_EQ(om.n_faces(), 12u);
  Arrays back = to_arrays(om);
  EXPECT_EQ(back.positions, c.positions);
  EXPECT_EQ(back.faces.size(), 12u);
  EXPECT_EQ(back.colors, c.colors);
  ASSERT_TRUE(back.has_normals());
  // The corner (0,0,0)'s normal points out of the cube, along -(1,1,1).
  EXPECT_LT(back.normals[0][0], 0);
  EXPECT_LT(back.normals[0][2], 0);
  EXPECT_THROW(to_openmesh(test::fin()), std::invalid_argument);
}

TEST(Model, ManifoldInputRepairsOrRefusesUnderStrict) {
  ManifoldInput in = manifold_mesh(test::bowtie(), false);
  EXPECT_EQ(in.before.non_manifold_vertices, 1u);
  EXPECT_EQ(in.repair.split_vertices, 1u);
  EXPECT_EQ(in.mesh.n_vertices(), 6u);
  try {
    manifold_mesh(test::bowtie(), true);
    FAIL() << "strict accepted a non-manifold mesh";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("non-manifold vertices"), std::string::npos) << e.what();
  }
  Arrays points = test::cube();
  points.faces.clear();
  EXPECT_THROW(manifold_mesh(points, false), std::invalid_argument);
}

TEST(Repair, SplitVerticesKeepTheirColours) {
  Arrays m = test::bowtie();
  m.colors = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}, {0, 1, 1}};
  Arrays fixed = repair(m);
  ASSERT_EQ(fixed.positions.size(), 6u);
  ASSERT_EQ(fixed.colors.size(), 6u);
  for (std::size_t i = 0; i < fixed.positions.size(); ++i)
    if (fixed.positions[i] == Vec3f{0, 0, 0}) {
      EXPECT_EQ(fixed.colors[i], (Vec3f{1, 0, 0}));
    }
}

}  // namespace
}  // namespace fusion::mesh
