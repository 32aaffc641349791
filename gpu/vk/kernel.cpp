#include "gpu/vk/kernel.hpp"

#include <algorithm>
#include <map>
#include <set>
#include <utility>

#include "shaders/registry.hpp"

namespace fusion::gpu {
namespace {

// SPIR-V opcodes and enums used by reflect() (SPIR-V 1.3 specification, section 3).
constexpr std::uint32_t kMagic = 0x07230203;
constexpr std::uint32_t kOpExecutionMode = 16;
constexpr std::uint32_t kOpTypePointer = 32;
constexpr std::uint32_t kOpVariable = 59;
constexpr std::uint32_t kOpDecorate = 71;
constexpr std::uint32_t kDecorationBufferBlock = 3;
constexpr std::uint32_t kDecorationBinding = 33;
constexpr std::uint32_t kDecorationDescriptorSet = 34;
constexpr std::uint32_t kExecutionModeLocalSize = 17;
constexpr std::uint32_t kStorageUniformConstant = 0;
constexpr std::uint32_t kStorageUniform = 2;
constexpr std::uint32_t kStoragePushConstant = 9;
constexpr std::uint32_t kStorageStorageBuffer = 12;

}  // namespace

ShaderInterface reflect(std::span<const std::uint32_t> spirv, std::string_view name) {
  const std::string who = "shader '" + std::string(name) + "'";
  if (spirv.size() < 5 || spirv[0] != kMagic) throw Error(who + " is not SPIR-V");

  std::map<std::uint32_t, std::uint32_t> binding_of, set_of;  // variable id -> decoration
  std::set<std::uint32_t> buffer_block_types;                 // struct ids decorated BufferBlock
  std::map<std::uint32_t, std::pair<std::uint32_t, std::uint32_t>> pointers;  // id -> class, type
  std::map<std::uint32_t, std::uint32_t> variables;  // variable id -> pointer type id
  ShaderInterface out;

  for (std::size_t i = 5; i < spirv.size();) {
    std::uint32_t count = spirv[i] >> 16;
    std::uint32_t op = spirv[i] & 0xFFFF;
    if (count == 0 || i + count > spirv.size()) throw Error(who + " has a truncated instruction");
    const std::uint32_t* w = &spirv[i];
    if (op == kOpDecorate && count >= 3) {
      if (w[2] == kDecorationBinding && count >= 4) binding_of[w[1]] = w[3];
      if (w[2] == kDecorationDescriptorSet && count >= 4) set_of[w[1]] = w[3];
      if (w[2] == kDecorationBufferBlock) buffer_block_types.insert(w[1]);
    } else if (op == kOpExecutionMode && count >= 6 && w[2] == kExecutionModeLocalSize) {
      out.local_size = {w[3], w[4], w[5]};
    } else if (op == kOpTypePointer && count >= 4) {
      pointers[w[1]] = {w[2], w[3]};  // result id -> storage class, pointee type
    } else if (op == kOpVariable && count >= 4) {
      variables[w[2]] = w[1];
      if (w[3] == kStoragePushConstant) out.has_push_constants = true;
    }
    i += count;
  }

  for (const auto& [var, binding] : binding_of) {
    auto set = set_of.find(var);
    std::uint32_t set_index = set == set_of.end() ? 0 : set->second;
    if (set_index != 0)
      throw Error(who + " uses descriptor set " + std::to_string(set_index) +
                  "; the runtime supports set 0 only");
    auto v = variables.find(var);
    if (v == variables.end()) continue;
    auto ptr = pointers.find(v->second);
    if (ptr == pointers.end()) continue;
    auto [storage, pointee] = ptr->second;
    bool storage_buffer = storage == kStorageStorageBuffer ||
                          (storage == kStorageUniform && buffer_block_types.count(pointee));
    if (!storage_buffer) {
      const char* kind =
          storage == kStorageUniformConstant ? "an image or sampler" : "a uniform buffer";
      throw Error(who + " binding " + std::to_string(binding) + " is " + kind +
                  "; the runtime binds storage buffers only");
    }
    out.bindings.push_back(binding);
  }
  std::sort(out.bindings.begin(), out.bindings.end());
  return out;
}

Kernel::Kernel(std::shared_ptr<Context> ctx, std::string_view shader,
               std::uint32_t push_constant_bytes, std::vector<SpecConstant> spec)
    : Kernel(
          ctx,
          [&] {
            auto code = shaders::find(shader);
            if (code.empty()) throw Error("no embedded shader named '" + std::string(shader) + "'");
            return code;
          }(),
          std::string(shader), push_constant_bytes, std::move(spec)) {}

Kernel::Kernel(std::shared_ptr<Context> ctx, std::span<const std::uint32_t> spirv, std::string name,
               std::uint32_t push_constant_bytes, std::vector<SpecConstant> spec)
    : ctx_(std::move(ctx)), name_(std::move(name)), push_bytes_(push_constant_bytes) {
  iface_ = reflect(spirv, name_);
  const DeviceLimits& lim = ctx_->limits();
  if (push_bytes_ % 4 != 0 || push_bytes_ > lim.max_push_constants_bytes)
    throw Error("kernel '" + name_ + "': push constants of " + std::to_string(push_bytes_) +
                " bytes must be a multiple of 4 and at most " +
                std::to_string(lim.max_push_constants_bytes));
  if ((push_bytes_ > 0) != iface_.has_push_constants)
    throw Error("kernel '" + name_ + "': " +
                (push_bytes_ ? "push constants given but the shader declares none"
                             : "the shader declares push constants but no size was given"));
  if (iface_.bindings.size() > lim.max_storage_buffers_per_stage)
    throw Error("kernel '" + name_ + "' uses " + std::to_string(iface_.bindings.size()) +
                " storage buffers; the device allows " +
                std::to_string(lim.max_storage_buffers_per_stage));
  std::uint64_t invocations =
      std::uint64_t(iface_.local_size[0]) * iface_.local_size[1] * iface_.local_size[2];
  if (invocations > lim.max_workgroup_invocations)
    throw Error("kernel '" + name_ + "' has " + std::to_string(invocations) +
                " invocations per workgroup; the device allows " +
                std::to_string(lim.max_workgroup_invocations));

  VkDevice dev = ctx_->device();
  try {
    VkShaderModuleCreateInfo mi{VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO};
    mi.codeSize = spirv.size_bytes();
    mi.pCode = spirv.data();
    FUSION_VK(vkCreateShaderModule(dev, &mi, nullptr, &module_));

    std::vector<VkDescriptorSetLayoutBinding> bindings;
    for (std::uint32_t b : iface_.bindings) {
      VkDescriptorSetLayoutBinding lb{};
      lb.binding = b;
      lb.descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
      lb.descriptorCount = 1;
      lb.stageFlags = VK_SHADER_STAGE_COMPUTE_BIT;
      bindings.push_back(lb);
    }
    VkDescriptorSetLayoutCreateInfo si{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO};
    si.bindingCount = static_cast<std::uint32_t>(bindings.size());
    si.pBindings = bindings.data();
    FUSION_VK(vkCreateDescriptorSetLayout(dev, &si, nullptr, &set_layout_));

    VkPushConstantRange range{VK_SHADER_STAGE_COMPUTE_BIT, 0, push_bytes_};
    VkPipelineLayoutCreateInfo li{VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO};
    li.setLayoutCount = 1;
    li.pSetLayouts = &set_layout_;
    li.pushConstantRangeCount = push_bytes_ ? 1 : 0;
    li.pPushConstantRanges = &range;
    FUSION_VK(vkCreatePipelineLayout(dev, &li, nullptr, &layout_));

    std::vector<VkSpecializationMapEntry> entries;
    std::vector<std::uint32_t> values;
    for (const SpecConstant& s : spec) {
      entries.push_back({s.id, static_cast<std::uint32_t>(values.size() * 4), 4});
      values.push_back(s.bits);
    }
    VkSpecializationInfo spec_info{};
    spec_info.mapEntryCount = static_cast<std::uint32_t>(entries.size());
    spec_info.pMapEntries = entries.data();
    spec_info.dataSize = values.size() * 4;
    spec_info.pData = values.data();

    VkComputePipelineCreateInfo pi{VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO};
    // DISPATCH_BASE lets Sequence split dispatches larger than maxComputeWorkGroupCount.
    pi.flags = VK_PIPELINE_CREATE_DISPATCH_BASE_BIT;
    pi.stage.sType = VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO;
    pi.stage.stage = VK_SHADER_STAGE_COMPUTE_BIT;
    pi.stage.module = module_;
    pi.stage.pName = "main";
    pi.stage.pSpecializationInfo = entries.empty() ? nullptr : &spec_info;
    pi.layout = layout_;
    FUSION_VK(vkCreateComputePipelines(dev, VK_NULL_HANDLE, 1, &pi, nullptr, &pipeline_));
    ctx_->check_validation();
  } catch (...) {
    release();
    throw;
  }
}

Kernel::~Kernel() {
  release();
}

Kernel::Kernel(Kernel&& o) noexcept
    : ctx_(std::move(o.ctx_)),
      name_(std::move(o.name_)),
      iface_(std::move(o.iface_)),
      push_bytes_(o.push_bytes_),
      module_(std::exchange(o.module_, VK_NULL_HANDLE)),
      set_layout_(std::exchange(o.set_layout_, VK_NULL_HANDLE)),
      layout_(std::exchange(o.layout_, VK_NULL_HANDLE)),
      pipeline_(std::exchange(o.pipeline_, VK_NULL_HANDLE)) {}

void Kernel::release() noexcept {
  if (!ctx_) return;
  VkDevice dev = ctx_->device();
  if (pipeline_) vkDestroyPipeline(dev, pipeline_, nullptr);
  if (layout_) vkDestroyPipelineLayout(dev, layout_, nullptr);
  if (set_layout_) vkDestroyDescriptorSetLayout(dev, set_layout_, nullptr);
  if (module_) vkDestroyShaderModule(dev, module_, nullptr);
  pipeline_ = VK_NULL_HANDLE;
  layout_ = VK_NULL_HANDLE;
  set_layout_ = VK_NULL_HANDLE;
  module_ = VK_NULL_HANDLE;
}

}  // namespace fusion::gpu
