// The block-hashed TSDF volume against its CPU oracle (tests/reference/fusion_ref): allocation
// covers exactly the truncation band, integration, raycast and marching cubes agree value by
// value, hash collisions and swapping under a tiny budget lose nothing, budgets fail clearly,
// seams weld, and a scene far larger than a dense grid could hold fuses with memory that follows
// its surface.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "gpu/fusion/hashed_volume.hpp"
#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "mesh/check.hpp"
#include "tests/reference/fusion_ref.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;
using HashedVolumeTest = GpuTest;

double distance(const test::Vec3& a, const test::Vec3& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                   (a[2] - b[2]) * (a[2] - b[2]));
}

const proto::Intrinsics kSmall{160, 120, 131.25f, 131.25f, 79.5f, 59.5f};

// Frames rendered from a scene, preprocessed for integration (raw metric depth).
struct Frames {
  std::vector<proto::Frame> frames;
  std::vector<std::vector<float>> depth_m;
};

Frames room_frames(int n, std::uint64_t seed = 3) {
  auto poses = test::line({0.95, 0.75, 0.7}, {0.7, 0.95, 0.8}, {0.2, 0.2, 0.15}, n);
  test::RenderOptions ro;
  ro.noise = true;
  ro.seed = seed;
  Frames f;
  f.frames = test::render_sequence(test::room(), kSmall, poses, ro);
  return f;
}

// A walk along the room's x = 0 wall, each camera looking at the next stretch of it: early blocks
// leave the view for good.
Frames wall_sweep() {
  std::vector<proto::Pose> poses;
  for (int i = 0; i < 10; ++i)
    poses.push_back(test::look_at({1.0, 0.3 + 0.4 * i, 0.8}, {0.0, 0.5 + 0.4 * i, 0.5}));
  Frames f;
  f.frames = test::render_sequence(test::room(), kSmall, poses, {});
  return f;
}

HashedVolumeConfig small_config(float voxel = 0.02f) {
  HashedVolumeConfig c;
  c.voxel_size_m = voxel;
  c.truncation_m = 4 * voxel;
  c.max_device_bytes = 64ull << 20;
  c.max_host_bytes = 64ull << 20;
  c.initial_pool_blocks = 64;  // memory grows with the surface from a small start
  c.initial_table_entries = 1024;
  return c;
}

// How many of `a`'s points have one of `b`'s within `tol` on every axis.
std::size_t shared_points(const std::vector<std::array<float, 3>>& a,
                          std::vector<std::array<float, 3>> b, float tol) {
  std::sort(b.begin(), b.end());
  std::size_t shared = 0;
  for (const auto& p : a) {
    auto it = std::lower_bound(b.begin(), b.end(), std::array<float, 3>{p[0] - tol, -1e30f, -1e30f});
    for (; it != b.end() && (*it)[0] <= p[0] + tol; ++it)
      if (std::abs((*it)[1] - p[1]) <= tol && std::abs((*it)[2] - p[2]) <= tol) {
        ++shared;
        break;
      }
  }
  return shared;
}

// Preprocesses frame i on the device and keeps its metric depth on the host too.
const Buffer& preprocess(DepthPreprocessor& pre, const proto::Frame& f, std::vector<float>* host) {
  pre.run(f.depth, f.depth_scale);
  if (host) *host = pre.raw_depth_m().download<float>();
  return pre.raw_depth_m();
}

PreprocessOptions raw_only() {
  PreprocessOptions p;
  p.levels = 1;
  p.filter = false;
  return p;
}

std::set<BlockCoord> coords(const std::vector<BlockVoxels>& blocks) {
  std::set<BlockCoord> s;
  for (const auto& b : blocks) s.insert(b.coord);
  return s;
}

