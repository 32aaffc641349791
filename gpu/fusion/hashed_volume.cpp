#include "gpu/fusion/hashed_volume.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "gpu/fusion/marching_cubes_table.hpp"

namespace fusion::gpu {
namespace {

constexpr std::uint64_t kBlockBytes = FUSION_BLOCK_VOXELS * 8;
constexpr std::uint64_t kTableBytesPerBlock = 4 * sizeof(HashEntry);
// Marching cubes names an edge 3 * (block id * 512 + voxel) + axis in 32 bits.
constexpr std::uint64_t kMaxBlocks = (1ull << 32) / (3 * FUSION_BLOCK_VOXELS);

std::string mib(std::uint64_t bytes) {
  return std::to_string((bytes + (1 << 20) - 1) >> 20) + " MiB";
}

const HashedVolumeConfig& validated(const std::shared_ptr<Context>& ctx,
                                    const HashedVolumeConfig& c) {
  auto bad = [](const std::string& m) { throw std::invalid_argument("hashed volume: " + m); };
  if (!(c.voxel_size_m >= 0.0005f && c.voxel_size_m <= 0.5f))
    bad("voxel size must be between 0.0005 and 0.5 m");
  if (!(c.truncation_m >= 2 * c.voxel_size_m) || !std::isfinite(c.truncation_m))
    bad("truncation must be at least two voxels (" + std::to_string(2 * c.voxel_size_m) + " m)");
  if (c.max_weight < 1 || c.max_weight > 65535) bad("max_weight must be 1..65535");
  if (!(c.max_depth_m > 0) || !std::isfinite(c.max_depth_m)) bad("max_depth_m must be positive");
  if (c.bounds_min_m.has_value() != c.bounds_max_m.has_value())
    bad("bounds need both a minimum and a maximum corner");
  if (c.bounds_min_m)
    for (int a = 0; a < 3; ++a)
      if (!std::isfinite((*c.bounds_min_m)[a]) || !std::isfinite((*c.bounds_max_m)[a]) ||
          !((*c.bounds_min_m)[a] < (*c.bounds_max_m)[a]))
        bad("bounds must be finite with min < max on every axis");
  if (c.initial_table_entries < 16 || c.initial_table_entries > (1u << 26) ||
      (c.initial_table_entries & (c.initial_table_entries - 1)))
    bad("initial_table_entries must be a power of two in 16..2^26");
  if (c.initial_pool_blocks < 1) bad("initial_pool_blocks must be at least 1");
  if (!ctx->features().buffer_device_address)
    throw Error(
        "the hashed TSDF volume needs buffer device addresses (Vulkan 1.2 or "
        "VK_KHR_buffer_device_address); use --volume dense on this device");
  if (!ctx->features().shader_buffer_int64_atomics)
    throw Error(
        "the hashed TSDF volume needs 64-bit buffer atomics (shaderBufferInt64Atomics); "
        "use --volume dense on this device");
  return c;
}

void set_pose(float* r, const Mat34& m) {
  for (int i = 0; i < 12; ++i) r[i] = static_cast<float>(m[i]);
}

std::uint32_t next_pow2(std::uint64_t n) {
  std::uint64_t p = 1;
  while (p < n) p <<= 1;
  return static_cast<std::uint32_t>(std::min<std::uint64_t>(p, 1u << 31));
}

}  // namespace

HashedVolume::HashedVolume(std::shared_ptr<Context> ctx, const HashedVolumeConfig& config)
    : ctx_(ctx),
      config_(validated(ctx, config)),
      alloc_(ctx, "hash_alloc"),
      integrate_(ctx, "hash_integrate"),
      raycast_(ctx, "hash_raycast"),
      ranges_(ctx, "hash_ranges", sizeof(shader::HashRangeParams)),
      blocks_op_(ctx, "hash_blocks", sizeof(shader::HashBlockOpParams)),
      table_write_(ctx, "hash_table_write", sizeof(shader::HashTableWriteParams)),
      classify_(ctx, "hash_mc_classify"),
      triangles_(ctx, "hash_mc_triangles"),
      vertices_(ctx, "hash_mc_vertices"),
      params_(ctx, 256, Memory::HostVisible, "hashed volume parameters"),
      counters_(ctx, 16, Memory::HostVisible, "block allocation counters"),
      mc_table_(
          Buffer::from<std::uint32_t>(ctx, marching_cubes::gpu_table(), "marching cubes table")),
      seq_(ctx) {
  if (config_.color_band_m <= 0) config_.color_band_m = config_.truncation_m * 0.5f;
  const auto& limits = ctx_->limits();
  const std::uint64_t budget =
      config_.max_device_bytes ? config_.max_device_bytes : limits.device_local_heap_bytes / 2;
  device_budget_ = budget;
  // The table holds every block, resident or swapped, at up to 4 entries (64 bytes) a block (it
  // doubles at half load), so the budget keeps room for the table of every block the pool and
  // the host budget can hold.
  const std::uint64_t host_blocks = config_.max_host_bytes / kBlockBytes;
  const std::uint64_t reserved = std::max<std::uint64_t>(16ull * config_.initial_table_entries,
                                                         kTableBytesPerBlock * host_blocks);
  const std::uint64_t pool = budget > reserved ? budget - reserved : 0;
  max_pool_blocks_ = std::min<std::uint64_t>(pool / (kBlockBytes + kTableBytesPerBlock),
                                             limits.max_memory_allocation_size / kBlockBytes);
  max_pool_blocks_ = std::min<std::uint64_t>(max_pool_blocks_, kMaxBlocks);
  if (max_pool_blocks_ < 64)
    throw std::invalid_argument(
        "hashed volume: a GPU memory budget of " + mib(budget) + " holds fewer than 64 blocks (" +
        mib(64 * (kBlockBytes + kTableBytesPerBlock)) + ") next to the hash table for " +
        std::to_string(host_blocks) + " blocks swapped to host memory (" + mib(reserved) +
        "); raise --max-gpu-memory-mb or lower --max-host-memory-mb");
  reset();
}

void HashedVolume::reset() {
  blocks_.clear();
  free_slots_.clear();
  slot_block_.clear();
  slot_coords_.clear();
  host_pages_.clear();
  free_pages_.clear();
  pool_.reset();
  pool_blocks_ = 0;
  resident_ = swapped_ = swap_outs_ = swap_ins_ = rebuilds_ = 0;
  peak_device_ = peak_host_ = last_voxels_ = 0;
  stamp_ = 0;
  frame_blocks_.clear();
  grow_pool(static_cast<std::uint32_t>(
      std::min<std::uint64_t>(config_.initial_pool_blocks, max_pool_blocks_)));
  rebuild_table(config_.initial_table_entries);
  rebuilds_ = 0;
  note_peaks();
}

shader::HashVolumeParams HashedVolume::volume_params() const {
  shader::HashVolumeParams v{};
  std::uint64_t a = pool_->device_address();
  v.pool_lo = static_cast<std::uint32_t>(a);
  v.pool_hi = static_cast<std::uint32_t>(a >> 32);
  v.table_mask = table_entries_ - 1;
  v.stamp = stamp_;
  v.voxel_size = config_.voxel_size_m;
  v.truncation = config_.truncation_m;
  constexpr int kFar = FUSION_BLOCK_COORD_LIMIT * FUSION_BLOCK;
  int* lo = &v.bound_min_x;
  int* hi = &v.bound_max_x;
  for (int a = 0; a < 3; ++a) {
    lo[a] = -kFar, hi[a] = kFar;
    if (config_.bounds_min_m) {
      // Voxel i is centred at (i + 0.5) * voxel_size: inside where min <= centre < max.
      auto first = [&](float m) {
        return static_cast<int>(
            std::clamp<double>(std::ceil(m / config_.voxel_size_m - 0.5), -kFar, kFar));
      };
      lo[a] = first((*config_.bounds_min_m)[a]);
      hi[a] = first((*config_.bounds_max_m)[a]);
    }
  }
  return v;
}

void HashedVolume::rebuild_table(std::uint32_t entries) {
  std::vector<std::uint64_t> keys(blocks_.size());
  std::vector<std::uint32_t> slots(blocks_.size());
  for (std::size_t i = 0; i < blocks_.size(); ++i)
    keys[i] = block_key(blocks_[i].coord), slots[i] = blocks_[i].slot;
  entries = std::max(entries, next_pow2(4 * blocks_.size()));
  std::vector<HashEntry> table;
  for (;;) {
    if (std::uint64_t(entries) * sizeof(HashEntry) > ctx_->limits().max_storage_buffer_range)
      throw VolumeBudgetError("hashed volume: a hash table for " + std::to_string(blocks_.size()) +
                              " blocks exceeds one storage binding of this device");
    auto where = place_keys(keys, slots, entries, table);
    if (where) {
      table_.emplace(ctx_, std::uint64_t(entries) * sizeof(HashEntry), Memory::DeviceLocal,
                     "block hash table");
      table_->upload(table);
      entry_block_.assign(entries, FUSION_SLOT_NONE);
      for (std::size_t i = 0; i < blocks_.size(); ++i) {
        blocks_[i].entry = (*where)[i];
        entry_block_[(*where)[i]] = static_cast<std::uint32_t>(i);
      }
      table_entries_ = entries;
      ++rebuilds_;
      return;
    }
    entries *= 2;
  }
}

void HashedVolume::grow_pool(std::uint32_t blocks) {
  if (blocks <= pool_blocks_) return;
  const std::uint64_t old_bytes = std::uint64_t(pool_blocks_) * kBlockBytes;
  const std::uint64_t new_bytes = std::uint64_t(blocks) * kBlockBytes;
  if (pool_ && device_bytes() + new_bytes <= device_budget_) {
    // Old and new side by side for the copy.
    Buffer next(ctx_, new_bytes, Memory::DeviceLocal, "TSDF block pool", Buffer::Use::Addressed);
    seq_.copy(*pool_, next, old_bytes);
    seq_.submit();
    peak_device_ = std::max(peak_device_, device_bytes() + next.size());
    pool_ = std::move(next);
  } else {
    // Near the budget: through host memory, so that both never live on the device at once.
    std::vector<std::byte> keep(pool_ ? old_bytes : 0);
    if (pool_) pool_->read_bytes(keep.data(), old_bytes);
    pool_.reset();
    pool_.emplace(ctx_, new_bytes, Memory::DeviceLocal, "TSDF block pool", Buffer::Use::Addressed);
    if (!keep.empty()) pool_->write_bytes(keep.data(), old_bytes);
  }
  slot_block_.resize(blocks, FUSION_SLOT_NONE);
  slot_coords_.resize(blocks, {0, 0, 0, 0});
  slot_coords_dirty_ = true;
  for (std::uint32_t s = blocks; s-- > pool_blocks_;) free_slots_.push_back(s);
  pool_blocks_ = blocks;
}

std::uint64_t HashedVolume::device_bytes() const {
  return (pool_ ? pool_->size() : 0) + (table_ ? table_->size() : 0);
}

void HashedVolume::note_peaks() {
  peak_device_ = std::max(peak_device_, device_bytes());
  peak_host_ = std::max<std::uint64_t>(peak_host_, swapped_ * kBlockBytes);
}

void HashedVolume::keep_timings(std::vector<Timing>& into) {
  into.insert(into.end(), seq_.timings().begin(), seq_.timings().end());
}

void HashedVolume::write_table(const std::vector<std::array<std::uint32_t, 2>>& writes) {
  if (writes.empty()) return;
  Buffer list = Buffer::from<std::array<std::uint32_t, 2>>(ctx_, writes, "table writes");
  shader::HashTableWriteParams push{static_cast<std::uint32_t>(writes.size())};
  seq_.dispatch(table_write_, {&list, &*table_}, push, groups_for(table_write_, push.count),
                "hash_table_write");
  seq_.submit();
  keep_timings(timings_);
}

void HashedVolume::make_room(std::size_t needed, const std::array<double, 3>& eye,
                             const std::function<bool(std::uint32_t)>& keep, const char* what) {
  if (free_slots_.size() >= needed) return;
  const std::uint64_t want = resident_ + needed;
  const std::uint64_t target = std::min<std::uint64_t>(
      max_pool_blocks_, std::max<std::uint64_t>(pool_blocks_ * 3ull / 2, want + want / 4));
  if (target > pool_blocks_) grow_pool(static_cast<std::uint32_t>(target));
  if (free_slots_.size() >= needed) return;
  const std::size_t shortfall = needed - free_slots_.size();
  std::vector<std::pair<double, std::uint32_t>> candidates;
  for (std::uint32_t id = 0; id < blocks_.size(); ++id) {
    const Block& b = blocks_[id];
    if (b.slot >= FUSION_SLOT_FIRST_SPECIAL || keep(id)) continue;
    double d2 = 0;
    for (int a = 0; a < 3; ++a) {
      double c = (b.coord[a] + 0.5) * FUSION_BLOCK * config_.voxel_size_m - eye[a];
      d2 += c * c;
    }
    candidates.push_back({-d2, id});
  }
  if (candidates.size() < shortfall)
    throw VolumeBudgetError(std::string("hashed volume: ") + what + " needs " +
                            std::to_string(needed + resident_ - candidates.size()) +
                            " blocks on the GPU at once, but the GPU memory budget (" +
                            mib(device_budget_) + ", --max-gpu-memory-mb) holds " +
                            std::to_string(max_pool_blocks_) + " blocks of " +
                            std::to_string(kBlockBytes) + " bytes; raise it");
  std::partial_sort(candidates.begin(), candidates.begin() + shortfall, candidates.end());
  std::vector<std::uint32_t> out(shortfall);
  for (std::size_t i = 0; i < shortfall; ++i) out[i] = candidates[i].second;
  swap_out(out);
}

void HashedVolume::swap_out(const std::vector<std::uint32_t>& ids) {
  if (ids.empty()) return;
  const std::uint64_t bytes = ids.size() * kBlockBytes;
  if ((swapped_ + ids.size()) * kBlockBytes > config_.max_host_bytes)
    throw VolumeBudgetError("hashed volume: the GPU memory budget holds " +
                            std::to_string(max_pool_blocks_) +
                            " blocks and host memory for swapped blocks (" +
                            mib(config_.max_host_bytes) + ", --max-host-memory-mb) holds " +
                            std::to_string(swapped_) + " already; " + std::to_string(ids.size()) +
                            " more blocks (" + mib(bytes) + ") need room; raise either budget");
  Buffer staging(ctx_, bytes, Memory::HostVisible, "swap-out staging", Buffer::Use::Addressed);
  std::vector<std::uint32_t> slots(ids.size());
  std::vector<std::array<std::uint32_t, 2>> writes(ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    slots[i] = blocks_[ids[i]].slot;
    writes[i] = {blocks_[ids[i]].entry, FUSION_SLOT_HOST};
  }
  Buffer slot_list = Buffer::from<std::uint32_t>(ctx_, slots, "swap-out slots");
  shader::HashBlockOpParams push{};
  const std::uint64_t pa = pool_->device_address(), sa = staging.device_address();
  push.pool_lo = std::uint32_t(pa), push.pool_hi = std::uint32_t(pa >> 32);
  push.staging_lo = std::uint32_t(sa), push.staging_hi = std::uint32_t(sa >> 32);
  push.count = static_cast<std::uint32_t>(ids.size());
  push.mode = 2;
  seq_.dispatch(blocks_op_, {&slot_list}, push, Groups{push.count, 1, 1}, "hash_swap_out");
  seq_.submit();
  keep_timings(timings_);
  write_table(writes);
  const std::byte* src = staging.mapped().data();
  for (std::size_t i = 0; i < ids.size(); ++i) {
    std::uint32_t page;
    if (!free_pages_.empty()) {
      page = free_pages_.back();
      free_pages_.pop_back();
    } else {
      page = static_cast<std::uint32_t>(host_pages_.size() / (kBlockBytes / 4));
      host_pages_.resize(host_pages_.size() + kBlockBytes / 4);
    }
    std::memcpy(host_pages_.data() + std::size_t(page) * (kBlockBytes / 4), src + i * kBlockBytes,
                kBlockBytes);
    Block& b = blocks_[ids[i]];
    slot_block_[b.slot] = FUSION_SLOT_NONE;
    slot_coords_[b.slot][3] = 0;
    free_slots_.push_back(b.slot);
    b.slot = FUSION_SLOT_HOST;
    b.page = page;
  }
  resident_ -= ids.size();
  swapped_ += ids.size();
  swap_outs_ += ids.size();
  note_peaks();
}

void HashedVolume::make_resident(const std::vector<std::uint32_t>& ids) {
  if (ids.empty()) return;
  if (free_slots_.size() < ids.size())
    throw std::logic_error("hashed volume: make_resident without free slots");
  std::vector<std::uint32_t> cleared, loaded, pages;
  std::vector<std::array<std::uint32_t, 2>> writes;
  for (std::uint32_t id : ids) {
    Block& b = blocks_[id];
    std::uint32_t slot = free_slots_.back();
    free_slots_.pop_back();
    slot_block_[slot] = id;
    slot_coords_[slot] = {b.coord[0], b.coord[1], b.coord[2], 1};
    if (b.slot == FUSION_SLOT_HOST) {
      loaded.push_back(slot);
      pages.push_back(b.page);
    } else {
      cleared.push_back(slot);
    }
    b.slot = slot;
    writes.push_back({b.entry, slot});
  }
  const std::uint64_t pa = pool_->device_address();
  shader::HashBlockOpParams push{};
  push.pool_lo = std::uint32_t(pa), push.pool_hi = std::uint32_t(pa >> 32);
  std::optional<Buffer> clear_list, load_list, staging;
  if (!cleared.empty()) {
    clear_list.emplace(Buffer::from<std::uint32_t>(ctx_, cleared, "new block slots"));
    push.count = static_cast<std::uint32_t>(cleared.size());
    push.mode = 0;
    seq_.dispatch(blocks_op_, {&*clear_list}, push, Groups{push.count, 1, 1}, "hash_clear");
  }
  if (!loaded.empty()) {
    staging.emplace(ctx_, loaded.size() * kBlockBytes, Memory::HostVisible, "swap-in staging",
                    Buffer::Use::Addressed);
    std::byte* dst = staging->mapped().data();
    for (std::size_t i = 0; i < pages.size(); ++i) {
      std::memcpy(dst + i * kBlockBytes,
                  host_pages_.data() + std::size_t(pages[i]) * (kBlockBytes / 4), kBlockBytes);
      free_pages_.push_back(pages[i]);
    }
    load_list.emplace(Buffer::from<std::uint32_t>(ctx_, loaded, "swap-in slots"));
    const std::uint64_t sa = staging->device_address();
    push.staging_lo = std::uint32_t(sa), push.staging_hi = std::uint32_t(sa >> 32);
    push.count = static_cast<std::uint32_t>(loaded.size());
    push.mode = 1;
    seq_.dispatch(blocks_op_, {&*load_list}, push, Groups{push.count, 1, 1}, "hash_swap_in");
    swapped_ -= loaded.size();
    swap_ins_ += loaded.size();
  }
  seq_.submit();
  keep_timings(timings_);
  resident_ += ids.size();
  slot_coords_dirty_ = true;
  write_table(writes);
  if (swapped_ == 0) host_pages_.clear(), host_pages_.shrink_to_fit(), free_pages_.clear();
}

void HashedVolume::integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                             const proto::Intrinsics& k, const proto::Pose& T_world_camera) {
  const std::uint64_t pixels = check_frame(depth_m, rgb, k);
  check_pose(T_world_camera, "integrate: pose");
  timings_.clear();
  stage_colour(ctx_, rgb, pixels, color_);
  ++stamp_;
  if (4 * (blocks_.size() + 1) > std::uint64_t(table_entries_) * 2)
    rebuild_table(table_entries_ * 2);

  // 1. Allocation: rerun after growing the table or a list when one overflowed (the rebuild
  // forgets what the failed run inserted; only the host's blocks are kept).
  shader::HashAllocParams ap{};
  set_pose(&ap.r00, rigid(T_world_camera));
  ap.fx = k.fx, ap.fy = k.fy, ap.cx = k.cx, ap.cy = k.cy;
  ap.width = k.width, ap.height = k.height;
  std::array<std::uint32_t, 4> counts{};
  for (int attempt = 0;; ++attempt) {
    if (!inserted_ || inserted_capacity_ < 4096)
      inserted_capacity_ = std::max(inserted_capacity_, 4096u),
      inserted_.emplace(ctx_, inserted_capacity_ * 16ull, Memory::DeviceLocal, "inserted blocks");
    if (!touched_ || touched_capacity_ < 4096)
      touched_capacity_ = std::max(touched_capacity_, 4096u),
      touched_.emplace(ctx_, touched_capacity_ * 4ull, Memory::DeviceLocal, "touched blocks");
    ap.volume = volume_params();
    ap.new_capacity = inserted_capacity_;
    ap.touched_capacity = touched_capacity_;
    write_params(params_, ap);
    seq_.fill(counters_, 0);
    seq_.dispatch(alloc_, {&params_, &*table_, &depth_m, &counters_, &*inserted_, &*touched_},
                  groups_for(alloc_, (k.width + FUSION_ALLOC_TILE - 1) / FUSION_ALLOC_TILE,
                             (k.height + FUSION_ALLOC_TILE - 1) / FUSION_ALLOC_TILE),
                  "hash_alloc");
    seq_.submit();
    keep_timings(timings_);
    std::memcpy(counts.data(), counters_.mapped().data(), 16);
    if (counts[FUSION_ALLOC_OUTSIDE])
      throw std::invalid_argument(
          "hashed volume: the frame reaches beyond " +
          std::to_string(double(kBlockCoordLimit) * FUSION_BLOCK * config_.voxel_size_m) +
          " m from the world origin on some axis");
    const bool overflow = counts[FUSION_ALLOC_OVERFLOW] != 0;
    const bool lists_full = counts[FUSION_ALLOC_NEW] > inserted_capacity_ ||
                            counts[FUSION_ALLOC_TOUCHED] > touched_capacity_;
    if (!overflow && !lists_full) break;
    if (attempt >= 24) throw Error("hashed volume: block allocation did not settle");
    if (counts[FUSION_ALLOC_NEW] > inserted_capacity_) {
      inserted_capacity_ = next_pow2(counts[FUSION_ALLOC_NEW]);
      inserted_.reset();
    }
    if (counts[FUSION_ALLOC_TOUCHED] > touched_capacity_) {
      touched_capacity_ = next_pow2(counts[FUSION_ALLOC_TOUCHED]);
      touched_.reset();
    }
    rebuild_table(overflow ? table_entries_ * 2 : table_entries_);
  }

  // 2. The host records the new blocks and gives every touched block a slot.
  const std::uint32_t n_new = counts[FUSION_ALLOC_NEW], n_touched = counts[FUSION_ALLOC_TOUCHED];
  if (blocks_.size() + n_new > kMaxBlocks)
    throw VolumeBudgetError("hashed volume: more than " + std::to_string(kMaxBlocks) +
                            " blocks; use a coarser --voxel-size or bounds");
  if (n_new) {
    std::vector<std::array<std::uint32_t, 4>> inserted(n_new);
    inserted_->read_bytes(inserted.data(), n_new * 16ull);
    for (const auto& e : inserted) {
      Block b;
      b.coord = key_coord(std::uint64_t(e[1]) | std::uint64_t(e[2]) << 32);
      b.entry = e[0];
      entry_block_[e[0]] = static_cast<std::uint32_t>(blocks_.size());
      blocks_.push_back(b);
    }
  }
  std::vector<std::uint32_t> frame_blocks(n_touched), needed;
  if (n_touched) touched_->read_bytes(frame_blocks.data(), n_touched * 4ull);
  for (auto& id : frame_blocks) {
    id = entry_block_[id];
    blocks_[id].touched = stamp_;
    if (blocks_[id].slot >= FUSION_SLOT_FIRST_SPECIAL) needed.push_back(id);
  }
  const std::array<double, 3> eye{T_world_camera[3], T_world_camera[7], T_world_camera[11]};
  make_room(
      needed.size(), eye, [&](std::uint32_t id) { return blocks_[id].touched == stamp_; },
      "this frame");
  make_resident(needed);
  note_peaks();

  // 3. Integration over the touched blocks.
  last_voxels_ = std::uint64_t(n_touched) * FUSION_BLOCK_VOXELS;
  std::sort(frame_blocks.begin(), frame_blocks.end());  // a fixed order: the same result each run
  frame_blocks_ = frame_blocks;
  if (n_touched == 0) return;
  std::vector<std::array<std::int32_t, 4>> list(n_touched);
  for (std::size_t i = 0; i < n_touched; ++i) {
    const Block& b = blocks_[frame_blocks[i]];
    list[i] = {b.coord[0], b.coord[1], b.coord[2], static_cast<std::int32_t>(b.slot)};
  }
  Buffer block_list = Buffer::from<std::array<std::int32_t, 4>>(ctx_, list, "integrated blocks");
  shader::HashIntegrateParams ip{};
  ip.volume = volume_params();
  set_pose(&ip.r00, inverse_rigid(T_world_camera));
  ip.fx = k.fx, ip.fy = k.fy, ip.cx = k.cx, ip.cy = k.cy;
  ip.width = k.width, ip.height = k.height;
  ip.has_color = rgb.empty() ? 0 : 1;
  ip.max_weight = config_.max_weight;
  ip.color_band = config_.color_band_m;
  ip.near_m = 0.05f;
  ip.far_m = config_.max_depth_m + config_.truncation_m;
  ip.block_count = n_touched;
  write_params(params_, ip);
  seq_.dispatch(integrate_, {&params_, &depth_m, &*color_, &block_list}, Groups{n_touched, 1, 1},
                "integrate");
  seq_.submit();
  keep_timings(timings_);
}

