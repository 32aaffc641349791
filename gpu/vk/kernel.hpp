#pragma once
// A compute kernel: pipeline and layout made from embedded SPIR-V. The storage-buffer bindings
// and the workgroup size are read from the SPIR-V itself, so a dispatch that forgets a binding
// is an error naming it rather than undefined behaviour on the GPU.

#include <vulkan/vulkan.h>

#include <array>
#include <bit>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gpu/vk/context.hpp"

namespace fusion::gpu {

/// A specialization constant (`layout(constant_id = id) const ...`) as its 32-bit pattern.
struct SpecConstant {
  std::uint32_t id;
  std::uint32_t bits;
  static SpecConstant u32(std::uint32_t id, std::uint32_t v) { return {id, v}; }
  static SpecConstant i32(std::uint32_t id, std::int32_t v) {
    return {id, std::bit_cast<std::uint32_t>(v)};
  }
  static SpecConstant f32(std::uint32_t id, float v) {
    return {id, std::bit_cast<std::uint32_t>(v)};
  }
  /// GLSL `const bool` specialization constants are 32-bit 0/1.
  static SpecConstant boolean(std::uint32_t id, bool v) { return {id, v ? 1u : 0u}; }
};

/// What reflection found in a SPIR-V module.
struct ShaderInterface {
  std::vector<std::uint32_t> bindings;        // descriptor set 0 storage-buffer bindings, sorted
  std::array<std::uint32_t, 3> local_size{};  // 0 where not a literal (LocalSizeId)
  bool has_push_constants = false;
};

/// Parses the subset of SPIR-V the runtime needs. Throws gpu::Error on malformed input or on
/// bindings the runtime does not support (other sets, uniform buffers, images).
ShaderInterface reflect(std::span<const std::uint32_t> spirv, std::string_view name);

class Kernel {
 public:
  /// The embedded shader shaders/<shader>.comp. `push_constant_bytes` is sizeof the push block
  /// (0 for none).
  Kernel(std::shared_ptr<Context> ctx, std::string_view shader,
         std::uint32_t push_constant_bytes = 0, std::vector<SpecConstant> spec = {});
  /// A kernel from SPIR-V words, e.g. for shaders built elsewhere.
  Kernel(std::shared_ptr<Context> ctx, std::span<const std::uint32_t> spirv, std::string name,
         std::uint32_t push_constant_bytes = 0, std::vector<SpecConstant> spec = {});
  ~Kernel();
  Kernel(Kernel&& other) noexcept;
  Kernel& operator=(Kernel&&) = delete;
  Kernel(const Kernel&) = delete;
  Kernel& operator=(const Kernel&) = delete;

  const std::string& name() const { return name_; }
  const ShaderInterface& interface() const { return iface_; }
  std::uint32_t push_constant_bytes() const { return push_bytes_; }
  const std::array<std::uint32_t, 3>& local_size() const { return iface_.local_size; }
  VkPipeline pipeline() const { return pipeline_; }
  VkPipelineLayout layout() const { return layout_; }
  VkDescriptorSetLayout set_layout() const { return set_layout_; }

 private:
  void release() noexcept;

  std::shared_ptr<Context> ctx_;
  std::string name_;
  ShaderInterface iface_;
  std::uint32_t push_bytes_ = 0;
  VkShaderModule module_ = VK_NULL_HANDLE;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
};

}  // namespace fusion::gpu
