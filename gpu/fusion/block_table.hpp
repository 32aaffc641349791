#pragma once
// The host side of the hashed volume's block table: block keys and hashes exactly as
// shaders/hash_volume.glsl computes them, and the open-addressing table the host builds when it
// creates or grows the GPU table. Plain C++, so the rules are testable without a device.

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "shaders/interface.h"

namespace fusion::gpu {

using BlockCoord = std::array<std::int32_t, 3>;

/// One GPU table entry (16 bytes, as HashEntry in hash_volume.glsl).
struct HashEntry {
  std::uint64_t key = ~0ull;  // empty
  std::uint32_t slot = FUSION_SLOT_NONE;
  std::uint32_t stamp = 0;
};
static_assert(sizeof(HashEntry) == 16);

constexpr std::uint64_t kEmptyKey = ~0ull;
constexpr std::int32_t kBlockCoordLimit = FUSION_BLOCK_COORD_LIMIT;

inline bool key_in_range(const BlockCoord& b) {
  for (auto c : b)
    if (c <= -kBlockCoordLimit || c >= kBlockCoordLimit) return false;
  return true;
}
inline std::uint64_t block_key(const BlockCoord& b) {
  auto u = [](std::int32_t c) { return std::uint64_t(std::uint32_t(c + kBlockCoordLimit)); };
  return u(b[0]) | u(b[1]) << 21 | u(b[2]) << 42;
}
inline BlockCoord key_coord(std::uint64_t key) {
  auto c = [&](int shift) {
    return std::int32_t((key >> shift) & ((1u << 21) - 1)) - kBlockCoordLimit;
  };
  return {c(0), c(21), c(42)};
}
inline std::uint32_t block_hash(const BlockCoord& b) {
  return (std::uint32_t(b[0]) * 73856093u) ^ (std::uint32_t(b[1]) * 19349669u) ^
         (std::uint32_t(b[2]) * 83492791u);
}

/// Places `keys` (distinct) with their slots into a table of `entries` (a power of two) by
/// linear probing from each key's home, as the GPU inserts them. Returns the entry index of each
/// key, or nothing when one would land more than FUSION_HASH_MAX_PROBE past its home (the caller
/// then grows the table).
std::optional<std::vector<std::uint32_t>> place_keys(std::span<const std::uint64_t> keys,
                                                     std::span<const std::uint32_t> slots,
                                                     std::uint32_t entries,
                                                     std::vector<HashEntry>& table);

/// The entry index of `key` in a table built by place_keys or the GPU, or nothing.
std::optional<std::uint32_t> find_key(std::span<const HashEntry> table, std::uint64_t key);

}  // namespace fusion::gpu
