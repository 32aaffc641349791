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

// normal_map.comp: normals from central differences of the vertex map, facing the camera; it
// back-projects the neighbours' depths itself with the level's intrinsics.
struct NormalMapParams {
  uint width;
  uint height;
  float fx;
  float fy;
  float cx;
  float cy;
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
  uint with_colors;   // 0: leave the colour map 0
  uint with_normals;  // 0: leave the normal map 0 (tracking derives normals from the depths)
};

// ---- Hashed TSDF volume (gpu/fusion/hashed_volume.cpp) ----
// Voxels live in blocks of FUSION_BLOCK^3 (x fastest inside a block), the same two words per
// voxel as the dense grid. Voxel (x, y, z) is centred at (x + 0.5, y + 0.5, z + 0.5) * voxel_size
// in the world and lies in block floor((x, y, z) / FUSION_BLOCK). A block pool holds the voxels of
// the resident blocks, FUSION_BLOCK_VOXELS per slot, reached through a buffer device address. An
// open-addressing hash table (linear probing, a power-of-two size) maps block coordinates to slots:
// each entry is { uint64 key, uint slot, uint stamp }; key packs (x, y, z) + 2^20 into 21 bits each
// (x lowest), an empty entry's key is all ones. A key present in the table lies at most
// FUSION_HASH_MAX_PROBE entries past its home, so lookups stop there.
#define FUSION_BLOCK 8
#define FUSION_BLOCK_VOXELS 512
#define FUSION_BLOCK_COORD_LIMIT 1048576
#define FUSION_HASH_MAX_PROBE 128
// Entry slots that are no pool slot: a miss, a block just inserted (the host assigns its slot), a
// block swapped out to host memory, and one swapped out that this frame asked for again.
#define FUSION_SLOT_NONE 0xFFFFFFFFu
#define FUSION_SLOT_PENDING 0xFFFFFFFEu
#define FUSION_SLOT_HOST 0xFFFFFFFDu
#define FUSION_SLOT_WANTED 0xFFFFFFFCu
#define FUSION_SLOT_FIRST_SPECIAL 0xFFFFFFF0u

struct HashVolumeParams {
  uint pool_lo;     // buffer device address of the block pool
  uint pool_hi;
  uint table_mask;  // table entries - 1
  uint stamp;       // the current frame's number (1, 2, ...), marks entries touched this frame
  float voxel_size;
  float truncation;  // metres
  // Optional bounds in voxels, [min, max): voxels outside are not fused.
  int bound_min_x;
  int bound_min_y;
  int bound_min_z;
  int bound_max_x;
  int bound_max_y;
  int bound_max_z;
};

// hash_alloc.comp: every depth pixel inserts the blocks its truncation band touches and lists the
// entries touched this frame (once each) and those it inserted.
struct HashAllocParams {
  HashVolumeParams volume;
  // T_world_camera, row-major 3x4.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint width;
  uint height;
  uint new_capacity;      // entries the list of inserted entries holds
  uint touched_capacity;  // entries the list of touched entries holds
};
// Pixels per side of the tile one hash_alloc.comp invocation walks.
#define FUSION_ALLOC_TILE 4
// Counters of hash_alloc.comp, in a host-visible buffer of 4 uints.
#define FUSION_ALLOC_NEW 0
#define FUSION_ALLOC_TOUCHED 1
#define FUSION_ALLOC_OVERFLOW 2  // nonzero: a key found no entry within FUSION_HASH_MAX_PROBE
#define FUSION_ALLOC_OUTSIDE 3   // blocks beyond FUSION_BLOCK_COORD_LIMIT, not inserted

// hash_integrate.comp: one workgroup per listed block { x, y, z, slot }.
struct HashIntegrateParams {
  HashVolumeParams volume;
  // T_camera_world, row-major 3x4: camera = R * world + t.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint width;
  uint height;
  uint has_color;
  uint max_weight;
  float color_band;
  float near_m;
  float far_m;
  uint block_count;
};

// hash_raycast.comp: as RaycastParams, over the hashed volume.
struct HashRaycastParams {
  HashVolumeParams volume;
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint width;
  uint height;
  float near_m;
  float far_m;
  float fine_step;
  float coarse_step;
  float band_step;
  uint with_colors;
  uint range_tiles_x;  // tiles per row of the depth ranges
  uint with_normals;
};

// hash_ranges.comp: per FUSION_RANGE_TILE^2-pixel tile of a camera, the camera depths between
// which its rays meet resident blocks.
#define FUSION_RANGE_TILE 8
struct HashRangeParams {
  // T_camera_world, row-major 3x4: camera = R * world + t.
  float r00, r01, r02, t0;
  float r10, r11, r12, t1;
  float r20, r21, r22, t2;
  float fx, fy, cx, cy;
  uint tiles_x;
  uint tiles_y;
  uint slots;  // entries of the slot list
  float voxel_size;
  float near_m;
  float far_m;
};

// hash_mc_*.comp: marching cubes over listed blocks; a cube belongs to the block of its lowest
// corner. Edge ids are 3 * (block id * FUSION_BLOCK_VOXELS + voxel in block) + axis of the
// edge's lower voxel, with the host's block ids (slot_block[] maps a slot to its block id).
struct HashMarchParams {
  HashVolumeParams volume;
  uint capacity;  // entries the output list holds
  uint count;     // entries of the input list
  uint pad0;
  uint pad1;
};

// hash_blocks.comp: per listed pool slot, mode 0 clears the block (weight 0), 1 copies it from
// the staging area (swapped back in), 2 copies it to the staging area (swapped out).
struct HashBlockOpParams {
  uint pool_lo;
  uint pool_hi;
  uint staging_lo;
  uint staging_hi;
  uint count;
  uint mode;
};

// hash_table_write.comp: entries[index].slot = slot for each listed (index, slot).
struct HashTableWriteParams {
  uint count;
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
// current frame's depths and normals (camera frame) meet the model maps raycast at the previous
// pose (depths, and normals from them in the model camera's frame, as for the current frame). Points are back-projected from depths in the
// kernel: on SIMD drivers (lavapipe) every vec4 read costs four gathers, so one float per point
// instead of a vec4 halves the kernel's reads. The 6x6 system is built in the current camera
// frame: unknown x = (w, v) with T_new = T * exp(x). Read from a storage buffer.
struct IcpParams {
  // The model camera from the current one: T_world_model^-1 * T (T the current estimate of
  // T_world_camera), row-major 3x4.
  float m00, m01, m02, mt0;
  float m10, m11, m12, mt1;
  float m20, m21, m22, mt2;
  // Its inverse, the current camera from the model's, row-major 3x4.
  float c00, c01, c02, ct0;
  float c10, c11, c12, ct1;
  float c20, c21, c22, ct2;
  float fx, fy, cx, cy;          // of the model maps
  float cur_fx, cur_fy, cur_cx, cur_cy;  // of the current level
  uint width;            // of the current level's maps
  uint height;
  uint model_width;      // of the model maps (one coarse raycast serves every level)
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
static_assert(sizeof(HashVolumeParams) == 48);
}  // namespace fusion::shader
#endif

#endif  // FUSION_SHADERS_INTERFACE_H
