// End to end: an analytic scene rendered into 640x480 depth and colour, encoded as a Kinect
// capture (11-bit disparity packets and Bayer packets in a .kcap file), opened like any dataset
// and reconstructed with ICP into a mesh that must lie on the scene.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "server/ingest/open_dataset.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/kinect_synth.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion {
namespace {

using KinectReplay = test::GpuTest;

TEST_F(KinectReplay, AReplayedSyntheticCaptureReconstructsTheScene) {
  const proto::Intrinsics k = test::kinect_intrinsics();
  const test::Scene scene = test::room();
  const auto poses = test::line({0.9, 0.9, 0.7}, {0.84, 0.95, 0.72}, {0.2, 0.2, 0.15}, 4);
  test::RenderOptions ro;
  ro.depth_scale = 1000;
  ro.max_steps = 256;
  const auto frames = test::render_sequence(scene, k, poses, ro);

  const auto path = std::filesystem::temp_directory_path() /
                    ("kinect_e2e_" + std::to_string(::getpid()) + ".kcap");
  test::write_capture(path, frames, {}, true);
  const auto source = ingest::open_dataset(path);
  ASSERT_EQ(source->size(), 4u);
  EXPECT_FALSE(source->frame(0).color.empty());

  pipeline::ReconstructOptions o;
  o.poses = pipeline::ReconstructOptions::Poses::Icp;
  o.voxel_size_m = 0.02f;
  o.volume_size_m = 1.6f;
  const pipeline::ReconstructResult r = pipeline::reconstruct(ctx, *source, o);
  std::filesystem::remove(path);

  EXPECT_EQ(r.stats["frames"]["lost"], 0) << r.stats["tracking"].dump();
  ASSERT_EQ(r.trajectory.size(), 4u);
  // The tracked motion (first camera = origin) against the true one: 6.4 cm in all.
  const proto::Pose truth = test::compose(test::inverse(poses[0]), poses[3]);
  EXPECT_LT(test::translation_distance(r.trajectory.back().T_world_camera, truth), 0.01);
  EXPECT_LT(test::rotation_angle_deg(r.trajectory.back().T_world_camera, truth), 1.0);

  ASSERT_GT(r.mesh.faces.size(), 1000u);
  std::vector<double> err;
  for (const auto& p : r.mesh.positions) {
    const test::Vec3 w = test::transform(poses[0], {p[0], p[1], p[2]});
    err.push_back(std::abs(scene.distance(w)));
  }
  std::sort(err.begin(), err.end());
  std::printf("kinect e2e: %zu faces, median %.2f mm, p95 %.2f mm, end pose off by %.2f mm\n",
              r.mesh.faces.size(), err[err.size() / 2] * 1e3, err[err.size() * 95 / 100] * 1e3,
              test::translation_distance(r.trajectory.back().T_world_camera, truth) * 1e3);
  EXPECT_LT(err[err.size() / 2], 0.002);
  EXPECT_LT(err[err.size() * 95 / 100], 0.01);
  EXPECT_FALSE(r.mesh.colors.empty());
}

}  // namespace
}  // namespace fusion
