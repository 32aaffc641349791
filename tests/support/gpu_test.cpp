#include "tests/support/gpu_test.hpp"

#include <iostream>

namespace fusion::test {

std::shared_ptr<gpu::Context> context() {
  static std::shared_ptr<gpu::Context> ctx = [] {
    auto c = gpu::Context::create();
    std::cerr << "[fusion] device: " << c->info().name << " (" << c->info().type
              << "), validation: " << (c->validation_enabled() ? "on" : "off") << "\n";
    return c;
  }();
  return ctx;
}

}  // namespace fusion::test
