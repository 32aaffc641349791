#pragma once
// The data contract every layer shares: camera intrinsics and one RGB-D frame as it arrives
// from a reader, an upload or the Kinect. Plain values, no logic beyond trivial accessors.

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

namespace fusion::proto {

/// Pinhole intrinsics of a depth image, in pixels; pixel centres at integer coordinates.
struct Intrinsics {
  std::uint32_t width = 0;
  std::uint32_t height = 0;
  float fx = 0, fy = 0, cx = 0, cy = 0;
};

/// Row-major 4x4 rigid transform T_world_camera (camera-to-world), metres.
using Pose = std::array<double, 16>;

/// One RGB-D frame. Depth 0 means "no measurement"; colour, when present, is registered to
/// depth and has the same size.
struct Frame {
  Intrinsics intrinsics;
  std::vector<std::uint16_t> depth;  // width * height raw units, row-major
  float depth_scale = 5000.0f;       // raw units per metre (TUM: 5000, Kinect mm: 1000)
  std::vector<std::uint8_t> color;   // width * height * 3 RGB8, or empty
  double timestamp = 0;              // seconds
  std::optional<Pose> T_world_camera;
};

}  // namespace fusion::proto
