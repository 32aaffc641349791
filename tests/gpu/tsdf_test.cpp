// The TSDF volume: marching cubes of analytic SDFs, integration against an analytic sphere,
// raycast depth against rendered truth, and the volume's edge cases.

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <vector>

#include "gpu/fusion/marching_cubes_table.hpp"
#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "mesh/check.hpp"
#include "shaders/interface.h"
#include "tests/support/gpu_test.hpp"
#include "tests/support/scenes.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;
using test::Vec3;

constexpr proto::Pose kIdentity = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};

VolumeConfig cube_config(std::uint32_t res, float voxel, std::array<float, 3> origin) {
  VolumeConfig c;
  c.resolution = {res, res, res};
  c.voxel_size_m = voxel;
  c.truncation_m = 4 * voxel;
  c.origin_m = origin;
  return c;
}

Vec3 voxel_centre(const VolumeConfig& c, std::uint32_t x, std::uint32_t y, std::uint32_t z) {
  return {c.origin_m[0] + (x + 0.5) * c.voxel_size_m, c.origin_m[1] + (y + 0.5) * c.voxel_size_m,
          c.origin_m[2] + (z + 0.5) * c.voxel_size_m};
}

// Fills the volume with an analytic signed distance (truncated and scaled as integration would).
void upload_sdf(TsdfVolume& v, const std::function<double(const Vec3&)>& sdf) {
  const VolumeConfig& c = v.config();
  std::vector<Voxel> voxels(v.voxel_count());
  for (std::uint32_t z = 0; z < c.resolution[2]; ++z)
    for (std::uint32_t y = 0; y < c.resolution[1]; ++y)
      for (std::uint32_t x = 0; x < c.resolution[0]; ++x) {
        Voxel& vox = voxels[(std::size_t(z) * c.resolution[1] + y) * c.resolution[0] + x];
        vox.tsdf = float(std::clamp(sdf(voxel_centre(c, x, y, z)) / c.truncation_m, -1.0, 1.0));
        vox.weight = 1;
        vox.rgb = {200, 100, 50};
        vox.color_weight = 1;
      }
  v.upload(voxels);
}

double signed_volume(const proto::MeshArrays& m) {
  double vol = 0;
  for (const auto& f : m.faces) {
    const auto &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
    vol += (double(a[0]) * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
            double(a[1]) * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
            double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) /
           6.0;
  }
  return vol;
}

TEST(MarchingCubesTable, EveryCaseIsClosedAroundItsCorners) {
  const auto& cases = marching_cubes::cases();
  EXPECT_TRUE(cases[0].triangles.empty());
  EXPECT_TRUE(cases[255].triangles.empty());
  EXPECT_EQ(cases[1].triangles.size(), 1u);
  for (int c = 1; c < 255; ++c) {
    // Each sign-changing edge of the cube is used, and complementary cases use the same edges.
    std::array<int, 12> uses{};
    for (const auto& t : cases[c].triangles)
      for (auto e : t) ++uses[e];
    for (int e = 0; e < 12; ++e) {
      const auto& edge = marching_cubes::edges()[e];
      bool a = (c >> edge.corner) & 1, b = (c >> (edge.corner | (1u << edge.axis))) & 1;
      EXPECT_EQ(uses[e] > 0, a != b) << "case " << c << " edge " << e;
    }
    EXPECT_LE(cases[c].triangles.size(), 5u) << "case " << c;
    // Edges inside the cube (drawn twice within the case) never lie in a cube face, where the
    // neighbour across the face could draw them too.
    std::map<std::pair<int, int>, int> drawn;
    for (const auto& t : cases[c].triangles)
      for (int k = 0; k < 3; ++k) ++drawn[std::minmax(int(t[k]), int(t[(k + 1) % 3]))];
    for (const auto& [e, n] : drawn) {
      if (n != 2) continue;
      const auto &a = marching_cubes::edges()[e.first], &b = marching_cubes::edges()[e.second];
      for (std::uint32_t j = 0; j < 3; ++j) {
        if (j == a.axis || j == b.axis) continue;
        EXPECT_NE((a.corner >> j) & 1, (b.corner >> j) & 1)
            << "case " << c << ": chord " << e.first << "-" << e.second << " lies in a face";
      }
    }
  }
}

