#pragma once
// KinectFusion's camera tracking on the GPU: frame-to-model projective point-to-plane ICP,
// coarse to fine over the depth pyramid, against model maps raycast from the TSDF volume at the
// previous pose. The 6x6 system is built in the current camera frame, summed on the GPU in a
// fixed order and solved on the host in double with column scaling; the scaled system's
// conditioning tells a scene that pins all six degrees of freedom from a plane or a sphere.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/volume.hpp"
#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"
#include "proto/frame.hpp"

namespace fusion::gpu {

struct TrackerOptions {
  std::array<int, 3> iterations{10, 5, 4};  // per pyramid level, 0 = finest; run coarse to fine
  float max_distance_m = 0.10f;             // correspondence rejection (KinectFusion: 0.1 m)
  float max_angle_deg = 20.0f;              // and normal-angle rejection
  std::size_t min_inliers = 300;            // at the finest level iterated
  double min_inlier_fraction = 0.15;        // of the current frame's valid vertices there
  double min_conditioning = 1e-4;           // smallest / largest eigenvalue of the scaled system
  double max_translation_m = 0.15;          // a larger jump between frames is implausible
  double max_rotation_deg = 20.0;
  float near_m = 0.2f, far_m = 6.0f;  // raycast range of the model maps
  // The finest level uses every n-th pixel in x and y: 4 samples it at the quarter-size model's
  // density. Against 2: ICP 35% cheaper, ATE TUM fr1_xyz 3.018 -> 3.036 mm, 7-Scenes redkitchen
  // 500-599 7.36 -> 7.32 mm, 500-799 19.83 -> 19.86 mm.
  std::uint32_t finest_stride = 4;
  // Pyramid level of the one model raycast every level associates against: 2 = quarter size
  // (160x120 for VGA). Point-to-plane residuals use the model's points and tangent planes, so a
  // coarser model samples the same surface more sparsely. Against half size (level 1) it was
  // 3.5x cheaper to raycast at the same ATE (TUM fr1_xyz 37 frames: 3.018 against 3.032 mm;
  // 7-Scenes redkitchen frames 500-599: 7.36 against 7.40 mm, 500-799: 19.83 against 19.67 mm).
  int model_level = 2;
  // A level stops iterating once a step moves less than both of these.
  double converged_m = 1e-4, converged_rad = 1e-4;
};

/// What tracking one frame found.
struct TrackResult {
  proto::Pose T_world_camera{};  // the estimate (the initial pose when lost)
  bool tracked = false;
  std::string status;  // "tracked", or why not: "too few inliers ...", "ill-conditioned ..."
  std::size_t inliers = 0;
  double inlier_fraction = 0;
  double rmse_m = 0;        // point-to-plane residual RMS of the inliers
  double conditioning = 0;  // of the last system solved at the finest level
  int iterations = 0;
};

class Tracker {
 public:
  Tracker(std::shared_ptr<Context> ctx, const proto::Intrinsics& intrinsics,
          TrackerOptions options = {});

  /// Tracks the frame held by `current` (preprocessed, with at least as many pyramid levels as
  /// iterated) against `volume` seen from `previous`, starting at `initial`.
  TrackResult track(const DepthPreprocessor& current, Volume& volume, const proto::Pose& previous,
                    const proto::Pose& initial);

  const TrackerOptions& options() const { return options_; }
  /// GPU milliseconds of the last track()'s ICP steps.
  double icp_ms() const { return icp_ms_; }
  /// GPU milliseconds of the last track()'s model raycast and the model's normal map.
  double raycast_ms() const { return raycast_ms_; }

 private:
  std::shared_ptr<Context> ctx_;
  proto::Intrinsics intrinsics_;
  TrackerOptions options_;
  Kernel icp_;
  Buffer params_;
  Kernel model_normal_map_;       // normal_map.comp over the model's depth map
  ModelMaps model_;               // raycast at options.model_level, shared by every level
  Buffer model_normals_;          // vec4 per model pixel, model camera frame (0 where invalid)
  std::vector<Buffer> partials_;  // per level, host-visible
  Sequence seq_;
  double icp_ms_ = 0, raycast_ms_ = 0;
};

/// Solves the normal equations of one ICP step (upper triangle of A^T A row by row, then A^T b,
/// as icp.comp sums them) with the rotation columns scaled by the scene's length; returns the
/// increment (w, v) and the scaled system's conditioning (smallest / largest eigenvalue; 0 when
/// singular).
struct IcpStep {
  std::array<double, 6> x{};
  double conditioning = 0;
};
IcpStep solve_icp(const std::array<double, 21>& AtA, const std::array<double, 6>& Atb);

/// T * exp(x) for an increment x = (w, v) in the camera frame (rotation by Rodrigues).
proto::Pose apply_increment(const proto::Pose& T, const std::array<double, 6>& x);

}  // namespace fusion::gpu
