#pragma once
// The Vulkan context: instance, the chosen physical device, a logical device with one compute
// queue, and what the device can do. Everything else in gpu/ holds a shared_ptr<Context>, so a
// context lives until the last buffer or kernel made from it is gone.

#include <vulkan/vulkan.h>

#include <array>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "gpu/vk/error.hpp"

namespace fusion::gpu {

/// One physical device as the loader reports it.
struct DeviceInfo {
  std::uint32_t index = 0;
  std::string name;
  std::string type;         // "discrete", "integrated", "virtual", "cpu", "other"
  std::string driver_name;  // e.g. "llvmpipe", "NVIDIA" (empty where the driver does not say)
  std::string driver_info;  // e.g. "Mesa 22.3.6 (LLVM 15.0.6)"
  std::uint32_t api_version = 0;
  std::uint32_t vendor_id = 0;
  std::uint32_t device_id = 0;
  bool usable = false;       // Vulkan >= 1.1 and a compute queue
  std::string why_unusable;  // set when !usable
};

/// The limits the runtime checks and the kernels size themselves by.
struct DeviceLimits {
  std::uint64_t max_storage_buffer_range = 0;
  std::uint64_t max_memory_allocation_size = 0;
  std::uint64_t device_local_heap_bytes = 0;
  std::array<std::uint32_t, 3> max_workgroup_count{};
  std::array<std::uint32_t, 3> max_workgroup_size{};
  std::uint32_t max_workgroup_invocations = 0;
  std::uint32_t max_shared_memory_bytes = 0;
  std::uint32_t max_push_constants_bytes = 0;
  std::uint32_t max_storage_buffers_per_stage = 0;
  std::uint32_t subgroup_size = 0;
  bool timestamps = false;         // the compute queue can write timestamps
  double timestamp_period_ns = 0;  // nanoseconds per timestamp tick
  std::uint32_t timestamp_valid_bits = 0;
};

/// Optional features; those marked "enabled" are switched on when the device has them.
struct DeviceFeatures {
  bool shader_float64 = false;         // enabled
  bool shader_int64 = false;           // enabled
  bool shader_int16 = false;           // enabled
  bool storage_buffer_16bit = false;   // enabled
  bool subgroup_arithmetic = false;    // reported
  bool buffer_device_address = false;  // reported
  bool shader_atomic_float = false;    // reported (VK_EXT_shader_atomic_float)
  bool shader_buffer_int64_atomics = false;  // enabled (hashed volume's table)
};

struct ContextOptions {
  /// Device by index or case-insensitive name substring; unset: FUSION_VK_DEVICE, else the best
  /// (discrete > integrated > virtual > cpu).
  std::optional<std::string> device;
  /// Khronos validation with synchronization validation; unset: FUSION_VK_VALIDATION=1.
  std::optional<bool> validation;
  /// How long a submission may run before it is reported as hung.
  std::chrono::milliseconds fence_timeout{std::chrono::minutes(10)};
};

class Context : public std::enable_shared_from_this<Context> {
 public:
  /// Creates the instance and device. Throws gpu::Error when there is no Vulkan driver (naming
  /// mesa-vulkan-drivers), no usable device, or no device matching the selection.
  static std::shared_ptr<Context> create(const ContextOptions& options = {});

  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  VkInstance instance() const { return instance_; }
  VkPhysicalDevice physical_device() const { return physical_; }
  VkDevice device() const { return device_; }
  std::uint32_t queue_family() const { return queue_family_; }

  const DeviceInfo& info() const { return devices_[chosen_]; }
  /// Every device the loader reported, usable or not, in the loader's order.
  const std::vector<DeviceInfo>& devices() const { return devices_; }
  const DeviceLimits& limits() const { return limits_; }
  const DeviceFeatures& features() const { return features_; }
  const VkPhysicalDeviceMemoryProperties& memory_properties() const { return memory_; }
  bool validation_enabled() const { return validation_; }
  std::chrono::milliseconds fence_timeout() const { return fence_timeout_; }

  /// Submits to the compute queue under the queue lock (lavapipe has one queue; the server
  /// submits from several threads). The caller waits on `fence` and then calls
  /// check_validation().
  void submit(const VkSubmitInfo& submit, VkFence fence);

  /// Throws ValidationError with every message the validation layer reported since the last
  /// call. The runtime calls this after each submission and object creation.
  void check_validation();
  /// Returns and clears the messages reported so far (for tests that expect some).
  std::vector<std::string> take_validation_messages();

 private:
  Context() = default;
  static VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT,
                                                   VkDebugUtilsMessageTypeFlagsEXT,
                                                   const VkDebugUtilsMessengerCallbackDataEXT*,
                                                   void*);
  void create_instance(bool validation);
  void choose_device(const std::optional<std::string>& selection);
  void create_device();

  VkInstance instance_ = VK_NULL_HANDLE;
  VkDebugUtilsMessengerEXT messenger_ = VK_NULL_HANDLE;
  VkPhysicalDevice physical_ = VK_NULL_HANDLE;
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  std::uint32_t queue_family_ = 0;
  std::vector<VkPhysicalDevice> physicals_;
  std::vector<DeviceInfo> devices_;
  std::size_t chosen_ = 0;
  DeviceLimits limits_;
  DeviceFeatures features_;
  VkPhysicalDeviceMemoryProperties memory_{};
  bool validation_ = false;
  std::chrono::milliseconds fence_timeout_{};
  std::mutex queue_mutex_;
  std::mutex messages_mutex_;
  std::vector<std::string> messages_;
};

}  // namespace fusion::gpu
