#include "gpu/vk/context.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <utility>

namespace fusion::gpu {
namespace {

constexpr const char* kValidationLayer = "VK_LAYER_KHRONOS_validation";

bool env_flag(const char* name) {
  const char* v = std::getenv(name);
  return v && *v && std::strcmp(v, "0") != 0 && std::strcmp(v, "false") != 0;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

const char* type_name(VkPhysicalDeviceType type) {
  switch (type) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU:
      return "discrete";
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU:
      return "integrated";
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU:
      return "virtual";
    case VK_PHYSICAL_DEVICE_TYPE_CPU:
      return "cpu";
    default:
      return "other";
  }
}

// Lower is better: real GPUs first, lavapipe (a CPU device) last.
int type_rank(const std::string& type) {
  static const char* order[] = {"discrete", "integrated", "virtual", "cpu", "other"};
  for (int i = 0; i < 5; ++i)
    if (type == order[i]) return i;
  return 5;
}

bool has_extension(VkPhysicalDevice dev, const char* name) {
  std::uint32_t n = 0;
  vkEnumerateDeviceExtensionProperties(dev, nullptr, &n, nullptr);
  std::vector<VkExtensionProperties> exts(n);
  vkEnumerateDeviceExtensionProperties(dev, nullptr, &n, exts.data());
  for (const auto& e : exts)
    if (std::strcmp(e.extensionName, name) == 0) return true;
  return false;
}

std::optional<std::uint32_t> compute_queue_family(VkPhysicalDevice dev) {
  std::uint32_t n = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(dev, &n, nullptr);
  std::vector<VkQueueFamilyProperties> families(n);
  vkGetPhysicalDeviceQueueFamilyProperties(dev, &n, families.data());
  // Prefer a compute queue that also does graphics: that is the "universal" queue on every
  // driver, and the one with timestamp support on some.
  std::optional<std::uint32_t> any;
  for (std::uint32_t i = 0; i < n; ++i) {
    if (!(families[i].queueFlags & VK_QUEUE_COMPUTE_BIT)) continue;
    if (families[i].queueFlags & VK_QUEUE_GRAPHICS_BIT) return i;
    if (!any) any = i;
  }
  return any;
}

std::string version_string(std::uint32_t v) {
  return std::to_string(VK_API_VERSION_MAJOR(v)) + "." + std::to_string(VK_API_VERSION_MINOR(v)) +
         "." + std::to_string(VK_API_VERSION_PATCH(v));
}

}  // namespace

std::shared_ptr<Context> Context::create(const ContextOptions& options) {
  std::shared_ptr<Context> ctx(new Context());
  ctx->fence_timeout_ = options.fence_timeout;
  bool validation = options.validation.value_or(env_flag("FUSION_VK_VALIDATION"));
  ctx->create_instance(validation);
  std::optional<std::string> selection = options.device;
  if (!selection) {
    if (const char* env = std::getenv("FUSION_VK_DEVICE"); env && *env) selection = env;
  }
  ctx->choose_device(selection);
  ctx->create_device();
  ctx->check_validation();
  return ctx;
}

Context::~Context() {
  if (device_) {
    vkDeviceWaitIdle(device_);
    vkDestroyDevice(device_, nullptr);
  }
  if (messenger_) {
    auto destroy = reinterpret_cast<PFN_vkDestroyDebugUtilsMessengerEXT>(
        vkGetInstanceProcAddr(instance_, "vkDestroyDebugUtilsMessengerEXT"));
    if (destroy) destroy(instance_, messenger_, nullptr);
  }
  if (instance_) vkDestroyInstance(instance_, nullptr);
}

VKAPI_ATTR VkBool32 VKAPI_CALL Context::on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                   VkDebugUtilsMessageTypeFlagsEXT,
                                                   const VkDebugUtilsMessengerCallbackDataEXT* data,
                                                   void* user) {
  auto* self = static_cast<Context*>(user);
  std::string text =
      severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT ? "error: " : "warning: ";
  text += data && data->pMessage ? data->pMessage : "(no message)";
  std::lock_guard lock(self->messages_mutex_);
  self->messages_.push_back(std::move(text));
  return VK_FALSE;  // never abort the call: the runtime turns messages into exceptions itself
}

