#pragma once
// The per-vertex work of quadric surface fitting on the GPU (shaders/fit.comp): one Jacobi step
// per call over CSR inputs built on the host (mesh/fit.cpp builds them, and runs the same maths on
// the CPU as the oracle), so GPU and CPU see exactly the same neighbourhoods. It knows nothing of
// meshes: vertices, rings and fit sets are plain arrays of the structs in shaders/fit_interface.h.

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"
#include "shaders/fit_interface.h"

namespace fusion::gpu {

class SurfaceFitter {
 public:
  explicit SurfaceFitter(std::shared_ptr<Context> ctx);

  /// Uploads the inputs of the next steps; call again when any of them changes (anisotropic
  /// fitting rebuilds `vertices`, `fit` and `features` between steps). `params.vertex_count` must
  /// be vertices.size(); indices are checked by the host side that builds them, not here.
  void set_inputs(const shader::FitParams& params, std::span<const shader::FitVertex> vertices,
                  std::span<const std::uint32_t> ring, std::span<const std::uint32_t> fit,
                  std::span<const shader::FitFeature> features);

  /// Replaces the uniforms of the next steps (the host adapts them to the noise after the first
  /// step); the vertex count must stay that of set_inputs().
  void set_params(const shader::FitParams& params);

  /// The filtered vertex normals (xyz per vertex, fit space) that the next steps read where
  /// params.frame_normals is set; they change every step. Throws std::invalid_argument when the
  /// size is not 3 x the vertex count.
  void set_normals(std::span<const float> normals);

  /// One Jacobi step: `in` holds xyz per vertex (fit space); writes the new positions to `out`
  /// and each vertex's FUSION_FIT_STATUS_* bits to `status`. Throws std::invalid_argument when a
  /// size does not match the inputs.
  void step(std::span<const float> in, std::span<float> out, std::span<std::uint32_t> status);

  /// GPU milliseconds of the last step's kernels.
  double last_ms() const;
  const std::shared_ptr<Context>& context() const { return ctx_; }

 private:
  // A device-local buffer of at least `bytes`, reallocated only to grow.
  Buffer& ensure(std::optional<Buffer>& buffer, std::uint64_t bytes, const char* label);

  std::shared_ptr<Context> ctx_;
  // Four passes, each fit.comp specialised for its vertices: 1-rings of up to 6, 8 and 16
  // neighbours, and the crease and corner vertices (surface_fitter.cpp: kPasses).
  static constexpr std::size_t kPassCount = 4;
  std::array<std::optional<Kernel>, kPassCount> kernels_;
  Sequence seq_;
  shader::FitParams params_{};
  std::array<std::uint32_t, kPassCount> list_offset_{}, count_{};  // into lists_
  std::optional<Buffer> vertices_, ring_, fit_, features_, lists_, in_, out_, status_, normals_;
};

}  // namespace fusion::gpu
