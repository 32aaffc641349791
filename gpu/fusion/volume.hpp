#pragma once
// What every TSDF volume offers (the dense grid of tsdf_volume.hpp and the block-hashed volume of
// hashed_volume.hpp), the model maps a raycast fills, and the rigid-pose helpers both use.

#include <array>
#include <cstdint>
#include <cstring>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "gpu/vk/buffer.hpp"
#include "gpu/vk/sequence.hpp"
#include "proto/frame.hpp"
#include "proto/mesh.hpp"

namespace fusion::gpu {

/// Raycast output at one camera, all device buffers of width * height items.
struct ModelMaps {
  ModelMaps(std::shared_ptr<Context> ctx, const proto::Intrinsics& intrinsics);
  proto::Intrinsics intrinsics;
  Buffer vertices;  // vec4 world position, w = 1 where a ray hit the surface
  Buffer normals;   // vec4 world normal (unit, out of the surface), w = 1 where valid
  Buffer depth_m;   // float camera depth of the hit, 0 for none
  Buffer colors;    // RGBA8 (alpha 255 where the surface has colour)
};

/// What a raycast fills besides vertices and depths. Tracking asks for neither: it takes the
/// model's normals from the depth map (as KinectFusion does), and TSDF normals, six trilinear
/// samples per pixel, were 60% of a raycast on lavapipe.
struct RaycastOutputs {
  bool normals = true;  // TSDF gradient normals (world frame)
  bool colors = true;
};

/// One voxel as the host sees it (tests, debugging).
struct Voxel {
  float tsdf = 0;            // [-1, 1]
  std::uint32_t weight = 0;  // 0: never observed
  std::array<std::uint8_t, 3> rgb{};
  std::uint32_t color_weight = 0;
};

/// Voxels as both volumes store them: two words (layout in shaders/interface.h).
Voxel unpack_voxel(const std::array<std::uint32_t, 2>& raw);
std::array<std::uint32_t, 2> pack_voxel(const Voxel& v);

/// What a volume holds and has used, for stats.json.
struct VolumeStats {
  std::string kind;                // "dense" or "hashed"
  std::uint64_t voxels = 0;        // voxels stored (allocated blocks x 512 for hashed)
  std::uint64_t device_bytes = 0;  // now
  std::uint64_t peak_device_bytes = 0;
  std::uint64_t host_bytes = 0;  // swapped-out blocks now
  std::uint64_t peak_host_bytes = 0;
  std::uint64_t blocks_allocated = 0;  // hashed: every block ever allocated (none is dropped)
  std::uint64_t blocks_resident = 0;   // in the device pool
  std::uint64_t blocks_swapped = 0;    // in host memory now
  std::uint64_t swap_outs = 0, swap_ins = 0;  // block moves so far
  std::uint64_t table_entries = 0;            // hash table size
  std::uint64_t table_rebuilds = 0;           // grown or rebuilt after a probe overflow
};

class Volume {
 public:
  virtual ~Volume() = default;
  /// Fuses metric depth (device buffer of intrinsics.width * height floats, 0 = invalid, e.g.
  /// DepthPreprocessor::raw_depth_m()) and optional RGB8 colour registered to it, seen from
  /// T_world_camera (row-major camera-to-world).
  virtual void integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                         const proto::Intrinsics& intrinsics,
                         const proto::Pose& T_world_camera) = 0;
  /// Model maps seen from T_world_camera with rays between near_m and far_m camera depth:
  /// vertices and depths always, normals and colours as `outputs` asks (0 where not asked).
  virtual void raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m,
                       float far_m, RaycastOutputs outputs = {}) = 0;
  /// The zero level set as a welded, indexed mesh with normals and colours; empty when nothing
  /// was observed.
  virtual proto::MeshArrays extract_mesh() = 0;
  virtual void reset() = 0;
  virtual VolumeStats stats() const = 0;
  virtual float voxel_size_m() const = 0;
  virtual float truncation_m() const = 0;
  /// Voxels the last integrate() visited, for throughput figures.
  virtual std::uint64_t last_integrated_voxels() const = 0;
  /// GPU milliseconds of the last integrate() or raycast(), by label.
  virtual const std::vector<Timing>& timings() const = 0;
  /// GPU milliseconds of the last extract_mesh()'s passes, by label.
  virtual const std::vector<Timing>& extract_timings() const = 0;
};

/// Copies a parameter block into a host-visible parameter buffer.
template <class T>
void write_params(Buffer& params, const T& value) {
  static_assert(std::is_trivially_copyable_v<T>);
  if (params.size() < sizeof(T)) throw Error("parameter block larger than its buffer");
  std::memcpy(params.mapped().data(), &value, sizeof(T));
}

/// Sum of the timings labelled `label`.
double ms_of(const std::vector<Timing>& timings, std::string_view label);

/// Checks an integrate() call's inputs (std::invalid_argument naming what is wrong) and returns
/// the pixel count.
std::uint64_t check_frame(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                          const proto::Intrinsics& k);
/// The frame's RGB8 colour as RGBA8 in a host-visible buffer of `pixels` words (made or remade
/// in `buffer` as needed; left as it was when `rgb` is empty).
void stage_colour(const std::shared_ptr<Context>& ctx, std::span<const std::uint8_t> rgb,
                  std::uint64_t pixels, std::optional<Buffer>& buffer);

/// Ray steps both volumes' raycasts take (metres); throws std::invalid_argument unless
/// 0 <= near < far.
struct RaySteps {
  float fine = 0, coarse = 0, band = 0;
};
RaySteps ray_steps(float voxel_size_m, float truncation_m, float near_m, float far_m);

/// Rigid transforms as row-major 3x4 [R | t].
using Mat34 = std::array<double, 12>;
Mat34 rigid(const proto::Pose& T);
Mat34 inverse_rigid(const proto::Pose& T);
/// Throws std::invalid_argument naming `what` unless T is finite and rigid (orthonormal
/// rotation with determinant +1, last row 0 0 0 1).
void check_pose(const proto::Pose& T, const std::string& what = "pose");

}  // namespace fusion::gpu
