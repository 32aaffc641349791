// Checks of the synthetic RGB-D generator against closed-form ground truth: depths of planes,
// spheres and tori, the Kinect v1 noise statistics, trajectories, pose algebra and MeshSdf.

#include "tests/support/synthetic.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <set>
#include <vector>

namespace fusion::test {
namespace {

constexpr double kPi = 3.14159265358979323846;

Vec3 sub3(const Vec3& a, const Vec3& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
double dot3(const Vec3& a, const Vec3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
double norm3(const Vec3& a) {
  return std::sqrt(dot3(a, a));
}
Vec3 unit3(const Vec3& a) {
  const double n = norm3(a);
  return {a[0] / n, a[1] / n, a[2] / n};
}
Vec3 cross3(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

// Kinect-v1-like intrinsics scaled to 160x120 and 320x240.
proto::Intrinsics small_k() {
  return {160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
}
proto::Intrinsics medium_k() {
  return {320, 240, 262.5f, 262.5f, 159.5f, 119.5f};
}

// The world-frame ray o + z dir through pixel (u, v), dir's camera z being 1.
void pixel_ray(const proto::Intrinsics& K, const proto::Pose& T, double u, double v, Vec3* o,
               Vec3* dir) {
  const Mat3 R = rotation(T);
  const Vec3 c{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0};
  *o = translation(T);
  *dir = {R[0] * c[0] + R[1] * c[1] + R[2] * c[2], R[3] * c[0] + R[4] * c[1] + R[5] * c[2],
          R[6] * c[0] + R[7] * c[1] + R[8] * c[2]};
}

// The camera depth of the first intersection of the ray o + z dir with a sphere; 0 if none.
double ray_sphere_depth(const Vec3& o, const Vec3& dir, const Vec3& c, double r) {
  const Vec3 oc = sub3(o, c);
  const double a = dot3(dir, dir), b = 2 * dot3(dir, oc), cc = dot3(oc, oc) - r * r;
  const double disc = b * b - 4 * a * cc;
  if (disc < 0) return 0;
  const double z = (-b - std::sqrt(disc)) / (2 * a);
  return z > 0 ? z : 0;
}

double max_abs_diff(const proto::Pose& a, const proto::Pose& b) {
  double m = 0;
  for (int i = 0; i < 16; ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

// Checks that a pose's rotation is orthonormal with determinant +1.
void expect_rigid(const proto::Pose& p) {
  const Mat3 R = rotation(p);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += R[3 * k + i] * R[3 * k + j];
      EXPECT_NEAR(s, i == j ? 1.0 : 0.0, 1e-12);
    }
  }
  const Vec3 c0{R[0], R[3], R[6]}, c1{R[1], R[4], R[7]}, c2{R[2], R[5], R[8]};
  EXPECT_NEAR(dot3(c0, cross3(c1, c2)), 1.0, 1e-12);
  EXPECT_EQ(p[12], 0);
  EXPECT_EQ(p[13], 0);
  EXPECT_EQ(p[14], 0);
  EXPECT_EQ(p[15], 1);
}

std::size_t valid_count(const proto::Frame& f) {
  return static_cast<std::size_t>(
      std::count_if(f.depth.begin(), f.depth.end(), [](std::uint16_t d) { return d != 0; }));
}

// Mean and standard deviation of the valid (non-zero) depths minus `truth`.
void residual_stats(const std::vector<float>& z, double truth, double* mean, double* sigma,
                    std::size_t* n) {
  double s = 0, s2 = 0;
  *n = 0;
  for (float x : z) {
    if (x == 0) continue;
    const double r = x - truth;
    s += r;
    s2 += r * r;
    ++*n;
  }
  *mean = s / *n;
  *sigma = std::sqrt(s2 / *n - *mean * *mean);
}

// --- depth ------------------------------------------------------------------------------------

TEST(SyntheticRender, FrontoParallelPlaneDepthIsItsDistance) {
  const proto::Intrinsics K = medium_k();
  const double D = 1.2345678;
  // Identity camera, and a rotated, translated one with the plane D ahead along its axis.
  const proto::Pose T2 = from_axis_angle({0.3, -1, 0.4}, 0.7, {0.2, -0.5, 1.1});
  const Vec3 axis{T2[2], T2[6], T2[10]};
  const Vec3 p2{T2[3] + D * axis[0], T2[7] + D * axis[1], T2[11] + D * axis[2]};
  for (const auto& [scene, T] : {std::pair{plane_scene({0, 0, D}, {0, 0, -1}), identity_pose()},
                                 std::pair{plane_scene(p2, {-axis[0], -axis[1], -axis[2]}), T2}}) {
    const proto::Frame f = render(scene, K, T);
    ASSERT_EQ(f.depth.size(), std::size_t(K.width) * K.height);
    ASSERT_EQ(f.color.size(), 3 * f.depth.size());
    EXPECT_EQ(f.depth_scale, 5000.0f);
    const auto expected = static_cast<std::uint16_t>(std::round(D * 5000.0));
    for (std::size_t i = 0; i < f.depth.size(); ++i) {
      ASSERT_EQ(f.depth[i], expected) << "pixel " << i;
      ASSERT_LE(std::abs(D - f.depth[i] / 5000.0), 0.5 / 5000.0);
    }
    const std::vector<float> z = render_depth_m(scene, K, T);
    for (float x : z) ASSERT_NEAR(x, D, 1e-6);
    EXPECT_NEAR(true_depth(scene, K, T, 3.25, 200.5), D, 1e-9);
  }
}

TEST(SyntheticRender, DepthRangeAndScale) {
  const proto::Intrinsics K = small_k();
  RenderOptions o;
  o.depth_scale = 1000;
  EXPECT_EQ(render(plane_scene({0, 0, 2.0004}), K, identity_pose(), o).depth[0], 2000);
  EXPECT_EQ(valid_count(render(plane_scene({0, 0, 0.25}), K, identity_pose(), o)), 0u);
  EXPECT_EQ(valid_count(render(plane_scene({0, 0, 4.1}), K, identity_pose(), o)), 0u);
  o.max_depth = 5;
  EXPECT_EQ(valid_count(render(plane_scene({0, 0, 4.1}), K, identity_pose(), o)),
            std::size_t(K.width) * K.height);
  // Beyond the uint16 range at 5000 units per metre (13.1 m).
  o.depth_scale = 5000;
  o.max_depth = 20;
  EXPECT_EQ(valid_count(render(plane_scene({0, 0, 14}), K, identity_pose(), o)), 0u);
  // Looking away from the plane.
  EXPECT_EQ(valid_count(render(plane_scene({0, 0, -1}), K, identity_pose())), 0u);
}

TEST(SyntheticRender, SphereMatchesAnalyticRayIntersection) {
  const proto::Intrinsics K = medium_k();
  const Vec3 c{0.1, -0.2, 1.3};
  const double r = 0.35;
  const Scene scene = sphere_scene(c, r);
  const proto::Pose T = from_axis_angle({0, 1, 0.2}, 0.15, {0.05, 0.02, -0.1});
  const std::vector<float> z = render_depth_m(scene, K, T);
  std::size_t hits = 0, mismatched = 0;
  double worst = 0;
  for (std::uint32_t v = 0; v < K.height; ++v) {
    for (std::uint32_t u = 0; u < K.width; ++u) {
      Vec3 o, dir;
      pixel_ray(K, T, u, v, &o, &dir);
      const double expected = ray_sphere_depth(o, dir, c, r);
      const float got = z[v * K.width + u];
      if ((expected > 0) != (got > 0)) {
        ++mismatched;
        continue;
      }
      if (expected == 0) continue;
      ++hits;
      worst = std::max(worst, std::abs(got - expected));
    }
  }
  EXPECT_GT(hits, 10000u);
  EXPECT_LT(worst, 1e-5);
  // Hit/miss may differ only for rays within 1e-6 m of tangency; none at this sampling.
  EXPECT_EQ(mismatched, 0u);
  // Sub-pixel exact depth.
  Vec3 o, dir;
  pixel_ray(K, T, 170.3, 101.7, &o, &dir);
  EXPECT_NEAR(true_depth(scene, K, T, 170.3, 101.7), ray_sphere_depth(o, dir, c, r), 1e-9);
}

TEST(SyntheticRender, TiltedPlaneInverseDepthIsLinearInPixels) {
  const proto::Intrinsics K = medium_k();
  // Camera frame = world frame; the plane n.X = n.p0 with n facing the camera.
  const Vec3 n = unit3({0.3, -0.2, -1});
  const Vec3 p0{0, 0, 1.5};
  const Scene scene = plane_scene(p0, n);
  const std::vector<float> z = render_depth_m(scene, K, identity_pose());
  // 1/z = (n . (x, y, 1)) / (n . p0), x = (u - cx)/fx, y = (v - cy)/fy: a*u + b*v + c.
  const double np0 = dot3(n, p0);
  const double a = n[0] / K.fx / np0, b = n[1] / K.fy / np0;
  const double c0 = (n[2] - n[0] * K.cx / K.fx - n[1] * K.cy / K.fy) / np0;
  double worst = 0;
  std::size_t valid = 0;
  for (std::uint32_t v = 0; v < K.height; ++v) {
    for (std::uint32_t u = 0; u < K.width; ++u) {
      const float zi = z[v * K.width + u];
      if (zi == 0) continue;
      ++valid;
      const double inv = a * u + b * v + c0;
      worst = std::max(worst, std::abs(1.0 / zi - inv) / inv);
    }
  }
  EXPECT_EQ(valid, std::size_t(K.width) * K.height);
  EXPECT_LT(worst, 2e-7);  // float precision
  // Second differences of 1/z vanish along rows and columns (linearity without the model).
  const std::size_t w = K.width;
  for (std::size_t v = 1; v + 1 < K.height; v += 7) {
    for (std::size_t u = 1; u + 1 < K.width; u += 5) {
      const double row = 1 / z[v * w + u - 1] - 2 / z[v * w + u] + 1 / z[v * w + u + 1];
      const double col = 1 / z[(v - 1) * w + u] - 2 / z[v * w + u] + 1 / z[(v + 1) * w + u];
      ASSERT_LT(std::abs(row), 1e-6);
      ASSERT_LT(std::abs(col), 1e-6);
    }
  }
}

TEST(SyntheticRender, TorusDepthAndHole) {
  const proto::Intrinsics K = small_k();
  Scene scene;
  scene.add(std::make_shared<TorusSdf>(Vec3{0, 0, 2}, Vec3{0, 0, 1}, 0.3, 0.1));
  // The ray through the hole's centre misses; the one through the tube's front-most point
  // hits it at z = 2 - 0.1.
  EXPECT_EQ(true_depth(scene, K, identity_pose(), K.cx, K.cy), 0);
  const double u = K.cx + K.fx * 0.3 / 1.9;
  EXPECT_NEAR(true_depth(scene, K, identity_pose(), u, K.cy), 1.9, 1e-9);
  // Analytic normal = the central-difference one.
  const TorusSdf torus({0.1, 0.2, 0.3}, {1, 1, 0}, 0.4, 0.15);
  const Vec3 p{0.5, -0.1, 0.45};
  const Vec3 na = torus.normal(p), nd = torus.Sdf::normal(p);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(na[k], nd[k], 1e-7);
}

// --- colour -------------------------------------------------------------------------------------

TEST(SyntheticRender, ColoursDeterministicAndNonZeroExactlyOnHits) {
  const proto::Intrinsics K = small_k();
  for (const Scene& scene : {room(), sphere_scene()}) {
    const proto::Pose T = scene.size() > 1 ? room_camera() : identity_pose();
    const proto::Frame a = render(scene, K, T), b = render(scene, K, T);
    EXPECT_EQ(a.depth, b.depth);
    EXPECT_EQ(a.color, b.color);
    std::set<std::array<std::uint8_t, 3>> distinct;
    std::size_t misses = 0;
    for (std::size_t i = 0; i < a.depth.size(); ++i) {
      const std::array<std::uint8_t, 3> rgb{a.color[3 * i], a.color[3 * i + 1], a.color[3 * i + 2]};
      const bool lit = rgb[0] + rgb[1] + rgb[2] > 0;
      ASSERT_EQ(lit, a.depth[i] != 0) << "pixel " << i;
      if (a.depth[i] == 0) ++misses;
      if (lit) distinct.insert(rgb);
    }
    EXPECT_GT(distinct.size(), 20u);  // a pattern, not a flat colour
    if (scene.size() == 1) {
      EXPECT_GT(misses, 1000u);  // the sphere leaves background
    }
  }
  // The pattern is a function of the world point only.
  const Pattern stripes;
  EXPECT_EQ(stripes.at({0.1, 0.2, 0.3}), stripes.at({0.1, 0.2, 0.3}));
  Pattern checker{Pattern::Kind::kChecker, {10, 20, 30}, {200, 210, 220}, 0.1, {1, 0, 0}};
  EXPECT_EQ(checker.at({0.01, 0.02, 0.03}), (Rgb{10, 20, 30}));
  EXPECT_EQ(checker.at({0.11, 0.02, 0.03}), (Rgb{200, 210, 220}));
  EXPECT_EQ(checker.at({0.11, 0.12, 0.03}), (Rgb{10, 20, 30}));
}

// --- trajectories
// ---------------------------------------------------------------------------------

TEST(SyntheticTrajectory, LookAtIsRigidAndCentresTheTarget) {
  const proto::Intrinsics K = medium_k();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> uni(-2, 2);
  std::vector<std::pair<Vec3, Vec3>> cases{{{0.9, 0.9, 0.7}, {0, 0, 0}},
                                           {{0, 0, 3}, {0, 0, 0}},  // straight down: up fallback
                                           {{0, 0, -1}, {0, 0, 2}},
                                           {{1, 2, 3}, {1, 2.5, 3}}};
  for (int i = 0; i < 50; ++i)
    cases.push_back({{uni(rng), uni(rng), uni(rng)}, {uni(rng), uni(rng), uni(rng)}});
  for (const auto& [eye, target] : cases) {
    const proto::Pose T = look_at(eye, target);
    expect_rigid(T);
    const Vec3 p = project(K, T, target);
    EXPECT_NEAR(p[0], K.cx, 1e-9);
    EXPECT_NEAR(p[1], K.cy, 1e-9);
    EXPECT_NEAR(p[2], norm3(sub3(target, eye)), 1e-12);
    const Vec3 x{T[0], T[4], T[8]}, y{T[1], T[5], T[9]};
    const Vec3 view = unit3(sub3(target, eye));
    if (std::abs(view[2]) < 0.999) {
      EXPECT_NEAR(x[2], 0, 1e-12);  // x horizontal
      EXPECT_LT(y[2], 0);           // y points down
    }
  }
  EXPECT_THROW(look_at({1, 1, 1}, {1, 1, 1}), std::invalid_argument);
}

TEST(SyntheticTrajectory, OrbitAndLineSeeTheirTarget) {
  const proto::Intrinsics K = medium_k();
  const Vec3 center{0.2, 0.3, 0.1};
  const double radius = 1.2, height = 0.5;
  const std::vector<proto::Pose> poses = orbit(center, radius, height, 12, 0, 2 * kPi * 11 / 12);
  ASSERT_EQ(poses.size(), 12u);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    expect_rigid(poses[i]);
    const Vec3 p = project(K, poses[i], center);
    EXPECT_NEAR(p[0], K.cx, 1e-9);
    EXPECT_NEAR(p[1], K.cy, 1e-9);
    EXPECT_NEAR(p[2], std::hypot(radius, height), 1e-12);
    EXPECT_NEAR(poses[i][11], center[2] + height, 1e-12);
    if (i > 0) {
      EXPECT_NEAR(translation_distance(poses[i - 1], poses[i]), 2 * radius * std::sin(kPi / 12),
                  1e-12);
    }
  }
  EXPECT_NEAR(poses[3][3], center[0] + radius * std::cos(kPi / 2), 1e-12);
  EXPECT_NEAR(poses[3][7], center[1] + radius, 1e-12);

  const std::vector<proto::Pose> l = line({1, 0, 0.5}, {0, 1, 0.5}, center, 5);
  ASSERT_EQ(l.size(), 5u);
  EXPECT_NEAR(l[2][3], 0.5, 1e-12);
  EXPECT_NEAR(l[4][7], 1.0, 1e-12);
  for (const proto::Pose& T : l) {
    const Vec3 p = project(K, T, center);
    EXPECT_NEAR(p[0], K.cx, 1e-9);
    EXPECT_NEAR(p[1], K.cy, 1e-9);
  }
}

TEST(SyntheticTrajectory, SequenceCarriesTimestampsPosesAndFreshNoise) {
  const proto::Intrinsics K = small_k();
  const std::vector<proto::Pose> poses = orbit({0, 0, 0}, 1.0, 0.3, 3, 0, 0.2);
  Scene scene;
  scene.add(std::make_shared<SphereSdf>(Vec3{0, 0, 0}, 0.4));
  RenderOptions o;
  o.noise = true;
  const std::vector<proto::Frame> frames = render_sequence(scene, K, poses, o);
  ASSERT_EQ(frames.size(), 3u);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    EXPECT_DOUBLE_EQ(frames[i].timestamp, i / 30.0);
    ASSERT_TRUE(frames[i].T_world_camera.has_value());
    EXPECT_EQ(*frames[i].T_world_camera, poses[i]);
    EXPECT_GT(valid_count(frames[i]), 3000u);
  }
  // Frame 0 is render() with the sequence's seed; the others draw other noise.
  EXPECT_EQ(frames[0].depth, render(scene, K, poses[0], o).depth);
  o.seed += 1;
  EXPECT_EQ(frames[1].depth, render(scene, K, poses[1], o).depth);
  EXPECT_NE(frames[1].depth, render(scene, K, poses[1], RenderOptions{.noise = true}).depth);
}

// --- noise
// ----------------------------------------------------------------------------------------

TEST(SyntheticNoise, AxialSigmaOfAFrontoParallelPlane) {
  const proto::Intrinsics K = small_k();
  for (double D : {1.0, 2.0}) {
    RenderOptions o;
    o.noise = true;
    o.seed = 42;
    const std::vector<float> z = render_depth_m(plane_scene({0, 0, D}), K, identity_pose(), o);
    double mean, sigma;
    std::size_t n;
    residual_stats(z, D, &mean, &sigma, &n);
    const double model = 0.0012 + 0.0019 * (D - 0.4) * (D - 0.4);
    std::printf(
        "noise at %.1f m: measured sigma %.5f m (model %.5f, ratio %.3f), mean %+.6f m, "
        "%zu pixels\n",
        D, sigma, model, sigma / model, mean, n);
    EXPECT_EQ(n, z.size());  // all within 60 degrees: nothing dropped
    EXPECT_NEAR(sigma, model, 0.05 * model);
    EXPECT_LT(std::abs(mean), 4 * model / std::sqrt(double(n)));
    // Reproducible per seed, different across seeds.
    EXPECT_EQ(z, render_depth_m(plane_scene({0, 0, D}), K, identity_pose(), o));
    o.seed = 43;
    EXPECT_NE(z, render_depth_m(plane_scene({0, 0, D}), K, identity_pose(), o));
  }
}

TEST(SyntheticNoise, LateralJitterBlursADepthEdgeBySigmaL) {
  const proto::Intrinsics K = medium_k();
  // A box face at z = 1 covering the image left of u = 160.5 (between two columns), in front of
  // the plane z = 2.
  const double x_edge = (160.5 - K.cx) / K.fx;
  Scene scene = plane_scene({0, 0, 2});
  scene.add(std::make_shared<BoxSdf>(Vec3{x_edge - 1, 0, 1.25}, Vec3{1, 2, 0.25}));
  RenderOptions o;
  o.noise = true;
  o.seed = 9;
  const std::vector<float> z = render_depth_m(scene, K, identity_pose(), o);
  // A sample crosses the edge when its u jitter exceeds the pixel's distance to it: for the
  // columns 0.5 px away, probability 1 - Phi(0.5 / sigma_L), sigma_L at the pixel's incidence.
  auto crossing = [&](std::uint32_t u, double px, double* expected) {
    std::size_t n = 0;
    *expected = 0;
    for (std::uint32_t v = 0; v < K.height; ++v) {
      const float zi = z[v * K.width + u];
      const bool near = u < 161;
      n += near ? zi > 1.5f : (zi > 0 && zi < 1.5f);
      const Vec3 r{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1};
      const double theta = std::acos(1 / norm3(r));
      const double sigma = 0.8 + 0.035 * theta / (kPi / 2 - theta);
      *expected += 0.5 * std::erfc(px / sigma / std::sqrt(2.0));
    }
    *expected /= K.height;
    return double(n) / K.height;
  };
  double e160, e161, e158, e163;
  const double f160 = crossing(160, 0.5, &e160), f161 = crossing(161, 0.5, &e161);
  const double f158 = crossing(158, 2.5, &e158), f163 = crossing(163, 2.5, &e163);
  std::printf(
      "lateral: crossing fraction %.3f / %.3f at 0.5 px (model %.3f), %.3f / %.3f at "
      "2.5 px (model %.4f)\n",
      f160, f161, e160, f158, f163, e158);
  EXPECT_NEAR(0.5 * (f160 + f161), 0.5 * (e160 + e161), 0.06);
  EXPECT_LT(f158, 0.02);
  EXPECT_LT(f163, 0.02);
}

TEST(SyntheticNoise, DisparityQuantisationSteps) {
  const proto::Intrinsics K = small_k();
  RenderOptions o;
  o.quantize_disparity = true;
  for (double D : {1.0, 2.0}) {
    // A plane tilted about x so that the rows span about D +- 20 %.
    const Scene scene = plane_scene({0, 0, D}, unit3({0, -0.4, -1}));
    const std::vector<float> z = render_depth_m(scene, K, identity_pose(), o);
    std::set<float> values;
    for (float x : z) {
      ASSERT_GT(x, 0);
      values.insert(x);
      // Every depth is 1 / (a raw + b) for an integer raw.
      const double raw = (1.0 / x - 3.3309495161) / -0.0030711016;
      ASSERT_NEAR(raw, std::round(raw), 2e-3);
    }
    ASSERT_GT(values.size(), 5u);
    // Consecutive steps near D: about 3.07 mm at 1 m and 12.3 mm at 2 m (0.0030711 z^2).
    const double model = 0.0030711016 * D * D;
    double worst = 0, near_step = 0, nearest = 1e9;
    for (auto it = values.begin(); std::next(it) != values.end(); ++it) {
      const double mid = 0.5 * (*it + *std::next(it)), step = *std::next(it) - *it;
      worst = std::max(worst, std::abs(step / (0.0030711016 * mid * mid) - 1));
      if (std::abs(mid - D) < nearest) {
        nearest = std::abs(mid - D);
        near_step = step;
      }
    }
    std::printf("disparity step at %.1f m: %.2f mm (model %.2f mm), %zu levels\n", D,
                1e3 * near_step, 1e3 * model, values.size());
    EXPECT_LT(worst, 0.02);
    EXPECT_NEAR(near_step, model, 0.05 * model);
  }
}

TEST(SyntheticNoise, GrazingSamplesAreDropped) {
  const proto::Intrinsics K = small_k();
  // A plane seen at 75 degrees at the image centre, steeper towards the top rows.
  const double alpha = 75.0 * kPi / 180;
  const Vec3 n{0, -std::sin(alpha), -std::cos(alpha)};
  const Scene scene = plane_scene({0, 0, 1.5}, n);
  RenderOptions noisy;
  noisy.noise = true;
  const proto::Frame clean = render(scene, K, identity_pose());
  const proto::Frame f = render(scene, K, identity_pose(), noisy);
  std::size_t steep = 0, steep_kept = 0, mild = 0, mild_kept = 0;
  for (std::uint32_t v = 0; v < K.height; ++v) {
    for (std::uint32_t u = 0; u < K.width; ++u) {
      const std::size_t i = v * K.width + u;
      if (clean.depth[i] == 0) continue;
      const Vec3 r{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1};
      const double theta = std::acos(std::abs(dot3(n, r)) / norm3(r)) * 180 / kPi;
      if (theta > 78) {
        ++steep;
        steep_kept += f.depth[i] != 0;
      } else if (theta < 72) {
        ++mild;
        mild_kept += f.depth[i] != 0;
      }
    }
  }
  std::printf(
      "grazing: %zu of %zu clean pixels kept with noise; %zu steep (> 78 deg) kept of "
      "%zu, %zu mild (< 72 deg) of %zu\n",
      valid_count(f), valid_count(clean), steep_kept, steep, mild_kept, mild);
  EXPECT_GT(steep, 1000u);
  EXPECT_EQ(steep_kept, 0u);
  EXPECT_GT(mild, 4000u);
  EXPECT_GT(mild_kept, 0.99 * mild);
  EXPECT_LT(valid_count(f), 0.8 * valid_count(clean));
}

// --- the room
// --------------------------------------------------------------------------------------

TEST(SyntheticScene, RoomIsFullyVisibleFromTheCorner) {
  const proto::Intrinsics K = medium_k();
  const Scene scene = room();
  EXPECT_EQ(scene.size(), 5u);
  for (const proto::Pose& T : {room_camera(), look_at({0.9, 0.9, 0.7}, {0, 0, 0})}) {
    const std::vector<float> z = render_depth_m(scene, K, T);
    std::size_t valid = 0;
    float lo = 1e9f, hi = 0;
    for (float x : z) {
      if (x == 0) continue;
      ++valid;
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
    const double fraction = double(valid) / z.size();
    std::printf("room: %.1f %% valid, depth %.3f .. %.3f m\n", 100 * fraction, lo, hi);
    EXPECT_GT(fraction, 0.9);
    EXPECT_GT(lo, 0.6);
    EXPECT_LT(hi, 1.5);
    // Every primitive is seen: the colours of all five appear.
    const proto::Frame f = render(scene, K, T);
    std::array<std::size_t, 5> seen{};
    for (std::size_t i = 0; i < f.depth.size(); ++i) {
      if (f.depth[i] == 0) continue;
      Vec3 o, dir;
      pixel_ray(K, T, double(i % K.width), double(i / K.width), &o, &dir);
      const double zi = f.depth[i] / 5000.0;
      const Vec3 p{o[0] + zi * dir[0], o[1] + zi * dir[1], o[2] + zi * dir[2]};
      double best = 1e9;
      std::size_t which = 0;
      for (std::size_t k = 0; k < 5; ++k) {
        const double d = std::abs(scene.primitives()[k]->distance(p));
        if (d < best) best = d, which = k;
      }
      ++seen[which];
    }
    for (std::size_t k = 0; k < 5; ++k) EXPECT_GT(seen[k], 500u) << "primitive " << k;
  }
}

// --- poses
// ------------------------------------------------------------------------------------------

TEST(SyntheticPose, ComposeInverseRoundTrip) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> uni(-1, 1);
  for (int i = 0; i < 100; ++i) {
    const proto::Pose a = from_axis_angle({uni(rng), uni(rng), uni(rng)}, 3 * uni(rng),
                                          {uni(rng), uni(rng), uni(rng)});
    const proto::Pose b = from_axis_angle({uni(rng), uni(rng), uni(rng)}, 3 * uni(rng),
                                          {uni(rng), uni(rng), uni(rng)});
    expect_rigid(a);
    EXPECT_LT(max_abs_diff(compose(a, inverse(a)), identity_pose()), 1e-12);
    EXPECT_LT(max_abs_diff(compose(inverse(a), a), identity_pose()), 1e-12);
    EXPECT_LT(max_abs_diff(inverse(inverse(a)), a), 1e-12);
    EXPECT_LT(max_abs_diff(inverse(compose(a, b)), compose(inverse(b), inverse(a))), 1e-12);
    const Vec3 x{uni(rng), uni(rng), uni(rng)};
    const Vec3 ab = transform(compose(a, b), x), a_b = transform(a, transform(b, x));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(ab[k], a_b[k], 1e-12);
    const Vec3 back = transform(inverse(a), transform(a, x));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(back[k], x[k], 1e-12);
    EXPECT_NEAR(rotation_angle_deg(a, b), rotation_angle_deg(b, a), 1e-9);
  }
  for (double deg : {0.0, 1e-6, 0.01, 1.0, 45.0, 90.0, 179.0, 179.99}) {
    const proto::Pose p = from_axis_angle({1, -2, 0.5}, deg * kPi / 180, {3, 4, 0});
    const double tol = std::max(1e-9, deg * 1e-12);
    EXPECT_NEAR(rotation_angle_deg(identity_pose(), p), deg, tol);
    EXPECT_NEAR(rotation_angle_deg(p, identity_pose()), deg, tol);
    EXPECT_DOUBLE_EQ(translation_distance(identity_pose(), p), 5.0);
  }
  const proto::Pose p = from_axis_angle({0, 0, 1}, kPi / 2, {1, 2, 3});
  const Vec3 x = transform(p, {1, 0, 0});
  EXPECT_NEAR(x[0], 1, 1e-15);
  EXPECT_NEAR(x[1], 3, 1e-15);
  EXPECT_NEAR(x[2], 3, 1e-15);
}

// --- MeshSdf
// ------------------------------------------------------------------------------------------

TEST(SyntheticMeshSdf, ClosedCubeAgreesWithBox) {
  const Vec3 c{0.25, -0.5, 1.0}, h{0.5, 0.25, 0.375};  // exact in float
  const mesh::Arrays m = box_mesh(c, h);
  ASSERT_EQ(m.faces.size(), 12u);
  const MeshSdf mesh_sdf(m);
  const BoxSdf box(c, h);
  // Outward faces: the normals point away from the centre.
  const std::vector<std::array<float, 3>> normals = mesh::face_normals(m);
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    Vec3 centroid{0, 0, 0};
    for (std::uint32_t k : m.faces[f]) {
      for (int j = 0; j < 3; ++j) centroid[j] += m.positions[k][j] / 3.0;
    }
    const Vec3 n{normals[f][0], normals[f][1], normals[f][2]};
    EXPECT_NEAR(norm3(n), 1, 1e-6);
    EXPECT_GT(dot3(n, sub3(centroid, c)), 0.2) << "face " << f;
  }

  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> uni(-1.6, 1.6);
  std::vector<Vec3> points;
  for (int i = 0; i < 3000; ++i) {
    points.push_back({c[0] + uni(rng) * h[0], c[1] + uni(rng) * h[1], c[2] + uni(rng) * h[2]});
  }
  // Near edges and corners, inside and out.
  for (double s : {-1.05, -0.95, 0.95, 1.05}) {
    for (double t : {-1.02, -0.3, 0.98, 1.01}) {
      points.push_back({c[0] + s * h[0], c[1] + t * h[1], c[2] + 1.03 * h[2]});
      points.push_back({c[0] + s * h[0], c[1] + t * h[1], c[2] - 0.97 * h[2]});
    }
  }
  for (const Vec3& p : points) {
    const double dm = mesh_sdf.distance(p), db = box.distance(p);
    ASSERT_NEAR(dm, db, 1e-6) << p[0] << " " << p[1] << " " << p[2];
  }
  // A rotated box against its rotated mesh (float vertices: 1e-6).
  const Mat3 R = axis_angle({1, 2, -1}, 0.6);
  mesh::Arrays rm = m;
  for (mesh::Vec3f& q : rm.positions) {
    const Vec3 d{q[0] - c[0], q[1] - c[1], q[2] - c[2]};
    for (int k = 0; k < 3; ++k) {
      q[k] = float(c[k] + R[3 * k] * d[0] + R[3 * k + 1] * d[1] + R[3 * k + 2] * d[2]);
    }
  }
  const MeshSdf rotated_mesh(rm);
  const BoxSdf rotated_box(c, h, R);
  for (const Vec3& p : points) {
    ASSERT_NEAR(rotated_mesh.distance(p), rotated_box.distance(p), 2e-6);
  }
  // Rendering the two gives the same depth.
  const proto::Intrinsics K = small_k();
  const proto::Pose T = look_at({1.2, 0.6, 2.2}, c);
  Scene ms, bs;
  ms.add(std::make_shared<MeshSdf>(rm));
  bs.add(std::make_shared<BoxSdf>(c, h, R));
  const std::vector<float> zm = render_depth_m(ms, K, T), zb = render_depth_m(bs, K, T);
  std::size_t both = 0, differ = 0;
  for (std::size_t i = 0; i < zm.size(); ++i) {
    if ((zm[i] > 0) != (zb[i] > 0)) ++differ;
    if (zm[i] > 0 && zb[i] > 0) {
      ++both;
      ASSERT_NEAR(zm[i], zb[i], 1e-5);
    }
  }
  EXPECT_GT(both, 2000u);
  EXPECT_LE(differ, 5u);  // silhouette pixels where float vertices move the edge
}

TEST(SyntheticMeshSdf, SignIsRightAtSharpAndConcaveEdges) {
  std::mt19937_64 rng(5);
  // A regular tetrahedron: dihedral angle 70.5 degrees, where the nearest face's normal alone
  // gets the sign wrong beside the edges.
  const std::array<Vec3, 4> v{Vec3{1, 1, 1}, Vec3{1, -1, -1}, Vec3{-1, 1, -1}, Vec3{-1, -1, 1}};
  mesh::Arrays tet;
  for (const Vec3& p : v) tet.positions.push_back({float(p[0]), float(p[1]), float(p[2])});
  tet.faces = {{0, 1, 2}, {0, 3, 1}, {0, 2, 3}, {1, 3, 2}};
  mesh::Arrays inward = tet;  // the other orientation: the volume's sign decides
  for (mesh::Triangle& f : inward.faces) std::swap(f[1], f[2]);
  mesh::Arrays soup;  // unwelded: every face its own three vertices
  for (const mesh::Triangle& f : tet.faces) {
    const auto base = static_cast<std::uint32_t>(soup.positions.size());
    for (std::uint32_t k : f) soup.positions.push_back(tet.positions[k]);
    soup.faces.push_back({base, base + 1, base + 2});
  }
  const MeshSdf a(tet), b(inward), s(soup);
  // Inside iff behind all four face planes; inside the distance is the nearest plane's.
  std::array<Vec3, 4> plane_n;
  for (int f = 0; f < 4; ++f) plane_n[f] = unit3({-v[3 - f][0], -v[3 - f][1], -v[3 - f][2]});
  std::uniform_real_distribution<double> uni(-1.5, 1.5);
  int edge_points = 0;
  for (int i = 0; i < 4000; ++i) {
    const Vec3 p{uni(rng), uni(rng), uni(rng)};
    double plane_max = -1e9;
    for (int f = 0; f < 4; ++f) {
      // The face opposite vertex 3 - f has outward normal -v[3-f]/|v| and offset 1/sqrt(3).
      plane_max = std::max(plane_max, dot3(p, plane_n[f]) - 1 / std::sqrt(3.0));
    }
    const double d = a.distance(p);
    if (std::abs(plane_max) < 1e-9) continue;
    ASSERT_EQ(d < 0, plane_max < 0) << p[0] << " " << p[1] << " " << p[2];
    if (plane_max < 0) {
      ASSERT_NEAR(d, plane_max, 1e-6);
    }
    ASSERT_NEAR(b.distance(p), d, 1e-12);
    ASSERT_NEAR(s.distance(p), d, 1e-12);
  }
  // Points beside each edge, just outside along the edge's bisector and off it.
  for (int i = 0; i < 4; ++i) {
    for (int j = i + 1; j < 4; ++j) {
      const Vec3 mid{(v[i][0] + v[j][0]) / 2, (v[i][1] + v[j][1]) / 2, (v[i][2] + v[j][2]) / 2};
      for (double t : {1.01, 1.1, 1.5}) {
        const Vec3 p{mid[0] * t, mid[1] * t, mid[2] * t};
        EXPECT_GT(a.distance(p), 0) << i << j << t;
        ++edge_points;
      }
    }
  }
  EXPECT_EQ(edge_points, 18);

  // An L-shaped prism: the reflex edge at x = y = 1 is concave.
  const std::array<std::array<float, 2>, 6> poly{
      {{0, 0}, {2, 0}, {2, 1}, {1, 1}, {1, 2}, {0, 2}}};  // counter-clockwise
  mesh::Arrays L;
  for (float z : {0.0f, 1.0f}) {
    for (const auto& q : poly) L.positions.push_back({q[0], q[1], z});
  }
  for (std::uint32_t k = 0; k < 6; ++k) {  // sides, outward
    const std::uint32_t n = (k + 1) % 6;
    L.faces.push_back({k, n, n + 6});
    L.faces.push_back({k, n + 6, k + 6});
  }
  // Caps as a fan from the reflex vertex 3: bottom facing -z, top facing +z.
  for (std::uint32_t k : {4u, 5u, 0u, 1u}) {
    const std::uint32_t n = (k + 1) % 6;
    L.faces.push_back({3, n, k});
    L.faces.push_back({9, k + 6, n + 6});
  }
  const MeshSdf l_sdf(L);
  auto in_l = [](const Vec3& p) {
    const bool in_xy = p[0] > 0 && p[1] > 0 && ((p[0] < 2 && p[1] < 1) || (p[0] < 1 && p[1] < 2));
    return in_xy && p[2] > 0 && p[2] < 1;
  };
  std::uniform_real_distribution<double> around(-0.5, 2.5);
  for (int i = 0; i < 4000; ++i) {
    const Vec3 p{around(rng), around(rng), around(rng) * 0.5};
    const double d = l_sdf.distance(p);
    if (std::abs(d) < 1e-9) continue;
    ASSERT_EQ(d < 0, in_l(p)) << p[0] << " " << p[1] << " " << p[2];
  }
  // Beside the reflex edge: in the notch (outside) and in the crook (inside).
  EXPECT_NEAR(l_sdf.distance({1.1, 1.1, 0.5}), 0.1, 1e-7);
  EXPECT_NEAR(l_sdf.distance({0.9, 0.9, 0.5}), -std::sqrt(0.02), 1e-7);
  EXPECT_NEAR(l_sdf.distance({1.05, 1.2, 0.5}), 0.05, 1e-7);
}

TEST(SyntheticMeshSdf, VertexColoursAndBadMeshes) {
  mesh::Arrays m = box_mesh({0, 0, 1}, {0.25, 0.25, 0.25});
  m.colors.assign(m.positions.size(), {0.5f, 0.25f, 1.0f});
  Scene scene;
  scene.add(std::make_shared<MeshSdf>(m));
  const proto::Frame f = render(scene, small_k(), identity_pose());
  std::size_t hits = 0;
  for (std::size_t i = 0; i < f.depth.size(); ++i) {
    if (f.depth[i] == 0) continue;
    ++hits;
    ASSERT_EQ(f.color[3 * i], 128);
    ASSERT_EQ(f.color[3 * i + 1], 64);
    ASSERT_EQ(f.color[3 * i + 2], 255);
    ASSERT_EQ(f.depth[i], 3750);  // the front face z = 0.75
  }
  EXPECT_GT(hits, 1000u);

  mesh::Arrays open = box_mesh({0, 0, 0}, {1, 1, 1});
  open.faces.resize(2);  // one square: no volume
  EXPECT_THROW(MeshSdf{open}, std::invalid_argument);
  mesh::Arrays flipped = box_mesh({0, 0, 0}, {1, 1, 1});
  std::swap(flipped.faces[3][1], flipped.faces[3][2]);  // one face the wrong way round
  EXPECT_THROW(MeshSdf{flipped}, std::invalid_argument);
  EXPECT_THROW(MeshSdf{mesh::Arrays{}}, std::invalid_argument);
}

}  // namespace
}  // namespace fusion::test
