#pragma once
// Errors of the Vulkan runtime. Every failing Vulkan call becomes a gpu::Error carrying the
// VkResult and the call, so a caller can tell device loss or out-of-memory (retry smaller, fall
// back, report) from a bug. Nothing in gpu/ calls exit() or abort().

#include <vulkan/vulkan.h>

#include <stdexcept>
#include <string>

namespace fusion::gpu {

/// Name of a VkResult ("VK_ERROR_DEVICE_LOST"), or "VkResult(<n>)" for an unknown code.
const char* result_name(VkResult result);

class Error : public std::runtime_error {
 public:
  /// A runtime error that is not a failed Vulkan call (bad argument, limit exceeded, ...).
  explicit Error(const std::string& message, VkResult result = VK_ERROR_UNKNOWN,
                 std::string call = {});

  VkResult result() const { return result_; }
  /// The Vulkan call that failed, empty for errors raised by the runtime itself.
  const std::string& call() const { return call_; }

  bool device_lost() const { return result_ == VK_ERROR_DEVICE_LOST; }
  bool out_of_memory() const {
    return result_ == VK_ERROR_OUT_OF_DEVICE_MEMORY || result_ == VK_ERROR_OUT_OF_HOST_MEMORY;
  }

 private:
  VkResult result_;
  std::string call_;
};

/// Raised when the Khronos validation layer (FUSION_VK_VALIDATION=1) reported anything.
class ValidationError : public Error {
 public:
  using Error::Error;
};

/// Throws gpu::Error naming `call` unless `result` is VK_SUCCESS.
void check(VkResult result, const char* call);

}  // namespace fusion::gpu

/// FUSION_VK(vkSomething(...)): runs the call and throws gpu::Error naming it on failure.
#define FUSION_VK(expr) ::fusion::gpu::check((expr), #expr)
