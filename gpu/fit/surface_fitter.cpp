#include "gpu/fit/surface_fitter.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "gpu/vk/error.hpp"

namespace fusion::gpu {
namespace {

template <typename T>
void upload(Buffer& b, std::span<const T> data) {
  if (!data.empty()) b.upload(data);
}

}  // namespace

SurfaceFitter::SurfaceFitter(std::shared_ptr<Context> ctx)
    : ctx_(ctx),
      kernel_(ctx, "fit", sizeof(shader::FitPush), {SpecConstant::boolean(0, false)}),
      feature_kernel_(ctx, "fit", sizeof(shader::FitPush), {SpecConstant::boolean(0, true)}),
      seq_(ctx) {
  if (!ctx_->features().buffer_device_address)
    throw Error("surface fitting needs buffer device addresses, which '" + ctx_->info().name +
                "' lacks");
}

Buffer& SurfaceFitter::ensure(std::optional<Buffer>& buffer, std::uint64_t bytes,
                              const char* label) {
  // Empty arrays still need a binding: 64 bytes at least.
  bytes = std::max<std::uint64_t>(bytes, 64);
  if (!buffer || buffer->size() < bytes) {
    buffer.reset();
    buffer.emplace(ctx_, bytes, Memory::DeviceLocal, label, Buffer::Use::Addressed);
  }
  return *buffer;
}

void SurfaceFitter::set_inputs(const shader::FitParams& params,
                               std::span<const shader::FitVertex> vertices,
                               std::span<const std::uint32_t> ring,
                               std::span<const std::uint32_t> fit,
                               std::span<const shader::FitFeature> features) {
  if (params.vertex_count != vertices.size())
    throw std::invalid_argument("surface fitter: vertex_count " +
                                std::to_string(params.vertex_count) + " but " +
                                std::to_string(vertices.size()) + " vertices");
  params_ = params;
  upload(ensure(vertices_, vertices.size_bytes(), "fit vertices"), vertices);
  upload(ensure(ring_, ring.size_bytes(), "fit rings"), ring);
  upload(ensure(fit_, fit.size_bytes(), "fit points"), fit);
  upload(ensure(features_, features.size_bytes(), "fit features"), features);
  // The vertices the feature pass fits: exactly those fit.comp's is_feature() skips.
  std::vector<std::uint32_t> list;
  for (std::size_t v = 0; v < vertices.size(); ++v)
    if ((vertices[v].flags & (FUSION_FIT_FLAG_CREASE | FUSION_FIT_FLAG_CORNER)) != 0u &&
        vertices[v].feature != FUSION_FIT_NO_FEATURE)
      list.push_back(static_cast<std::uint32_t>(v));
  feature_count_ = static_cast<std::uint32_t>(list.size());
  upload(ensure(feature_list_, list.size() * sizeof(std::uint32_t), "fit feature list"),
         std::span<const std::uint32_t>(list));
  const std::uint64_t n = params.vertex_count;
  ensure(in_, n * 12, "fit positions in");
  ensure(out_, n * 12, "fit positions out");
  ensure(status_, n * 4, "fit status");
}

void SurfaceFitter::step(std::span<const float> in, std::span<float> out,
                         std::span<std::uint32_t> status) {
  const std::size_t n = params_.vertex_count;
  if (!vertices_) throw std::invalid_argument("surface fitter: step() before set_inputs()");
  if (in.size() != 3 * n || out.size() != 3 * n || status.size() != n)
    throw std::invalid_argument("surface fitter: " + std::to_string(n) +
                                " vertices need 3n floats in and out and n statuses, got " +
                                std::to_string(in.size()) + ", " + std::to_string(out.size()) +
                                ", " + std::to_string(status.size()));
  if (n == 0) return;
  in_->upload(in);
  shader::FitPush push{};
  push.params = params_;
  auto put = [](const std::optional<Buffer>& b, shader::uint& lo, shader::uint& hi) {
    const std::uint64_t a = b->device_address();
    lo = static_cast<shader::uint>(a), hi = static_cast<shader::uint>(a >> 32);
  };
  put(vertices_, push.vertices_lo, push.vertices_hi);
  put(ring_, push.ring_lo, push.ring_hi);
  put(fit_, push.fit_lo, push.fit_hi);
  put(features_, push.features_lo, push.features_hi);
  put(in_, push.in_lo, push.in_hi);
  put(out_, push.out_lo, push.out_hi);
  put(status_, push.status_lo, push.status_hi);
  put(feature_list_, push.feature_list_lo, push.feature_list_hi);
  push.feature_count = feature_count_;
  // The two passes write disjoint vertices, so they need no barrier between them.
  seq_.dispatch(kernel_, {}, push, groups_for(kernel_, static_cast<std::uint32_t>(n)), "fit");
  if (feature_count_ > 0)
    seq_.dispatch(feature_kernel_, {}, push, groups_for(feature_kernel_, feature_count_),
                  "fit features");
  seq_.submit();
  out_->read_bytes(out.data(), out.size_bytes());
  status_->read_bytes(status.data(), status.size_bytes());
}

}  // namespace fusion::gpu
