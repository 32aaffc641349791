// Surface fitting on the GPU (shaders/fit.comp via gpu::SurfaceFitter) against its CPU oracle
// (mesh/fit_kernel.hpp) on the same host-built inputs, and the whole GPU loop on noisy surfaces.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "gpu/fit/surface_fitter.hpp"
#include "mesh/fit.hpp"
#include "mesh/fit_gpu.hpp"
#include "mesh/metrics.hpp"
#include "tests/mesh/shapes.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::test {
namespace {

struct Agreement {
  double max_diff = 0;          // fit space: mean edge lengths
  std::size_t over = 0;         // vertices differing by more than 1e-4
  std::size_t status_diff = 0;  // vertices whose status bits differ
  double max_move = 0;
};

// One step from the same positions and inputs on both.
Agreement compare_step(gpu::SurfaceFitter& fitter, const mesh::FitInputs& inputs,
                       const std::vector<Vec3f>& in) {
  std::vector<Vec3f> cpu, gpu_out;
  mesh::FitStepStats cs = mesh::fit_step_cpu(inputs, in, cpu);
  mesh::FitStepStats gs = mesh::gpu_fit_step(fitter)(inputs, true, in, gpu_out);
  Agreement a;
  for (std::size_t v = 0; v < in.size(); ++v) {
    double d = std::sqrt(dist2(to_d(cpu[v]), to_d(gpu_out[v])));
    a.max_diff = std::max(a.max_diff, d);
    a.over += d > 1e-4;
  }
  a.status_diff = std::size_t(std::abs(double(cs.quadric) - double(gs.quadric)) +
                              std::abs(double(cs.tangled) - double(gs.tangled)) +
                              std::abs(double(cs.feature) - double(gs.feature)) +
                              std::abs(double(cs.fixed) - double(gs.fixed)));
  a.max_move = cs.max_move;
  return a;
}

// `steps` Jacobi steps, each compared on the same inputs and then taken from the CPU's result
// (rebuilding the anisotropic inputs between steps as the loop does).
// sigma > 0: the uniforms of the loop's later steps for that noise estimate (robust refit and
// normal weights on, mesh::adapt_to_noise()).
void expect_steps_agree(gpu::SurfaceFitter& fitter, const Arrays& m, const mesh::FitOptions& o,
                        int steps, double sigma = 0) {
  mesh::FitInputs inputs = mesh::build_fit_inputs(m, o);
  if (sigma > 0) {
    mesh::adapt_to_noise(inputs, sigma);
    EXPECT_GT(inputs.params.robust_scale, 0.0f);
    EXPECT_GT(inputs.params.normal_falloff, 0.0f);
    EXPECT_EQ(inputs.params.frame_normals, 1u);
  }
  std::vector<Vec3f> pos = mesh::to_fit_space(inputs, m.positions);
  for (int step = 0; step < steps; ++step) {
    if (step > 0) mesh::update_fit_inputs(inputs, pos);
    Agreement a = compare_step(fitter, inputs, pos);
    EXPECT_GT(a.max_move, 0.01) << "step " << step << ": nothing moved, nothing compared";
    EXPECT_LT(a.max_diff, 1e-4) << "step " << step;
    EXPECT_EQ(a.status_diff, 0u) << "step " << step;
    std::printf("step %d: max |gpu - cpu| %.3g mean edges (largest move %.3g)\n", step, a.max_diff,
                a.max_move);
    std::vector<Vec3f> next;
    mesh::fit_step_cpu(inputs, pos, next);
    pos.swap(next);
  }
}

TEST_F(GpuTest, FitStepMatchesTheCpuOracleOnANoisySphere) {
  Arrays m = icosphere(3, 1.0);  // 642 vertices
  add_noise(m, mesh::vertex_normals(m), 0.3 * mean_edge(m), 7);
  gpu::SurfaceFitter fitter(ctx);
  expect_steps_agree(fitter, m, {}, 3);
}

// The later steps' kernel: filtered frames, normal weights and the robust refit.
TEST_F(GpuTest, FitStepMatchesTheCpuOracleWithRobustFits) {
  Arrays m = icosphere(3, 1.0);
  add_noise(m, mesh::vertex_normals(m), 0.3 * mean_edge(m), 8);
  gpu::SurfaceFitter fitter(ctx);
  expect_steps_agree(fitter, m, {}, 3, 0.3);
  Cube c = cube(6);
  add_noise(c.mesh, mesh::vertex_normals(c.mesh), 0.1 * mean_edge(c.mesh), 4);
  mesh::FitOptions o;
  o.mode = mesh::FitMode::Anisotropic;
  expect_steps_agree(fitter, c.mesh, o, 2, 0.1);
  expect_steps_agree(fitter, c.mesh, {}, 2, 0.1);  // isotropic across the creases
}

// The shader unrolls rings of up to 8 and falls back to loops above that (shaders/fit.comp):
// UV spheres whose poles have every valence from 3 to 16 (the largest the kernel moves), side by
// side in one mesh so that SIMD groups mix them.
TEST_F(GpuTest, FitStepMatchesTheCpuOracleOnRingsOfEveryValence) {
  Arrays m;
  for (int segments = 3; segments <= 16; ++segments) {
    Arrays s = uv_sphere(segments, 4, 1.0, {3.0 * segments, 0, 0});
    const auto offset = static_cast<std::uint32_t>(m.positions.size());
    m.positions.insert(m.positions.end(), s.positions.begin(), s.positions.end());
    for (Triangle t : s.faces) m.faces.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  }
  add_noise(m, mesh::vertex_normals(m), 0.1 * mean_edge(m), 5);
  mesh::FitInputs inputs = mesh::build_fit_inputs(m, {});
  std::vector<int> moved_by_valence(17, 0);
  for (const shader::FitVertex& v : inputs.vertices)
    if ((v.flags & ~FUSION_FIT_FLAG_RING_LEADS) == 0 && v.ring_count <= 16)
      moved_by_valence[v.ring_count] = 1;
  for (int k = 3; k <= 16; ++k)
    EXPECT_EQ(moved_by_valence[k], 1) << "no free vertex of valence " << k;
  gpu::SurfaceFitter fitter(ctx);
  expect_steps_agree(fitter, m, {}, 2);
  expect_steps_agree(fitter, m, {}, 2, 0.1);
}

// Boundary vertices take the open-fan path (normal-only moves, no closing triangle).
TEST_F(GpuTest, FitStepMatchesTheCpuOracleOnAnOpenSurface) {
  Arrays m = grid(24, [](double x, double y) { return 0.002 * (x - 12) * (y - 9) + 0.01 * x * x; });
  add_noise(m, mesh::vertex_normals(m), 0.2 * mean_edge(m), 9);
  ASSERT_GT(mesh::build_fit_inputs(m, {}).boundary_vertices, 80u);
  gpu::SurfaceFitter fitter(ctx);
  expect_steps_agree(fitter, m, {}, 2);
  expect_steps_agree(fitter, m, {}, 2, 0.2);
}

TEST_F(GpuTest, FitStepMatchesTheCpuOracleOnANoisyCubeAnisotropically) {
  Cube c = cube(6);
  add_noise(c.mesh, mesh::vertex_normals(c.mesh), 0.1 * mean_edge(c.mesh), 3);
  mesh::FitOptions o;
  o.mode = mesh::FitMode::Anisotropic;
  ASSERT_FALSE(mesh::build_fit_inputs(c.mesh, o).features.empty());  // the feature path is used
  gpu::SurfaceFitter fitter(ctx);
  expect_steps_agree(fitter, c.mesh, o, 2);
}

TEST_F(GpuTest, GpuSmoothingOfANoisySphereHalvesItsError) {
  Arrays truth = icosphere(3, 1.0);
  Arrays noisy = truth;
  add_noise(noisy, mesh::vertex_normals(noisy), 0.3 * mean_edge(noisy), 11);
  auto radial = [](const Arrays& m) {
    double s = 0;
    for (const Vec3f& p : m.positions) s += std::fabs(norm(to_d(p)) - 1.0);
    return s / double(m.positions.size());
  };
  mesh::FitOptions o;
  Arrays on_gpu = noisy, on_cpu = noisy;
  gpu::SurfaceFitter fitter(ctx);
  mesh::FitReport rg = mesh::smooth_gpu(on_gpu, o, fitter);
  mesh::FitReport rc = mesh::smooth_cpu(on_cpu, o);
  EXPECT_EQ(rg.iterations, rc.iterations);
  EXPECT_LT(radial(on_gpu), 0.5 * radial(noisy));
  EXPECT_NEAR(radial(on_gpu), radial(on_cpu), 0.02 * radial(noisy));
  EXPECT_GE(mesh::angle_stats(on_gpu).min_deg, mesh::angle_stats(noisy).min_deg);
  for (const Vec3f& p : on_gpu.positions)
    for (float x : p) ASSERT_TRUE(std::isfinite(x));
}

TEST_F(GpuTest, SurfaceFitterRefusesMismatchedSizes) {
  gpu::SurfaceFitter fitter(ctx);
  std::vector<float> in(9), out(9);
  std::vector<std::uint32_t> status(3);
  EXPECT_THROW(fitter.step(in, out, status), std::invalid_argument);  // no inputs yet
  Arrays m = icosphere(0, 1.0);
  mesh::FitInputs inputs = mesh::build_fit_inputs(m, {});
  shader::FitParams bad = inputs.params;
  bad.vertex_count += 1;
  EXPECT_THROW(fitter.set_inputs(bad, inputs.vertices, inputs.ring, inputs.fit, inputs.features),
               std::invalid_argument);
  EXPECT_THROW(fitter.set_normals(inputs.normals), std::invalid_argument);  // no inputs yet
  fitter.set_inputs(inputs.params, inputs.vertices, inputs.ring, inputs.fit, inputs.features);
  EXPECT_THROW(fitter.step(in, out, status), std::invalid_argument);  // 3 vertices, not 12
  std::vector<float> in12(36), out12(36);
  std::vector<std::uint32_t> status12(12);
  for (std::size_t v = 0; v < 12; ++v)
    for (int k = 0; k < 3; ++k) in12[3 * v + k] = m.positions[v][k];
  ASSERT_EQ(inputs.params.frame_normals, 1u);
  EXPECT_THROW(fitter.step(in12, out12, status12), std::invalid_argument);  // normals missing
  EXPECT_THROW(fitter.set_normals(in), std::invalid_argument);              // 3 normals, not 12
  EXPECT_THROW(fitter.set_params(bad), std::invalid_argument);
  fitter.set_normals(inputs.normals);
  fitter.step(in12, out12, status12);
  for (float x : out12) EXPECT_TRUE(std::isfinite(x));
}

}  // namespace
}  // namespace fusion::test