void HashedVolume::raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m,
                           float far_m, RaycastOutputs outputs) {
  check_pose(T_world_camera, "raycast: pose");
  const proto::Intrinsics& k = maps.intrinsics;
  shader::HashRaycastParams p{};
  p.volume = volume_params();
  set_pose(&p.r00, rigid(T_world_camera));
  p.fx = k.fx, p.fy = k.fy, p.cx = k.cx, p.cy = k.cy;
  p.width = k.width, p.height = k.height;
  p.near_m = near_m, p.far_m = far_m;
  const RaySteps steps = ray_steps(config_.voxel_size_m, config_.truncation_m, near_m, far_m);
  p.fine_step = steps.fine, p.coarse_step = steps.coarse, p.band_step = steps.band;
  p.with_colors = outputs.colors ? 1u : 0u;
  p.with_normals = outputs.normals ? 1u : 0u;
  // Depth ranges per tile from the resident blocks' projections.
  if (slot_coords_dirty_ || !slot_coords_buffer_ ||
      slot_coords_buffer_->size() != slot_coords_.size() * 16) {
    slot_coords_buffer_.emplace(ctx_, slot_coords_.size() * 16, Memory::DeviceLocal, "slot blocks");
    slot_coords_buffer_->upload(slot_coords_);
    slot_coords_dirty_ = false;
  }
  shader::HashRangeParams rp{};
  set_pose(&rp.r00, inverse_rigid(T_world_camera));
  rp.fx = k.fx, rp.fy = k.fy, rp.cx = k.cx, rp.cy = k.cy;
  rp.tiles_x = (k.width + FUSION_RANGE_TILE - 1) / FUSION_RANGE_TILE;
  rp.tiles_y = (k.height + FUSION_RANGE_TILE - 1) / FUSION_RANGE_TILE;
  rp.slots = pool_blocks_;
  rp.voxel_size = config_.voxel_size_m;
  rp.near_m = near_m, rp.far_m = far_m;
  const std::uint64_t range_bytes = std::uint64_t(rp.tiles_x) * rp.tiles_y * 8;
  if (!ranges_buffer_ || ranges_buffer_->size() != range_bytes)
    ranges_buffer_.emplace(ctx_, range_bytes, Memory::DeviceLocal, "raycast depth ranges");
  p.range_tiles_x = rp.tiles_x;
  write_params(params_, p);
  seq_.fill(*ranges_buffer_, 0xFFFFFFFFu);
  seq_.dispatch(ranges_, {&*slot_coords_buffer_, &*ranges_buffer_}, rp,
                groups_for(ranges_, rp.slots), "raycast_ranges");
  seq_.dispatch(raycast_,
                {&params_, &maps.vertices, &maps.normals, &maps.depth_m, &maps.colors, &*table_,
                 &*ranges_buffer_},
                groups_for(raycast_, k.width, k.height), "raycast");
  seq_.submit();
  timings_.assign(seq_.timings().begin(), seq_.timings().end());
}

