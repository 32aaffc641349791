#version 450
// Fuses one frame into the listed blocks of the hashed volume: one workgroup per block, the same
// projective TSDF update as the dense grid (fuse_voxel). Each voxel is written by one invocation
// only, so no atomics are needed.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "hash_volume.glsl"

layout(local_size_x = 8, local_size_y = 8) in;
layout(std430, binding = 0) readonly buffer Params { HashIntegrateParams p; };
layout(std430, binding = 1) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 2) readonly buffer Color { uint rgba[]; };
layout(std430, binding = 3) readonly buffer Blocks { ivec4 blocks[]; };  // x, y, z, slot

// One invocation per (x, y) column of a block, walking its 8 voxels in z: the parameters are read
// once per column (per-voxel reads of the parameter buffer dominated on SIMD drivers) and the
// camera-frame position advances by one column of R per voxel.
void main() {
  uint bi = gl_WorkGroupID.x;
  HashIntegrateParams q = p;
  if (bi >= q.block_count) return;
  ivec4 e = blocks[bi];
  HashVolumeParams v = q.volume;
  BlockPool pool = pool_of(v);
  ivec3 voxel = e.xyz * FUSION_BLOCK + ivec3(gl_LocalInvocationID.xy, 0);
  vec3 world = (vec3(voxel) + 0.5) * v.voxel_size;
  vec3 cam = vec3(dot(vec3(q.r00, q.r01, q.r02), world) + q.t0,
                  dot(vec3(q.r10, q.r11, q.r12), world) + q.t1,
                  dot(vec3(q.r20, q.r21, q.r22), world) + q.t2);
  vec3 dz = vec3(q.r02, q.r12, q.r22) * v.voxel_size;
  uint index = uint(e.w) * uint(FUSION_BLOCK_VOXELS) + local_index(voxel);
  for (int k = 0; k < FUSION_BLOCK; ++k, cam += dz, index += uint(FUSION_BLOCK * FUSION_BLOCK)) {
    if (!in_bounds(v, voxel + ivec3(0, 0, k))) continue;
    if (cam.z < q.near_m || cam.z > q.far_m) continue;
    int u = int(round(q.fx * cam.x / cam.z + q.cx));
    int w = int(round(q.fy * cam.y / cam.z + q.cy));
    if (u < 0 || w < 0 || u >= int(q.width) || w >= int(q.height)) continue;
    uint pix = uint(w) * q.width + uint(u);
    float d = depth_m[pix];
    if (d <= 0.0) continue;
    float sdf = d - cam.z;
    if (sdf < -v.truncation) continue;  // far behind the surface: occluded, leave it alone
    uvec2 vox = pool.voxels[index];
    bool colour = q.has_color != 0u && abs(sdf) < q.color_band;
    uint c = colour ? rgba[pix] : 0u;
    if (fuse_voxel(vox, sdf, v.truncation, q.max_weight, colour, c)) pool.voxels[index] = vox;
  }
}
