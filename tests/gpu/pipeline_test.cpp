// The reconstruction job with ICP tracking on a synthetic sequence with ground truth.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "server/pipeline/reconstruct.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::pipeline {
namespace {

using test::GpuTest;

// Rendered frames served as a dataset.
class MemorySource : public ingest::FrameSource {
 public:
  MemorySource(std::vector<proto::Frame> frames, proto::Intrinsics k)
      : frames_(std::move(frames)), k_(k) {}
  std::size_t size() const override { return frames_.size(); }
  proto::Frame frame(std::size_t i) const override { return frames_.at(i); }
  const proto::Intrinsics& intrinsics() const override { return k_; }
  std::string name() const override { return "synthetic"; }
  bool has_poses() const override { return true; }

 private:
  std::vector<proto::Frame> frames_;
  proto::Intrinsics k_;
};

TEST_F(GpuTest, IcpReconstructionOfASixtyFrameSequenceIsAccurate) {
  const proto::Intrinsics k{160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
  const test::Scene scene = test::room();
  auto poses = test::line({0.95, 0.75, 0.7}, {0.75, 0.95, 0.78}, {0.2, 0.2, 0.15}, 60);
  test::RenderOptions ro;
  ro.noise = true;
  ro.seed = 5;
  MemorySource source(test::render_sequence(scene, k, poses, ro), k);

  ReconstructOptions o;
  o.poses = ReconstructOptions::Poses::Icp;
  o.voxel_size_m = 0.02f;
  o.volume_size_m = 1.6f;
  // The default placement: the first camera is the origin and the 1.6 m cube starts 0.4 m in
  // front of it, holding the room corner 1.45 m away.
  ReconstructResult r = reconstruct(ctx, source, o);

  EXPECT_EQ(r.stats["frames"]["lost"], 0) << r.stats["tracking"].dump();
  const auto& ate = r.stats["tracking"]["ate_vs_ground_truth"];
  ASSERT_FALSE(ate.is_null());
  EXPECT_EQ(ate["matched"], 60);
  EXPECT_LT(ate["rmse_m"].get<double>(), 0.005) << ate.dump();

  // The mesh, brought from the first camera's frame into the scene's, lies on the scene.
  ASSERT_GT(r.mesh.faces.size(), 1000u);
  std::vector<double> err;
  for (const auto& p : r.mesh.positions) {
    test::Vec3 w = test::transform(poses[0], {p[0], p[1], p[2]});
    err.push_back(std::abs(scene.distance(w)));
  }
  std::sort(err.begin(), err.end());
  EXPECT_LT(err[err.size() * 95 / 100], o.voxel_size_m);
  EXPECT_TRUE(r.stats["mesh"]["check"]["manifold"].get<bool>());
}

}  // namespace
}  // namespace fusion::pipeline
