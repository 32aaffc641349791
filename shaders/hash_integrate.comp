#version 450
// Fuses one frame into the listed blocks of the hashed volume: one workgroup per block, one
// invocation per voxel, the same projective TSDF update as the dense grid (fuse_voxel). Each voxel
// is written by one invocation only, so no atomics are needed.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "hash_volume.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 8) in;
layout(std430, binding = 0) readonly buffer Params { HashIntegrateParams p; };
layout(std430, binding = 1) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 2) readonly buffer Color { uint rgba[]; };
layout(std430, binding = 3) readonly buffer Blocks { ivec4 blocks[]; };  // x, y, z, slot

void main() {
  uint bi = gl_WorkGroupID.x;
  if (bi >= p.block_count) return;
  ivec4 e = blocks[bi];
  HashVolumeParams v = p.volume;
  ivec3 voxel = e.xyz * FUSION_BLOCK + ivec3(gl_LocalInvocationID);
  if (!in_bounds(v, voxel)) return;
  vec3 world = (vec3(voxel) + 0.5) * v.voxel_size;
  vec3 cam = vec3(dot(vec3(p.r00, p.r01, p.r02), world) + p.t0,
                  dot(vec3(p.r10, p.r11, p.r12), world) + p.t1,
                  dot(vec3(p.r20, p.r21, p.r22), world) + p.t2);
  if (cam.z < p.near_m || cam.z > p.far_m) return;
  int u = int(round(p.fx * cam.x / cam.z + p.cx));
  int w = int(round(p.fy * cam.y / cam.z + p.cy));
  if (u < 0 || w < 0 || u >= int(p.width) || w >= int(p.height)) return;
  uint pix = uint(w) * p.width + uint(u);
  float d = depth_m[pix];
  if (d <= 0.0) return;
  float sdf = d - cam.z;
  if (sdf < -v.truncation) return;  // far behind the surface: occluded, leave it alone
  BlockPool pool = pool_of(v);
  uint index = uint(e.w) * uint(FUSION_BLOCK_VOXELS) + local_index(voxel);
  uvec2 vox = pool.voxels[index];
  bool colour = p.has_color != 0u && abs(sdf) < p.color_band;
  uint c = colour ? rgba[pix] : 0u;
  if (fuse_voxel(vox, sdf, v.truncation, p.max_weight, colour, c)) pool.voxels[index] = vox;
}
