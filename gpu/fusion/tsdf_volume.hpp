#pragma once
// The dense TSDF volume of KinectFusion on the GPU (`--volume dense`): integration of depth and
// colour at a pose, raycast model maps, and marching cubes into a welded, coloured mesh. The grid
// lives in one buffer reached through its device address, so a 512^3 volume (1 GiB) is not bound
// by the 128 MiB binding range lavapipe has. The block-hashed volume (hashed_volume.hpp) is the
// default; both sit behind the Volume interface (volume.hpp).

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "gpu/fusion/volume.hpp"
#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"
#include "proto/frame.hpp"
#include "proto/mesh.hpp"

namespace fusion::gpu {

struct VolumeConfig {
  std::array<std::uint32_t, 3> resolution{256, 256, 256};  // voxels along x, y, z
  float voxel_size_m = 0.01f;
  float truncation_m = 0.04f;
  std::array<float, 3> origin_m{0, 0, 0};  // world position of the grid's minimum corner
  std::uint32_t max_weight = 128;          // integration weight cap (KinectFusion: 128)
  float color_band_m = 0;                  // colour fused where |sdf| < this; 0: truncation / 2
  float max_depth_m = 5.0f;                // deepest measurement integrated: bounds the frustum box
};

class TsdfVolume : public Volume {
 public:
  /// Throws gpu::Error when the device lacks buffer device addresses or memory, and
  /// std::invalid_argument on a bad configuration.
  TsdfVolume(std::shared_ptr<Context> ctx, const VolumeConfig& config);

  void integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                 const proto::Intrinsics& intrinsics, const proto::Pose& T_world_camera) override;
  void raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m, float far_m,
               RaycastOutputs outputs = {}) override;
  proto::MeshArrays extract_mesh() override;
  void reset() override;
  VolumeStats stats() const override;
  float voxel_size_m() const override { return config_.voxel_size_m; }
  float truncation_m() const override { return config_.truncation_m; }

  const VolumeConfig& config() const { return config_; }
  std::uint64_t voxel_count() const;
  /// Voxels integrated by the last integrate() call (the frustum box), for throughput figures.
  std::uint64_t last_integrated_voxels() const override { return last_box_voxels_; }
  const std::vector<Timing>& timings() const override { return seq_.timings(); }
  /// GPU milliseconds of the last extract_mesh()'s passes.
  const std::vector<Timing>& extract_timings() const override { return extract_timings_; }

  /// All voxels in storage order (x fastest), and their replacement (tests: analytic SDFs).
  std::vector<Voxel> download() const;
  void upload(std::span<const Voxel> voxels);
  /// The occupancy bricks (FUSION_BRICK^3 voxels, x fastest): nonzero where a voxel has held a
  /// TSDF value below 1. Raycasts leave the others in one step.
  std::vector<std::uint32_t> download_bricks() const;

 private:
  struct Box {
    std::array<std::uint32_t, 3> min{}, size{};
  };
  Box frustum_box(const proto::Intrinsics& k, const proto::Pose& T_world_camera, float near_m,
                  float far_m) const;

  std::shared_ptr<Context> ctx_;
  VolumeConfig config_;
  Buffer voxels_;  // addressable, 8 bytes per voxel
  Buffer bricks_;  // occupancy per FUSION_BRICK^3 brick, a uint each (see interface.h)
  Kernel integrate_, raycast_, classify_, triangles_, vertices_;
  Buffer params_;                // host-visible parameter block of the current operation
  std::optional<Buffer> color_;  // host-visible RGBA8 of the current frame
  Buffer table_;                 // marching-cubes case table
  Sequence seq_;
  std::uint64_t last_box_voxels_ = 0;
  std::vector<Timing> extract_timings_;
};

}  // namespace fusion::gpu