TEST_F(HashedVolumeTest, AllocationCoversExactlyTheTruncationBand) {
  Frames f = room_frames(3);
  HashedVolume vol(ctx, small_config());
  reference::SparseVolume ref = reference::from_blocks({}, vol.config());
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  std::set<BlockCoord> needed;
  for (const auto& frame : f.frames) {
    std::vector<float> depth;
    vol.integrate(preprocess(pre, frame, &depth), {}, kSmall, *frame.T_world_camera);
    auto band = reference::band_blocks(ref, depth, kSmall, *frame.T_world_camera);
    auto touched = vol.last_frame_blocks();
    std::size_t left_out = 0;  // this frame's band blocks that it did not integrate
    for (const auto& b : band) left_out += !std::binary_search(touched.begin(), touched.end(), b);
    EXPECT_EQ(left_out, 0u);
    needed.insert(band.begin(), band.end());
  }
  const std::set<BlockCoord> got = coords(vol.download_blocks());
  std::size_t missing = 0;
  for (const auto& b : needed) missing += got.count(b) == 0;
  EXPECT_GT(needed.size(), 100u);
  EXPECT_EQ(missing, 0u) << "blocks a voxel's TSDF value needs but allocation left out";
  // None far from the band: every allocated block is needed or next to a needed one, and the
  // dilation by the sampling gap and the pixel footprint costs few extra blocks.
  std::size_t far = 0;
  for (const auto& b : got) {
    bool near = false;
    for (int dz = -1; dz <= 1 && !near; ++dz)
      for (int dy = -1; dy <= 1 && !near; ++dy)
        for (int dx = -1; dx <= 1 && !near; ++dx)
          near = needed.count({b[0] + dx, b[1] + dy, b[2] + dz}) != 0;
    far += !near;
  }
  EXPECT_EQ(far, 0u);
  EXPECT_LT(got.size(), needed.size() * 3 / 2) << got.size() << " allocated, " << needed.size()
                                               << " needed";
}

TEST_F(HashedVolumeTest, IntegrationMatchesTheCpuOracleVoxelByVoxel) {
  Frames f = room_frames(4);
  HashedVolume vol(ctx, small_config());
  reference::SparseVolume ref = reference::from_blocks({}, vol.config());
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  for (const auto& frame : f.frames) {
    std::vector<float> depth;
    vol.integrate(preprocess(pre, frame, &depth), frame.color, kSmall, *frame.T_world_camera);
    auto touched = vol.last_frame_blocks();
    reference::integrate(ref, {touched.begin(), touched.end()}, depth, frame.color, kSmall,
                         *frame.T_world_camera);
  }
  auto blocks = vol.download_blocks();
  ASSERT_EQ(blocks.size(), ref.blocks.size());
  std::size_t voxels = 0, observed = 0, off = 0;
  double worst_tsdf = 0;
  int worst_rgb = 0;
  for (const auto& b : blocks) {
    const auto& r = ref.blocks.at(b.coord);
    for (int v = 0; v < FUSION_BLOCK_VOXELS; ++v, ++voxels) {
      const Voxel &g = b.voxels[v], &c = r[v];
      observed += g.weight > 0;
      if (g.weight != c.weight) {
        ++off;  // a voxel projecting onto a pixel border: float rounding may pick either pixel
        continue;
      }
      worst_tsdf = std::max(worst_tsdf, double(std::abs(g.tsdf - c.tsdf)));
      for (int k = 0; k < 3; ++k) worst_rgb = std::max(worst_rgb, std::abs(g.rgb[k] - c.rgb[k]));
    }
  }
  EXPECT_GT(observed, 20000u);
  EXPECT_LT(off, observed / 2000 + 1) << off << " of " << observed << " weights differ";
  EXPECT_LE(worst_tsdf, 4.0 / 32767) << "TSDF beyond four quanta of the oracle";
  EXPECT_LE(worst_rgb, 1);
}

TEST_F(HashedVolumeTest, RaycastDepthMatchesTheOracle) {
  Frames f = room_frames(3);
  HashedVolume vol(ctx, small_config());
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  for (const auto& frame : f.frames)
    vol.integrate(preprocess(pre, frame, nullptr), {}, kSmall, *frame.T_world_camera);
  reference::SparseVolume ref = reference::from_blocks(vol.download_blocks(), vol.config());
  const proto::Pose& T = *f.frames[1].T_world_camera;
  ModelMaps maps(ctx, kSmall);
  vol.raycast(T, maps, 0.2f, 3.0f);
  auto gpu_depth = maps.depth_m.download<float>();
  auto cpu_depth = reference::raycast_depth(ref, kSmall, T, 0.2f, 3.0f);
  std::size_t both = 0, agree = 0, only_one = 0, only_gpu = 0;
  for (std::size_t i = 0; i < gpu_depth.size(); ++i) {
    if ((gpu_depth[i] > 0) != (cpu_depth[i] > 0)) {
      ++only_one;
      only_gpu += gpu_depth[i] > 0;
      continue;
    }
    if (gpu_depth[i] == 0) continue;
    ++both;
    agree += std::abs(gpu_depth[i] - cpu_depth[i]) < 1e-3f;
  }
  EXPECT_GT(both, gpu_depth.size() * 8 / 10);
  EXPECT_GT(agree, both * 99 / 100) << agree << " of " << both << " within 1 mm";
  EXPECT_LT(only_one, gpu_depth.size() / 100) << only_gpu << " hit on the GPU only";
}

