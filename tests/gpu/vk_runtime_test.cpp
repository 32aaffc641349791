// The Vulkan runtime: buffers, kernels (push and specialization constants), chained dispatches
// and their barriers, dispatch splitting, timestamps, and the errors it promises.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <numeric>
#include <string>
#include <thread>
#include <vector>

#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"
#include "shaders/registry.hpp"
#include "tests/support/gpu_test.hpp"

namespace fusion::gpu {
namespace {

using test::GpuTest;

struct CountPush {
  std::uint32_t count;
};
struct FillPush {
  std::uint32_t count;
  std::uint32_t add;
};

Kernel test_kernel(const std::shared_ptr<Context>& ctx, const char* name, std::uint32_t push,
                   std::vector<SpecConstant> spec = {}) {
  auto code = test_shaders::find(name);
  if (code.empty()) throw std::runtime_error(std::string("no test shader ") + name);
  return Kernel(ctx, code, name, push, std::move(spec));
}

std::vector<std::uint8_t> pattern(std::size_t n) {
  std::vector<std::uint8_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = std::uint8_t((i * 131 + 7) ^ (i >> 8));
  return v;
}

class BufferRoundTrip : public GpuTest, public ::testing::WithParamInterface<std::uint64_t> {};

TEST_P(BufferRoundTrip, DeviceLocalAndHostVisibleKeepEveryByte) {
  const std::uint64_t n = GetParam();
  const auto data = pattern(n);
  for (Memory memory : {Memory::DeviceLocal, Memory::HostVisible}) {
    Buffer b(ctx, n, memory, "round trip");
    b.upload(data);
    EXPECT_EQ(b.download<std::uint8_t>(), data) << "size " << n;
  }
}

INSTANTIATE_TEST_SUITE_P(OddSizes, BufferRoundTrip,
                         ::testing::Values(1, 3, 5, 7, 4097, (1u << 20) + 3));

TEST_F(GpuTest, PartialUploadAndDownloadAtOddOffsets) {
  Buffer b(ctx, 1001, Memory::DeviceLocal, "partial");
  std::vector<std::uint8_t> zeros(1001, 0);
  b.upload(zeros);
  const auto part = pattern(13);
  b.upload(part, 501);
  std::vector<std::uint8_t> back(13);
  b.download(std::span<std::uint8_t>(back), 501);
  EXPECT_EQ(back, part);
  auto all = b.download<std::uint8_t>();
  EXPECT_EQ(all[500], 0);
  EXPECT_EQ(all[514], 0);
  EXPECT_THROW(b.upload(part, 990), Error);  // 990 + 13 > 1001
}

TEST_F(GpuTest, MovedBufferKeepsItsContents) {
  std::vector<std::uint32_t> v = {1, 2, 3, 4};
  Buffer a = Buffer::from<std::uint32_t>(ctx, v, "moved");
  Buffer b = std::move(a);
  EXPECT_EQ(b.download<std::uint32_t>(), v);
  EXPECT_EQ(a.handle(), VK_NULL_HANDLE);
}

TEST_F(GpuTest, DispatchWithPushAndSpecializationConstants) {
  const std::uint32_t n = 1000;  // not a multiple of the workgroup size
  Kernel k = test_kernel(ctx, "fill_pattern", sizeof(FillPush),
                         {SpecConstant::u32(0, 3), SpecConstant::f32(1, 0.5f)});
  EXPECT_EQ(k.local_size()[0], 64u);
  EXPECT_EQ(k.interface().bindings, (std::vector<std::uint32_t>{0, 1}));
  Buffer u(ctx, (n + 1) * 4, Memory::DeviceLocal, "u");
  Buffer f(ctx, n * 4, Memory::HostVisible, "f");
  Sequence seq(ctx);
  seq.fill(u, 0xDEADBEEF);
  seq.dispatch(k, {&u, &f}, FillPush{n, 7}, groups_for(k, n), "fill");
  seq.submit();
  auto us = u.download<std::uint32_t>();
  auto fs = f.download<float>();
  for (std::uint32_t i = 0; i < n; ++i) {
    ASSERT_EQ(us[i], i * 3 + 7) << i;
    ASSERT_EQ(fs[i], float(i) * 0.5f) << i;
  }
  EXPECT_EQ(us[n], 0xDEADBEEFu) << "the bounds check in the shader held";
  ASSERT_EQ(seq.timings().size(), ctx->limits().timestamps ? 1u : 0u);
  if (ctx->limits().timestamps) {
    EXPECT_GE(seq.ms("fill"), 0.0);
  }
}

TEST_F(GpuTest, DefaultSpecializationConstantsApplyWhenNoneGiven) {
  const std::uint32_t n = 64;
  Kernel k = test_kernel(ctx, "fill_pattern", sizeof(FillPush));
  Buffer u(ctx, n * 4), f(ctx, n * 4);
  Sequence seq(ctx);
  seq.dispatch(k, {&u, &f}, FillPush{n, 0}, groups_for(k, n));
  seq.submit();
  auto us = u.download<std::uint32_t>();
  EXPECT_EQ(us[10], 10u);
}

TEST_F(GpuTest, ChainedDispatchesSeeEachOthersWrites) {
  const std::uint32_t n = 4099;
  Kernel add = test_kernel(ctx, "add_one", sizeof(CountPush));
  Kernel sum = test_kernel(ctx, "sum_pair", sizeof(CountPush));
  std::vector<std::uint32_t> init(n);
  std::iota(init.begin(), init.end(), 0u);
  Buffer a = Buffer::from<std::uint32_t>(ctx, init, "a");
  Buffer b(ctx, n * 4, Memory::DeviceLocal, "b");
  Buffer c(ctx, n * 4, Memory::DeviceLocal, "c");
  Sequence seq(ctx);
  seq.copy(a, b, n * 4);  // b = i
  for (int r = 0; r < 5; ++r) seq.dispatch(add, {&a}, CountPush{n}, groups_for(add, n), "add");
  seq.dispatch(sum, {&a, &b, &c}, CountPush{n}, groups_for(sum, n), "sum");  // c = 2i + 5
  seq.copy(c, b, n * 4);                                                     // b = c
  seq.dispatch(add, {&b}, CountPush{n}, groups_for(add, n), "add");          // b = 2i + 6
  seq.submit();
  auto out = b.download<std::uint32_t>();
  for (std::uint32_t i = 0; i < n; ++i) ASSERT_EQ(out[i], 2 * i + 6) << i;
  if (ctx->limits().timestamps) {
    EXPECT_EQ(seq.timings().size(), 7u);
    EXPECT_GT(seq.ms("add"), 0.0);
  }
  // The sequence records again after a submit.
  seq.dispatch(add, {&b}, CountPush{n}, groups_for(add, n));
  seq.submit();
  EXPECT_EQ(b.download<std::uint32_t>()[1], 9u);
}

TEST_F(GpuTest, SequencesOnSeveralThreadsShareTheQueue) {
  // The server submits from several threads; each owns its Sequence, the context locks the queue.
  const std::uint32_t n = 1024;
  const int threads = 4, rounds = 25;
  Kernel add = test_kernel(ctx, "add_one", sizeof(CountPush));
  std::vector<std::uint32_t> result(threads, 0);
  std::vector<std::string> errors(threads);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&, t] {
      try {
        Buffer a(ctx, n * 4, Memory::DeviceLocal, "thread");
        Sequence seq(ctx);
        seq.fill(a, std::uint32_t(t * 1000));
        seq.submit();
        for (int r = 0; r < rounds; ++r) {
          seq.dispatch(add, {&a}, CountPush{n}, groups_for(add, n));
          seq.submit();
        }
        result[t] = a.download<std::uint32_t>()[n - 1];
      } catch (const std::exception& e) {
        errors[t] = e.what();
      }
    });
  }
  for (auto& th : pool) th.join();
  for (int t = 0; t < threads; ++t) {
    EXPECT_EQ(errors[t], "") << "thread " << t;
    EXPECT_EQ(result[t], std::uint32_t(t * 1000 + rounds)) << "thread " << t;
  }
}

