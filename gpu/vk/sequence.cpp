#include "gpu/vk/sequence.hpp"

#include <algorithm>
#include <limits>
#include <set>

namespace fusion::gpu {
namespace {

constexpr std::uint32_t kSetsPerPool = 64;
constexpr std::uint32_t kDescriptorsPerPool = 512;
constexpr std::uint32_t kMaxTimedCommands = 128;
constexpr std::uint32_t kNoQuery = std::numeric_limits<std::uint32_t>::max();

// Every command of a sequence is a compute dispatch, a transfer or a fill; this barrier orders
// all their writes before all later reads and writes (RAW and WAW), and its execution
// dependency orders earlier reads before later writes (WAR).
void full_barrier(VkCommandBuffer cmd) {
  VkMemoryBarrier barrier{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  barrier.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  barrier.dstAccessMask = VK_ACCESS_SHADER_READ_BIT | VK_ACCESS_SHADER_WRITE_BIT |
                          VK_ACCESS_TRANSFER_READ_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  VkPipelineStageFlags stages =
      VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT;
  vkCmdPipelineBarrier(cmd, stages, stages, 0, 1, &barrier, 0, nullptr, 0, nullptr);
}

}  // namespace

Groups groups_for(const Kernel& kernel, std::uint32_t tx, std::uint32_t ty, std::uint32_t tz) {
  const auto& ls = kernel.local_size();
  if (ls[0] == 0 || ls[1] == 0 || ls[2] == 0)
    throw Error("kernel '" + kernel.name() + "' has no literal local size; give Groups directly");
  auto div = [](std::uint32_t n, std::uint32_t d) { return (n + d - 1) / d; };
  return {div(tx, ls[0]), div(ty, ls[1]), div(tz, ls[2])};
}

Sequence::Sequence(std::shared_ptr<Context> ctx) : ctx_(std::move(ctx)) {
  VkDevice dev = ctx_->device();
  try {
    VkCommandPoolCreateInfo pi{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pi.queueFamilyIndex = ctx_->queue_family();
    pi.flags = VK_COMMAND_POOL_CREATE_TRANSIENT_BIT;
    FUSION_VK(vkCreateCommandPool(dev, &pi, nullptr, &pool_));
    VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    ai.commandPool = pool_;
    ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    ai.commandBufferCount = 1;
    FUSION_VK(vkAllocateCommandBuffers(dev, &ai, &cmd_));
    VkFenceCreateInfo fi{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    FUSION_VK(vkCreateFence(dev, &fi, nullptr, &fence_));
    if (ctx_->limits().timestamps) {
      VkQueryPoolCreateInfo qi{VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO};
      qi.queryType = VK_QUERY_TYPE_TIMESTAMP;
      qi.queryCount = 2 * kMaxTimedCommands;
      FUSION_VK(vkCreateQueryPool(dev, &qi, nullptr, &queries_));
      query_capacity_ = qi.queryCount;
    }
  } catch (...) {
    release();
    throw;
  }
}

Sequence::~Sequence() {
  release();
}

void Sequence::release() noexcept {
  VkDevice dev = ctx_->device();
  // A submission that failed half-way (timeout, device loss) may still be running: wait for it
  // before freeing what it uses.
  if (in_flight_)
    vkWaitForFences(dev, 1, &fence_, VK_TRUE, ctx_->fence_timeout().count() * 1000000ull);
  if (recording_) vkEndCommandBuffer(cmd_);
  for (auto& p : descriptor_pools_) vkDestroyDescriptorPool(dev, p.pool, nullptr);
  descriptor_pools_.clear();
  if (queries_) vkDestroyQueryPool(dev, queries_, nullptr);
  if (fence_) vkDestroyFence(dev, fence_, nullptr);
  if (pool_) vkDestroyCommandPool(dev, pool_, nullptr);  // frees cmd_
  queries_ = VK_NULL_HANDLE;
  fence_ = VK_NULL_HANDLE;
  pool_ = VK_NULL_HANDLE;
}

void Sequence::begin() {
  if (recording_) return;
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  FUSION_VK(vkBeginCommandBuffer(cmd_, &bi));
  recording_ = true;
  pending_ = false;
  labels_.clear();
}

void Sequence::before_command() {
  begin();
  if (pending_ && auto_barriers_) full_barrier(cmd_);
  pending_ = true;
}

VkDescriptorSet Sequence::allocate_set(const Kernel& kernel) {
  auto need = static_cast<std::uint32_t>(kernel.interface().bindings.size());
  if (descriptor_pools_.empty() || descriptor_pools_.back().sets_left == 0 ||
      descriptor_pools_.back().descriptors_left < need) {
    VkDescriptorPoolSize size{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER,
                              std::max(kDescriptorsPerPool, need)};
    VkDescriptorPoolCreateInfo ci{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO};
    ci.maxSets = kSetsPerPool;
    ci.poolSizeCount = 1;
    ci.pPoolSizes = &size;
    VkDescriptorPool pool;
    FUSION_VK(vkCreateDescriptorPool(ctx_->device(), &ci, nullptr, &pool));
    descriptor_pools_.push_back({pool, kSetsPerPool, size.descriptorCount});
  }
  DescriptorPool& p = descriptor_pools_.back();
  VkDescriptorSetLayout layout = kernel.set_layout();
  VkDescriptorSetAllocateInfo ai{VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO};
  ai.descriptorPool = p.pool;
  ai.descriptorSetCount = 1;
  ai.pSetLayouts = &layout;
  VkDescriptorSet set;
  FUSION_VK(vkAllocateDescriptorSets(ctx_->device(), &ai, &set));
  p.sets_left -= 1;
  p.descriptors_left -= need;
  return set;
}

std::uint32_t Sequence::timestamp_pair(std::string_view label) {
  if (label.empty() || !queries_) return kNoQuery;
  auto pair = static_cast<std::uint32_t>(labels_.size());
  if (2 * pair + 2 > query_capacity_) return kNoQuery;  // beyond kMaxTimedCommands: untimed
  labels_.emplace_back(label);
  vkCmdResetQueryPool(cmd_, queries_, 2 * pair, 2);
  return 2 * pair;
}

Sequence& Sequence::dispatch(const Kernel& kernel, std::span<const Buffer* const> buffers,
                             std::span<const std::byte> push, Groups groups,
                             std::string_view label) {
  const auto& bindings = kernel.interface().bindings;
  const std::string who = "dispatch of kernel '" + kernel.name() + "'";
  if (buffers.size() != bindings.size()) {
    std::string msg = who + " got " + std::to_string(buffers.size()) +
                      " buffer(s) but the shader has " + std::to_string(bindings.size()) +
                      " binding(s)";
    if (buffers.size() < bindings.size())
      msg += "; binding " + std::to_string(bindings[buffers.size()]) + " is missing";
    throw Error(msg);
  }
  for (std::size_t i = 0; i < buffers.size(); ++i) {
    if (!buffers[i] || !buffers[i]->handle())
      throw Error(who + ": binding " + std::to_string(bindings[i]) + " is missing (null buffer)");
    if (buffers[i]->use() == Buffer::Use::Transfer)
      throw Error(who + ": buffer '" + buffers[i]->label() +
                  "' is a transfer buffer, not bindable");
    if (buffers[i]->size() > ctx_->limits().max_storage_buffer_range)
      throw Error(who + ": buffer '" + buffers[i]->label() + "' of " +
                  std::to_string(buffers[i]->size()) +
                  " bytes exceeds maxStorageBufferRange; reach it through its device address");
    if (buffers[i]->context().get() != ctx_.get())
      throw Error(who + ": buffer '" + buffers[i]->label() + "' belongs to another context");
  }
  if (push.size() != kernel.push_constant_bytes())
    throw Error(who + " got " + std::to_string(push.size()) + " push-constant bytes, expected " +
                std::to_string(kernel.push_constant_bytes()));
  if (groups.x == 0 || groups.y == 0 || groups.z == 0) return *this;  // nothing to run

  before_command();
  VkDescriptorSet set = allocate_set(kernel);
  std::vector<VkDescriptorBufferInfo> infos(buffers.size());
  std::vector<VkWriteDescriptorSet> writes(buffers.size());
  for (std::size_t i = 0; i < buffers.size(); ++i) {
    infos[i] = {buffers[i]->handle(), 0, VK_WHOLE_SIZE};
    writes[i] = {VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET};
    writes[i].dstSet = set;
    writes[i].dstBinding = bindings[i];
    writes[i].descriptorCount = 1;
    writes[i].descriptorType = VK_DESCRIPTOR_TYPE_STORAGE_BUFFER;
    writes[i].pBufferInfo = &infos[i];
  }
  vkUpdateDescriptorSets(ctx_->device(), static_cast<std::uint32_t>(writes.size()), writes.data(),
                         0, nullptr);

  std::uint32_t q = timestamp_pair(label);
  if (q != kNoQuery) vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, queries_, q);
  vkCmdBindPipeline(cmd_, VK_PIPELINE_BIND_POINT_COMPUTE, kernel.pipeline());
  vkCmdBindDescriptorSets(cmd_, VK_PIPELINE_BIND_POINT_COMPUTE, kernel.layout(), 0, 1, &set, 0,
                          nullptr);
  if (!push.empty())
    vkCmdPushConstants(cmd_, kernel.layout(), VK_SHADER_STAGE_COMPUTE_BIT, 0,
                       static_cast<std::uint32_t>(push.size()), push.data());

  // Split each dimension into chunks the device accepts; the chunks of one logical dispatch
  // touch disjoint invocations, so they need no barrier between them.
  const auto& max = ctx_->limits().max_workgroup_count;
  const std::uint32_t total[3] = {groups.x, groups.y, groups.z};
  // The first chunk uses plain vkCmdDispatch: the synchronization validation of the Debian 12
  // layer (1.3.239) tracks shader accesses of vkCmdDispatch but not of vkCmdDispatchBase.
  for (std::uint32_t z = 0; z < total[2]; z += max[2])
    for (std::uint32_t y = 0; y < total[1]; y += max[1])
      for (std::uint32_t x = 0; x < total[0]; x += max[0]) {
        std::uint32_t cx = std::min(max[0], total[0] - x), cy = std::min(max[1], total[1] - y),
                      cz = std::min(max[2], total[2] - z);
        if (x == 0 && y == 0 && z == 0)
          vkCmdDispatch(cmd_, cx, cy, cz);
        else
          vkCmdDispatchBase(cmd_, x, y, z, cx, cy, cz);
      }
  if (q != kNoQuery) vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, queries_, q + 1);
  return *this;
}

Sequence& Sequence::copy(const Buffer& src, Buffer& dst, std::uint64_t bytes,
                         std::uint64_t src_offset, std::uint64_t dst_offset,
                         std::string_view label) {
  src.check_range(bytes, src_offset, "copy source");
  dst.check_range(bytes, dst_offset, "copy destination");
  if (bytes == 0) return *this;
  before_command();
  std::uint32_t q = timestamp_pair(label);
  if (q != kNoQuery) vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, queries_, q);
  VkBufferCopy region{src_offset, dst_offset, bytes};
  vkCmdCopyBuffer(cmd_, src.handle(), dst.handle(), 1, &region);
  if (q != kNoQuery) vkCmdWriteTimestamp(cmd_, VK_PIPELINE_STAGE_ALL_COMMANDS_BIT, queries_, q + 1);
  return *this;
}

Sequence& Sequence::fill(Buffer& dst, std::uint32_t word) {
  dst.check_range(dst.size(), 0, "fill");
  before_command();
  vkCmdFillBuffer(cmd_, dst.handle(), 0, VK_WHOLE_SIZE, word);
  return *this;
}

void Sequence::submit() {
  timings_.clear();
  if (!recording_) return;
  // Make every write of the sequence visible to host reads of mapped memory.
  VkMemoryBarrier to_host{VK_STRUCTURE_TYPE_MEMORY_BARRIER};
  to_host.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
  to_host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
  vkCmdPipelineBarrier(cmd_, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                       VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &to_host, 0, nullptr, 0, nullptr);
  recording_ = false;
  FUSION_VK(vkEndCommandBuffer(cmd_));

  VkDevice dev = ctx_->device();
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &cmd_;
  try {
    ctx_->submit(si, fence_);
  } catch (...) {
    reset_recording();  // never submitted: drop what was recorded
    throw;
  }
  in_flight_ = true;
  auto timeout_ns = static_cast<std::uint64_t>(ctx_->fence_timeout().count()) * 1000000ull;
  VkResult r = vkWaitForFences(dev, 1, &fence_, VK_TRUE, timeout_ns);
  if (r != VK_SUCCESS) {
    // The work may still be running and uses buffers the caller is about to free while the
    // exception unwinds: wait for the device to finish (or declare itself lost) first.
    vkDeviceWaitIdle(dev);
    in_flight_ = false;
    vkResetFences(dev, 1, &fence_);
    reset_recording();
    if (r == VK_TIMEOUT)
      throw Error(
          "GPU work did not finish within " + std::to_string(ctx_->fence_timeout().count()) + " ms",
          r, "vkWaitForFences");
    check(r, "vkWaitForFences");
  }
  in_flight_ = false;
  FUSION_VK(vkResetFences(dev, 1, &fence_));

  if (!labels_.empty()) {
    std::vector<std::uint64_t> ticks(2 * labels_.size());
    FUSION_VK(vkGetQueryPoolResults(dev, queries_, 0, static_cast<std::uint32_t>(ticks.size()),
                                    ticks.size() * sizeof(std::uint64_t), ticks.data(),
                                    sizeof(std::uint64_t),
                                    VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT));
    const auto& lim = ctx_->limits();
    std::uint64_t mask =
        lim.timestamp_valid_bits >= 64 ? ~0ull : (1ull << lim.timestamp_valid_bits) - 1;
    for (std::size_t i = 0; i < labels_.size(); ++i) {
      std::uint64_t dt = ((ticks[2 * i + 1] - ticks[2 * i]) & mask);
      timings_.push_back({labels_[i], dt * lim.timestamp_period_ns * 1e-6});
    }
  }
  reset_recording();
  ctx_->check_validation();
}

void Sequence::reset_recording() noexcept {
  VkDevice dev = ctx_->device();
  if (recording_) vkEndCommandBuffer(cmd_);
  recording_ = false;
  pending_ = false;
  vkResetCommandPool(dev, pool_, 0);
  for (auto& p : descriptor_pools_) vkDestroyDescriptorPool(dev, p.pool, nullptr);
  descriptor_pools_.clear();
}

void Sequence::discard() noexcept {
  if (!in_flight_) reset_recording();
}

double Sequence::ms(std::string_view label) const {
  double sum = 0;
  for (const Timing& t : timings_)
    if (t.label == label) sum += t.ms;
  return sum;
}

}  // namespace fusion::gpu