VolumeStats HashedVolume::stats() const {
  VolumeStats s;
  s.kind = "hashed";
  s.voxels = blocks_.size() * std::uint64_t(FUSION_BLOCK_VOXELS);
  s.device_bytes = device_bytes();
  s.peak_device_bytes = peak_device_;
  s.host_bytes = swapped_ * kBlockBytes;
  s.peak_host_bytes = peak_host_;
  s.blocks_allocated = blocks_.size();
  s.blocks_resident = resident_;
  s.blocks_swapped = swapped_;
  s.swap_outs = swap_outs_;
  s.swap_ins = swap_ins_;
  s.table_entries = table_entries_;
  s.table_rebuilds = rebuilds_;
  return s;
}

std::vector<BlockVoxels> HashedVolume::download_blocks() const {
  auto pool = pool_->download<std::array<std::uint32_t, 2>>();
  std::vector<BlockVoxels> out(blocks_.size());
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const Block& b = blocks_[i];
    out[i].coord = b.coord;
    for (std::size_t v = 0; v < FUSION_BLOCK_VOXELS; ++v) {
      std::array<std::uint32_t, 2> raw{};
      if (b.slot < FUSION_SLOT_FIRST_SPECIAL) {
        raw = pool[std::size_t(b.slot) * FUSION_BLOCK_VOXELS + v];
      } else if (b.slot == FUSION_SLOT_HOST) {
        const std::uint32_t* w = host_pages_.data() + std::size_t(b.page) * (kBlockBytes / 4);
        raw = {w[2 * v], w[2 * v + 1]};
      }
      out[i].voxels[v] = unpack_voxel(raw);
    }
  }
  std::sort(out.begin(), out.end(), [](const BlockVoxels& a, const BlockVoxels& b) {
    return std::make_tuple(a.coord[2], a.coord[1], a.coord[0]) <
           std::make_tuple(b.coord[2], b.coord[1], b.coord[0]);
  });
  return out;
}

