#pragma once
// A reconstruction job: frames with poses in, a coloured mesh, previews and statistics out. The
// chain of DESIGN.md run from a FrameSource: preprocessing -> TSDF integration -> raycast
// previews -> marching cubes, with progress reported between frames. The CLI and the service
// both run it.

#include <array>
#include <cstddef>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tracker.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "gpu/fusion/volume.hpp"
#include "proto/frame.hpp"
#include "proto/mesh.hpp"
#include "server/ingest/frame_source.hpp"
#include "server/ingest/image.hpp"
#include "server/pipeline/trajectory.hpp"

namespace fusion::pipeline {

struct ReconstructOptions {
  /// Given: fuse at the dataset's poses. Icp: track every frame against the model (KinectFusion;
  /// the first camera is the world origin) and fuse at the tracked poses.
  enum class Poses { Given, Icp } poses = Poses::Icp;
  gpu::TrackerOptions tracker;
  float voxel_size_m = 0.01f;
  /// Hashed (default): blocks of voxels in a GPU hash table, unbounded, memory following the
  /// surface. Dense: one grid of volume_size_m^3 (default 3 m).
  enum class VolumeKind { Hashed, Dense } volume = VolumeKind::Hashed;
  /// Cube side: the dense grid's extent, or optional bounds of the hashed volume (voxels
  /// outside are not fused); unset: hashed unbounded, dense 3 m.
  std::optional<float> volume_size_m;
  /// World position of that cube's minimum corner; unset: centred laterally on the first
  /// camera's optical axis, its near face 0.4 m in front of that camera.
  std::optional<std::array<float, 3>> volume_origin_m;
  /// Hashed volume budgets: device memory for blocks and table (0: half the device's), host
  /// memory for blocks swapped out of it.
  std::uint64_t max_gpu_memory_mb = 0;
  std::uint64_t max_host_memory_mb = 4096;
  float truncation_m = 0;  // 0: four voxels
  float min_depth_m = 0.2f, max_depth_m = 4.0f;
  std::size_t max_frames = 0;  // 0: all
};

/// Called after each frame with (frames done, frames total).
using Progress = std::function<void(std::size_t done, std::size_t total)>;

struct ReconstructResult {
  proto::MeshArrays mesh;
  ingest::Image8 preview_normals;  // shaded surface seen from the last camera
  ingest::Image8 preview_color;    // its colour
  nlohmann::json stats;
  std::vector<std::string> warnings;
  std::vector<StampedPose> trajectory;  // the poses frames were fused at, in frame order
};

/// {"width", "height", "fx", "fy", "cx", "cy"} of an intrinsics, as stats.json writes it.
nlohmann::json intrinsics_json(const proto::Intrinsics& k);

/// The dense volume placement the options give for a first camera pose.
gpu::VolumeConfig volume_config(const ReconstructOptions& options, const proto::Pose& first_pose);

/// Throws std::invalid_argument naming the option when `options` are out of range.
void validate(const ReconstructOptions& options);

/// Empty when the hashed volume's budgets fit together, else why not: a GPU budget must hold 64
/// blocks next to the hash-table entries of every block host memory may take (1/64 of it).
std::string budget_problem(std::uint64_t max_gpu_memory_mb, std::uint64_t max_host_memory_mb);

/// Given poses: fuses every frame that has a pose (T_world_camera) at that pose and skips the
/// others (counted and warned about); throws std::invalid_argument when no frame has one. ICP:
/// tracks each frame from the last good pose; lost frames are counted, reported per frame in the
/// statistics and not fused, and the next frame tries to re-acquire. Where the frames carry
/// ground truth, the statistics give the ATE of the tracked trajectory. Throws
/// std::invalid_argument when the options are out of range, and lets reader and GPU errors
/// through.
ReconstructResult reconstruct(const std::shared_ptr<gpu::Context>& ctx,
                              const ingest::FrameSource& source, const ReconstructOptions& options,
                              const Progress& progress = {});

/// Writes mesh.ply (binary, coloured), preview-normals.png, preview-color.png, trajectory.txt
/// (TUM format) and stats.json into `dir` (created if missing).
void write_outputs(const ReconstructResult& result, const std::filesystem::path& dir);

/// Shades model maps into the two previews: Lambertian grey lit from the camera, and colour.
void render_previews(const gpu::ModelMaps& maps, const proto::Pose& T_world_camera,
                     ingest::Image8& shaded, ingest::Image8& color);

}  // namespace fusion::pipeline
