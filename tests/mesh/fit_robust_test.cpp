// Robust fits (mesh/fit.hpp, "Robust fits"): the kernel's frame from a filtered normal and its
// robust (IRLS) refit, the vertex update that follows the filtered normals, and the options that
// adapt to the noise estimate.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <vector>

#include "mesh/fit.hpp"
#include "mesh/fit_kernel.hpp"
#include "tests/mesh/shapes.hpp"

namespace fusion::mesh {
namespace {

// Options without any of the filtered-normal machinery: the kernel alone.
FitOptions plain_options() {
  FitOptions o;
  o.filtered_frames = false;
  o.normal_update_passes = 0;
  o.robust_scale = 0;
  return o;
}

// One kernel step of vertex v; the new position in fit space.
Vec3f step_vertex(const FitInputs& in, const std::vector<Vec3f>& pos, std::uint32_t v,
                  const std::vector<float>* normals = nullptr) {
  float out[3];
  fitk::fit_vertex(v, in.params, in.vertices.data(), in.ring.data(), in.fit.data(), nullptr,
                   pos[0].data(), out, normals ? normals->data() : nullptr);
  return {out[0], out[1], out[2]};
}

TEST(FitRobust, RefitBarelyBendsTowardsAnOutlier) {
  // A flat 9x9 grid, its centre on the plane and one 2-ring point 3 grid spacings above it: the
  // plain least-squares quadric bends towards the outlier and lifts the centre; the robust refit
  // (Cauchy scale 0.2 grid spacings) keeps it near the plane.
  Arrays m = test::flat_grid(9);
  const std::uint32_t centre = 4 * 9 + 4;
  m.positions[centre + 2][2] = 3.0f;
  FitInputs in = build_fit_inputs(m, plain_options());
  const std::vector<Vec3f> pos = to_fit_space(in, m.positions);
  const double lift_plain = step_vertex(in, pos, centre)[2] - pos[centre][2];
  in.params.robust_scale = 0.2f;
  const double lift_robust = step_vertex(in, pos, centre)[2] - pos[centre][2];
  std::printf("outlier 3 spacings up: centre lifted %.4f plain, %.4f robust (fit space)\n",
              lift_plain, lift_robust);
  EXPECT_GT(std::fabs(lift_plain), 0.02);
  EXPECT_LT(std::fabs(lift_robust), 0.25 * std::fabs(lift_plain));
}

TEST(FitRobust, FrameNormalReplacesThePlaneFit) {
  // A flat grid with its centre 0.3 above: the plane fit's normal is (0, 0, 1), so a given
  // normal (0, 0, 1) changes nothing, an unusable one (zero) falls back to the plane fit, and a
  // tilted one moves the centre along itself, so sideways too.
  Arrays m = test::flat_grid(9);
  const std::uint32_t centre = 4 * 9 + 4;
  m.positions[centre][2] = 0.3f;
  FitInputs in = build_fit_inputs(m, plain_options());
  const std::vector<Vec3f> pos = to_fit_space(in, m.positions);
  const Vec3f pca = step_vertex(in, pos, centre);
  in.params.frame_normals = 1;
  std::vector<float> normals(3 * pos.size(), 0.0f);
  const Vec3f fallback = step_vertex(in, pos, centre, &normals);
  normals[3 * centre + 2] = 1.0f;
  const Vec3f up = step_vertex(in, pos, centre, &normals);
  const float t = 20.0f * 3.14159265f / 180.0f;
  normals[3 * centre] = std::sin(t);
  normals[3 * centre + 2] = std::cos(t);
  const Vec3f tilted = step_vertex(in, pos, centre, &normals);
  const float plane = pos[0][2];  // the grid's plane in fit space
  std::printf("centre: plane fit (%.4f %.4f %.4f), tilted frame (%.4f %.4f %.4f)\n", pca[0],
              pca[1], pca[2], tilted[0], tilted[1], tilted[2]);
  for (int k = 0; k < 3; ++k) {
    EXPECT_FLOAT_EQ(fallback[k], pca[k]);
    EXPECT_NEAR(up[k], pca[k], 1e-6);
  }
  // Both move the raised centre down towards the plane, the tilted frame also sideways.
  EXPECT_LT(pca[2], pos[centre][2] - 0.05);
  EXPECT_LT(tilted[2], pos[centre][2] - 0.05);
  EXPECT_GT(pca[2], plane);
  EXPECT_NEAR(pca[0], pos[centre][0], 1e-5);
  EXPECT_GT(std::fabs(tilted[0] - pca[0]), 0.02);
}

// RMS of z over the vertices.
double rms_z(const std::vector<Vec3f>& pos) {
  double s = 0;
  for (const Vec3f& p : pos) s += double(p[2]) * p[2];
  return std::sqrt(s / double(pos.size()));
}

TEST(FitRobust, FollowingTheFilteredNormalsFlattensANoisyPlane) {
  Arrays m = test::flat_grid(24);
  std::mt19937 rng(11);
  std::normal_distribution<float> noise(0.0f, 0.2f);
  for (Vec3f& p : m.positions) p[2] = noise(rng);
  FitOptions o = plain_options();
  o.normal_update_passes = 1;
  FitInputs in = build_fit_inputs(m, o);
  std::vector<Vec3f> pos = to_fit_space(in, m.positions);
  const double before = rms_z(pos);
  follow_filtered_normals(in, pos, 3);
  const double after = rms_z(pos);
  std::printf("noisy plane: RMS z %.4f -> %.4f (fit space) after 3 passes\n", before, after);
  EXPECT_LT(after, 0.6 * before);
  EXPECT_GT(after, 0.05 * before);  // a few passes, not a flattening
  // Boundary vertices stay.
  const std::vector<Vec3f> start = to_fit_space(in, m.positions);
  EXPECT_EQ(pos[0], start[0]);
  std::vector<Vec3f> wrong(3);
  EXPECT_THROW(follow_filtered_normals(in, wrong, 1), std::invalid_argument);
  FitInputs none = build_fit_inputs(m, plain_options());
  EXPECT_THROW(follow_filtered_normals(none, pos, 1), std::invalid_argument);
  follow_filtered_normals(none, pos, 0);  // nothing to do, nothing needed
}

TEST(FitRobust, AdaptsTheRobustScaleAndTheRadiusToTheNoise) {
  FitOptions o;
  o.robust_scale = 2;
  o.noise_radius = 1;
  FitInputs in = build_fit_inputs(test::flat_grid(6), o);
  EXPECT_EQ(in.params.robust_scale, 0.0f);  // the first step fits plainly
  EXPECT_EQ(in.params.frame_normals, 1u);
  EXPECT_EQ(in.normals.size(), 3 * in.vertex_count());
  adapt_to_noise(in, 0.4);
  EXPECT_NEAR(in.params.robust_scale, 0.8, 1e-6);
  const double s = o.weight_sigma * 1.4;
  EXPECT_NEAR(in.params.weight_falloff, 1 / (2 * s * s), 1e-6);
  adapt_to_noise(in, std::nan(""));  // no estimate: unchanged
  EXPECT_NEAR(in.params.robust_scale, 0.8, 1e-6);
  for (double bad : {-1.0, std::nan("")}) {
    FitOptions b;
    b.robust_scale = bad;
    EXPECT_THROW(validate_fit_options(b), std::invalid_argument);
    FitOptions r;
    r.noise_radius = bad;
    EXPECT_THROW(validate_fit_options(r), std::invalid_argument);
  }
  FitOptions passes;
  passes.normal_update_passes = 11;
  EXPECT_THROW(validate_fit_options(passes), std::invalid_argument);
}

}  // namespace
}  // namespace fusion::mesh
