#include "gpu/vk/error.hpp"

#include <string>

namespace fusion::gpu {

const char* result_name(VkResult result) {
  switch (result) {
#define FUSION_CASE(x) \
  case x:              \
    return #x;
    FUSION_CASE(VK_SUCCESS)
    FUSION_CASE(VK_NOT_READY)
    FUSION_CASE(VK_TIMEOUT)
    FUSION_CASE(VK_EVENT_SET)
    FUSION_CASE(VK_EVENT_RESET)
    FUSION_CASE(VK_INCOMPLETE)
    FUSION_CASE(VK_ERROR_OUT_OF_HOST_MEMORY)
    FUSION_CASE(VK_ERROR_OUT_OF_DEVICE_MEMORY)
    FUSION_CASE(VK_ERROR_INITIALIZATION_FAILED)
    FUSION_CASE(VK_ERROR_DEVICE_LOST)
    FUSION_CASE(VK_ERROR_MEMORY_MAP_FAILED)
    FUSION_CASE(VK_ERROR_LAYER_NOT_PRESENT)
    FUSION_CASE(VK_ERROR_EXTENSION_NOT_PRESENT)
    FUSION_CASE(VK_ERROR_FEATURE_NOT_PRESENT)
    FUSION_CASE(VK_ERROR_INCOMPATIBLE_DRIVER)
    FUSION_CASE(VK_ERROR_TOO_MANY_OBJECTS)
    FUSION_CASE(VK_ERROR_FORMAT_NOT_SUPPORTED)
    FUSION_CASE(VK_ERROR_FRAGMENTED_POOL)
    FUSION_CASE(VK_ERROR_UNKNOWN)
    FUSION_CASE(VK_ERROR_OUT_OF_POOL_MEMORY)
    FUSION_CASE(VK_ERROR_INVALID_EXTERNAL_HANDLE)
    FUSION_CASE(VK_ERROR_FRAGMENTATION)
    FUSION_CASE(VK_ERROR_INVALID_OPAQUE_CAPTURE_ADDRESS)
    FUSION_CASE(VK_PIPELINE_COMPILE_REQUIRED)
    FUSION_CASE(VK_ERROR_VALIDATION_FAILED_EXT)
    FUSION_CASE(VK_ERROR_INVALID_SHADER_NV)
#undef FUSION_CASE
    default:
      break;
  }
  static thread_local std::string unknown;
  unknown = "VkResult(" + std::to_string(static_cast<int>(result)) + ")";
  return unknown.c_str();
}

Error::Error(const std::string& message, VkResult result, std::string call)
    : std::runtime_error(message), result_(result), call_(std::move(call)) {}

void check(VkResult result, const char* call) {
  if (result == VK_SUCCESS) return;
  std::string message = std::string(call) + " failed: " + result_name(result);
  if (result == VK_ERROR_DEVICE_LOST)
    message += " (the GPU was lost: a driver reset or a kernel that ran too long)";
  else if (result == VK_ERROR_OUT_OF_DEVICE_MEMORY)
    message += " (the GPU is out of memory: use a smaller volume or image)";
  throw Error(message, result, call);
}

}  // namespace fusion::gpu
