#pragma once
// Internals shared by mesh/fit.cpp (inputs, anisotropic classification), mesh/fit_normals.cpp
// (filtered normals, the vertex update that follows them) and mesh/fit_loop.cpp. Not an API.

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "mesh/fit.hpp"
#include "mesh/parallel.hpp"
#include "mesh/vec3.hpp"

namespace fusion::mesh::fit_detail {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr unsigned kMaxThreads = 16;

inline unsigned thread_count(const FitOptions& o) {
  unsigned hw = o.threads != 0 ? o.threads : std::thread::hardware_concurrency();
  return std::max(1u, std::min(hw, kMaxThreads));
}

// Runs fn(range, begin, end) over [0, n) split into at most `threads` contiguous ranges, each
// run once on its own thread; `range` < threads indexes per-range partial results. fn must not
// throw (nothing here does beyond std::bad_alloc).
template <typename Fn>
void parallel_ranges(std::size_t n, unsigned threads, const Fn& fn) {
  if (n == 0) return;
  const std::size_t t = std::max<std::size_t>(1, std::min<std::size_t>(threads, (n + 255) / 256));
  parallel::for_chunks(n, (n + t - 1) / t, static_cast<unsigned>(t),
                       [&](std::size_t range, std::size_t begin, std::size_t end) {
                         fn(static_cast<unsigned>(range), begin, end);
                       });
}

// Throws std::invalid_argument "<who>: <got> positions for <nv> vertices" unless got == nv.
inline void require_one_per_vertex(const char* who, std::size_t got, std::size_t nv) {
  if (got == nv) return;
  std::string msg = who;
  msg += ": ";
  msg += std::to_string(got);
  msg += " positions for ";
  msg += std::to_string(nv);
  msg += " vertices";
  throw std::invalid_argument(msg);
}

inline vec::D3 normalized(const vec::D3& v) {
  const double l = vec::norm(v);
  return l > 0 && std::isfinite(l) ? vec::scale(v, 1 / l) : vec::D3{0, 0, 0};
}

// Per face of FitInputs::faces: unit normal after bilateral filtering (0 where undefined),
// centroid and area of the positions it was computed from.
struct FaceGeometry {
  std::vector<vec::D3> normal, centroid;
  std::vector<double> area;
};

// The faces of `pos` (fit space) with their normals filtered by in.options.normal_filter_passes
// passes of bilateral normal filtering (mesh/fit.hpp, "Filtered normals").
FaceGeometry face_geometry(const FitInputs& in, const std::vector<Vec3f>& pos, unsigned threads);

// in.normals from g: per vertex the area-weighted mean of its faces' filtered normals, unit
// (0 for a vertex without area); and in.params.frame_normals = 1.
void set_frame_normals(FitInputs& in, const FaceGeometry& g, unsigned threads);

// The anisotropic rebuild of update_fit_inputs() from filtered faces g.
void classify_features(FitInputs& in, const FaceGeometry& g, unsigned threads);

}  // namespace fusion::mesh::fit_detail