TEST_F(GpuTest, ValidationCatchesAMissingBarrier) {
  if (!ctx->validation_enabled()) GTEST_SKIP() << "needs FUSION_VK_VALIDATION=1";
  const std::uint32_t n = 256;
  Kernel add = test_kernel(ctx, "add_one", sizeof(CountPush));
  Buffer a(ctx, n * 4, Memory::DeviceLocal, "hazard");
  Buffer b(ctx, n * 4, Memory::DeviceLocal, "copy");
  Sequence seq(ctx);
  seq.set_auto_barriers(false);
  // A kernel writes `a`, then a copy reads it with no barrier between them. (The Debian 12
  // layer, 1.3.239, does not report a dispatch-after-dispatch hazard, so a transfer is used.)
  seq.dispatch(add, {&a}, CountPush{n}, groups_for(add, n));
  seq.copy(a, b, n * 4);
  try {
    seq.submit();
    FAIL() << "an unordered write and read of one buffer were not reported";
  } catch (const ValidationError& e) {
    EXPECT_NE(std::string(e.what()).find("HAZARD"), std::string::npos) << e.what();
  }
}

TEST_F(GpuTest, DispatchesBeyondTheGroupCountLimitAreSplit) {
  const std::uint32_t gx = 70000, gy = 2;  // lavapipe and most GPUs allow 65535 per dimension
  ASSERT_LT(ctx->limits().max_workgroup_count[0], gx) << "this device needs no split";
  Kernel k = test_kernel(ctx, "group_index", 0);
  Buffer hits(ctx, std::uint64_t(gx) * gy * 4, Memory::DeviceLocal, "hits");
  Sequence seq(ctx);
  seq.fill(hits, 0);
  seq.dispatch(k, {&hits}, Groups{gx, gy, 1});
  seq.submit();
  auto h = hits.download<std::uint32_t>();
  for (std::uint32_t y = 0; y < gy; ++y)
    for (std::uint32_t x = 0; x < gx; ++x) ASSERT_EQ(h[y * gx + x], x + 1) << x << "," << y;
}

