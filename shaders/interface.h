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


// ---- TSDF volume (gpu/fusion/tsdf_volume.cpp) ----
// A dense grid of res_x * res_y * res_z voxels, axis-aligned in the world, voxel (x, y, z) centred
// at origin + (x + 0.5, y + 0.5, z + 0.5) * voxel_size and stored at index (z * res_y + y) * res_x
// + x as two words, reached through a buffer device address:
//   word 0: TSDF in [-1, 1] as int16 (x 32767) in the low half, integration weight in the high half
//   word 1: RGB8 colour in the low 24 bits, colour weight (0..255) in the high 8
// Weight 0 means never observed.
// Voxels per side of a brick of the occupancy grid that raycasts use to skip empty space: one uint
// per brick, nonzero once any of its voxels held a TSDF value below 1 (a surface's band).
#define FUSION_BRICK 8

struct VolumeParams {
  uint address_lo;  // buffer device address of the voxels
  uint address_hi;
  uint res_x;
  uint res_y;
  uint res_z;
  float voxel_size;
  float truncation;  // metres
  float origin_x;
  float origin_y;
  float origin_z;
};

// integrate.comp: one frame's metric depth (and colour) fused over the voxel box
// [box_min, box_min + box_size) that holds the camera frustum. Read from a storage buffer.
struct IntegrateParams {
  VolumeParams volume;
  uint box_min_x;
  uint box_min_y;
  uint box_min_z;
  uint box_size_x;
  uint box_size_y;
  uint box_size_z;
  // T_camera_world, row-major 3x4: camera = R * world + t.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint width;
  uint height;
  uint has_color;
  uint max_weight;        // integration weight cap (<= 65535)
  float color_band;       // colour is fused where |sdf| < color_band (metres)
  float near_m;           // camera depths integrated: [near_m, far_m]
  float far_m;
};

// raycast.comp: model maps seen from a camera. Read from a storage buffer.
struct RaycastParams {
  VolumeParams volume;
  // T_world_camera, row-major 3x4: world = R * camera + t.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint width;
  uint height;
  float near_m;       // rays start at this camera depth
  float far_m;        // and end at this one
  float fine_step;    // ray step (metres) near and behind surfaces
  float coarse_step;  // ray step through empty and unobserved space
  // Inside the truncation band a step is max(fine_step, tsdf * band_step): the TSDF is a
  // distance estimate in truncations, so a ray need not crawl from the band's edge to the surface.
  float band_step;
  uint with_colors;  // 0: leave the colour map 0 (tracking needs only vertices and normals)
};

// Words per case of the marching-cubes table (gpu/fusion/marching_cubes_table.hpp).
#define FUSION_MC_WORDS_PER_CASE 37

// mc_*.comp: marching cubes over the cubes [0, res - 1)^3 of the volume.
struct MarchingParams {
  VolumeParams volume;
  uint capacity;  // entries the output buffer holds (the count may exceed it: then rerun)
  uint count;     // entries of the input list
  uint pad0;
  uint pad1;
};


// icp.comp: one Gauss-Newton step of projective point-to-plane ICP at one pyramid level. The
// current frame's vertices and normals (camera frame) meet the model maps raycast at the previous
// pose (world frame). The 6x6 system is built in the current camera frame: unknown x = (w, v)
// with T_new = T * exp(x). Read from a storage buffer.
struct IcpParams {
  // Current estimate T_world_camera, row-major 3x4.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  // The model's camera: T_camera_world of the previous pose, row-major 3x4.
  float m00, m01, m02, mt0;
  float m10, m11, m12, mt1;
  float m20, m21, m22, mt2;
  float fx, fy, cx, cy;  // of the model maps
  uint width;            // of the current level's maps
  uint height;
  uint model_width;      // of the model maps (the finest level uses the half-size model)
  uint model_height;
  uint stride;           // use every stride-th pixel of the current level in x and y
  uint pad0;
  float max_distance_m;  // correspondences further apart are rejected
  float min_normal_cos;  // and those whose normals differ by more than acos of this
};

// Values each workgroup of icp.comp sums: 21 of the upper triangle of A^T A, 6 of A^T b, then
// the residual sum of squares, the inlier count and the count of valid current pixels.
#define FUSION_ICP_TERMS 30

#ifdef __cplusplus
static_assert(sizeof(VolumeParams) == 40);
}  // namespace fusion::shader
#endif

#endif  // FUSION_SHADERS_INTERFACE_H
