#pragma once
// Recording and submission. A Sequence records dispatches and copies into one command buffer,
// puts a memory barrier between consecutive commands (so each sees the previous one's writes),
// submits once and waits on a fence. Labelled commands get GPU timestamps, so every stage of a
// pipeline can report its milliseconds, on lavapipe too.
//
// A Sequence belongs to one thread (it owns its command and descriptor pools); the buffers and
// kernels it records must outlive submit().

#include <vulkan/vulkan.h>

#include <array>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "gpu/vk/buffer.hpp"
#include "gpu/vk/context.hpp"
#include "gpu/vk/kernel.hpp"

namespace fusion::gpu {

/// A number of workgroups in x, y, z.
struct Groups {
  std::uint32_t x = 1, y = 1, z = 1;
};

/// Workgroups needed to cover `threads` invocations with the kernel's local size.
Groups groups_for(const Kernel& kernel, std::uint32_t threads_x, std::uint32_t threads_y = 1,
                  std::uint32_t threads_z = 1);

/// The GPU time of one labelled command, from its timestamps.
struct Timing {
  std::string label;
  double ms = 0;
};

class Sequence {
 public:
  explicit Sequence(std::shared_ptr<Context> ctx);
  ~Sequence();
  Sequence(const Sequence&) = delete;
  Sequence& operator=(const Sequence&) = delete;

  /// Records `kernel` over `groups` with buffers bound at the kernel's bindings in order
  /// (buffers[i] goes to the i-th smallest binding number). Dispatches wider than the device's
  /// maxComputeWorkGroupCount are split into several with vkCmdDispatchBase, so
  /// gl_GlobalInvocationID stays what the shader expects.
  Sequence& dispatch(const Kernel& kernel, std::span<const Buffer* const> buffers,
                     std::span<const std::byte> push, Groups groups, std::string_view label = {});

  template <class Push>
  Sequence& dispatch(const Kernel& kernel, std::initializer_list<const Buffer*> buffers,
                     const Push& push, Groups groups, std::string_view label = {}) {
    return dispatch(kernel, std::span<const Buffer* const>(buffers.begin(), buffers.size()),
                    std::as_bytes(std::span<const Push>(&push, 1)), groups, label);
  }
  /// For kernels without push constants.
  Sequence& dispatch(const Kernel& kernel, std::initializer_list<const Buffer*> buffers,
                     Groups groups, std::string_view label = {}) {
    return dispatch(kernel, std::span<const Buffer* const>(buffers.begin(), buffers.size()), {},
                    groups, label);
  }

  Sequence& copy(const Buffer& src, Buffer& dst, std::uint64_t bytes, std::uint64_t src_offset = 0,
                 std::uint64_t dst_offset = 0, std::string_view label = {});
  /// Fills `bytes` (a multiple of 4, or the whole buffer) with a repeated 32-bit word.
  Sequence& fill(Buffer& dst, std::uint32_t word);

  /// Off only for tests that prove the validation layer catches a missing barrier.
  void set_auto_barriers(bool on) { auto_barriers_ = on; }

  /// Submits what was recorded, waits for it, and makes the results visible to the host.
  /// Afterwards the sequence is empty and can record again, also after an error: a submission
  /// that times out or fails is waited for (the device idles or reports loss) before the error
  /// is thrown, so the buffers it used may be freed.
  void submit();

  /// Drops what was recorded since the last submit() (after an error between recording and
  /// submitting, so the next submit() does not run stale commands).
  void discard() noexcept;

  /// Timings of the labelled commands of the last submit(), in recording order (empty where
  /// the device has no timestamps).
  const std::vector<Timing>& timings() const { return timings_; }
  /// Sum of the timings whose label is `label`.
  double ms(std::string_view label) const;

 private:
  void release() noexcept;
  void reset_recording() noexcept;
  void begin();
  void before_command();
  VkDescriptorSet allocate_set(const Kernel& kernel);
  std::uint32_t timestamp_pair(std::string_view label);

  std::shared_ptr<Context> ctx_;
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkCommandBuffer cmd_ = VK_NULL_HANDLE;
  VkFence fence_ = VK_NULL_HANDLE;
  VkQueryPool queries_ = VK_NULL_HANDLE;
  std::uint32_t query_capacity_ = 0;
  struct DescriptorPool {
    VkDescriptorPool pool;
    std::uint32_t sets_left;
    std::uint32_t descriptors_left;
  };
  std::vector<DescriptorPool> descriptor_pools_;
  std::vector<std::string> labels_;  // one per timestamp pair
  std::vector<Timing> timings_;
  bool recording_ = false;
  bool pending_ = false;  // a command was recorded since the last barrier
  bool auto_barriers_ = true;
  bool in_flight_ = false;  // submitted and not yet seen complete
};

}  // namespace fusion::gpu
