// Depth preprocessing on the GPU against analytic truth (rendered planes and spheres) and against
// the CPU reference loops in tests/reference.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "gpu/fusion/preprocess.hpp"
#include "tests/reference/preprocess_ref.hpp"
#include "tests/support/gpu_test.hpp"
#include "tests/support/scenes.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;
using test::Vec3;

constexpr double kPi = 3.14159265358979323846;
// 20 um raw units (scenes stay within the 1.31 m this reaches): quantisation then moves a vertex
// at most 10 um along its ray and tilts a central-difference normal by at most ~0.15 degrees, so
// the kernels themselves are what the 1e-4 m and 1 degree tolerances judge. At TUM's 5000 units/m
// quantisation alone tilts normals by ~1.5 degrees.
constexpr float kFineScale = 50000.0f;

proto::Intrinsics qvga() {
  return {320, 240, 262.5f, 262.5f, 159.5f, 119.5f};
}

Vec3 xyz(const Vec4& v) {
  return {v[0], v[1], v[2]};
}

double angle_deg(const Vec3& a, const Vec3& b) {
  double c = test::dot(test::normalized(a), test::normalized(b));
  return std::acos(std::clamp(c, -1.0, 1.0)) * 180.0 / kPi;
}

struct MapStats {
  int valid = 0;
  double max_distance = 0;
  double max_angle = 0;
};

// Distance of every valid vertex to the surface, and angle of every valid normal whose surface
// point is seen at a view angle below max_view_deg (steeper views amplify depth quantisation).
MapStats check_maps(const test::Surface& s, const std::vector<Vec4>& V, const std::vector<Vec4>& N,
                    double max_view_deg = 90) {
  MapStats st;
  for (std::size_t i = 0; i < V.size(); ++i) {
    if (V[i][3] == 0) continue;
    ++st.valid;
    Vec3 p = xyz(V[i]);
    st.max_distance = std::max(st.max_distance, s.distance(p));
    if (N[i][3] == 0) continue;
    Vec3 truth = s.normal(p);
    double view = angle_deg(truth, test::scale(p, -1.0));
    if (view < max_view_deg) st.max_angle = std::max(st.max_angle, angle_deg(xyz(N[i]), truth));
  }
  return st;
}

int count_hits(const std::vector<std::uint16_t>& raw) {
  return int(std::count_if(raw.begin(), raw.end(), [](auto r) { return r != 0; }));
}

PreprocessOptions unfiltered() {
  PreprocessOptions o;
  o.filter = false;
  return o;
}

TEST(LevelIntrinsics, HalvedPerLevel) {
  proto::Intrinsics k{640, 480, 525, 520, 319.5f, 239.5f};
  proto::Intrinsics k2 = level_intrinsics(k, 2);
  EXPECT_EQ(k2.width, 160u);
  EXPECT_EQ(k2.height, 120u);
  EXPECT_FLOAT_EQ(k2.fx, 131.25f);
  EXPECT_FLOAT_EQ(k2.fy, 130.0f);
  EXPECT_FLOAT_EQ(k2.cx, 79.875f);
  EXPECT_FLOAT_EQ(k2.cy, 59.875f);
}

TEST_F(GpuTest, PlaneVertexAndNormalMapsMatchTheAnalyticPlane) {
  const auto k = qvga();
  test::Plane plane({0.3, -0.2, -1.0}, 0.7);
  auto raw = test::render(plane, k, kFineScale);
  DepthPreprocessor pre(ctx, k, unfiltered());
  pre.run(raw, kFineScale);
  auto V = pre.level(0).vertices.download<Vec4>();
  auto N = pre.level(0).normals.download<Vec4>();
  MapStats st = check_maps(plane, V, N);
  EXPECT_EQ(st.valid, int(k.width * k.height));
  EXPECT_EQ(st.valid, count_hits(raw));
  EXPECT_LT(st.max_distance, 1e-4);
  EXPECT_LT(st.max_angle, 1.0);
}