void Context::create_instance(bool validation) {
  std::uint32_t loader_version = VK_API_VERSION_1_0;
  auto enumerate_version = reinterpret_cast<PFN_vkEnumerateInstanceVersion>(
      vkGetInstanceProcAddr(nullptr, "vkEnumerateInstanceVersion"));
  if (enumerate_version) enumerate_version(&loader_version);
  if (loader_version < VK_API_VERSION_1_1)
    throw Error("the Vulkan loader supports only Vulkan " + version_string(loader_version) +
                "; fusiond needs 1.1 (install libvulkan1 from Debian 12 or newer)");

  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "fusiond";
  app.pEngineName = "fusiond";
  app.apiVersion = std::min<std::uint32_t>(loader_version, VK_API_VERSION_1_3);

  std::vector<const char*> layers;
  std::vector<const char*> extensions;
  VkDebugUtilsMessengerCreateInfoEXT messenger_info{
      VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT};
  messenger_info.messageSeverity = VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT |
                                   VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
  messenger_info.messageType = VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT |
                               VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT |
                               VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT;
  messenger_info.pfnUserCallback = &Context::on_message;
  messenger_info.pUserData = this;
  VkValidationFeatureEnableEXT enables[] = {
      VK_VALIDATION_FEATURE_ENABLE_SYNCHRONIZATION_VALIDATION_EXT};
  VkValidationFeaturesEXT features{VK_STRUCTURE_TYPE_VALIDATION_FEATURES_EXT};
  features.enabledValidationFeatureCount = 1;
  features.pEnabledValidationFeatures = enables;
  features.pNext = &messenger_info;

  if (validation) {
    std::uint32_t n = 0;
    vkEnumerateInstanceLayerProperties(&n, nullptr);
    std::vector<VkLayerProperties> available(n);
    vkEnumerateInstanceLayerProperties(&n, available.data());
    bool found = std::any_of(available.begin(), available.end(), [](const auto& l) {
      return std::strcmp(l.layerName, kValidationLayer) == 0;
    });
    if (!found)
      throw Error(std::string("FUSION_VK_VALIDATION is set but the ") + kValidationLayer +
                  " layer is not installed (apt-get install vulkan-validationlayers)");
    layers.push_back(kValidationLayer);
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
    extensions.push_back(VK_EXT_VALIDATION_FEATURES_EXTENSION_NAME);
  }

  VkInstanceCreateInfo info{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  info.pApplicationInfo = &app;
  info.enabledLayerCount = static_cast<std::uint32_t>(layers.size());
  info.ppEnabledLayerNames = layers.data();
  info.enabledExtensionCount = static_cast<std::uint32_t>(extensions.size());
  info.ppEnabledExtensionNames = extensions.data();
  if (validation) info.pNext = &features;

  VkResult r = vkCreateInstance(&info, nullptr, &instance_);
  if (r == VK_ERROR_INCOMPATIBLE_DRIVER)
    throw Error(
        "no Vulkan driver found: install mesa-vulkan-drivers (lavapipe, the CPU driver) or your "
        "GPU's Vulkan driver",
        r, "vkCreateInstance");
  check(r, "vkCreateInstance");
  validation_ = validation;

  if (validation) {
    auto create = reinterpret_cast<PFN_vkCreateDebugUtilsMessengerEXT>(
        vkGetInstanceProcAddr(instance_, "vkCreateDebugUtilsMessengerEXT"));
    if (!create) throw Error("the validation layer does not provide VK_EXT_debug_utils");
    FUSION_VK(create(instance_, &messenger_info, nullptr, &messenger_));
  }
}

void Context::choose_device(const std::optional<std::string>& selection) {
  std::uint32_t n = 0;
  VkResult r = vkEnumeratePhysicalDevices(instance_, &n, nullptr);
  if (r == VK_ERROR_INITIALIZATION_FAILED || (r == VK_SUCCESS && n == 0))
    throw Error(
        "no Vulkan device found: install mesa-vulkan-drivers (lavapipe, the CPU driver) or your "
        "GPU's Vulkan driver",
        r == VK_SUCCESS ? VK_ERROR_INCOMPATIBLE_DRIVER : r, "vkEnumeratePhysicalDevices");
  check(r, "vkEnumeratePhysicalDevices");
  physicals_.resize(n);
  FUSION_VK(vkEnumeratePhysicalDevices(instance_, &n, physicals_.data()));

  for (std::uint32_t i = 0; i < n; ++i) {
    VkPhysicalDeviceProperties2 props{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
    VkPhysicalDeviceDriverProperties driver{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
    VkPhysicalDeviceProperties basic;
    vkGetPhysicalDeviceProperties(physicals_[i], &basic);
    bool driver_props = basic.apiVersion >= VK_API_VERSION_1_2 ||
                        has_extension(physicals_[i], VK_KHR_DRIVER_PROPERTIES_EXTENSION_NAME);
    if (driver_props) props.pNext = &driver;
    vkGetPhysicalDeviceProperties2(physicals_[i], &props);

    DeviceInfo d;
    d.index = i;
    d.name = props.properties.deviceName;
    d.type = type_name(props.properties.deviceType);
    d.api_version = props.properties.apiVersion;
    d.vendor_id = props.properties.vendorID;
    d.device_id = props.properties.deviceID;
    if (driver_props) {
      d.driver_name = driver.driverName;
      d.driver_info = driver.driverInfo;
    }
    if (d.api_version < VK_API_VERSION_1_1)
      d.why_unusable = "Vulkan " + version_string(d.api_version) + " < 1.1";
    else if (!compute_queue_family(physicals_[i]))
      d.why_unusable = "no compute queue";
    d.usable = d.why_unusable.empty();
    devices_.push_back(std::move(d));
  }

  auto list = [&] {
    std::ostringstream s;
    for (const auto& d : devices_)
      s << "\n  [" << d.index << "] " << d.name << " (" << d.type << ")"
        << (d.usable ? "" : " unusable: " + d.why_unusable);
    return s.str();
  };

  std::optional<std::size_t> pick;
  if (selection) {
    const std::string& sel = *selection;
    bool numeric = !sel.empty() && std::all_of(sel.begin(), sel.end(), ::isdigit);
    for (const auto& d : devices_) {
      bool match = numeric ? std::to_string(d.index) == sel
                           : lower(d.name).find(lower(sel)) != std::string::npos;
      if (match) {
        pick = d.index;
        break;
      }
    }
    if (!pick)
      throw Error("FUSION_VK_DEVICE='" + sel +
                  "' matches no Vulkan device; the devices are:" + list());
    if (!devices_[*pick].usable)
      throw Error("the selected Vulkan device '" + devices_[*pick].name +
                  "' cannot be used: " + devices_[*pick].why_unusable);
  } else {
    for (const auto& d : devices_) {
      if (!d.usable) continue;
      if (!pick || type_rank(d.type) < type_rank(devices_[*pick].type)) pick = d.index;
    }
    if (!pick) throw Error("no usable Vulkan device (1.1 with a compute queue):" + list());
  }
  chosen_ = *pick;
  physical_ = physicals_[chosen_];
}

void Context::create_device() {
  queue_family_ = *compute_queue_family(physical_);

  VkPhysicalDeviceSubgroupProperties subgroup{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  VkPhysicalDeviceProperties2 props{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  VkPhysicalDeviceMaintenance3Properties maint3{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_MAINTENANCE_3_PROPERTIES};
  props.pNext = &subgroup;
  subgroup.pNext = &maint3;
  vkGetPhysicalDeviceProperties2(physical_, &props);
  const VkPhysicalDeviceLimits& l = props.properties.limits;

  vkGetPhysicalDeviceMemoryProperties(physical_, &memory_);
  for (std::uint32_t i = 0; i < memory_.memoryHeapCount; ++i)
    if (memory_.memoryHeaps[i].flags & VK_MEMORY_HEAP_DEVICE_LOCAL_BIT)
      limits_.device_local_heap_bytes =
          std::max<std::uint64_t>(limits_.device_local_heap_bytes, memory_.memoryHeaps[i].size);

  std::uint32_t nf = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(physical_, &nf, nullptr);
  std::vector<VkQueueFamilyProperties> families(nf);
  vkGetPhysicalDeviceQueueFamilyProperties(physical_, &nf, families.data());

  limits_.max_storage_buffer_range = l.maxStorageBufferRange;
  limits_.max_memory_allocation_size = maint3.maxMemoryAllocationSize;
  for (int i = 0; i < 3; ++i) {
    limits_.max_workgroup_count[i] = l.maxComputeWorkGroupCount[i];
    limits_.max_workgroup_size[i] = l.maxComputeWorkGroupSize[i];
  }
  limits_.max_workgroup_invocations = l.maxComputeWorkGroupInvocations;
  limits_.max_shared_memory_bytes = l.maxComputeSharedMemorySize;
  limits_.max_push_constants_bytes = l.maxPushConstantsSize;
  limits_.max_storage_buffers_per_stage = l.maxPerStageDescriptorStorageBuffers;
  limits_.subgroup_size = subgroup.subgroupSize;
  limits_.timestamp_valid_bits = families[queue_family_].timestampValidBits;
  limits_.timestamps = limits_.timestamp_valid_bits > 0;  // this queue family can write them
  limits_.timestamp_period_ns = l.timestampPeriod;
  features_.subgroup_arithmetic =
      (subgroup.supportedOperations & VK_SUBGROUP_FEATURE_ARITHMETIC_BIT) &&
      (subgroup.supportedStages & VK_SHADER_STAGE_COMPUTE_BIT);

  // Optional features: query, then enable what the device has. Buffer device addresses (core in
  // 1.2, VK_KHR_buffer_device_address before) let a TSDF volume exceed one binding's range.
  const bool bda_core = info().api_version >= VK_API_VERSION_1_2;
  const bool bda_ext =
      !bda_core && has_extension(physical_, VK_KHR_BUFFER_DEVICE_ADDRESS_EXTENSION_NAME);
  VkPhysicalDeviceBufferDeviceAddressFeatures bda{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_BUFFER_DEVICE_ADDRESS_FEATURES};
  VkPhysicalDevice16BitStorageFeatures storage16{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_16BIT_STORAGE_FEATURES};
  if (bda_core || bda_ext) storage16.pNext = &bda;
  // 64-bit buffer atomics (core in 1.2, VK_KHR_shader_atomic_int64 before): the hashed volume
  // claims its table's 64-bit keys with compare-and-swap.
  const bool atomic64_ext =
      !bda_core && has_extension(physical_, VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME);
  VkPhysicalDeviceShaderAtomicInt64Features atomic64{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_INT64_FEATURES};
  const bool query_atomic64 = bda_core || atomic64_ext;
  if (query_atomic64) {
    atomic64.pNext = storage16.pNext;
    storage16.pNext = &atomic64;
  }
  VkPhysicalDeviceFeatures2 supported{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
  supported.pNext = &storage16;
  vkGetPhysicalDeviceFeatures2(physical_, &supported);
  features_.shader_float64 = supported.features.shaderFloat64;
  features_.shader_int64 = supported.features.shaderInt64;
  features_.shader_int16 = supported.features.shaderInt16;
  features_.storage_buffer_16bit = storage16.storageBuffer16BitAccess;
  features_.buffer_device_address = (bda_core || bda_ext) && bda.bufferDeviceAddress;
  features_.shader_atomic_float =
      has_extension(physical_, VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME);
  features_.shader_buffer_int64_atomics =
      query_atomic64 && supported.features.shaderInt64 && atomic64.shaderBufferInt64Atomics;

  VkPhysicalDeviceBufferDeviceAddressFeatures enable_bda{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_BUFFER_DEVICE_ADDRESS_FEATURES};
  enable_bda.bufferDeviceAddress = features_.buffer_device_address;
  VkPhysicalDevice16BitStorageFeatures enable16{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_16BIT_STORAGE_FEATURES};
  enable16.storageBuffer16BitAccess = storage16.storageBuffer16BitAccess;
  if (features_.buffer_device_address) enable16.pNext = &enable_bda;
  VkPhysicalDeviceShaderAtomicInt64Features enable_atomic64{
      VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_INT64_FEATURES};
  enable_atomic64.shaderBufferInt64Atomics = features_.shader_buffer_int64_atomics;
  if (features_.shader_buffer_int64_atomics) {
    enable_atomic64.pNext = enable16.pNext;
    enable16.pNext = &enable_atomic64;
  }
  VkPhysicalDeviceFeatures2 enabled{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
  enabled.pNext = &enable16;
  enabled.features.shaderFloat64 = supported.features.shaderFloat64;
  enabled.features.shaderInt64 = supported.features.shaderInt64;
  enabled.features.shaderInt16 = supported.features.shaderInt16;
  std::vector<const char*> device_extensions;
  if (bda_ext && features_.buffer_device_address)
    device_extensions.push_back(VK_KHR_BUFFER_DEVICE_ADDRESS_EXTENSION_NAME);
  if (atomic64_ext && features_.shader_buffer_int64_atomics)
    device_extensions.push_back(VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME);

  float priority = 1.0f;
  VkDeviceQueueCreateInfo queue{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  queue.queueFamilyIndex = queue_family_;
  queue.queueCount = 1;
  queue.pQueuePriorities = &priority;

  VkDeviceCreateInfo info{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  info.pNext = &enabled;
  info.queueCreateInfoCount = 1;
  info.pQueueCreateInfos = &queue;
  info.enabledExtensionCount = static_cast<std::uint32_t>(device_extensions.size());
  info.ppEnabledExtensionNames = device_extensions.data();
  FUSION_VK(vkCreateDevice(physical_, &info, nullptr, &device_));
  vkGetDeviceQueue(device_, queue_family_, 0, &queue_);
}

void Context::submit(const VkSubmitInfo& submit, VkFence fence) {
  {
    std::lock_guard lock(queue_mutex_);
    FUSION_VK(vkQueueSubmit(queue_, 1, &submit, fence));
  }
}

void Context::check_validation() {
  if (!validation_) return;
  std::vector<std::string> messages = take_validation_messages();
  if (messages.empty()) return;
  std::string text =
      "Vulkan validation reported " + std::to_string(messages.size()) + " message(s):";
  for (const auto& m : messages) text += "\n  " + m;
  throw ValidationError(text, VK_ERROR_VALIDATION_FAILED_EXT);
}

std::vector<std::string> Context::take_validation_messages() {
  std::lock_guard lock(messages_mutex_);
  return std::exchange(messages_, {});
}

}  // namespace fusion::gpu