// A sphere's SDF written into blocks straddling many seams.
std::vector<BlockVoxels> sphere_blocks(float voxel, const test::Vec3& c, double r, float trunc) {
  std::vector<BlockVoxels> out;
  const int lo = int(std::floor((c[0] - r - 2 * trunc) / (voxel * 8))) - 1;
  const int hi = int(std::ceil((c[0] + r + 2 * trunc) / (voxel * 8))) + 1;
  for (int bz = lo; bz <= hi; ++bz)
    for (int by = lo; by <= hi; ++by)
      for (int bx = lo; bx <= hi; ++bx) {
        BlockVoxels b;
        b.coord = {bx, by, bz};
        bool near = false;
        for (int v = 0; v < FUSION_BLOCK_VOXELS; ++v) {
          test::Vec3 p{(bx * 8 + (v & 7) + 0.5) * voxel, (by * 8 + ((v >> 3) & 7) + 0.5) * voxel,
                       (bz * 8 + (v >> 6) + 0.5) * voxel};
          double d = distance(p, c) - r;
          b.voxels[v].tsdf = float(std::clamp(d / trunc, -1.0, 1.0));
          b.voxels[v].weight = 1;
          b.voxels[v].rgb = {200, 100, 50};
          b.voxels[v].color_weight = 1;
          near |= std::abs(d) < trunc;
        }
        if (near) out.push_back(b);
      }
  return out;
}

TEST_F(HashedVolumeTest, MarchingCubesAcrossBlockSeamsIsClosedAndMatchesTheOracle) {
  auto config = small_config(0.01f);
  HashedVolume vol(ctx, config);
  // Centred off the block grid so that the surface crosses seams at every angle.
  auto blocks = sphere_blocks(0.01f, {0.013, -0.027, 0.031}, 0.2, config.truncation_m);
  vol.upload_blocks(blocks);
  proto::MeshArrays m = vol.extract_mesh();
  ASSERT_GT(m.faces.size(), 5000u);
  mesh::CheckReport check = mesh::check(m);
  EXPECT_TRUE(check.clean()) << mesh::to_json(check).dump();
  EXPECT_EQ(check.boundary_edges, 0u);
  // One vertex per position: no duplicates across seams.
  std::set<std::array<float, 3>> distinct(m.positions.begin(), m.positions.end());
  EXPECT_EQ(distinct.size(), m.positions.size());
  double worst = 0;
  for (const auto& p : m.positions)
    worst = std::max(worst, std::abs(distance({p[0], p[1], p[2]}, {0.013, -0.027, 0.031}) - 0.2));
  EXPECT_LT(worst, 0.1 * 0.01);
  // The oracle's mesh of the stored (quantized) voxels is the same mesh.
  proto::MeshArrays r =
      reference::marching_cubes(reference::from_blocks(vol.download_blocks(), config));
  EXPECT_EQ(r.faces.size(), m.faces.size());
  ASSERT_EQ(r.positions.size(), m.positions.size());
  EXPECT_EQ(shared_points(m.positions, r.positions, 1e-6f), m.positions.size());
}

TEST_F(HashedVolumeTest, HashCollisionsLoseNothing) {
  Frames f = room_frames(3);
  HashedVolume roomy(ctx, small_config());
  auto tiny_config = small_config();
  tiny_config.initial_table_entries = 16;  // every insert collides; the table must regrow
  HashedVolume tiny(ctx, tiny_config);
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  for (const auto& frame : f.frames) {
    const Buffer& d = preprocess(pre, frame, nullptr);
    roomy.integrate(d, frame.color, kSmall, *frame.T_world_camera);
    tiny.integrate(d, frame.color, kSmall, *frame.T_world_camera);
  }
  EXPECT_GT(tiny.stats().table_rebuilds, 2u);
  auto a = roomy.download_blocks(), b = tiny.download_blocks();
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].coord, b[i].coord);
    for (int v = 0; v < FUSION_BLOCK_VOXELS; ++v)
      ASSERT_EQ(pack_voxel(a[i].voxels[v]), pack_voxel(b[i].voxels[v]));
  }
  // Every block is in the table where a lookup finds it.
  auto table = tiny.download_table();
  for (const auto& blk : b) ASSERT_TRUE(find_key(table, block_key(blk.coord)).has_value());
}

