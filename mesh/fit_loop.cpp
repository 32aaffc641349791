// The fitting loop of mesh/fit.hpp: Jacobi steps by any backend, the noise estimate, the
// fidelity to the input and the stopping rules (see "Convergence" in mesh/fit.hpp).

#include <algorithm>
#include <cmath>
#include <vector>

#include "mesh/fit.hpp"
#include "mesh/metrics.hpp"
#include "mesh/vec3.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;

// Area-weighted unit vertex normals of `pos` over `faces` ({0, 0, 0} where a vertex has no area).
std::vector<D3> normals_of(const std::vector<Triangle>& faces, const std::vector<Vec3f>& pos) {
  std::vector<D3> n(pos.size(), D3{0, 0, 0});
  for (const Triangle& f : faces) {
    const D3 a = to_d(pos[f[0]]);
    const D3 c = cross(sub(to_d(pos[f[1]]), a), sub(to_d(pos[f[2]]), a));
    for (std::uint32_t v : f) n[v] = add(n[v], c);
  }
  for (D3& x : n) {
    const double l = norm(x);
    x = l > 0 ? scale(x, 1 / l) : D3{0, 0, 0};
  }
  return n;
}

// The median of |x| over `values` (0 for none); reorders them.
double median_abs(std::vector<double>& values) {
  if (values.empty()) return 0;
  for (double& x : values) x = std::fabs(x);
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

}  // namespace

double normal_update_weight(const FitOptions& o, double sigma) {
  if (!std::isfinite(sigma)) return 0;
  return std::clamp((sigma - o.normal_update_from) / (o.normal_update_full - o.normal_update_from),
                    0.0, 1.0);
}

void adapt_to_noise(FitInputs& in, double sigma) {
  const FitOptions& o = in.options;
  if (!(std::isfinite(sigma) && sigma > 0)) return;
  in.params.robust_scale = static_cast<float>(o.robust_scale * sigma);
  in.params.normal_falloff =
      o.normal_weight_deg > 0
          ? static_cast<float>(1.0 / (1.0 - std::cos(o.normal_weight_deg * 3.14159265358979 / 180)))
          : 0.0f;
  if (o.weight_sigma > 0) {
    const double s = o.weight_sigma * (1 + o.noise_radius * sigma);
    in.params.weight_falloff = static_cast<float>(1.0 / (2 * s * s));
  }
}

double noise_from_first_step(const FitInputs& in, const std::vector<Vec3f>& before,
                             const std::vector<Vec3f>& after) {
  const std::vector<D3> n = normals_of(in.faces, before);
  std::vector<double> moves;
  moves.reserve(before.size());
  for (std::size_t v = 0; v < before.size(); ++v) {
    if (fitk::kernel_fixed(in.vertices[v]) || norm(n[v]) == 0) continue;
    moves.push_back(dot(sub(to_d(after[v]), to_d(before[v])), n[v]));
  }
  // 1.4826 median |x| estimates the standard deviation of a normal x; the first step removes
  // kFirstStepShare of the noise along the normals (measured on spheres, tori, a cube and the
  // bunny at 0.2 to 0.5 mean edges: 0.62 .. 0.66).
  return 1.4826 * median_abs(moves) / kFirstStepShare;
}

FitReport smooth(Arrays& mesh, const FitOptions& options, const FitStep& step) {
  FitInputs in = build_fit_inputs(mesh, options);
  const std::vector<Vec3f> start = to_fit_space(in, mesh.positions);
  std::vector<Vec3f> cur = start, next;
  FitReport report;
  report.stop = FitReport::Stop::Iterations;
  FitStepStats last;
  const bool anisotropic = options.mode == FitMode::Anisotropic;
  for (int it = 0; it < options.iterations; ++it) {
    const bool rebuilt = it > 0 && needs_filtered_normals(options);
    if (rebuilt) update_fit_inputs(in, cur);
    last = step(in, it == 0 || (rebuilt && anisotropic), cur, next);
    if (it == 0) {
      report.noise_estimate = noise_from_first_step(in, cur, next);
      adapt_to_noise(in, report.noise_estimate);
    }
    follow_filtered_normals(in, next, options.normal_update_passes,
                            normal_update_weight(options, report.noise_estimate));
    if (options.fidelity > 0) {
      // The offset from the input along the normal shrinks by `fidelity` per step: a fixed point
      // balances the fit's pull against it instead of drifting (file comment of fit.hpp).
      const std::vector<D3> n = normals_of(in.faces, next);
      for (std::size_t v = 0; v < next.size(); ++v) {
        if (next[v] == start[v] || norm(n[v]) == 0) continue;
        const double back = options.fidelity * dot(sub(to_d(next[v]), to_d(start[v])), n[v]);
        for (int k = 0; k < 3; ++k) next[v][k] = static_cast<float>(next[v][k] - back * n[v][k]);
      }
    }
    double sum = 0, largest = 0;
    for (std::size_t v = 0; v < next.size(); ++v) {
      const double d = std::sqrt(dist2(to_d(next[v]), to_d(cur[v])));
      sum += d;
      largest = std::max(largest, d);
    }
    cur.swap(next);
    ++report.iterations;
    report.last_max_move = largest;
    report.last_mean_move = next.empty() ? 0 : sum / static_cast<double>(next.size());
    if (largest < options.tolerance) {
      report.stop = FitReport::Stop::Tolerance;
      break;
    }
    if (report.last_mean_move < options.stop_fraction * report.noise_estimate) {
      report.stop = FitReport::Stop::Noise;
      break;
    }
  }
  report.plane_fallbacks = last.plane + last.tangent;
  report.tangled = last.tangled;
  report.boundary_vertices = in.boundary_vertices;
  for (const fitk::FitVertex& fv : in.vertices) {
    if (fv.flags & fitk::kFlagCrease) ++report.crease_vertices;
    if (fv.flags & fitk::kFlagCorner) ++report.corner_vertices;
    if (fitk::kernel_fixed(fv)) ++report.fixed_vertices;
  }
  if (report.iterations == 0) return report;
  const std::vector<Vec3f> world = from_fit_space(in, cur);
  for (std::size_t v = 0; v < cur.size(); ++v)
    if (cur[v] != start[v]) mesh.positions[v] = world[v];
  if (mesh.has_normals()) mesh.normals = vertex_normals(mesh);
  return report;
}

FitReport smooth_cpu(Arrays& mesh, const FitOptions& options) {
  return smooth(mesh, options,
                [](const FitInputs& in, bool, const std::vector<Vec3f>& cur,
                   std::vector<Vec3f>& next) { return fit_step_cpu(in, cur, next); });
}

}  // namespace fusion::mesh