TEST_F(GpuTest, SphereVertexAndNormalMapsMatchTheAnalyticSphere) {
  const auto k = qvga();
  test::Sphere sphere({0.05, -0.03, 1.0}, 0.3);
  auto raw = test::render(sphere, k, kFineScale);
  DepthPreprocessor pre(ctx, k, unfiltered());
  pre.run(raw, kFineScale);
  auto V = pre.level(0).vertices.download<Vec4>();
  auto N = pre.level(0).normals.download<Vec4>();
  MapStats st = check_maps(sphere, V, N, 60.0);
  EXPECT_GT(st.valid, 10000);
  EXPECT_EQ(st.valid, count_hits(raw));
  EXPECT_LT(st.max_distance, 1e-4);
  EXPECT_LT(st.max_angle, 1.0);
}

TEST_F(GpuTest, CoarseLevelsUseScaledIntrinsics) {
  // A fronto-parallel plane has one depth everywhere, so pyramid averaging is exact and any
  // error in a level's intrinsics shows as vertices off the analytic ray.
  const auto k = qvga();
  test::Plane wall({0, 0, -1}, 1.2);
  auto raw = test::render(wall, k, kFineScale);
  DepthPreprocessor pre(ctx, k, unfiltered());
  pre.run(raw, kFineScale);
  ASSERT_EQ(pre.levels(), 3);
  for (int l = 1; l < 3; ++l) {
    const proto::Intrinsics& kl = pre.level(l).intrinsics;
    auto V = pre.level(l).vertices.download<Vec4>();
    auto N = pre.level(l).normals.download<Vec4>();
    double worst = 0, worst_angle = 0;
    for (std::uint32_t v = 0; v < kl.height; ++v)
      for (std::uint32_t u = 0; u < kl.width; ++u) {
        const Vec4& p = V[v * kl.width + u];
        ASSERT_EQ(p[3], 1.0f) << "level " << l << " pixel " << u << "," << v;
        // The level-l pixel (u, v) is centred on level-0 pixel (u, v) * 2^l.
        Vec3 truth = test::scale(test::pixel_ray(k, u * (1 << l), v * (1 << l)), 1.2);
        worst = std::max(worst, test::norm(test::sub(xyz(p), truth)));
        const Vec4& n = N[v * kl.width + u];
        if (n[3] > 0) worst_angle = std::max(worst_angle, angle_deg(xyz(n), {0, 0, -1}));
      }
    EXPECT_LT(worst, 1e-4) << "level " << l;
    EXPECT_LT(worst_angle, 0.1) << "level " << l;
  }
}

TEST_F(GpuTest, BilateralKeepsATiltedPlaneWithinHalfAMillimetre) {
  const auto k = qvga();
  test::Plane plane({0.25, 0.15, -1.0}, 1.0);
  auto raw = test::render(plane, k, 20000.0);  // 50 um units: reaches this plane's 1.5 m corner
  DepthPreprocessor pre(ctx, k);               // filter on, PCL's parameters
  pre.run(raw, 20000.0f);
  auto V = pre.level(0).vertices.download<Vec4>();
  // Judged where the whole window lies in the image: at the border the window is one-sided and
  // its mean pixel sits up to ~sigma_space off centre, which on a plane tilted like this one
  // biases depth by millimetres (as in PCL kinfu; tracking rejects such points by distance).
  const int r = pre.options().bilateral_radius;
  double worst = 0;
  int valid = 0;
  for (int v = r; v < int(k.height) - r; ++v)
    for (int u = r; u < int(k.width) - r; ++u) {
      const Vec4& p = V[v * k.width + u];
      ASSERT_EQ(p[3], 1.0f) << u << "," << v;
      ++valid;
      worst = std::max(worst, plane.distance(xyz(p)));
    }
  EXPECT_GT(valid, 60000);
  EXPECT_LT(worst, 0.5e-3);
  EXPECT_GT(worst, 1e-6) << "the filter ran (1/z, not z, is linear in pixels)";
}

