#include "gpu/vk/buffer.hpp"

#include <cstring>
#include <utility>

#include "gpu/vk/sequence.hpp"

namespace fusion::gpu {
namespace {

std::string mib(std::uint64_t bytes) {
  return std::to_string(bytes) + " bytes (" + std::to_string(bytes / double(1 << 20)) + " MiB)";
}

std::uint32_t pick_memory_type(const VkPhysicalDeviceMemoryProperties& props, std::uint32_t allowed,
                               Memory memory, bool& coherent) {
  auto find = [&](VkMemoryPropertyFlags want) -> int {
    for (std::uint32_t i = 0; i < props.memoryTypeCount; ++i)
      if ((allowed & (1u << i)) && (props.memoryTypes[i].propertyFlags & want) == want)
        return static_cast<int>(i);
    return -1;
  };
  int type = -1;
  if (memory == Memory::DeviceLocal) {
    type = find(VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT);
    if (type < 0) type = find(0);
  } else {
    type = find(VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
    if (type < 0) type = find(VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT);
  }
  if (type < 0) throw Error("no Vulkan memory type fits this buffer");
  coherent = props.memoryTypes[type].propertyFlags & VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
  return static_cast<std::uint32_t>(type);
}

}  // namespace

Buffer::Buffer(std::shared_ptr<Context> ctx, std::uint64_t bytes, Memory memory, std::string label,
               Use use)
    : ctx_(std::move(ctx)), size_(bytes), memory_(memory), use_(use), label_(std::move(label)) {
  const bool addressable = use == Use::Addressed;
  const DeviceLimits& lim = ctx_->limits();
  if (bytes == 0) throw Error("buffer '" + label_ + "' has size 0");
  if (addressable && !ctx_->features().buffer_device_address)
    throw Error("buffer '" + label_ + "' needs buffer device addresses, which " +
                ctx_->info().name + " does not support");
  if (use == Use::Bound && bytes > lim.max_storage_buffer_range)
    throw Error("buffer '" + label_ + "' of " + mib(bytes) +
                " exceeds this device's maxStorageBufferRange of " +
                mib(lim.max_storage_buffer_range) + "; split it over several buffers");
  if (lim.max_memory_allocation_size && bytes > lim.max_memory_allocation_size)
    throw Error("buffer '" + label_ + "' of " + mib(bytes) +
                " exceeds this device's maxMemoryAllocationSize of " +
                mib(lim.max_memory_allocation_size));

  VkDevice dev = ctx_->device();
  VkBufferCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  info.size = bytes;
  info.usage = VK_BUFFER_USAGE_TRANSFER_SRC_BIT | VK_BUFFER_USAGE_TRANSFER_DST_BIT;
  if (use != Use::Transfer) info.usage |= VK_BUFFER_USAGE_STORAGE_BUFFER_BIT;
  if (addressable) info.usage |= VK_BUFFER_USAGE_SHADER_DEVICE_ADDRESS_BIT;
  info.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  try {
    FUSION_VK(vkCreateBuffer(dev, &info, nullptr, &buffer_));
    VkMemoryRequirements req;
    vkGetBufferMemoryRequirements(dev, buffer_, &req);
    VkMemoryAllocateInfo alloc{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    alloc.allocationSize = req.size;
    alloc.memoryTypeIndex =
        pick_memory_type(ctx_->memory_properties(), req.memoryTypeBits, memory, coherent_);
    VkMemoryAllocateFlagsInfo flags{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_FLAGS_INFO};
    flags.flags = VK_MEMORY_ALLOCATE_DEVICE_ADDRESS_BIT;
    if (addressable) alloc.pNext = &flags;
    FUSION_VK(vkAllocateMemory(dev, &alloc, nullptr, &memory_handle_));
    FUSION_VK(vkBindBufferMemory(dev, buffer_, memory_handle_, 0));
    if (addressable) {
      VkBufferDeviceAddressInfo ai{VK_STRUCTURE_TYPE_BUFFER_DEVICE_ADDRESS_INFO};
      ai.buffer = buffer_;
      address_ = vkGetBufferDeviceAddress(dev, &ai);
    }
    if (memory == Memory::HostVisible) {
      void* p = nullptr;
      FUSION_VK(vkMapMemory(dev, memory_handle_, 0, VK_WHOLE_SIZE, 0, &p));
      mapped_ = static_cast<std::byte*>(p);
    }
    ctx_->check_validation();
  } catch (...) {
    release();
    throw;
  }
}

Buffer::~Buffer() {
  release();
}

Buffer::Buffer(Buffer&& o) noexcept
    : ctx_(std::move(o.ctx_)),
      buffer_(std::exchange(o.buffer_, VK_NULL_HANDLE)),
      memory_handle_(std::exchange(o.memory_handle_, VK_NULL_HANDLE)),
      size_(std::exchange(o.size_, 0)),
      memory_(o.memory_),
      coherent_(o.coherent_),
      mapped_(std::exchange(o.mapped_, nullptr)),
      address_(std::exchange(o.address_, 0)),
      use_(o.use_),
      label_(std::move(o.label_)) {}

Buffer& Buffer::operator=(Buffer&& o) noexcept {
  if (this != &o) {
    release();
    ctx_ = std::move(o.ctx_);
    buffer_ = std::exchange(o.buffer_, VK_NULL_HANDLE);
    memory_handle_ = std::exchange(o.memory_handle_, VK_NULL_HANDLE);
    size_ = std::exchange(o.size_, 0);
    memory_ = o.memory_;
    coherent_ = o.coherent_;
    mapped_ = std::exchange(o.mapped_, nullptr);
    address_ = std::exchange(o.address_, 0);
    use_ = o.use_;
    label_ = std::move(o.label_);
  }
  return *this;
}

void Buffer::release() noexcept {
  if (!ctx_) return;
  VkDevice dev = ctx_->device();
  if (mapped_) vkUnmapMemory(dev, memory_handle_);
  if (buffer_) vkDestroyBuffer(dev, buffer_, nullptr);
  if (memory_handle_) vkFreeMemory(dev, memory_handle_, nullptr);
  mapped_ = nullptr;
  buffer_ = VK_NULL_HANDLE;
  memory_handle_ = VK_NULL_HANDLE;
}

void Buffer::check_range(std::uint64_t bytes, std::uint64_t offset, const char* what) const {
  if (!buffer_) throw Error(std::string(what) + " on a moved-from buffer");
  if (offset > size_ || bytes > size_ - offset)
    throw Error(std::string(what) + " of " + std::to_string(bytes) + " bytes at offset " +
                std::to_string(offset) + " is outside buffer '" + label_ + "' of " +
                std::to_string(size_) + " bytes");
}

void Buffer::flush(std::uint64_t, std::uint64_t) const {
  if (coherent_) return;
  VkMappedMemoryRange range{VK_STRUCTURE_TYPE_MAPPED_MEMORY_RANGE};
  range.memory = memory_handle_;
  range.size = VK_WHOLE_SIZE;
  FUSION_VK(vkFlushMappedMemoryRanges(ctx_->device(), 1, &range));
}

void Buffer::invalidate(std::uint64_t, std::uint64_t) const {
  if (coherent_) return;
  VkMappedMemoryRange range{VK_STRUCTURE_TYPE_MAPPED_MEMORY_RANGE};
  range.memory = memory_handle_;
  range.size = VK_WHOLE_SIZE;
  FUSION_VK(vkInvalidateMappedMemoryRanges(ctx_->device(), 1, &range));
}

std::span<std::byte> Buffer::mapped() {
  if (!mapped_) throw Error("buffer '" + label_ + "' is not host-visible");
  return {mapped_, size_};
}

std::uint64_t Buffer::device_address() const {
  if (!address_) throw Error("buffer '" + label_ + "' was not created addressable");
  return address_;
}

void Buffer::write_bytes(const void* src, std::uint64_t bytes, std::uint64_t offset) {
  check_range(bytes, offset, "upload");
  if (bytes == 0) return;
  if (mapped_) {
    std::memcpy(mapped_ + offset, src, bytes);
    flush(offset, bytes);
    return;
  }
  Buffer staging(ctx_, bytes, Memory::HostVisible, label_ + " (staging)", Use::Transfer);
  std::memcpy(staging.mapped_, src, bytes);
  staging.flush(0, bytes);
  Sequence seq(ctx_);
  seq.copy(staging, *this, bytes, 0, offset);
  seq.submit();
}

void Buffer::read_bytes(void* dst, std::uint64_t bytes, std::uint64_t offset) const {
  check_range(bytes, offset, "download");
  if (bytes == 0) return;
  if (mapped_) {
    invalidate(offset, bytes);
    std::memcpy(dst, mapped_ + offset, bytes);
    return;
  }
  Buffer staging(ctx_, bytes, Memory::HostVisible, label_ + " (staging)", Use::Transfer);
  Sequence seq(ctx_);
  seq.copy(*this, staging, bytes, offset, 0);
  seq.submit();
  staging.invalidate(0, bytes);
  std::memcpy(dst, staging.mapped_, bytes);
}

}  // namespace fusion::gpu
