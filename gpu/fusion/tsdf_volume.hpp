#pragma once
// The TSDF volume of KinectFusion on the GPU: integration of depth and colour at a pose, raycast
// model maps, and marching cubes into a welded, coloured mesh. The dense grid lives in one buffer
// reached through its device address, so a 512^3 volume (1 GiB) is not bound by the 128 MiB
// binding range lavapipe has; callers see only the Volume interface, so a block-sparse volume can
// replace the dense one later.

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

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

/// Raycast output at one camera, all device buffers of width * height items.
struct ModelMaps {
  ModelMaps(std::shared_ptr<Context> ctx, const proto::Intrinsics& intrinsics);
  proto::Intrinsics intrinsics;
  Buffer vertices;  // vec4 world position, w = 1 where a ray hit the surface
  Buffer normals;   // vec4 world normal (unit, out of the surface), w = 1 where valid
  Buffer depth_m;   // float camera depth of the hit, 0 for none
  Buffer colors;    // RGBA8 (alpha 255 where the surface has colour)
};

/// One voxel as the host sees it (tests, debugging).
struct Voxel {
  float tsdf = 0;            // [-1, 1]
  std::uint32_t weight = 0;  // 0: never observed
  std::array<std::uint8_t, 3> rgb{};
  std::uint32_t color_weight = 0;
};

/// What every volume implementation offers.
class Volume {
 public:
  virtual ~Volume() = default;
  /// Fuses metric depth (device buffer of intrinsics.width * height floats, 0 = invalid, e.g.
  /// DepthPreprocessor::raw_depth_m()) and optional RGB8 colour registered to it, seen from
  /// T_world_camera (row-major camera-to-world).
  virtual void integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                         const proto::Intrinsics& intrinsics,
                         const proto::Pose& T_world_camera) = 0;
  /// Model maps seen from T_world_camera with rays between near_m and far_m camera depth.
  /// Without `with_colors` the colour map is left 0 (tracking needs only vertices and normals).
  virtual void raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m,
                       float far_m, bool with_colors = true) = 0;
  /// The zero level set as a welded, indexed mesh with normals and colours; empty when nothing
  /// was observed.
  virtual proto::MeshArrays extract_mesh() = 0;
  virtual std::uint64_t memory_bytes() const = 0;
  virtual void reset() = 0;
  /// GPU milliseconds of the last integrate() or raycast().
  virtual const std::vector<Timing>& timings() const = 0;
};

class TsdfVolume : public Volume {
 public:
  /// Throws gpu::Error when the device lacks buffer device addresses or memory, and
  /// std::invalid_argument on a bad configuration.
  TsdfVolume(std::shared_ptr<Context> ctx, const VolumeConfig& config);

  void integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                 const proto::Intrinsics& intrinsics, const proto::Pose& T_world_camera) override;
  void raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m, float far_m,
               bool with_colors = true) override;
  proto::MeshArrays extract_mesh() override;
  std::uint64_t memory_bytes() const override { return voxels_.size(); }
  void reset() override;

  const VolumeConfig& config() const { return config_; }
  std::uint64_t voxel_count() const;
  /// Voxels integrated by the last integrate() call (the frustum box), for throughput figures.
  std::uint64_t last_integrated_voxels() const { return last_box_voxels_; }
  const std::vector<Timing>& timings() const override { return seq_.timings(); }
  /// GPU milliseconds of the last extract_mesh()'s passes.
  const std::vector<Timing>& extract_timings() const { return extract_timings_; }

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