TEST_F(GpuTest, MarchingCubesOfASphereIsClosedManifoldAndOnTheSurface) {
  const float vs = 0.015f;
  auto cfg = cube_config(48, vs, {-0.36f, -0.36f, -0.36f});
  TsdfVolume vol(ctx, cfg);
  const Vec3 c = {0.01, -0.02, 0.015};
  const double r = 0.25;
  upload_sdf(vol, [&](const Vec3& p) { return test::norm(test::sub(p, c)) - r; });
  proto::MeshArrays m = vol.extract_mesh();
  ASSERT_GT(m.faces.size(), 1000u);
  mesh::CheckReport rep = mesh::check(m);
  EXPECT_TRUE(rep.clean()) << ::testing::PrintToString(rep.problems());
  EXPECT_TRUE(rep.closed());
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.duplicate_vertices, 0u) << "welded by edge id";
  double worst = 0, worst_normal = 0;
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    Vec3 p = {m.positions[i][0], m.positions[i][1], m.positions[i][2]};
    Vec3 radial = test::normalized(test::sub(p, c));
    worst = std::max(worst, std::abs(test::norm(test::sub(p, c)) - r));
    Vec3 n = {m.normals[i][0], m.normals[i][1], m.normals[i][2]};
    worst_normal = std::max(worst_normal, std::acos(std::clamp(test::dot(n, radial), -1.0, 1.0)));
  }
  EXPECT_LT(worst, 0.5 * vs);
  EXPECT_LT(worst_normal * 180 / 3.14159265, 5.0);
  // Faces point outward, and the enclosed volume is the sphere's to a few percent.
  EXPECT_NEAR(signed_volume(m), 4.0 / 3.0 * 3.14159265 * r * r * r,
              0.03 * (4.0 / 3.0 * 3.14159265 * r * r * r));
  ASSERT_TRUE(m.has_colors());
  EXPECT_NEAR(m.colors[0][0], 200 / 255.0, 1e-6);
}

TEST_F(GpuTest, MarchingCubesOfATorusHasGenusOne) {
  const float vs = 0.01f;
  auto cfg = cube_config(64, vs, {-0.32f, -0.32f, -0.32f});
  TsdfVolume vol(ctx, cfg);
  const double R = 0.2, rr = 0.07;
  upload_sdf(vol, [&](const Vec3& p) {
    double q = std::sqrt(p[0] * p[0] + p[1] * p[1]) - R;
    return std::sqrt(q * q + p[2] * p[2]) - rr;
  });
  proto::MeshArrays m = vol.extract_mesh();
  mesh::CheckReport rep = mesh::check(m);
  EXPECT_TRUE(rep.clean()) << ::testing::PrintToString(rep.problems());
  EXPECT_TRUE(rep.closed());
  // Euler characteristic V - E + F = 2 - 2g = 0 for a torus.
  EXPECT_EQ(long(m.positions.size()) - long(rep.edges) + long(m.faces.size()), 0);
}

TEST_F(GpuTest, EmptyVolumeGivesAnEmptyMesh) {
  TsdfVolume vol(ctx, cube_config(16, 0.02f, {0, 0, 0}));
  proto::MeshArrays m = vol.extract_mesh();
  EXPECT_TRUE(m.positions.empty());
  EXPECT_TRUE(m.faces.empty());
}

TEST_F(GpuTest, UnobservedCornersRaiseNoWalls) {
  // Only the half x < 0 is observed: the plane of the observed/unobserved border must not
  // become a surface, only the sphere's observed half.
  const float vs = 0.02f;
  auto cfg = cube_config(32, vs, {-0.32f, -0.32f, -0.32f});
  TsdfVolume vol(ctx, cfg);
  std::vector<Voxel> voxels(vol.voxel_count());
  for (std::uint32_t z = 0; z < 32; ++z)
    for (std::uint32_t y = 0; y < 32; ++y)
      for (std::uint32_t x = 0; x < 32; ++x) {
        Vec3 p = voxel_centre(cfg, x, y, z);
        Voxel& v = voxels[(z * 32 + y) * 32 + x];
        v.tsdf = float(std::clamp((test::norm(p) - 0.2) / cfg.truncation_m, -1.0, 1.0));
        v.weight = p[0] < 0 ? 1 : 0;
      }
  vol.upload(voxels);
  proto::MeshArrays m = vol.extract_mesh();
  ASSERT_GT(m.faces.size(), 100u);
  for (const auto& p : m.positions) {
    EXPECT_LT(p[0], 0.0f);
    EXPECT_NEAR(std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), 0.2, 0.5 * vs);
  }
  EXPECT_TRUE(mesh::check(m).manifold());
}

