#include "gpu/fit/surface_fitter.hpp"

#include <algorithm>
#include <array>
#include <iterator>
#include <stdexcept>
#include <string>

#include "gpu/vk/error.hpp"

namespace fusion::gpu {
namespace {

template <typename T>
void upload(Buffer& b, std::span<const T> data) {
  if (!data.empty()) b.upload(data);
}

// The pipelines, by the vertices they fit: fit.comp specialised with (feature pass, ring slots).
struct PassSpec {
  bool feature;
  std::uint32_t ring_slots;
  const char* label;
};
constexpr PassSpec kPasses[] = {
    {false, 6, "fit 6"}, {false, 8, "fit 8"}, {false, 16, "fit 16"}, {true, 16, "fit features"}};
static_assert(std::size(kPasses) == 4);

// Which pass fits vertex V: crease and corner vertices the feature pass, the others the
// smallest ring class that holds their 1-ring (larger rings than FUSION_FIT_MAX_RING go to the
// largest, which leaves them fixed).
std::size_t pass_of(const shader::FitVertex& V) {
  if ((V.flags & (FUSION_FIT_FLAG_CREASE | FUSION_FIT_FLAG_CORNER)) != 0u &&
      V.feature != FUSION_FIT_NO_FEATURE)
    return 3;
  return V.ring_count <= 6 ? 0 : V.ring_count <= 8 ? 1 : 2;
}

}  // namespace

SurfaceFitter::SurfaceFitter(std::shared_ptr<Context> ctx) : ctx_(ctx), seq_(ctx) {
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
  // Every vertex in exactly one pass's list, the lists one after another in one buffer; each
  // list in vertex order, so that neighbouring invocations read neighbouring data.
  count_.fill(0);
  for (const shader::FitVertex& V : vertices) ++count_[pass_of(V)];
  for (std::size_t p = 1; p < kPassCount; ++p)
    list_offset_[p] = list_offset_[p - 1] + count_[p - 1];
  std::array<std::uint32_t, kPassCount> next = list_offset_;
  std::vector<std::uint32_t> lists(vertices.size());
  for (std::size_t v = 0; v < vertices.size(); ++v)
    lists[next[pass_of(vertices[v])]++] = static_cast<std::uint32_t>(v);
  upload(ensure(lists_, lists.size() * sizeof(std::uint32_t), "fit vertex lists"),
         std::span<const std::uint32_t>(lists));
  const std::uint64_t n = params.vertex_count;
  ensure(in_, n * 12, "fit positions in");
  ensure(out_, n * 12, "fit positions out");
  ensure(status_, n * 4, "fit status");
}

void SurfaceFitter::set_params(const shader::FitParams& params) {
  if (params.vertex_count != params_.vertex_count)
    throw std::invalid_argument("surface fitter: set_params() with vertex_count " +
                                std::to_string(params.vertex_count) + " for inputs of " +
                                std::to_string(params_.vertex_count) + " vertices");
  params_ = params;
}

void SurfaceFitter::set_normals(std::span<const float> normals) {
  if (!vertices_) throw std::invalid_argument("surface fitter: set_normals() before set_inputs()");
  if (normals.size() != 3 * std::size_t(params_.vertex_count))
    throw std::invalid_argument("surface fitter: " + std::to_string(params_.vertex_count) +
                                " vertices need 3n normal floats, got " +
                                std::to_string(normals.size()));
  upload(ensure(normals_, normals.size_bytes(), "fit normals"), normals);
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
  if (params_.frame_normals != 0u && !normals_)
    throw std::invalid_argument("surface fitter: frame_normals set but no set_normals()");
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
  put(normals_ ? normals_ : in_, push.normals_lo, push.normals_hi);  // in_: never read
  // Pipelines are compiled on first use (most meshes need two or three of the four), all before
  // anything is recorded, so that a failed compilation leaves no half-recorded step behind.
  for (std::size_t p = 0; p < kPassCount; ++p)
    if (count_[p] > 0 && !kernels_[p])
      kernels_[p].emplace(ctx_, "fit", sizeof(shader::FitPush),
                          std::vector<SpecConstant>{SpecConstant::boolean(0, kPasses[p].feature),
                                                    SpecConstant::u32(1, kPasses[p].ring_slots)});
  // The passes write disjoint vertices, so they need no barriers between them.
  const std::uint64_t lists = lists_->device_address();
  for (std::size_t p = 0; p < kPassCount; ++p) {
    if (count_[p] == 0) continue;
    const std::uint64_t a = lists + std::uint64_t(list_offset_[p]) * sizeof(std::uint32_t);
    push.list_lo = static_cast<shader::uint>(a), push.list_hi = static_cast<shader::uint>(a >> 32);
    push.list_count = count_[p];
    seq_.dispatch(*kernels_[p], {}, push, groups_for(*kernels_[p], count_[p]), kPasses[p].label);
  }
  seq_.submit();
  out_->read_bytes(out.data(), out.size_bytes());
  status_->read_bytes(status.data(), status.size_bytes());
}

double SurfaceFitter::last_ms() const {
  double ms = 0;
  for (const PassSpec& p : kPasses) ms += seq_.ms(p.label);
  return ms;
}

}  // namespace fusion::gpu