TEST_F(HashedVolumeTest, SwappingUnderATinyBudgetGivesTheSameMesh) {
  // Early blocks leave the view and must be swapped out.
  Frames f = wall_sweep();
  HashedVolume unlimited(ctx, small_config(0.01f));
  auto tight_config = small_config(0.01f);
  tight_config.max_device_bytes = 3ull << 20;  // about 700 blocks and the table
  tight_config.max_host_bytes = 16ull << 20;
  HashedVolume tight(ctx, tight_config);
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  for (const auto& frame : f.frames) {
    const Buffer& d = preprocess(pre, frame, nullptr);
    unlimited.integrate(d, frame.color, kSmall, *frame.T_world_camera);
    tight.integrate(d, frame.color, kSmall, *frame.T_world_camera);
  }
  VolumeStats s = tight.stats();
  ASSERT_GT(s.blocks_allocated, tight.pool_capacity()) << "the scene must exceed the budget";
  EXPECT_GT(s.swap_outs, 0u);
  EXPECT_LE(s.peak_device_bytes, tight_config.max_device_bytes);
  EXPECT_EQ(s.blocks_allocated, unlimited.stats().blocks_allocated);
  proto::MeshArrays a = unlimited.extract_mesh(), b = tight.extract_mesh();
  ASSERT_GT(a.faces.size(), 1000u);
  EXPECT_EQ(a.faces.size(), b.faces.size());
  ASSERT_EQ(a.positions.size(), b.positions.size());
  std::sort(a.positions.begin(), a.positions.end());
  std::sort(b.positions.begin(), b.positions.end());
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_GT(tight.stats().swap_ins, 0u);
}

TEST_F(HashedVolumeTest, BudgetsThatCannotHoldAFrameFailClearly) {
  Frames f = room_frames(1);
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  const Buffer& d = preprocess(pre, f.frames[0], nullptr);
  auto c = small_config(0.005f);
  c.max_device_bytes = 1ull << 20;  // ~250 blocks: less than one frame touches
  c.max_host_bytes = 8ull << 20;
  HashedVolume vol(ctx, c);
  try {
    vol.integrate(d, {}, kSmall, *f.frames[0].T_world_camera);
    FAIL() << "expected VolumeBudgetError " << vol.stats().blocks_allocated << " " << vol.pool_capacity();
  } catch (const VolumeBudgetError& e) {
    EXPECT_NE(std::string(e.what()).find("--max-gpu-memory-mb"), std::string::npos) << e.what();
  }
  // Host memory for swapped blocks spent: the error names that budget.
  Frames sweep = wall_sweep();
  auto h = small_config(0.01f);
  h.max_device_bytes = 3ull << 20;
  h.max_host_bytes = 0;
  HashedVolume no_host(ctx, h);
  try {
    for (const auto& frame : sweep.frames)
      no_host.integrate(preprocess(pre, frame, nullptr), {}, kSmall, *frame.T_world_camera);
    FAIL() << "expected VolumeBudgetError";
  } catch (const VolumeBudgetError& e) {
    EXPECT_NE(std::string(e.what()).find("--max-host-memory-mb"), std::string::npos) << e.what();
  }
  EXPECT_THROW(HashedVolume(ctx, [] {
                 auto t = small_config();
                 t.max_device_bytes = 64 << 10;
                 return t;
               }()),
               std::invalid_argument);
  // A budget too small for the table of all the blocks host memory could take is refused.
  try {
    auto t = small_config();
    t.max_device_bytes = 16 << 20;
    t.max_host_bytes = 4ull << 30;
    HashedVolume refused(ctx, t);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("--max-host-memory-mb"), std::string::npos) << e.what();
  }
}