TEST(ContextTest, ATimedOutSubmissionIsAnErrorAndNothingIsFreedUnderTheGpu) {
  ContextOptions o;
  o.fence_timeout = std::chrono::milliseconds(1);
  auto ctx = Context::create(o);
  Kernel k = test_kernel(ctx, "group_index", 0);
  Sequence seq(ctx);
  {
    // 280,000 workgroups: far more than 1 ms of work, on lavapipe and on a GPU alike.
    Buffer hits(ctx, std::uint64_t(70000) * 4 * 4, Memory::DeviceLocal, "hits");
    seq.dispatch(k, {&hits}, Groups{70000, 4, 1});
    try {
      seq.submit();
    } catch (const Error& e) {
      // A device fast enough finishes in time; otherwise the error says what happened.
      EXPECT_EQ(e.result(), VK_TIMEOUT) << e.what();
    }
  }  // `hits` is freed here: only safe because the timed-out work was waited for
  // The sequence records and runs again (a tiny job may itself exceed 1 ms: that is an error,
  // not a crash or a validation message).
  Buffer small(ctx, 64, Memory::HostVisible, "small");
  seq.fill(small, 7);
  try {
    seq.submit();
    EXPECT_EQ(small.download<std::uint32_t>()[3], 7u);
  } catch (const Error& e) {
    EXPECT_EQ(e.result(), VK_TIMEOUT) << e.what();
  }
  EXPECT_TRUE(ctx->take_validation_messages().empty());
}

TEST_F(GpuTest, AddressedBuffersPastTheBindingRangeRoundTrip) {
  if (!ctx->features().buffer_device_address) GTEST_SKIP() << "no buffer device addresses";
  const std::uint64_t n = ctx->limits().max_storage_buffer_range + 4096;
  if (n > ctx->limits().max_memory_allocation_size) GTEST_SKIP() << "allocation limit";
  Buffer big(ctx, n, Memory::DeviceLocal, "big volume", Buffer::Use::Addressed);
  EXPECT_NE(big.device_address(), 0u);
  std::vector<std::uint8_t> tail = pattern(4096);
  big.upload(tail, n - 4096);
  std::vector<std::uint8_t> all(n);
  big.download(std::span<std::uint8_t>(all));  // staging past the binding range
  EXPECT_TRUE(std::equal(tail.begin(), tail.end(), all.end() - 4096));
  Kernel add = test_kernel(ctx, "add_one", sizeof(CountPush));
  Sequence seq(ctx);
  EXPECT_THROW(seq.dispatch(add, {&big}, CountPush{1}, Groups{1}), Error);  // too big to bind
}

