#include "gpu/fusion/preprocess.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "shaders/interface.h"

namespace fusion::gpu {
namespace {

// Pixels per workgroup of bilateral.comp (its TILE_W x TILE_H).
constexpr std::uint32_t kBilateralTileW = 64, kBilateralTileH = 16;

constexpr const char* kStages[] = {"upload",  "depth_to_meters", "bilateral",
                                   "pyramid", "vertex_map",      "normal_map"};

void validate(const proto::Intrinsics& k, const PreprocessOptions& o) {
  auto bad = [](const std::string& what) { throw std::invalid_argument("preprocess: " + what); };
  if (k.width < 4 || k.height < 4)
    bad("image size " + std::to_string(k.width) + "x" + std::to_string(k.height) + " is below 4x4");
  if (!(k.fx > 0) || !(k.fy > 0) || !std::isfinite(k.fx) || !std::isfinite(k.fy))
    bad("focal lengths fx, fy must be positive and finite");
  if (!std::isfinite(k.cx) || !std::isfinite(k.cy)) bad("principal point cx, cy must be finite");
  if (o.levels < 1 || o.levels > 8) bad("levels must be in 1..8");
  if ((k.width >> (o.levels - 1)) < 4 || (k.height >> (o.levels - 1)) < 4)
    bad("image too small for " + std::to_string(o.levels) + " pyramid levels");
  if (!(o.min_depth_m >= 0) || !(o.max_depth_m > o.min_depth_m))
    bad("need 0 <= min_depth_m < max_depth_m");
  if (o.bilateral_radius < 0 || o.bilateral_radius > 16) bad("bilateral_radius must be in 0..16");
  if (!(o.sigma_space_px > 0) || !(o.sigma_depth_m > 0)) bad("bilateral sigmas must be positive");
  if (!(o.pyramid_max_diff_m > 0)) bad("pyramid_max_diff_m must be positive");
}

std::uint64_t pixels(const proto::Intrinsics& k) {
  return std::uint64_t(k.width) * k.height;
}

}  // namespace

proto::Intrinsics level_intrinsics(const proto::Intrinsics& base, int level) {
  proto::Intrinsics k = base;
  float s = std::ldexp(1.0f, -level);
  k.width = base.width >> level;
  k.height = base.height >> level;
  k.fx = base.fx * s;
  k.fy = base.fy * s;
  k.cx = base.cx * s;
  k.cy = base.cy * s;
  return k;
}

DepthPreprocessor::DepthPreprocessor(std::shared_ptr<Context> ctx,
                                     const proto::Intrinsics& intrinsics, PreprocessOptions options)
    : ctx_(ctx),
      intrinsics_(intrinsics),
      options_((validate(intrinsics, options), options)),
      to_meters_(ctx, "depth_to_meters", sizeof(shader::DepthToMetersParams)),
      bilateral_(ctx, "bilateral", sizeof(shader::BilateralParams),
                 {SpecConstant::i32(0, options_.bilateral_radius)}),
      pyramid_(ctx, "pyramid_down", sizeof(shader::PyramidParams)),
      vertex_map_(ctx, "vertex_map", sizeof(shader::VertexMapParams)),
      normal_map_(ctx, "normal_map", sizeof(shader::NormalMapParams)),
      // Raw depth is packed two pixels per 32-bit word; round up to whole words.
      staging_(ctx, (pixels(intrinsics) + 1) / 2 * 4, Memory::HostVisible, "raw depth (staging)"),
      raw_(ctx, (pixels(intrinsics) + 1) / 2 * 4, Memory::DeviceLocal, "raw depth"),
      depth_raw_m_(ctx, pixels(intrinsics) * sizeof(float), Memory::DeviceLocal, "depth_m"),
      seq_(ctx) {
  for (int l = 0; l < options_.levels; ++l) {
    proto::Intrinsics k = level_intrinsics(intrinsics_, l);
    std::string tag = " (level " + std::to_string(l) + ")";
    levels_.push_back(
        PyramidLevel{k, Buffer(ctx, pixels(k) * sizeof(float), Memory::DeviceLocal, "depth" + tag),
                     Buffer(ctx, pixels(k) * sizeof(Vec4), Memory::DeviceLocal, "vertices" + tag),
                     Buffer(ctx, pixels(k) * sizeof(Vec4), Memory::DeviceLocal, "normals" + tag)});
  }
}

void DepthPreprocessor::run(std::span<const std::uint16_t> raw, float depth_scale) {
  if (raw.size() != pixels(intrinsics_))
    throw std::invalid_argument("preprocess: depth image has " + std::to_string(raw.size()) +
                                " pixels, expected " + std::to_string(intrinsics_.width) + "x" +
                                std::to_string(intrinsics_.height) + " = " +
                                std::to_string(pixels(intrinsics_)));
  if (!(depth_scale > 0) || !std::isfinite(depth_scale))
    throw std::invalid_argument("preprocess: depth_scale must be positive (raw units per metre)");

  staging_.write_bytes(raw.data(), raw.size_bytes());
  const std::uint32_t w = intrinsics_.width, h = intrinsics_.height;

  seq_.copy(staging_, raw_, staging_.size(), 0, 0, "upload");
  shader::DepthToMetersParams m{w, h, 1.0f / depth_scale, options_.min_depth_m,
                                options_.max_depth_m};
  seq_.dispatch(to_meters_, {&raw_, &depth_raw_m_}, m, groups_for(to_meters_, w, h),
                "depth_to_meters");

  if (options_.filter) {
    const float ss = options_.sigma_space_px, sd = options_.sigma_depth_m;
    shader::BilateralParams b{w, h, options_.bilateral_radius, 1.0f / (2 * ss * ss),
                              1.0f / (2 * sd * sd)};
    seq_.dispatch(bilateral_, {&depth_raw_m_, &levels_[0].depth_m}, b,
                  Groups{(w + kBilateralTileW - 1) / kBilateralTileW,
                         (h + kBilateralTileH - 1) / kBilateralTileH, 1},
                  "bilateral");
  } else {
    seq_.copy(depth_raw_m_, levels_[0].depth_m, depth_raw_m_.size());
  }

  for (std::size_t l = 1; l < levels_.size(); ++l) {
    const proto::Intrinsics& src = levels_[l - 1].intrinsics;
    const proto::Intrinsics& dst = levels_[l].intrinsics;
    shader::PyramidParams p{src.width, src.height, dst.width, dst.height,
                            options_.pyramid_max_diff_m};
    seq_.dispatch(pyramid_, {&levels_[l - 1].depth_m, &levels_[l].depth_m}, p,
                  groups_for(pyramid_, dst.width, dst.height), "pyramid");
  }
  for (PyramidLevel& lv : levels_) {
    const proto::Intrinsics& k = lv.intrinsics;
    shader::VertexMapParams v{k.width, k.height, k.fx, k.fy, k.cx, k.cy};
    seq_.dispatch(vertex_map_, {&lv.depth_m, &lv.vertices}, v,
                  groups_for(vertex_map_, k.width, k.height), "vertex_map");
    shader::NormalMapParams n{k.width, k.height, k.fx, k.fy, k.cx, k.cy};
    seq_.dispatch(normal_map_, {&lv.depth_m, &lv.normals}, n,
                  groups_for(normal_map_, k.width, k.height), "normal_map");
  }
  seq_.submit();
}

std::vector<Timing> DepthPreprocessor::stage_timings() const {
  std::vector<Timing> out;
  for (const char* stage : kStages) out.push_back({stage, seq_.ms(stage)});
  return out;
}

}  // namespace fusion::gpu
