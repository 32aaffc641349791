// Given-pose fusion of synthetic sequences with the Kinect noise model: the fused mesh against the
// analytic scene.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "mesh/check.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;

struct Fused {
  proto::MeshArrays mesh;
  std::vector<double> errors;  // |scene distance| of every vertex
};

Fused fuse(const std::shared_ptr<Context>& ctx, const test::Scene& scene,
           const std::vector<proto::Pose>& poses, const VolumeConfig& cfg, bool noise) {
  const proto::Intrinsics k{160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
  test::RenderOptions ro;
  ro.noise = noise;
  ro.seed = 11;
  auto frames = test::render_sequence(scene, k, poses, ro);
  TsdfVolume vol(ctx, cfg);
  PreprocessOptions po;
  po.levels = 1;
  po.filter = false;
  DepthPreprocessor pre(ctx, k, po);
  for (const auto& f : frames) {
    pre.run(f.depth, f.depth_scale);
    vol.integrate(pre.raw_depth_m(), f.color, k, *f.T_world_camera);
  }
  Fused out;
  out.mesh = vol.extract_mesh();
  for (const auto& p : out.mesh.positions)
    out.errors.push_back(std::abs(scene.distance({p[0], p[1], p[2]})));
  return out;
}

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, std::size_t(q * v.size()))];
}

double rms(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return std::sqrt(s / v.size());
}

VolumeConfig room_volume() {
  VolumeConfig c;
  c.resolution = {64, 64, 64};
  c.voxel_size_m = 0.02f;
  c.truncation_m = 0.08f;
  c.origin_m = {-0.1f, -0.1f, -0.1f};
  return c;
}

std::vector<proto::Pose> room_poses() {
  return test::line({0.95, 0.8, 0.7}, {0.8, 0.95, 0.75}, {0.2, 0.2, 0.15}, 8);
}

TEST_F(GpuTest, GivenPoseFusionOfTheRoomIsWithinAVoxel) {
  const VolumeConfig cfg = room_volume();
  for (bool noise : {false, true}) {
    Fused f = fuse(ctx, test::room(), room_poses(), cfg, noise);
    ASSERT_GT(f.mesh.faces.size(), 2000u) << "noise " << noise;
    const double p95 = percentile(f.errors, 0.95), r = rms(f.errors);
    EXPECT_LT(p95, cfg.voxel_size_m) << "noise " << noise << " rms " << r;
    EXPECT_LT(r, 0.5 * cfg.voxel_size_m) << "noise " << noise;
    EXPECT_TRUE(mesh::check(f.mesh).oriented()) << "noise " << noise;
    ASSERT_TRUE(f.mesh.has_colors());
  }
}

TEST_F(GpuTest, FusedColoursFollowTheScene) {
  const VolumeConfig cfg = room_volume();
  test::Scene scene = test::room();
  Fused f = fuse(ctx, scene, room_poses(), cfg, false);
  // Colour is averaged over the band around the surface, so compare away from pattern edges: the
  // median channel error stays small.
  std::vector<double> err;
  for (std::size_t i = 0; i < f.mesh.positions.size(); ++i) {
    const auto& p = f.mesh.positions[i];
    test::Rgb truth = scene.color({p[0], p[1], p[2]});
    for (int c = 0; c < 3; ++c) err.push_back(std::abs(f.mesh.colors[i][c] * 255.0 - truth[c]));
  }
  EXPECT_LT(percentile(err, 0.5), 20.0);
}

}  // namespace
}  // namespace fusion::gpu
