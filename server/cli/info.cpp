#include "server/cli/info.hpp"

#include <iostream>
#include <string>

namespace fusion::cli {
namespace {

std::string version(std::uint32_t v) {
  return std::to_string(VK_API_VERSION_MAJOR(v)) + "." + std::to_string(VK_API_VERSION_MINOR(v)) +
         "." + std::to_string(VK_API_VERSION_PATCH(v));
}

nlohmann::json device_json(const gpu::DeviceInfo& d) {
  nlohmann::json j = {{"index", d.index},
                      {"name", d.name},
                      {"type", d.type},
                      {"driver", d.driver_name},
                      {"driver_info", d.driver_info},
                      {"vulkan", version(d.api_version)},
                      {"vendor_id", d.vendor_id},
                      {"device_id", d.device_id},
                      {"usable", d.usable}};
  if (!d.usable) j["why_unusable"] = d.why_unusable;
  return j;
}

}  // namespace

nlohmann::json device_report(const gpu::Context& ctx) {
  const gpu::DeviceLimits& l = ctx.limits();
  const gpu::DeviceFeatures& f = ctx.features();
  nlohmann::json device = device_json(ctx.info());
  device["software"] = ctx.info().type == "cpu";
  device["limits"] = {{"max_storage_buffer_range", l.max_storage_buffer_range},
                      {"max_memory_allocation_size", l.max_memory_allocation_size},
                      {"device_local_heap_bytes", l.device_local_heap_bytes},
                      {"max_workgroup_count", l.max_workgroup_count},
                      {"max_workgroup_size", l.max_workgroup_size},
                      {"max_workgroup_invocations", l.max_workgroup_invocations},
                      {"max_shared_memory_bytes", l.max_shared_memory_bytes},
                      {"max_push_constants_bytes", l.max_push_constants_bytes},
                      {"max_storage_buffers_per_stage", l.max_storage_buffers_per_stage},
                      {"subgroup_size", l.subgroup_size},
                      {"timestamps", l.timestamps},
                      {"timestamp_period_ns", l.timestamp_period_ns}};
  device["features"] = {{"shader_float64", f.shader_float64},
                        {"shader_int64", f.shader_int64},
                        {"shader_int16", f.shader_int16},
                        {"storage_buffer_16bit", f.storage_buffer_16bit},
                        {"subgroup_arithmetic", f.subgroup_arithmetic},
                        {"buffer_device_address", f.buffer_device_address},
                        {"shader_atomic_float", f.shader_atomic_float},
                        {"shader_buffer_int64_atomics", f.shader_buffer_int64_atomics}};
  nlohmann::json all = nlohmann::json::array();
  for (const auto& d : ctx.devices()) all.push_back(device_json(d));
  return {{"device", device}, {"validation", ctx.validation_enabled()}, {"devices", all}};
}

int run_info(int argc, char** argv) {
  for (int i = 2; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << "usage: fusion info\n"
                   "Prints the Vulkan device fusiond uses (FUSION_VK_DEVICE=<index|name> picks "
                   "one; FUSION_VK_VALIDATION=1 turns on validation) as JSON.\n";
      return 0;
    }
    std::cerr << "fusion info: unknown argument '" << a << "'\n";
    return 2;
  }
  auto ctx = gpu::Context::create();
  std::cout << device_report(*ctx).dump(2) << "\n";
  return 0;
}

}  // namespace fusion::cli
