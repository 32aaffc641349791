// ICP tracking against synthetic scenes with known motion.

#include <gtest/gtest.h>

#include <string>

#include <cmath>

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tracker.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;

const proto::Intrinsics kK{320, 240, 262.5f, 262.5f, 159.5f, 119.5f};

VolumeConfig room_volume() {
  VolumeConfig c;
  c.resolution = {96, 96, 96};
  c.voxel_size_m = 0.015f;
  c.truncation_m = 0.06f;
  c.origin_m = {-0.1f, -0.1f, -0.1f};
  return c;
}

struct Rig {
  Rig(std::shared_ptr<Context> ctx, const test::Scene& scene, bool noise)
      : scene(scene), vol(ctx, room_volume()), pre(ctx, kK), tracker(ctx, kK) {
    ro.noise = noise;
    ro.seed = 3;
  }
  // Renders the scene at `pose` into the preprocessor.
  void see(const proto::Pose& pose, std::uint64_t seed = 1) {
    ro.seed = seed;
    proto::Frame f = test::render(scene, kK, pose, ro);
    pre.run(f.depth, f.depth_scale);
  }
  void integrate(const proto::Pose& pose) { vol.integrate(pre.raw_depth_m(), {}, kK, pose); }

  test::Scene scene;
  test::RenderOptions ro;
  TsdfVolume vol;
  DepthPreprocessor pre;
  Tracker tracker;
};

proto::Pose moved(const proto::Pose& p, double dx, double dy, double dz, double deg) {
  // A motion in the camera frame: rotate about a generic axis, then translate.
  return test::compose(
      p, test::from_axis_angle({0.3, 1.0, 0.2}, deg * 3.14159265358979 / 180, {dx, dy, dz}));
}

TEST_F(GpuTest, IcpRecoversKnownMotionInTheRoom) {
  for (bool noise : {false, true}) {
    Rig rig(ctx, test::room(), noise);
    const proto::Pose p0 = test::room_camera();
    rig.see(p0, 1);
    rig.integrate(p0);
    const proto::Pose p1 = moved(p0, 0.012, -0.008, 0.01, 1.2);
    rig.see(p1, 2);
    TrackResult r = rig.tracker.track(rig.pre, rig.vol, p0, p0);
    ASSERT_TRUE(r.tracked) << r.status;
    const double dt = test::translation_distance(r.T_world_camera, p1);
    const double da = test::rotation_angle_deg(r.T_world_camera, p1);
    EXPECT_LT(dt, 0.002) << "noise " << noise;
    EXPECT_LT(da, 0.2) << "noise " << noise;
    EXPECT_GT(r.conditioning, 1e-3);
    EXPECT_GT(r.inlier_fraction, 0.5);
  }
}

TEST_F(GpuTest, TrackerRefusesAFrameOfAnotherSize) {
  Rig rig(ctx, test::room(), false);
  proto::Intrinsics big = kK;
  big.width *= 2, big.height *= 2, big.fx *= 2, big.fy *= 2, big.cx *= 2, big.cy *= 2;
  DepthPreprocessor other(ctx, big);
  try {
    rig.tracker.track(other, rig.vol, test::room_camera(), test::room_camera());
    ADD_FAILURE() << "a frame of another size was tracked";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("the tracker was made for"), std::string::npos)
        << e.what();
  }
}

TEST_F(GpuTest, IcpSaysAPlaneOrASphereDoesNotPinSixDegreesOfFreedom) {
  const proto::Pose p0 = test::look_at({0.3, 0.2, 1.0}, {0.3, 0.2, 0.0}, {0, 1, 0});
  for (int scene = 0; scene < 2; ++scene) {
    test::Scene s = scene == 0 ? test::plane_scene({0, 0, 0}, {0, 0, 1})
                               : test::sphere_scene({0.3, 0.2, 0.3}, 0.35);
    Rig rig(ctx, s, false);
    rig.see(p0);
    rig.integrate(p0);
    rig.see(moved(p0, 0.01, 0.0, 0.0, 0.5));
    TrackResult r = rig.tracker.track(rig.pre, rig.vol, p0, p0);
    EXPECT_FALSE(r.tracked) << (scene ? "sphere" : "plane");
    EXPECT_NE(r.status.find("ill-conditioned"), std::string::npos) << r.status;
  }
}

TEST_F(GpuTest, IcpReportsLossAfterADroppedFrameJump) {
  Rig rig(ctx, test::room(), false);
  const proto::Pose p0 = test::room_camera();
  rig.see(p0);
  rig.integrate(p0);
  rig.see(moved(p0, 0.25, -0.1, 0.1, 25));  // frames dropped: far beyond ICP's basin
  TrackResult r = rig.tracker.track(rig.pre, rig.vol, p0, p0);
  EXPECT_FALSE(r.tracked) << "a wrong pose was accepted";
  EXPECT_EQ(r.T_world_camera, p0) << "a lost frame keeps the last good pose";
  EXPECT_NE(r.status.find("lost"), std::string::npos);
}

TEST(IcpSolve, ScaledSolveAndIncrement) {
  // A system with a known solution: A = diag, b = A x.
  std::array<double, 21> AtA{};
  std::array<double, 6> Atb{};
  const double diag[6] = {4, 9, 16, 100, 400, 900}, x[6] = {0.01, -0.02, 0.03, 0.1, 0.2, -0.3};
  for (int r = 0, k = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c, ++k) AtA[k] = r == c ? diag[r] : 0;
  for (int r = 0; r < 6; ++r) Atb[r] = diag[r] * x[r];
  IcpStep s = solve_icp(AtA, Atb);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(s.x[i], x[i], 1e-12);
  // Rotation columns scaled by L = sqrt(29 / 1400): eigenvalues 4/L^2 ... 900, so the
  // conditioning is the smallest over the largest of those.
  const double l2 = (4.0 + 9 + 16) / (100.0 + 400 + 900);
  EXPECT_NEAR(s.conditioning, (4 / l2 < 100 ? 4 / l2 : 100) / std::max(16 / l2, 900.0), 1e-9);
  AtA[0] = 0;  // a direction with no information
  EXPECT_EQ(solve_icp(AtA, Atb).conditioning, 0.0);
  proto::Pose I = test::identity_pose();
  proto::Pose T = apply_increment(I, {0, 0, 0.1, 1, 2, 3});
  EXPECT_NEAR(test::rotation_angle_deg(I, T), 0.1 * 180 / 3.14159265358979, 1e-9);
  EXPECT_NEAR(T[3], 1, 1e-12);
}

}  // namespace
}  // namespace fusion::gpu