struct Integrated {
  proto::Intrinsics k{160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
  std::vector<std::uint16_t> raw;
};

const proto::Intrinsics kQvga{320, 240, 262.5f, 262.5f, 159.5f, 119.5f};

TEST_F(GpuTest, IntegratedSphereTsdfIsWithinHalfAVoxelNearTheSurface) {
  const float vs = 0.01f;
  // The camera at the origin looks down +z at a sphere 0.8 m away.
  auto cfg = cube_config(64, vs, {-0.32f, -0.32f, 0.5f});
  TsdfVolume vol(ctx, cfg);
  const Vec3 c = {0.0, 0.0, 0.8};
  const double r = 0.2;
  test::Sphere sphere(c, r);
  Integrated f;
  f.k = kQvga;
  f.raw = test::render(sphere, f.k, 50000.0);
  DepthPreprocessor pre(ctx, f.k);
  pre.run(f.raw, 50000.0f);
  vol.integrate(pre.raw_depth_m(), {}, f.k, kIdentity);
  EXPECT_GT(vol.last_integrated_voxels(), 0u);
  auto voxels = vol.download();
  int near_surface = 0;
  double worst = 0;
  for (std::uint32_t z = 0; z < 64; ++z)
    for (std::uint32_t y = 0; y < 64; ++y)
      for (std::uint32_t x = 0; x < 64; ++x) {
        const Voxel& v = voxels[(z * 64 + y) * 64 + x];
        if (v.weight == 0) continue;
        Vec3 p = voxel_centre(cfg, x, y, z);
        double d = test::norm(test::sub(p, c)) - r;
        if (std::abs(d) > 0.5 * vs) continue;
        // Judged near the zero crossing where the surface faces the camera within 30 degrees:
        // the projective TSDF measures along the optical axis (off by 1/cos of the view angle)
        // from the nearest pixel's depth (off by the surface slope over half a pixel).
        Vec3 n = test::normalized(test::sub(p, c));
        if (-n[2] < std::cos(3.14159265 / 6)) continue;
        ++near_surface;
        worst = std::max(worst, std::abs(v.tsdf * cfg.truncation_m - d));
      }
  EXPECT_GT(near_surface, 300);
  EXPECT_LT(worst, 0.5 * vs);
}

TEST_F(GpuTest, IntegrationMarksExactlyTheBricksOfTheSurfaceBand) {
  // 70 voxels: the last brick along each axis is partial (6 of 8).
  auto cfg = cube_config(70, 0.01f, {-0.35f, -0.35f, 0.45f});
  TsdfVolume vol(ctx, cfg);
  Integrated f;
  f.k = kQvga;
  f.raw = test::render(test::Sphere({0.0, 0.0, 0.8}, 0.2), f.k, 50000.0);
  DepthPreprocessor pre(ctx, f.k);
  pre.run(f.raw, 50000.0f);
  vol.integrate(pre.raw_depth_m(), {}, f.k, kIdentity);
  auto voxels = vol.download();
  const std::uint32_t nb = (70 + FUSION_BRICK - 1) / FUSION_BRICK;
  std::vector<std::uint32_t> expected(nb * nb * nb, 0);
  for (std::uint32_t z = 0, i = 0; z < 70; ++z)
    for (std::uint32_t y = 0; y < 70; ++y)
      for (std::uint32_t x = 0; x < 70; ++x, ++i)
        if (voxels[i].weight > 0 && voxels[i].tsdf < 1.0f)
          expected[((z / FUSION_BRICK) * nb + y / FUSION_BRICK) * nb + x / FUSION_BRICK] = 1;
  auto bricks = vol.download_bricks();
  ASSERT_EQ(bricks.size(), expected.size());
  std::size_t occupied = 0, mismatched = 0;
  for (std::size_t b = 0; b < bricks.size(); ++b) {
    occupied += expected[b];
    mismatched += (bricks[b] != 0) != (expected[b] != 0);
  }
  EXPECT_GT(occupied, 20u);
  EXPECT_LT(occupied, bricks.size() / 2);  // most of the volume is skippable
  EXPECT_EQ(mismatched, 0u);
  // A reset forgets them; an upload derives them from its voxels.
  vol.reset();
  for (std::uint32_t b : vol.download_bricks()) ASSERT_EQ(b, 0u);
  vol.upload(voxels);
  bricks = vol.download_bricks();
  for (std::size_t b = 0; b < bricks.size(); ++b) ASSERT_EQ(bricks[b] != 0, expected[b] != 0);
}

TEST_F(GpuTest, RaycastDepthOfAPlaneAndASphereIsWithinAMillimetre) {
  const float vs = 0.008f;
  auto cfg = cube_config(96, vs, {-0.384f, -0.384f, 0.45f});
  Integrated f;
  f.k = kQvga;
  for (int scene = 0; scene < 2; ++scene) {
    TsdfVolume vol(ctx, cfg);
    std::unique_ptr<test::Surface> s;
    if (scene == 0)
      s = std::make_unique<test::Plane>(Vec3{0.2, -0.1, -1.0}, 0.8);
    else
      s = std::make_unique<test::Sphere>(Vec3{0.02, -0.01, 0.8}, 0.22);
    f.raw = test::render(*s, f.k, 50000.0);
    DepthPreprocessor pre(ctx, f.k);
    pre.run(f.raw, 50000.0f);
    vol.integrate(pre.raw_depth_m(), {}, f.k, kIdentity);
    ModelMaps maps(ctx, f.k);
    vol.raycast(kIdentity, maps, 0.1f, 2.0f);
    auto depth = maps.depth_m.download<float>();
    auto normals = maps.normals.download<std::array<float, 4>>();
    int hits = 0, truth_hits = 0, judged = 0;
    double worst = 0;
    const double margin = 2 * vs + cfg.truncation_m;
    auto inside = [&](const Vec3& p) {
      for (int a = 0; a < 3; ++a)
        if (p[a] < cfg.origin_m[a] + margin || p[a] > cfg.origin_m[a] + 96 * vs - margin)
          return false;
      return true;
    };
    for (std::uint32_t v = 0; v < f.k.height; ++v)
      for (std::uint32_t u = 0; u < f.k.width; ++u) {
        Vec3 ray = test::pixel_ray(f.k, u, v);
        auto z = s->depth_along(ray);
        std::size_t i = v * f.k.width + u;
        if (z && inside(test::scale(ray, *z))) ++truth_hits;
        if (depth[i] <= 0) continue;
        ++hits;
        ASSERT_TRUE(z.has_value()) << "hit where there is no surface at " << u << "," << v;
        EXPECT_EQ(normals[i][3], 1.0f);
        // Judged where the surface faces the camera within 45 degrees: each voxel takes the depth
        // of its nearest pixel, so the fused zero set is off by the surface slope over half a
        // pixel, which grows without bound toward the silhouette.
        Vec3 p = test::scale(ray, *z);
        if (test::dot(s->normal(p), test::scale(test::normalized(p), -1.0)) < std::sqrt(0.5))
          continue;
        ++judged;
        worst = std::max(worst, std::abs(depth[i] - *z));
      }
    EXPECT_GT(judged, 0.5 * hits) << "scene " << scene;
    // Rays grazing the silhouette of a surface seen once may pass its thin band unhit.
    EXPECT_GT(hits, 0.8 * truth_hits) << "scene " << scene;
    EXPECT_LT(worst, 1e-3) << "scene " << scene;
  }
}

TEST_F(GpuTest, EmptyFramesAndFramesLookingAwayChangeNothing) {
  auto cfg = cube_config(32, 0.02f, {-0.32f, -0.32f, 0.4f});
  TsdfVolume vol(ctx, cfg);
  Integrated f;
  DepthPreprocessor pre(ctx, f.k);
  pre.run(std::vector<std::uint16_t>(f.k.width * f.k.height, 0), 5000.0f);
  vol.integrate(pre.raw_depth_m(), {}, f.k, kIdentity);  // no measurements
  // Looking backwards (rotated 180 degrees about y) at nothing of the volume.
  proto::Pose back = {-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1};
  test::Plane wall({0, 0, -1}, 1.0);
  pre.run(test::render(wall, f.k, 5000.0), 5000.0f);
  vol.integrate(pre.raw_depth_m(), {}, f.k, back);
  EXPECT_EQ(vol.last_integrated_voxels(), 0u);
  for (const Voxel& v : vol.download()) ASSERT_EQ(v.weight, 0u);
  EXPECT_TRUE(vol.extract_mesh().faces.empty());
}

TEST_F(GpuTest, TheFrustumEdgeCutsTheVolumeCleanly) {
  // The camera sees only part of the volume: voxels outside its frustum stay unobserved, and
  // the partial surface still meshes into a manifold.
  auto cfg = cube_config(48, 0.02f, {-0.2f, -0.48f, 0.5f});
  TsdfVolume vol(ctx, cfg);
  Integrated f;
  test::Plane wall({0.1, 0, -1}, 0.9);
  DepthPreprocessor pre(ctx, f.k);
  pre.run(test::render(wall, f.k, 5000.0), 5000.0f);
  vol.integrate(pre.raw_depth_m(), {}, f.k, kIdentity);
  auto voxels = vol.download();
  int outside_seen = 0, inside_seen = 0;
  for (std::uint32_t z = 0; z < 48; ++z)
    for (std::uint32_t y = 0; y < 48; ++y)
      for (std::uint32_t x = 0; x < 48; ++x) {
        Vec3 p = voxel_centre(cfg, x, y, z);
        double u = f.k.fx * p[0] / p[2] + f.k.cx, v = f.k.fy * p[1] / p[2] + f.k.cy;
        bool in_view = u > -0.5 && v > -0.5 && u < f.k.width - 0.5 && v < f.k.height - 0.5;
        bool seen = voxels[(z * 48 + y) * 48 + x].weight > 0;
        if (seen && !in_view) ++outside_seen;
        if (seen && in_view) ++inside_seen;
      }
  EXPECT_EQ(outside_seen, 0);
  EXPECT_GT(inside_seen, 1000);
  proto::MeshArrays m = vol.extract_mesh();
  EXPECT_GT(m.faces.size(), 100u);
  EXPECT_TRUE(mesh::check(m).manifold());
}

TEST_F(GpuTest, BadIntegrationInputIsRefused) {
  TsdfVolume vol(ctx, cube_config(16, 0.02f, {0, 0, 0}));
  Integrated f;
  DepthPreprocessor pre(ctx, f.k);
  auto wrong = f.k;
  wrong.width = 100;
  EXPECT_THROW(vol.integrate(pre.raw_depth_m(), {}, wrong, kIdentity), std::invalid_argument);
  std::vector<std::uint8_t> rgb(10);
  EXPECT_THROW(vol.integrate(pre.raw_depth_m(), rgb, f.k, kIdentity), std::invalid_argument);
  proto::Pose skew = kIdentity;
  skew[0] = 2;
  EXPECT_THROW(vol.integrate(pre.raw_depth_m(), {}, f.k, skew), std::invalid_argument);
  proto::Pose mirror = kIdentity;
  mirror[0] = -1;  // orthonormal, but a reflection
  EXPECT_THROW(vol.integrate(pre.raw_depth_m(), {}, f.k, mirror), std::invalid_argument);
  VolumeConfig bad = cube_config(16, 0.02f, {0, 0, 0});
  bad.truncation_m = 0.03f;  // under two voxels: raycast normals would find no samples
  EXPECT_THROW(TsdfVolume(ctx, bad), std::invalid_argument);
}

}  // namespace
}  // namespace fusion::gpu
