#pragma once
// The fusion stages of a scan in one object (think nvblox's Mapper): add_frame() preprocesses a
// frame, tracks it against the model (or takes its given pose) and integrates it; mesh(),
// preview() and stats() read the model at any time. It holds the volume by the gpu::Volume
// interface, made by make_volume() from the options at the first fused frame, so the CLI, scan
// jobs and live scans fuse a frame the moment it arrives.

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tracker.hpp"
#include "gpu/fusion/volume.hpp"
#include "proto/frame.hpp"
#include "proto/mesh.hpp"
#include "server/ingest/frame_source.hpp"
#include "server/ingest/image.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "server/pipeline/trajectory.hpp"

namespace fusion::pipeline {

/// The volume the options ask for, placed for the first fused camera pose.
std::unique_ptr<gpu::Volume> make_volume(const std::shared_ptr<gpu::Context>& ctx,
                                         const ReconstructOptions& options,
                                         const proto::Pose& first_pose);

/// What became of one frame.
struct FrameResult {
  bool fused = false;
  std::string status;  // "fused", "no pose", or why tracking lost it
  proto::Pose T_world_camera{};
  std::size_t inliers = 0;
  double inlier_fraction = 0;
};

class Fusion {
 public:
  /// Throws std::invalid_argument when the options are out of range.
  Fusion(std::shared_ptr<gpu::Context> ctx, const proto::Intrinsics& intrinsics,
         const ReconstructOptions& options);

  /// Fuses one frame of the intrinsics given at construction. Given poses: a frame without one
  /// is skipped. ICP: tracked from the last good pose; a lost frame is not fused and the next
  /// one tries to re-acquire from that pose.
  FrameResult add_frame(const proto::Frame& frame);

  /// Marching cubes of the model as it stands (empty before the first fused frame).
  proto::MeshArrays mesh();
  /// Shaded and colour previews seen from `pose`; false (images untouched) before any frame.
  /// `downscale` > 1 renders at 1/downscale of the frames' width and height (live previews).
  bool preview(const proto::Pose& pose, ingest::Image8& shaded, ingest::Image8& color,
               int downscale = 1);
  /// Frames, tracking, volume memory and per-stage milliseconds so far.
  nlohmann::json stats() const;

  bool has_model() const { return volume_ != nullptr; }
  const proto::Intrinsics& intrinsics() const { return intrinsics_; }
  const ReconstructOptions& options() const { return options_; }
  const proto::Pose& last_pose() const { return last_pose_; }
  const std::vector<StampedPose>& trajectory() const { return trajectory_; }
  const gpu::Volume* volume() const { return volume_.get(); }
  std::size_t frames_fused() const { return fused_; }
  std::size_t frames_lost() const { return lost_; }
  std::size_t frames_skipped() const { return skipped_; }

 private:
  std::shared_ptr<gpu::Context> ctx_;
  proto::Intrinsics intrinsics_;
  ReconstructOptions options_;
  bool icp_;
  gpu::DepthPreprocessor pre_;
  std::optional<gpu::Tracker> tracker_;
  std::unique_ptr<gpu::Volume> volume_;
  std::optional<gpu::ModelMaps> preview_maps_;
  int preview_downscale_ = 1;
  proto::Pose last_pose_{};
  std::vector<StampedPose> trajectory_;
  std::size_t frames_ = 0, fused_ = 0, skipped_ = 0, lost_ = 0;
  nlohmann::json lost_frames_ = nlohmann::json::array();
  std::uint64_t integrated_voxels_ = 0;
  double preprocess_gpu_ms_ = 0, allocate_gpu_ms_ = 0, integrate_gpu_ms_ = 0, icp_gpu_ms_ = 0,
         track_raycast_gpu_ms_ = 0, track_wall_ms_ = 0, frame_wall_ms_ = 0;
};

/// What a caller knows of the frames it gave a Fusion, for conclude().
struct FusedFrames {
  std::string name;                   // the dataset's, for messages and statistics
  std::size_t total = 0;              // frames read (fused, lost, skipped)
  std::vector<StampedPose> truth;     // the frames' own poses, for the ATE of tracked ones
  std::vector<std::string> warnings;  // the reader's
  double decode_ms = 0;
  std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();
};

/// Fuses `source`'s frames into `fusion` in order until the options' max_frames are counted in
/// `run.total`, noting their own poses (truth) and read time in `run`; progress(i + 1, size)
/// after each. Lets reader and GPU errors through.
void fuse_frames(Fusion& fusion, const ingest::FrameSource& source, FusedFrames& run,
                 const Progress& progress = {});

/// The end of a reconstruction, whoever fed the frames (reconstruct(), or a live scan fused as
/// it arrived): preview from the last pose, marching cubes, mesh check and repair, statistics.
/// Throws std::invalid_argument when no frame was fused for want of a pose.
ReconstructResult conclude(const std::shared_ptr<gpu::Context>& ctx, Fusion& fusion,
                           const FusedFrames& frames);

}  // namespace fusion::pipeline
