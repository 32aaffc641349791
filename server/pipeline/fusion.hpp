#pragma once
// The fusion stages of a scan in one object (think nvblox's Mapper): add_frame() preprocesses a
// frame, tracks it against the model (or takes its given pose) and integrates it; mesh(),
// preview() and stats() read the model at any time. It holds the volume by the gpu::Volume
// interface, made by make_volume() from the options at the first fused frame, so the CLI, scan
// jobs and live scans fuse a frame the moment it arrives.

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
  bool preview(const proto::Pose& pose, ingest::Image8& shaded, ingest::Image8& color);
  /// Frames, tracking, volume memory and per-stage milliseconds so far.
  nlohmann::json stats() const;

  bool has_model() const { return volume_ != nullptr; }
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
  proto::Pose last_pose_{};
  std::vector<StampedPose> trajectory_;
  std::size_t frames_ = 0, fused_ = 0, skipped_ = 0, lost_ = 0;
  nlohmann::json lost_frames_ = nlohmann::json::array();
  std::uint64_t integrated_voxels_ = 0;
  double preprocess_gpu_ms_ = 0, allocate_gpu_ms_ = 0, integrate_gpu_ms_ = 0, icp_gpu_ms_ = 0,
         track_raycast_gpu_ms_ = 0, track_wall_ms_ = 0, frame_wall_ms_ = 0;
};

}  // namespace fusion::pipeline