TEST_F(GpuTest, BilateralReducesNoiseOnAPlane) {
  const auto k = qvga();
  test::Plane plane({0.1, -0.1, -1.0}, 1.0);
  auto raw = test::render(plane, k, kFineScale, 0.002);
  auto rms = [&](const std::vector<Vec4>& V) {
    double s = 0;
    int n = 0;
    for (const Vec4& v : V)
      if (v[3] > 0) s += std::pow(plane.distance(xyz(v)), 2), ++n;
    return std::sqrt(s / n);
  };
  DepthPreprocessor noisy(ctx, k, unfiltered());
  noisy.run(raw, kFineScale);
  DepthPreprocessor filtered(ctx, k);
  filtered.run(raw, kFineScale);
  double before = rms(noisy.level(0).vertices.download<Vec4>());
  double after = rms(filtered.level(0).vertices.download<Vec4>());
  EXPECT_GT(before, 1.5e-3);
  EXPECT_LT(after, before / 4) << "before " << before << " after " << after;
}

TEST_F(GpuTest, BilateralPreservesDepthEdges) {
  const auto k = qvga();
  test::Step step(k, 160, 1.0, 1.5);
  auto raw = test::render(step, k, 10000.0f);
  DepthPreprocessor pre(ctx, k);
  pre.run(raw, 10000.0f);
  auto D = pre.level(0).depth_m.download<float>();
  double worst = 0;
  for (std::uint32_t v = 0; v < k.height; ++v)
    for (std::uint32_t u = 150; u < 170; ++u) {
      double truth = u < 160 ? 1.0 : 1.5;
      worst = std::max(worst, std::abs(D[v * k.width + u] - truth));
    }
  EXPECT_LT(worst, 1e-4) << "the edge was blurred";
}

