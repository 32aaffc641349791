// Marching cubes over the hashed volume (HashedVolume::extract_mesh): the blocks are visited in a
// fixed order, in turns that fit the pool when some blocks are swapped out, and the edges of all
// turns are welded by their global ids, so a mesh is the same whether or not swapping happened.
#include <algorithm>
#include <cstring>
#include <unordered_map>
#include <unordered_set>

#include "gpu/fusion/hashed_volume.hpp"
#include "gpu/fusion/marching_cubes_table.hpp"

namespace fusion::gpu {

struct HashedVolume::MeshPart {
  std::vector<std::uint32_t> corners;  // 3 edge ids per triangle, in turn order
  // Vertex data by edge id (each edge computed in the turn that first needed it).
  std::unordered_map<std::uint32_t, std::array<float, 6>> geometry;  // position, normal
  std::unordered_map<std::uint32_t, std::uint32_t> colors;
};

void HashedVolume::march_blocks(const std::vector<std::uint32_t>& owners, MeshPart& part) {
  if (owners.empty()) return;
  std::vector<std::array<std::int32_t, 4>> list(owners.size());
  for (std::size_t i = 0; i < owners.size(); ++i) {
    const Block& b = blocks_[owners[i]];
    list[i] = {b.coord[0], b.coord[1], b.coord[2], static_cast<std::int32_t>(b.slot)};
  }
  Buffer block_list = Buffer::from<std::array<std::int32_t, 4>>(ctx_, list, "marched blocks");
  shader::HashMarchParams p{};
  p.volume = volume_params();
  p.count = static_cast<std::uint32_t>(owners.size());

  // Pass 1: active cubes, the list grown (and the pass rerun) when the count overflowed it.
  const std::uint64_t max_cap = ctx_->limits().max_storage_buffer_range / 8;
  std::uint64_t cap =
      std::min<std::uint64_t>(max_cap, std::max<std::uint64_t>(65536, owners.size() * 128));
  Buffer counter(ctx_, 4, Memory::HostVisible, "active cube count");
  std::vector<std::array<std::uint32_t, 2>> cubes;
  for (;;) {
    Buffer active(ctx_, cap * 8, Memory::DeviceLocal, "active cubes");
    p.capacity = static_cast<std::uint32_t>(cap);
    write_params(params_, p);
    seq_.fill(counter, 0);
    seq_.dispatch(classify_, {&params_, &block_list, &counter, &active, &*table_},
                  Groups{p.count, 1, 1}, "mc_classify");
    seq_.submit();
    keep_timings(extract_timings_);
    std::uint32_t count = 0;
    std::memcpy(&count, counter.mapped().data(), 4);
    if (count == 0) return;
    if (count > cap) {
      if (cap == max_cap)
        throw Error("marching cubes: " + std::to_string(count) +
                    " active cubes exceed one binding of this device");
      cap = std::min<std::uint64_t>(count, max_cap);
      continue;
    }
    cubes.resize(count);
    active.read_bytes(cubes.data(), std::uint64_t(count) * 8);
    break;
  }
  std::sort(cubes.begin(), cubes.end());  // the same mesh on every run and device

  // Pass 2: triangles as edge ids.
  const auto& cases = marching_cubes::cases();
  std::vector<std::uint32_t> first(cubes.size());
  std::uint64_t triangles = 0;
  for (std::size_t i = 0; i < cubes.size(); ++i) {
    first[i] = static_cast<std::uint32_t>(triangles);
    triangles += cases[cubes[i][1]].triangles.size();
  }
  Buffer sorted = Buffer::from<std::array<std::uint32_t, 2>>(ctx_, cubes, "active cubes (sorted)");
  Buffer offsets = Buffer::from<std::uint32_t>(ctx_, first, "triangle offsets");
  Buffer corners(ctx_, triangles * 12, Memory::DeviceLocal, "triangle corners");
  Buffer slot_blocks = Buffer::from<std::uint32_t>(ctx_, slot_block_, "slot blocks");
  p.count = static_cast<std::uint32_t>(cubes.size());
  write_params(params_, p);
  seq_.dispatch(
      triangles_,
      {&params_, &block_list, &sorted, &offsets, &mc_table_, &corners, &*table_, &slot_blocks},
      groups_for(triangles_, p.count), "mc_triangles");
  seq_.submit();
  keep_timings(extract_timings_);
  std::vector<std::uint32_t> ids = corners.download<std::uint32_t>();
  part.corners.insert(part.corners.end(), ids.begin(), ids.end());

  // Pass 3: the edges this turn is the first to need.
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  ids.erase(std::remove_if(ids.begin(), ids.end(),
                           [&](std::uint32_t id) { return part.geometry.count(id) != 0; }),
            ids.end());
  if (ids.empty()) return;
  std::vector<std::array<std::int32_t, 4>> info(blocks_.size());
  for (std::size_t i = 0; i < blocks_.size(); ++i) {
    const Block& b = blocks_[i];
    info[i] = {b.coord[0], b.coord[1], b.coord[2], static_cast<std::int32_t>(b.slot)};
  }
  Buffer block_info = Buffer::from<std::array<std::int32_t, 4>>(ctx_, info, "block info");
  Buffer edges = Buffer::from<std::uint32_t>(ctx_, ids, "vertex edges");
  Buffer positions(ctx_, ids.size() * 16, Memory::DeviceLocal, "mesh positions");
  Buffer normals(ctx_, ids.size() * 16, Memory::DeviceLocal, "mesh normals");
  Buffer colors(ctx_, ids.size() * 4, Memory::DeviceLocal, "mesh colours");
  p.count = static_cast<std::uint32_t>(ids.size());
  write_params(params_, p);
  seq_.dispatch(vertices_, {&params_, &edges, &positions, &normals, &colors, &*table_, &block_info},
                groups_for(vertices_, p.count), "mc_vertices");
  seq_.submit();
  keep_timings(extract_timings_);
  auto pos = positions.download<std::array<float, 4>>();
  auto nrm = normals.download<std::array<float, 4>>();
  auto col = colors.download<std::uint32_t>();
  for (std::size_t i = 0; i < ids.size(); ++i) {
    part.geometry[ids[i]] = {pos[i][0], pos[i][1], pos[i][2], nrm[i][0], nrm[i][1], nrm[i][2]};
    part.colors[ids[i]] = col[i];
  }
}

proto::MeshArrays HashedVolume::extract_mesh() {
  extract_timings_.clear();
  if (blocks_.empty()) return {};
  // A fixed order of the blocks: z, then y, then x.
  std::vector<std::uint32_t> order(blocks_.size());
  for (std::uint32_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    const auto &ca = blocks_[a].coord, &cb = blocks_[b].coord;
    return std::make_tuple(ca[2], ca[1], ca[0]) < std::make_tuple(cb[2], cb[1], cb[0]);
  });
  MeshPart part;
  if (swapped_ == 0) {
    march_blocks(order, part);
  } else {
    // Turns of owners whose blocks and 26 neighbours fit the pool together.
    grow_pool(static_cast<std::uint32_t>(std::min<std::uint64_t>(
        max_pool_blocks_, std::max<std::size_t>(pool_blocks_, blocks_.size()))));
    std::unordered_map<std::uint64_t, std::uint32_t> by_key;
    for (std::uint32_t i = 0; i < blocks_.size(); ++i) by_key[block_key(blocks_[i].coord)] = i;
    const std::size_t room = pool_blocks_;
    std::vector<std::uint32_t> owners;
    std::unordered_set<std::uint32_t> required;
    auto flush = [&] {
      std::vector<std::uint32_t> missing;
      for (std::uint32_t id : required)
        if (blocks_[id].slot >= FUSION_SLOT_FIRST_SPECIAL) missing.push_back(id);
      std::sort(missing.begin(), missing.end());
      const auto& c = blocks_[owners.front()].coord;
      std::array<double, 3> eye{};
      for (int a = 0; a < 3; ++a) eye[a] = (c[a] + 0.5) * FUSION_BLOCK * config_.voxel_size_m;
      make_room(
          missing.size(), eye, [&](std::uint32_t id) { return required.count(id) != 0; },
          "marching cubes");
      make_resident(missing);
      march_blocks(owners, part);
      owners.clear();
      required.clear();
    };
    for (std::uint32_t id : order) {
      std::vector<std::uint32_t> add{id};
      const auto& c = blocks_[id].coord;
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            BlockCoord n{c[0] + dx, c[1] + dy, c[2] + dz};
            if (!key_in_range(n)) continue;
            auto it = by_key.find(block_key(n));
            if (it != by_key.end()) add.push_back(it->second);
          }
      std::size_t grows = 0;
      for (std::uint32_t a : add) grows += required.count(a) == 0;
      if (!owners.empty() && required.size() + grows > room) flush();
      owners.push_back(id);
      required.insert(add.begin(), add.end());
    }
    if (!owners.empty()) flush();
  }
  note_peaks();
  if (part.corners.empty()) return {};

  // Weld: one vertex per distinct edge id.
  std::vector<std::uint32_t> ids = part.corners;
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  proto::MeshArrays mesh;
  mesh.faces.resize(part.corners.size() / 3);
  for (std::size_t t = 0; t < mesh.faces.size(); ++t)
    for (int c = 0; c < 3; ++c)
      mesh.faces[t][c] = static_cast<std::uint32_t>(
          std::lower_bound(ids.begin(), ids.end(), part.corners[3 * t + c]) - ids.begin());
  bool any_color = false;
  for (const auto& [id, c] : part.colors) any_color |= (c >> 24) != 0;
  mesh.positions.resize(ids.size());
  mesh.normals.resize(ids.size());
  if (any_color) mesh.colors.resize(ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const auto& g = part.geometry.at(ids[i]);
    mesh.positions[i] = {g[0], g[1], g[2]};
    mesh.normals[i] = {g[3], g[4], g[5]};
    if (any_color) {
      std::uint32_t c = part.colors.at(ids[i]);
      mesh.colors[i] = {float(c & 0xFF) / 255.0f, float((c >> 8) & 0xFF) / 255.0f,
                        float((c >> 16) & 0xFF) / 255.0f};
    }
  }
  return mesh;
}

}  // namespace fusion::gpu
