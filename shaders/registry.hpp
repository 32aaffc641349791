#pragma once
// The compute shaders compiled at build time (cmake/Shaders.cmake), looked up by the .comp file's
// base name: find("bilateral") is shaders/bilateral.comp as SPIR-V words.

#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace fusion::shaders {

/// SPIR-V of shaders/<name>.comp; empty when no such shader was built.
std::span<const std::uint32_t> find(std::string_view name);

/// Names of every embedded shader, in build order.
std::vector<std::string_view> names();

}  // namespace fusion::shaders