std::vector<BlockCoord> HashedVolume::last_frame_blocks() const {
  std::vector<BlockCoord> out;
  for (std::uint32_t id : frame_blocks_) out.push_back(blocks_[id].coord);
  std::sort(out.begin(), out.end());
  return out;
}

void HashedVolume::upload_blocks(std::span<const BlockVoxels> blocks) {
  reset();
  if (blocks.size() > max_pool_blocks_)
    throw VolumeBudgetError("hashed volume: " + std::to_string(blocks.size()) +
                            " blocks do not fit the GPU memory budget");
  host_pages_.resize(blocks.size() * (kBlockBytes / 4));
  std::vector<std::uint32_t> ids(blocks.size());
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    Block b;
    b.coord = blocks[i].coord;
    b.slot = FUSION_SLOT_HOST;
    b.page = static_cast<std::uint32_t>(i);
    for (std::size_t v = 0; v < FUSION_BLOCK_VOXELS; ++v) {
      auto raw = pack_voxel(blocks[i].voxels[v]);
      host_pages_[i * (kBlockBytes / 4) + 2 * v] = raw[0];
      host_pages_[i * (kBlockBytes / 4) + 2 * v + 1] = raw[1];
    }
    blocks_.push_back(b);
    ids[i] = static_cast<std::uint32_t>(i);
  }
  swapped_ = blocks.size();
  rebuild_table(table_entries_);
  make_room(
      ids.size(), {0, 0, 0}, [](std::uint32_t) { return true; }, "upload");
  make_resident(ids);
  note_peaks();
}

std::vector<HashEntry> HashedVolume::download_table() const {
  return table_->download<HashEntry>();
}

}  // namespace fusion::gpu
