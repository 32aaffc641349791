#pragma once
// Storage buffers. DeviceLocal buffers live in GPU memory and move data through a staging
// buffer; HostVisible buffers are persistently mapped. Sizes are checked against the device's
// maxStorageBufferRange and maxMemoryAllocationSize here, because lavapipe reports those limits
// but does not enforce them: a job that only works on lavapipe would fail on a real GPU.

#include <vulkan/vulkan.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "gpu/vk/context.hpp"

namespace fusion::gpu {

enum class Memory {
  DeviceLocal,  // fastest for kernels; upload/download through a staging copy
  HostVisible,  // mapped into the host; for staging and small, frequently read results
};

class Buffer {
 public:
  /// A buffer of `bytes` bytes (> 0). `label` names it in errors. A Bound buffer is a storage
  /// buffer for kernel bindings, so maxStorageBufferRange bounds it; an Addressed one is reached
  /// through its device_address() (needs the buffer_device_address feature) and a Transfer one
  /// only by copies (staging), so only maxMemoryAllocationSize bounds those.
  enum class Use { Bound, Addressed, Transfer };
  Buffer(std::shared_ptr<Context> ctx, std::uint64_t bytes, Memory memory = Memory::DeviceLocal,
         std::string label = "buffer", Use use = Use::Bound);
  ~Buffer();
  Buffer(Buffer&& other) noexcept;
  Buffer& operator=(Buffer&& other) noexcept;
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;

  /// A device-local buffer holding a copy of `data`.
  template <class T>
  static Buffer from(std::shared_ptr<Context> ctx, std::span<const T> data,
                     std::string label = "buffer") {
    Buffer b(std::move(ctx), data.size_bytes(), Memory::DeviceLocal, std::move(label));
    b.upload(data);
    return b;
  }

  VkBuffer handle() const { return buffer_; }
  std::uint64_t size() const { return size_; }
  Memory memory() const { return memory_; }
  const std::string& label() const { return label_; }
  Use use() const { return use_; }
  const std::shared_ptr<Context>& context() const { return ctx_; }

  /// Copies bytes in or out at `offset`; waits for the transfer. Throws on a range outside the
  /// buffer.
  void write_bytes(const void* src, std::uint64_t bytes, std::uint64_t offset = 0);
  void read_bytes(void* dst, std::uint64_t bytes, std::uint64_t offset = 0) const;

  template <class T>
  void upload(std::span<const T> data, std::uint64_t offset_bytes = 0) {
    static_assert(std::is_trivially_copyable_v<T>);
    write_bytes(data.data(), data.size_bytes(), offset_bytes);
  }
  template <class T>
  void upload(const std::vector<T>& data, std::uint64_t offset_bytes = 0) {
    upload(std::span<const T>(data), offset_bytes);
  }
  template <class T>
  void download(std::span<T> out, std::uint64_t offset_bytes = 0) const {
    static_assert(std::is_trivially_copyable_v<T>);
    read_bytes(out.data(), out.size_bytes(), offset_bytes);
  }
  /// The whole buffer as T; the size must be a multiple of sizeof(T).
  template <class T>
  std::vector<T> download() const {
    if (size_ % sizeof(T) != 0)
      throw Error("buffer '" + label_ + "' of " + std::to_string(size_) +
                  " bytes is not a whole number of " + std::to_string(sizeof(T)) + "-byte items");
    std::vector<T> out(size_ / sizeof(T));
    download(std::span<T>(out));
    return out;
  }

  /// The mapped bytes of a HostVisible buffer (throws for DeviceLocal).
  std::span<std::byte> mapped();

  /// The GPU address of an addressable buffer, for GL_EXT_buffer_reference (throws otherwise).
  std::uint64_t device_address() const;

 private:
  friend class Sequence;
  void release() noexcept;
  void check_range(std::uint64_t bytes, std::uint64_t offset, const char* what) const;
  void flush(std::uint64_t offset, std::uint64_t bytes) const;
  void invalidate(std::uint64_t offset, std::uint64_t bytes) const;

  std::shared_ptr<Context> ctx_;
  VkBuffer buffer_ = VK_NULL_HANDLE;
  VkDeviceMemory memory_handle_ = VK_NULL_HANDLE;
  std::uint64_t size_ = 0;
  Memory memory_ = Memory::DeviceLocal;
  bool coherent_ = true;
  std::byte* mapped_ = nullptr;
  std::uint64_t address_ = 0;
  Use use_ = Use::Bound;
  std::string label_;
};

}  // namespace fusion::gpu
