#pragma once
// The block-hashed TSDF volume (voxel hashing, as in Niessner et al. 2013 and InfiniTAM): only
// blocks of 8^3 voxels near observed surfaces exist. A GPU hash table maps block coordinates to
// slots of a block pool; each frame allocates the blocks its truncation band touches
// (hash_alloc.comp), the host gives new blocks their slots, and integration, raycasting and
// marching cubes visit allocated blocks only. The scene is unbounded (block coordinates reach
// +-2^20 blocks); optional bounds drop voxels outside a box.
//
// Memory follows the surface, under a budget: the pool grows up to `max_device_bytes`; past it,
// the blocks farthest from the camera that the frame does not touch are swapped to host memory
// and come back when a later frame touches them, and extraction visits swapped blocks in turns,
// so the mesh covers the whole scan. Only when `max_host_bytes` is spent too does integrate()
// throw VolumeBudgetError, naming the budget and the blocks needed. Nothing is dropped silently.

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <vector>

#include "gpu/fusion/block_table.hpp"
#include "gpu/fusion/volume.hpp"
#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"

namespace fusion::gpu {

struct HashedVolumeConfig {
  float voxel_size_m = 0.01f;
  float truncation_m = 0.04f;
  std::uint32_t max_weight = 128;
  float color_band_m = 0;    // colour fused where |sdf| < this; 0: truncation / 2
  float max_depth_m = 5.0f;  // deepest camera depth integrated
  /// Optional bounds (world, metres): voxels whose centre lies outside [min, max) are not fused.
  std::optional<std::array<float, 3>> bounds_min_m, bounds_max_m;
  /// Device memory for the block pool and the hash table; 0: half the device-local heap.
  std::uint64_t max_device_bytes = 0;
  /// Host memory for swapped-out blocks; 0: none may be swapped.
  std::uint64_t max_host_bytes = 4ull << 30;
  std::uint32_t initial_table_entries = 4096;  // a power of two (tests force collisions)
  std::uint32_t initial_pool_blocks = 256;     // 1 MiB; grows with the surface
};

/// The memory budget cannot hold what a frame or the mesh needs.
class VolumeBudgetError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One block as the host sees it (tests): its coordinates and voxels (x fastest).
struct BlockVoxels {
  BlockCoord coord{};
  std::array<Voxel, FUSION_BLOCK_VOXELS> voxels{};
};

class HashedVolume : public Volume {
 public:
  /// Throws gpu::Error when the device lacks buffer device addresses or 64-bit atomics, and
  /// std::invalid_argument on a bad configuration.
  HashedVolume(std::shared_ptr<Context> ctx, const HashedVolumeConfig& config);

  void integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                 const proto::Intrinsics& intrinsics, const proto::Pose& T_world_camera) override;
  void raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m, float far_m,
               RaycastOutputs outputs = {}) override;
  proto::MeshArrays extract_mesh() override;
  void reset() override;
  VolumeStats stats() const override;
  float voxel_size_m() const override { return config_.voxel_size_m; }
  float truncation_m() const override { return config_.truncation_m; }
  std::uint64_t last_integrated_voxels() const override { return last_voxels_; }
  const std::vector<Timing>& timings() const override { return timings_; }
  const std::vector<Timing>& extract_timings() const override { return extract_timings_; }

  const HashedVolumeConfig& config() const { return config_; }
  std::size_t block_count() const { return blocks_.size(); }
  std::uint32_t pool_capacity() const { return pool_blocks_; }
  /// Every allocated block, resident or swapped, sorted by coordinates.
  std::vector<BlockVoxels> download_blocks() const;
  /// The blocks the last integrate() fused the frame into (its truncation band's), sorted.
  std::vector<BlockCoord> last_frame_blocks() const;
  /// Replaces the volume's content by these blocks (distinct coordinates; tests: analytic SDFs).
  void upload_blocks(std::span<const BlockVoxels> blocks);
  /// The GPU hash table as it stands (tests).
  std::vector<HashEntry> download_table() const;

 private:
  struct Block {
    BlockCoord coord{};
    std::uint32_t slot = FUSION_SLOT_PENDING;  // a pool slot, or FUSION_SLOT_HOST
    std::uint32_t entry = 0;                   // index in the GPU table
    std::uint32_t page = 0;                    // host page while swapped
    std::uint32_t touched = 0;                 // last frame stamp that touched it
  };
  shader::HashVolumeParams volume_params() const;
  void rebuild_table(std::uint32_t entries);
  void grow_pool(std::uint32_t blocks);
  /// Frees slots until `needed` are free, swapping out resident blocks not in `keep` (a block id
  /// predicate), farthest from `eye` first.
  void make_room(std::size_t needed, const std::array<double, 3>& eye,
                 const std::function<bool(std::uint32_t)>& keep, const char* what);
  void swap_out(const std::vector<std::uint32_t>& ids);
  /// Gives the listed blocks (pending or swapped) slots, clearing new ones and copying swapped
  /// ones back; records the table writes. Slots must be free.
  void make_resident(const std::vector<std::uint32_t>& ids);
  void write_table(const std::vector<std::array<std::uint32_t, 2>>& writes);
  void keep_timings(std::vector<Timing>& into);
  std::uint64_t device_bytes() const;
  void note_peaks();

  // Marching cubes over `owners` (resident, with their neighbours resident): corner edge ids of
  // the triangles, and the distinct edges' vertex data appended to the accumulators.
  struct MeshPart;
  void march_blocks(const std::vector<std::uint32_t>& owners, MeshPart& part);

  std::shared_ptr<Context> ctx_;
  HashedVolumeConfig config_;
  std::uint64_t max_pool_blocks_ = 0, device_budget_ = 0;
  Kernel alloc_, integrate_, raycast_, ranges_, blocks_op_, table_write_, classify_, triangles_,
      vertices_;
  Buffer params_;  // host-visible parameter block of the current operation
  Buffer counters_;
  std::optional<Buffer> table_, pool_;
  std::optional<Buffer> inserted_, touched_, color_;
  std::optional<Buffer> slot_coords_buffer_, ranges_buffer_;  // for raycasts' depth ranges
  std::vector<std::array<std::int32_t, 4>> slot_coords_;      // per slot: block, 1 if resident
  bool slot_coords_dirty_ = true;
  std::uint32_t table_entries_ = 0, pool_blocks_ = 0;
  std::uint32_t inserted_capacity_ = 0, touched_capacity_ = 0;
  Buffer mc_table_;
  Sequence seq_;

  std::vector<Block> blocks_;
  std::vector<std::uint32_t> entry_block_;  // table entry -> block id (FUSION_SLOT_NONE: none)
  std::vector<std::uint32_t> slot_block_;   // pool slot -> block id (FUSION_SLOT_NONE: free)
  std::vector<std::uint32_t> free_slots_;
  std::vector<std::uint32_t> host_pages_;  // swapped blocks, 1024 words a page
  std::vector<std::uint32_t> free_pages_;
  std::uint32_t stamp_ = 0;
  std::vector<std::uint32_t> frame_blocks_;  // block ids the last frame touched
  std::uint64_t resident_ = 0, swapped_ = 0, swap_outs_ = 0, swap_ins_ = 0, rebuilds_ = 0;
  std::uint64_t peak_device_ = 0, peak_host_ = 0, last_voxels_ = 0;
  std::vector<Timing> timings_, extract_timings_;
};

}  // namespace fusion::gpu
