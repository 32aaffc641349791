#pragma once
// Plain C++ loops computing what the hashed volume's kernels compute: which blocks a frame's
// truncation band needs, the TSDF update of every voxel of a set of blocks, a raycast of the
// model's depth, and marching cubes over blocks. The oracle tests/gpu/hashed_volume_test.cpp
// checks the GPU against value by value.

#include <cstdint>
#include <map>
#include <set>
#include <span>
#include <vector>

#include "gpu/fusion/hashed_volume.hpp"
#include "proto/frame.hpp"
#include "proto/mesh.hpp"

namespace fusion::reference {

using gpu::BlockCoord;
using gpu::Voxel;

/// A block-sparse volume on the host, the same voxel layout and rules as gpu::HashedVolume.
struct SparseVolume {
  float voxel_size_m = 0.01f;
  float truncation_m = 0.04f;
  std::uint32_t max_weight = 128;
  float color_band_m = 0.02f;
  float near_m = 0.05f, far_m = 5.04f;  // camera depths integrated
  std::map<BlockCoord, std::array<Voxel, FUSION_BLOCK_VOXELS>> blocks;

  /// The voxel at voxel coordinates (x, y, z), or nullptr where its block is absent.
  const Voxel* voxel(std::int64_t x, std::int64_t y, std::int64_t z) const;
};

/// The blocks holding a voxel that integrating this frame gives a TSDF value below 1 in
/// magnitude (|sdf| < truncation), found by testing every voxel of the frustum up to the
/// deepest measurement.
std::set<BlockCoord> band_blocks(const SparseVolume& v, std::span<const float> depth_m,
                                 const proto::Intrinsics& k, const proto::Pose& T_world_camera);

/// Fuses the frame into the listed blocks (created empty where missing), voxel by voxel as
/// hash_integrate.comp does. `rgb` is RGB8 or empty.
void integrate(SparseVolume& v, const std::set<BlockCoord>& blocks, std::span<const float> depth_m,
               std::span<const std::uint8_t> rgb, const proto::Intrinsics& k,
               const proto::Pose& T_world_camera);

/// Camera depth of the first + to - zero crossing along each pixel's ray (0: none), marched in
/// steps of a tenth of a voxel with trilinear interpolation.
std::vector<float> raycast_depth(const SparseVolume& v, const proto::Intrinsics& k,
                                 const proto::Pose& T_world_camera, float near_m, float far_m);

/// Marching cubes over every block (cubes with an absent or unobserved corner skipped), welded by
/// edge; positions only (normals and colours left empty).
proto::MeshArrays marching_cubes(const SparseVolume& v);

/// The host's copy of a GPU volume's blocks.
SparseVolume from_blocks(const std::vector<gpu::BlockVoxels>& blocks,
                         const gpu::HashedVolumeConfig& config);

}  // namespace fusion::reference
