#pragma once
// TUM RGB-D benchmark folders (https://vision.in.tum.de/data/datasets/rgbd-dataset): rgb.txt
// and depth.txt list "timestamp file" lines, groundtruth.txt (optional) "t tx ty tz qx qy qz qw"
// camera-to-world poses; depth is 16-bit PNG at 5000 units per metre.

#include <array>
#include <filesystem>
#include <memory>
#include <optional>
#include <vector>

#include "proto/frame.hpp"
#include "server/ingest/frame_source.hpp"
#include "server/ingest/open_dataset.hpp"

namespace fusion::ingest {

/// TUM's recommended defaults (the ROS Kinect calibration); fr1 itself is 517.3, 516.5, 318.6,
/// 255.3 and fr2 520.9, 521.0, 325.1, 249.7. Width and height come from the depth images.
inline constexpr proto::Intrinsics kTumDefaultIntrinsics{
    .fx = 525.0f, .fy = 525.0f, .cx = 319.5f, .cy = 239.5f};
inline constexpr float kTumDepthScale = 5000.0f;

/// One ground-truth sample: time, translation and unit quaternion (x, y, z, w), camera-to-world.
struct TumPoseSample {
  double t = 0;
  std::array<double, 3> translation{};
  std::array<double, 4> rotation{0, 0, 0, 1};
};

/// Reads a TUM trajectory file (groundtruth.txt, or an estimate in the same format), sorted by
/// time, quaternions normalised. DatasetError naming file and line on malformed text.
std::vector<TumPoseSample> read_tum_trajectory(const std::filesystem::path& path);

/// The row-major 4x4 matrix of a sample.
proto::Pose tum_pose_matrix(const TumPoseSample& sample);

/// The pose at time t: interpolated (linear translation, quaternion slerp) between the samples
/// that bracket t when both are within max_dt of it, else the nearest sample within max_dt,
/// else nullopt. `trajectory` must be sorted by time.
std::optional<proto::Pose> tum_pose_at(const std::vector<TumPoseSample>& trajectory, double t,
                                       double max_dt);

/// Parses the lists of `dir`, pairs every depth image with the colour image nearest in time
/// (within options.max_color_time_difference) and the ground-truth pose at its timestamp, and
/// checks that the listed files exist. Frames are in depth-timestamp order, timestamps are the
/// depth images' (seconds, as in the lists).
DatasetIndex index_tum(const std::filesystem::path& dir, const DatasetOptions& options);

/// A lazy reader over index_tum(dir, options).
std::unique_ptr<FrameSource> open_tum(const std::filesystem::path& dir,
                                      const DatasetOptions& options = {});

}  // namespace fusion::ingest