TEST_F(GpuTest, InvalidPixelsStayInvalid) {
  const auto k = proto::Intrinsics{160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
  test::Plane plane({0.2, 0.1, -1.0}, 1.0);
  auto raw = test::render(plane, k, 10000.0);
  // A hole, a pixel beyond max depth and one below min depth.
  for (std::uint32_t v = 40; v < 50; ++v)
    for (std::uint32_t u = 60; u < 72; ++u) raw[v * k.width + u] = 0;
  raw[10 * k.width + 10] = 60000;  // 6 m > max_depth_m
  raw[20 * k.width + 20] = 1000;   // 0.1 m < min_depth_m
  DepthPreprocessor pre(ctx, k);
  pre.run(raw, 10000.0f);
  auto D0 = pre.level(0).depth_m.download<float>();
  auto V0 = pre.level(0).vertices.download<Vec4>();
  auto N0 = pre.level(0).normals.download<Vec4>();
  auto raw_m = pre.raw_depth_m().download<float>();
  for (auto [u, v] : {std::pair{10u, 10u}, {20u, 20u}, {60u, 40u}, {71u, 49u}, {65u, 45u}}) {
    std::size_t i = v * k.width + u;
    EXPECT_EQ(raw_m[i], 0.0f) << u << "," << v;
    EXPECT_EQ(D0[i], 0.0f) << u << "," << v;
    EXPECT_EQ(V0[i][3], 0.0f) << u << "," << v;
    EXPECT_EQ(N0[i][3], 0.0f) << u << "," << v;
    EXPECT_EQ(N0[i + 1][3], 0.0f) << "normal beside an invalid pixel at " << u << "," << v;
  }
  // Level 1 pixel (32, 22) is centred on level-0 pixel (64, 44), inside the hole.
  auto D1 = pre.level(1).depth_m.download<float>();
  EXPECT_EQ(D1[22 * pre.level(1).intrinsics.width + 32], 0.0f);
  // The image border has no normals (no central difference there).
  EXPECT_EQ(N0[0][3], 0.0f);
  EXPECT_EQ(N0[k.width * k.height - 1][3], 0.0f);
  // Away from them, everything is valid.
  EXPECT_EQ(V0[100 * k.width + 120][3], 1.0f);
  EXPECT_EQ(N0[100 * k.width + 120][3], 1.0f);
}

TEST_F(GpuTest, EveryLevelMatchesTheCpuReference) {
  // QVGA, and a size that fills none of the bilateral's 64x16 tiles or the 16x16 groups exactly.
  for (const proto::Intrinsics& k :
       {qvga(), proto::Intrinsics{150, 110, 123.0f, 123.0f, 74.5f, 54.5f}}) {
    SCOPED_TRACE(std::to_string(k.width) + "x" + std::to_string(k.height));
    test::Sphere sphere({-0.05, 0.02, 0.9}, 0.35);
    auto raw = test::render(sphere, k, 5000.0, 0.003, 7);
    for (std::size_t i = 0; i < raw.size(); i += 97) raw[i] = 0;  // scattered holes
    PreprocessOptions o;
    DepthPreprocessor pre(ctx, k, o);
    pre.run(raw, 5000.0f);
    auto ref = reference::preprocess(raw, 5000.0f, k, o);
    ASSERT_EQ(pre.levels(), int(ref.size()));
    for (int l = 0; l < pre.levels(); ++l) {
      auto D = pre.level(l).depth_m.download<float>();
      auto V = pre.level(l).vertices.download<Vec4>();
      auto N = pre.level(l).normals.download<Vec4>();
      ASSERT_EQ(D.size(), ref[l].depth_m.size());
      int mismatched_validity = 0;
      double worst_d = 0, worst_v = 0, worst_n = 0;
      for (std::size_t i = 0; i < D.size(); ++i) {
        worst_d = std::max(worst_d, double(std::abs(D[i] - ref[l].depth_m[i])));
        if ((V[i][3] > 0) != (ref[l].vertices[i][3] > 0)) ++mismatched_validity;
        if ((N[i][3] > 0) != (ref[l].normals[i][3] > 0)) ++mismatched_validity;
        for (int c = 0; c < 3; ++c) {
          worst_v = std::max(worst_v, double(std::abs(V[i][c] - ref[l].vertices[i][c])));
          if (N[i][3] > 0 && ref[l].normals[i][3] > 0)
            worst_n = std::max(worst_n, double(std::abs(N[i][c] - ref[l].normals[i][c])));
        }
      }
      EXPECT_EQ(mismatched_validity, 0) << "level " << l;
      EXPECT_LT(worst_d, 2e-6) << "level " << l;
      EXPECT_LT(worst_v, 2e-6) << "level " << l;
      EXPECT_LT(worst_n, 1e-3) << "level " << l;  // noisy normals: tiny differences amplified
    }
  }
}

TEST_F(GpuTest, BadInputIsRefusedWithAClearError) {
  const auto k = qvga();
  DepthPreprocessor pre(ctx, k);
  std::vector<std::uint16_t> wrong(100, 1000);
  try {
    pre.run(wrong, 5000.0f);
    FAIL() << "a 100-pixel frame was accepted for 320x240";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("320x240"), std::string::npos) << e.what();
  }
  std::vector<std::uint16_t> ok(k.width * k.height, 2500);
  EXPECT_THROW(pre.run(ok, 0.0f), std::invalid_argument);
  EXPECT_THROW(pre.run(ok, NAN), std::invalid_argument);
  auto bad = k;
  bad.fx = 0;
  EXPECT_THROW(DepthPreprocessor(ctx, bad), std::invalid_argument);
  PreprocessOptions o;
  o.levels = 7;  // 320 >> 6 = 5 but 240 >> 6 = 3 < 4
  EXPECT_THROW(DepthPreprocessor(ctx, k, o), std::invalid_argument);
  // After refusing bad input the preprocessor still works.
  pre.run(ok, 5000.0f);
  EXPECT_FLOAT_EQ(pre.level(0).depth_m.download<float>()[500], 0.5f);
}

}  // namespace
}  // namespace fusion::gpu