TEST_F(HashedVolumeTest, ACorridorFarLargerThanADenseGridFusesWithMemoryFollowingItsSurface) {
  // A corridor 2 m wide and 2.5 m high, 60 m long (1,200 voxels of 5 cm: more than the dense
  // grid's 1,024 per axis), walked down its middle looking ahead.
  test::Scene corridor;
  corridor.add(std::make_shared<test::PlaneSdf>(test::Vec3{0, 0, 0}, test::Vec3{0, 0, 1}));
  corridor.add(std::make_shared<test::PlaneSdf>(test::Vec3{0, -1, 0}, test::Vec3{0, 1, 0}));
  corridor.add(std::make_shared<test::PlaneSdf>(test::Vec3{0, 1, 0}, test::Vec3{0, -1, 0}));
  std::vector<proto::Pose> poses;
  for (int i = 0; i < 30; ++i)
    poses.push_back(test::look_at({2.0 * i, 0, 1.2}, {2.0 * i + 3.0, 0, 0.9}));
  test::RenderOptions ro;
  ro.max_depth = 4.0;
  auto frames = test::render_sequence(corridor, kSmall, poses, ro);
  auto c = small_config(0.05f);
  c.max_depth_m = 4.0f;
  HashedVolume vol(ctx, c);
  PreprocessOptions po = raw_only();
  po.max_depth_m = 4.0f;
  DepthPreprocessor pre(ctx, kSmall, po);
  for (const auto& frame : frames)
    vol.integrate(preprocess(pre, frame, nullptr), {}, kSmall, *frame.T_world_camera);
  VolumeStats s = vol.stats();
  // Observed surface: floor and two walls, about 62 m long (the first view reaches ~4 m ahead),
  // 2 m + 2 x 2.5 m across, each block face 0.4 m x 0.4 m; a band a truncation thick takes one
  // or two blocks per face.
  const double faces = 62 * (2.0 + 2 * 2.5) / (0.4 * 0.4);
  EXPECT_GT(double(s.blocks_allocated), 0.5 * faces);
  EXPECT_LT(double(s.blocks_allocated), 3.0 * faces);
  // Device memory is the blocks' (the pool grows by half its size or a quarter past what it
  // needs) and the table's.
  EXPECT_LT(double(s.device_bytes), 1.6 * s.blocks_allocated * 4096 + 16.0 * s.table_entries);
  proto::MeshArrays m = vol.extract_mesh();
  float x_max = -1e9f;
  for (const auto& p : m.positions) x_max = std::max(x_max, p[0]);
  EXPECT_GT(x_max, 58.0f) << "the far end of the corridor is in the mesh";
}

TEST_F(HashedVolumeTest, DenseAndHashedVolumesGiveTheSameMesh) {
  Frames f = room_frames(4);
  auto hc = small_config();
  HashedVolume hashed(ctx, hc);
  VolumeConfig dc;
  dc.voxel_size_m = hc.voxel_size_m;
  dc.truncation_m = hc.truncation_m;
  dc.resolution = {80, 80, 80};
  dc.origin_m = {-0.2f, -0.2f, -0.2f};  // a whole number of voxels: the grids coincide
  TsdfVolume dense(ctx, dc);
  DepthPreprocessor pre(ctx, kSmall, raw_only());
  for (const auto& frame : f.frames) {
    const Buffer& d = preprocess(pre, frame, nullptr);
    hashed.integrate(d, frame.color, kSmall, *frame.T_world_camera);
    dense.integrate(d, frame.color, kSmall, *frame.T_world_camera);
  }
  proto::MeshArrays a = dense.extract_mesh(), b = hashed.extract_mesh();
  ASSERT_GT(a.faces.size(), 2000u);
  // Surface cubes lie inside the band, where both volumes hold the same voxels; they differ only
  // where the dense grid keeps free space the band never reached.
  const std::size_t shared = shared_points(b.positions, a.positions, 1e-5f);
  EXPECT_GT(shared, b.positions.size() * 98 / 100);
  EXPECT_GT(double(b.faces.size()), 0.97 * double(a.faces.size()));
  EXPECT_LT(double(b.faces.size()), 1.03 * double(a.faces.size()));
  EXPECT_LT(hashed.stats().device_bytes, dense.stats().device_bytes);
}

}  // namespace
}  // namespace fusion::gpu
