// Convergence of the fitting loop (mesh/fit.hpp, "Convergence"): ten times the default
// iterations give a result no farther from the truth than the default on smooth and creased
// shapes, the noise estimate matches the noise added, and the stopping rule is what ends the
// loop. The shapes and seeds here were not used to choose the defaults (seeds 1 and 2 were).

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "mesh/fit.hpp"
#include "mesh/metrics.hpp"
#include "tests/mesh/shapes.hpp"

namespace fusion::mesh {
namespace {

struct Shape {
  std::string name;
  Arrays clean;
};

std::vector<Shape> family() {
  return {{"sphere", test::icosphere(4, 1.0)},
          {"torus", test::torus(120, 48, 1.0, 0.4)},
          {"bumpy sphere", test::bumpy_sphere(4)},
          {"lattice cube", test::cube(24).mesh}};
}

// The clean mesh with noise of `sigma` mean edges along its vertex normals.
Arrays noisy(const Arrays& clean, double sigma, std::uint32_t seed) {
  Arrays m = clean;
  std::vector<std::array<float, 3>> n;
  for (const Vec3f& v : vertex_normals(clean)) n.push_back({v[0], v[1], v[2]});
  test::add_noise(m, n, sigma * test::mean_edge(clean), seed);
  return m;
}

// RMS distance of the vertices to the clean surface, in its mean edges.
double rms_edges(const Arrays& m, const TriangleIndex& truth, double edge) {
  return distance_to_surface(m.positions, truth).rms / edge;
}

TEST(FitConverge, TenTimesTheIterationsIsNoWorseThanTheDefault) {
  const FitOptions defaults;
  for (const Shape& s : family()) {
    const TriangleIndex truth(s.clean);
    const double edge = test::mean_edge(s.clean);
    for (double sigma : {0.2, 0.5})
      for (std::uint32_t seed : {3u, 4u}) {
        const Arrays input = noisy(s.clean, sigma, seed);
        Arrays a = input, b = input;
        FitOptions many = defaults;
        many.iterations = 10 * defaults.iterations;
        const FitReport ra = smooth_cpu(a, defaults), rb = smooth_cpu(b, many);
        const double r0 = rms_edges(input, truth, edge), r1 = rms_edges(a, truth, edge),
                     r10 = rms_edges(b, truth, edge);
        std::printf(
            "%s, noise %.1f, seed %u: RMS %.4f -> %.4f (%d steps), %.4f with %d allowed "
            "(%d steps), x%.3f\n",
            s.name.c_str(), sigma, seed, r0, r1, ra.iterations, r10, many.iterations, rb.iterations,
            r10 / r1);
        EXPECT_LE(r10, 1.05 * r1) << s.name << " noise " << sigma << " seed " << seed;
        // Isotropic fitting rounds the cube's creases: it keeps less of its gain there.
        EXPECT_LE(r1, (s.name == "lattice cube" ? 0.62 : 0.35) * r0) << s.name;
        EXPECT_EQ(rb.stop, FitReport::Stop::Noise) << s.name;
        EXPECT_LT(rb.iterations, defaults.iterations) << s.name;
      }
  }
}

TEST(FitConverge, NoiseEstimateMatchesTheNoiseAdded) {
  for (const Shape& s : family()) {
    for (double sigma : {0.2, 0.3, 0.5}) {
      Arrays m = noisy(s.clean, sigma, 5);
      const FitReport r = smooth_cpu(m, FitOptions{});
      std::printf("%s: noise %.2f, estimated %.3f mean edges\n", s.name.c_str(), sigma,
                  r.noise_estimate);
      // Low at 0.5: the first step's moves are clamped at max_move h there.
      EXPECT_NEAR(r.noise_estimate, sigma, (sigma > 0.4 ? 0.2 : 0.1) * sigma) << s.name;
    }
    Arrays clean = s.clean;
    const FitReport r = smooth_cpu(clean, FitOptions{});
    const double floor = s.name == "lattice cube" ? 0.05 : 0.01;  // creases move at once
    EXPECT_LT(r.noise_estimate, floor) << s.name;
  }
}

TEST(FitConverge, RulesCanBeTurnedOffAndAreValidated) {
  const Arrays input = noisy(test::icosphere(3, 1.0), 0.3, 6);
  Arrays plain = input;
  FitOptions o;
  o.stop_fraction = 0;
  o.fidelity = 0;
  o.filtered_frames = false;  // and none of the robust fits' extra work between steps
  o.normal_update_passes = 0;
  o.robust_scale = 0;
  o.tolerance = 0;
  o.iterations = 7;
  const FitReport r = smooth_cpu(plain, o);
  EXPECT_EQ(r.iterations, 7);
  EXPECT_EQ(r.stop, FitReport::Stop::Iterations);
  EXPECT_GT(r.last_mean_move, 0.0);
  EXPECT_LT(r.last_mean_move, r.last_max_move);
  // Without fidelity each step is the kernel's alone: the same as stepping by hand.
  FitInputs in = build_fit_inputs(input, o);
  std::vector<Vec3f> cur = to_fit_space(in, input.positions), next;
  for (int i = 0; i < 7; ++i) fit_step_cpu(in, cur, next), cur.swap(next);
  const std::vector<Vec3f> by_hand = from_fit_space(in, cur);
  for (std::size_t v = 0; v < by_hand.size(); ++v)
    for (int k = 0; k < 3; ++k) ASSERT_NEAR(plain.positions[v][k], by_hand[v][k], 1e-6f) << v;
  for (double bad : {-0.1, 1.0, std::nan("")}) {
    FitOptions f;
    f.fidelity = bad;
    EXPECT_THROW(validate_fit_options(f), std::invalid_argument);
    FitOptions s;
    s.stop_fraction = bad;
    EXPECT_THROW(validate_fit_options(s), std::invalid_argument);
  }
}

}  // namespace
}  // namespace fusion::mesh
