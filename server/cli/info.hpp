#pragma once
// `fusion info`: which Vulkan device fusiond would use, and every device the loader sees.

#include <memory>

#include <nlohmann/json.hpp>

#include "gpu/vk/context.hpp"

namespace fusion::cli {

/// The context's chosen device, its limits and features, and all devices, as JSON.
nlohmann::json device_report(const gpu::Context& ctx);

int run_info(int argc, char** argv);

}  // namespace fusion::cli
