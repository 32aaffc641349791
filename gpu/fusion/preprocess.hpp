#pragma once
// KinectFusion's surface measurement on the GPU: raw uint16 depth -> metres (clipped), a
// bilateral-filtered copy, a 3-level pyramid, and per level a vertex map and a normal map in the
// camera frame. The unfiltered metric depth is kept for TSDF integration (as PCL kinfu does);
// the filtered pyramid feeds tracking.

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "gpu/vk/buffer.hpp"
#include "gpu/vk/kernel.hpp"
#include "gpu/vk/sequence.hpp"
#include "proto/frame.hpp"

namespace fusion::gpu {

struct PreprocessOptions {
  float min_depth_m = 0.2f;  // depths outside [min, max] become invalid
  float max_depth_m = 5.0f;
  int bilateral_radius = 6;  // 13x13 window, as PCL kinfu
  float sigma_space_px = 4.5f;
  float sigma_depth_m = 0.03f;
  float pyramid_max_diff_m = 0.09f;  // 3 sigma_depth: PCL's pyrDown range test
  int levels = 3;
  bool filter = true;  // false: the pyramid starts from the unfiltered depth
};

/// Intrinsics of pyramid level `level` (0 = full resolution): focal lengths and principal point
/// halved per level, sizes floored. Exact for a pyramid whose level-l+1 pixel (x, y) is centred
/// on level-l pixel (2x, 2y).
proto::Intrinsics level_intrinsics(const proto::Intrinsics& base, int level);

/// One level of the pyramid; all buffers are device-local, row-major, width * height items.
struct PyramidLevel {
  proto::Intrinsics intrinsics;
  Buffer depth_m;   // float, 0 = invalid
  Buffer vertices;  // vec4 (x, y, z, w), camera frame, w = 1 valid / 0 invalid
  Buffer normals;   // vec4 (nx, ny, nz, w), unit, facing the camera, w = 1 valid / 0 invalid
};

/// A vec4 element of a vertex or normal map on the host.
using Vec4 = std::array<float, 4>;

class DepthPreprocessor {
 public:
  /// For frames of intrinsics.width x intrinsics.height; throws std::invalid_argument on bad
  /// intrinsics or options.
  DepthPreprocessor(std::shared_ptr<Context> ctx, const proto::Intrinsics& intrinsics,
                    PreprocessOptions options = {});

  /// Preprocesses one frame; results stay on the GPU. `raw` must hold width * height values;
  /// `depth_scale` is raw units per metre. Throws std::invalid_argument on wrong sizes.
  void run(std::span<const std::uint16_t> raw, float depth_scale);

  int levels() const { return static_cast<int>(levels_.size()); }
  const PyramidLevel& level(int i) const { return levels_.at(i); }
  /// The clipped, unfiltered depth in metres at full resolution (for integration).
  const Buffer& raw_depth_m() const { return depth_raw_m_; }
  const PreprocessOptions& options() const { return options_; }

  /// GPU milliseconds per stage of the last run(): upload, depth_to_meters, bilateral, pyramid,
  /// vertex_map, normal_map (stages run per level are summed).
  std::vector<Timing> stage_timings() const;

 private:
  std::shared_ptr<Context> ctx_;
  proto::Intrinsics intrinsics_;
  PreprocessOptions options_;
  Kernel to_meters_, bilateral_, pyramid_, vertex_map_, normal_map_;
  Buffer staging_;  // host-visible raw depth
  Buffer raw_;      // device-local raw depth
  Buffer depth_raw_m_;
  std::vector<PyramidLevel> levels_;
  Sequence seq_;
};

}  // namespace fusion::gpu
