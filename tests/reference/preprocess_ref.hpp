#pragma once
// Plain C++ loops computing exactly what the preprocessing shaders compute: the oracle the GPU
// kernels are tested against and the baseline tests/bench/preprocess measures them against.

#include <cstdint>
#include <span>
#include <vector>

#include "gpu/fusion/preprocess.hpp"
#include "proto/frame.hpp"

namespace fusion::reference {

using gpu::Vec4;

std::vector<float> depth_to_meters(std::span<const std::uint16_t> raw, float depth_scale,
                                   float min_m, float max_m);
std::vector<float> bilateral(std::span<const float> depth, std::uint32_t w, std::uint32_t h,
                             int radius, float sigma_space_px, float sigma_depth_m);
std::vector<float> pyramid_down(std::span<const float> depth, std::uint32_t w, std::uint32_t h,
                                float max_diff_m);
std::vector<Vec4> vertex_map(std::span<const float> depth, const proto::Intrinsics& k);
std::vector<Vec4> normal_map(std::span<const Vec4> vertices, std::uint32_t w, std::uint32_t h);

struct Level {
  proto::Intrinsics intrinsics;
  std::vector<float> depth_m;
  std::vector<Vec4> vertices, normals;
};

/// The whole of DepthPreprocessor::run on the CPU.
std::vector<Level> preprocess(std::span<const std::uint16_t> raw, float depth_scale,
                              const proto::Intrinsics& k, const gpu::PreprocessOptions& o);

}  // namespace fusion::reference
