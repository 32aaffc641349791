#pragma once
// Camera trajectories: TUM-format files ("t tx ty tz qx qy qz qw", camera-to-world) and the
// absolute trajectory error (ATE) of an estimate against ground truth after rigid alignment.

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "proto/frame.hpp"

namespace fusion::pipeline {

struct StampedPose {
  double t = 0;  // seconds (7-Scenes: the frame index)
  proto::Pose T_world_camera{};
};

/// `trajectory` in TUM format, as write_trajectory writes it.
std::string format_trajectory(const std::vector<StampedPose>& trajectory);
/// Writes `trajectory` in TUM format (atomically).
void write_trajectory(const std::filesystem::path& path,
                      const std::vector<StampedPose>& trajectory);
/// Reads a TUM-format trajectory (comments allowed); throws naming the file and line.
std::vector<StampedPose> read_trajectory(const std::filesystem::path& path);

struct AteResult {
  double rmse_m = 0, mean_m = 0, median_m = 0, max_m = 0;
  std::size_t matched = 0;  // estimate poses with a ground-truth pose within max_dt
  std::size_t estimated = 0;
};

/// ATE: each estimated pose is matched to the ground-truth pose nearest in time (within max_dt
/// seconds); the estimate's positions are rigidly aligned to the truth's (Umeyama, no scale);
/// the statistics are of the remaining position differences. Throws std::invalid_argument with
/// fewer than three matches.
AteResult absolute_trajectory_error(const std::vector<StampedPose>& estimate,
                                    const std::vector<StampedPose>& ground_truth,
                                    double max_dt = 0.02);

}  // namespace fusion::pipeline