TEST_F(GpuTest, MissingBindingIsAnErrorNamingIt) {
  Kernel sum = test_kernel(ctx, "sum_pair", sizeof(CountPush));
  Buffer a(ctx, 64), b(ctx, 64);
  Sequence seq(ctx);
  try {
    seq.dispatch(sum, {&a, &b}, CountPush{16}, Groups{1});
    FAIL() << "dispatch with a binding missing was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("binding 2 is missing"), std::string::npos) << e.what();
  }
  EXPECT_THROW(seq.dispatch(sum, {&a, nullptr, &b}, CountPush{16}, Groups{1}), Error);
}

TEST_F(GpuTest, WrongPushConstantSizeIsAnError) {
  Kernel sum = test_kernel(ctx, "sum_pair", sizeof(CountPush));
  Buffer a(ctx, 64), b(ctx, 64), c(ctx, 64);
  Sequence seq(ctx);
  EXPECT_THROW(seq.dispatch(sum, {&a, &b, &c}, FillPush{1, 2}, Groups{1}), Error);
  EXPECT_THROW(test_kernel(ctx, "sum_pair", 0), Error);     // shader declares push constants
  EXPECT_THROW(test_kernel(ctx, "group_index", 8), Error);  // shader declares none
  EXPECT_THROW(test_kernel(ctx, "sum_pair", 132), Error);   // over the 128-byte limit
}

TEST_F(GpuTest, OverLimitAllocationsAreRefusedBeforeAllocating) {
  const DeviceLimits& lim = ctx->limits();
  try {
    Buffer big(ctx, lim.max_storage_buffer_range + 4, Memory::DeviceLocal, "volume");
    FAIL() << "a buffer past maxStorageBufferRange was created";
  } catch (const Error& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find("maxStorageBufferRange"), std::string::npos) << msg;
    EXPECT_NE(msg.find("volume"), std::string::npos) << msg;
  }
  EXPECT_THROW(Buffer(ctx, 0), Error);
}

TEST_F(GpuTest, UnknownShaderIsAnError) {
  EXPECT_THROW(Kernel(ctx, "no_such_shader"), Error);
  std::vector<std::uint32_t> garbage = {1, 2, 3, 4, 5, 6};
  EXPECT_THROW(Kernel(ctx, garbage, "garbage"), Error);
}

TEST_F(GpuTest, ProductShadersAreEmbedded) {
  auto names = shaders::names();
  for (const char* want :
       {"depth_to_meters", "bilateral", "pyramid_down", "vertex_map", "normal_map"})
    EXPECT_NE(std::find(names.begin(), names.end(), want), names.end()) << want;
  EXPECT_EQ(shaders::find("bilateral")[0], 0x07230203u);  // SPIR-V magic
}

TEST(ContextTest, DeviceSelectionByIndexNameAndErrors) {
  auto by_index = Context::create({.device = "0"});
  EXPECT_EQ(by_index->info().index, 0u);
  const std::string name = by_index->info().name;
  auto by_name = Context::create({.device = name.substr(0, 4)});
  EXPECT_EQ(by_name->info().name, name);
  try {
    Context::create({.device = "no-such-gpu-anywhere"});
    FAIL() << "a selection matching nothing was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos)
        << "the error lists the devices: " << e.what();
  }
  EXPECT_THROW(Context::create({.device = "99"}), Error);
}

TEST(ContextTest, PrefersRealGpusOverLavapipe) {
  auto ctx = test::context();
  for (const DeviceInfo& d : ctx->devices())
    if (d.usable && (d.type == "discrete" || d.type == "integrated")) {
      EXPECT_NE(ctx->info().type, "cpu") << "chose lavapipe although " << d.name << " is usable";
    }
  EXPECT_FALSE(ctx->devices().empty());
}

TEST(ContextTest, ResourcesKeepTheirContextAlive) {
  std::unique_ptr<Buffer> b;
  {
    auto ctx = Context::create();
    b = std::make_unique<Buffer>(ctx, 16, Memory::DeviceLocal, "outlives");
  }
  std::vector<std::uint32_t> v = {1, 2, 3, 4};
  b->upload(v);
  EXPECT_EQ(b->download<std::uint32_t>(), v);
}

}  // namespace
}  // namespace fusion::gpu
