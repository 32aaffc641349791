#include "gpu/fusion/block_table.hpp"

namespace fusion::gpu {

std::optional<std::vector<std::uint32_t>> place_keys(std::span<const std::uint64_t> keys,
                                                     std::span<const std::uint32_t> slots,
                                                     std::uint32_t entries,
                                                     std::vector<HashEntry>& table) {
  const std::uint32_t mask = entries - 1;
  table.assign(entries, HashEntry{});
  std::vector<std::uint32_t> where(keys.size());
  for (std::size_t k = 0; k < keys.size(); ++k) {
    std::uint32_t i = block_hash(key_coord(keys[k])) & mask;
    int n = 0;
    while (table[i].key != kEmptyKey) {
      if (++n >= FUSION_HASH_MAX_PROBE) return std::nullopt;
      i = (i + 1) & mask;
    }
    table[i].key = keys[k];
    table[i].slot = slots[k];
    where[k] = i;
  }
  return where;
}

std::optional<std::uint32_t> find_key(std::span<const HashEntry> table, std::uint64_t key) {
  if (table.empty()) return std::nullopt;
  const auto mask = static_cast<std::uint32_t>(table.size() - 1);
  std::uint32_t i = block_hash(key_coord(key)) & mask;
  for (int n = 0; n < FUSION_HASH_MAX_PROBE; ++n) {
    if (table[i].key == key) return i;
    if (table[i].key == kEmptyKey) return std::nullopt;
    i = (i + 1) & mask;
  }
  return std::nullopt;
}

}  // namespace fusion::gpu
