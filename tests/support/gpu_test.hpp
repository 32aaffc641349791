#pragma once
// Shared set-up of the GPU tests: one Vulkan context per test process (validation on when
// FUSION_VK_VALIDATION=1, as CTest sets it), and a fixture that fails a test on any validation
// message its GPU work produced.

#include <gtest/gtest.h>

#include <cstdint>
#include <memory>
#include <span>
#include <string_view>

#include "gpu/vk/context.hpp"

namespace fusion::test_shaders {
std::span<const std::uint32_t> find(std::string_view name);
}

namespace fusion::test {

/// The process-wide test context.
std::shared_ptr<gpu::Context> context();

class GpuTest : public ::testing::Test {
 protected:
  void SetUp() override { ctx = context(); }
  void TearDown() override {
    auto messages = ctx->take_validation_messages();
    for (const auto& m : messages) ADD_FAILURE() << "validation: " << m;
  }
  std::shared_ptr<gpu::Context> ctx;
};

}  // namespace fusion::test
