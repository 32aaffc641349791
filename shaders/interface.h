// The host/shader contract: push-constant blocks of every compute shader, written once and
// included by both GLSL (GL_GOOGLE_include_directive) and C++ (gpu/). Only 4-byte scalars are
// used, so std430 (push constants) and C++ agree on every offset without padding rules.
#ifndef FUSION_SHADERS_INTERFACE_H
#define FUSION_SHADERS_INTERFACE_H

#ifdef __cplusplus
#include <cstdint>
namespace fusion::shader {
using uint = std::uint32_t;
// Used without a trailing semicolon (GLSL rejects a stray one).
// Vulkan guarantees 128 bytes of push constants; every block must fit in that.
#define FUSION_PUSH_BLOCK(T)                                                      \
  static_assert(sizeof(T) <= 128, #T " exceeds the 128-byte push-constant limit"); \
  static_assert(sizeof(T) % 4 == 0, #T " must be a whole number of 4-byte words");
#else
#define FUSION_PUSH_BLOCK(T)
#endif

// Shared by the preprocessing kernels: one image level of width x height pixels.

// depth_to_meters.comp: raw uint16 depth (two per uint32 word) -> metres, 0 = invalid.
struct DepthToMetersParams {
  uint width;
  uint height;
  float inv_depth_scale;  // metres per raw unit (1 / units-per-metre)
  float min_depth_m;      // raw depths outside [min, max] become invalid
  float max_depth_m;
};
FUSION_PUSH_BLOCK(DepthToMetersParams)

// bilateral.comp: edge-preserving filter of a metric depth image.
struct BilateralParams {
  uint width;
  uint height;
  int radius;               // window is (2 radius + 1)^2 pixels
  float inv_2sigma_space2;  // 1 / (2 sigma_space^2), sigma in pixels
  float inv_2sigma_depth2;  // 1 / (2 sigma_depth^2), sigma in metres
};
FUSION_PUSH_BLOCK(BilateralParams)

// pyramid_down.comp: half-resolution level by averaging, around source pixel (2x, 2y), the
// valid depths of a 5x5 window that lie within max_diff_m of the centre depth.
struct PyramidParams {
  uint src_width;
  uint src_height;
  uint dst_width;
  uint dst_height;
  float max_diff_m;
};
FUSION_PUSH_BLOCK(PyramidParams)

// vertex_map.comp: V(u, v) = D(u, v) K^-1 [u, v, 1]; w = 1 valid, w = 0 invalid.
struct VertexMapParams {
  uint width;
  uint height;
  float fx;
  float fy;
  float cx;
  float cy;
};
FUSION_PUSH_BLOCK(VertexMapParams)

// normal_map.comp: normals from central differences of the vertex map, facing the camera.
struct NormalMapParams {
  uint width;
  uint height;
};
FUSION_PUSH_BLOCK(NormalMapParams)

#ifdef __cplusplus
}  // namespace fusion::shader
#endif

#endif  // FUSION_SHADERS_INTERFACE_H
