// Filtered normals for surface fitting (mesh/fit.hpp, "Robust fits"): bilateral filtering of the
// face normals, the vertex normals the kernel's frames come from, and the vertex update that
// follows the filtered normals.

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "mesh/fit.hpp"
#include "mesh/fit_detail.hpp"
#include "mesh/vec3.hpp"

namespace fusion::mesh {

using namespace vec;

namespace fit_detail {

FaceGeometry face_geometry(const FitInputs& in, const std::vector<Vec3f>& pos, unsigned threads) {
  const std::size_t nf = in.faces.size();
  FaceGeometry g;
  g.normal.resize(nf);
  g.centroid.resize(nf);
  g.area.resize(nf);
  parallel_ranges(nf, threads, [&](unsigned, std::size_t b, std::size_t e) {
    for (std::size_t f = b; f < e; ++f) {
      const D3 a = to_d(pos[in.faces[f][0]]), bb = to_d(pos[in.faces[f][1]]),
               c = to_d(pos[in.faces[f][2]]);
      const D3 x = cross(sub(bb, a), sub(c, a));
      g.area[f] = 0.5 * norm(x);
      g.normal[f] = normalized(x);
      g.centroid[f] = scale(add(add(a, bb), c), 1.0 / 3.0);
    }
  });
  const FitOptions& o = in.options;
  const double chord = 2 * std::sin(o.normal_sigma_deg * kPi / 360.0);
  const double inv_2sr2 = 1 / (2 * chord * chord);
  std::vector<D3> next(nf);
  for (int pass = 0; pass < o.normal_filter_passes; ++pass) {
    parallel_ranges(nf, threads, [&](unsigned, std::size_t b, std::size_t e) {
      for (std::size_t f = b; f < e; ++f) {
        D3 sum{0, 0, 0};
        for (std::uint32_t v : in.faces[f]) {
          for (std::uint32_t k = in.fan_begin[v]; k < in.fan_begin[v + 1]; ++k) {
            const std::uint32_t h = in.fan[k];
            const double w = std::exp(-0.5 * dist2(g.centroid[f], g.centroid[h]) -
                                      dist2(g.normal[f], g.normal[h]) * inv_2sr2);
            sum = add(sum, scale(g.normal[h], g.area[h] * w));
          }
        }
        const D3 n = normalized(sum);
        next[f] = n[0] == 0 && n[1] == 0 && n[2] == 0 ? g.normal[f] : n;
      }
    });
    g.normal.swap(next);
  }
  return g;
}

void set_frame_normals(FitInputs& in, const FaceGeometry& g, unsigned threads) {
  const std::size_t nv = in.vertices.size();
  in.normals.assign(3 * nv, 0.0f);
  parallel_ranges(nv, threads, [&](unsigned, std::size_t b, std::size_t e) {
    for (std::size_t v = b; v < e; ++v) {
      // A boundary vertex's one-sided fan tilts its mean normal: it keeps the plane fit's.
      if ((in.vertices[v].flags & fitk::kFlagBoundary) != 0u) continue;
      D3 sum{0, 0, 0};
      for (std::uint32_t k = in.fan_begin[v]; k < in.fan_begin[v + 1]; ++k)
        sum = add(sum, scale(g.normal[in.fan[k]], g.area[in.fan[k]]));
      const D3 n = normalized(sum);
      for (int c = 0; c < 3; ++c) in.normals[3 * v + c] = static_cast<float>(n[c]);
    }
  });
  in.params.frame_normals = 1u;
}

}  // namespace fit_detail

void follow_filtered_normals(const FitInputs& in, std::vector<Vec3f>& pos, int passes,
                             double weight) {
  const std::size_t nv = in.vertices.size();
  fit_detail::require_one_per_vertex("follow_filtered_normals", pos.size(), nv);
  if (passes <= 0 || !(weight > 0)) return;
  if (in.face_normals.size() != in.faces.size())
    throw std::invalid_argument("follow_filtered_normals: the inputs hold no filtered normals");
  const unsigned threads = fit_detail::thread_count(in.options);
  std::vector<D3> centroid(in.faces.size());
  std::vector<Vec3f> next(nv);
  for (int pass = 0; pass < passes; ++pass) {
    fit_detail::parallel_ranges(in.faces.size(), threads, [&](unsigned, std::size_t b,
                                                              std::size_t e) {
      for (std::size_t f = b; f < e; ++f) {
        const Triangle& t = in.faces[f];
        centroid[f] =
            scale(add(add(to_d(pos[t[0]]), to_d(pos[t[1]])), to_d(pos[t[2]])), 1.0 / 3.0);
      }
    });
    fit_detail::parallel_ranges(nv, threads, [&](unsigned, std::size_t b, std::size_t e) {
      for (std::size_t v = b; v < e; ++v) {
        next[v] = pos[v];
        const fitk::FitVertex& fv = in.vertices[v];
        const std::uint32_t begin = in.fan_begin[v], end = in.fan_begin[v + 1];
        if (fitk::kernel_fixed(fv) || (fv.flags & fitk::kFlagBoundary) != 0u || end == begin)
          continue;
        const D3 x = to_d(pos[v]);
        D3 move{0, 0, 0};
        for (std::uint32_t k = begin; k < end; ++k) {
          const D3& n = in.face_normals[in.fan[k]];
          move = add(move, scale(n, dot(n, sub(centroid[in.fan[k]], x))));
        }
        const D3 q = add(x, scale(move, weight / double(end - begin)));
        if (std::isfinite(q[0]) && std::isfinite(q[1]) && std::isfinite(q[2]))
          next[v] = {static_cast<float>(q[0]), static_cast<float>(q[1]), static_cast<float>(q[2])};
      }
    });
    pos.swap(next);
  }
}

}  // namespace fusion::mesh
