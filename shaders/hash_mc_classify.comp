#version 450
// Marching cubes over the hashed volume, pass 1: one workgroup per listed block, one invocation
// per cube whose lowest corner is a voxel of that block. Corners in the +x, +y, +z neighbours are
// read through the hash table, so cubes across block seams are classified like any other. As in
// mc_classify.comp, a cube with an absent or unobserved corner is skipped and TSDF 0 is outside.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 4
#include "hash_volume.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 8) in;
layout(std430, binding = 0) readonly buffer Params { HashMarchParams p; };
layout(std430, binding = 1) readonly buffer Blocks { ivec4 blocks[]; };  // x, y, z, slot
layout(std430, binding = 2) buffer Counter { uint active_count; };
layout(std430, binding = 3) writeonly buffer Active { uvec2 active_cubes[]; };

void main() {
  uint bi = gl_WorkGroupID.x;
  if (bi >= p.count) return;
  ivec4 e = blocks[bi];
  HashVolumeParams v = p.volume;
  BlockPool pool = pool_of(v);
  ivec3 c = e.xyz * FUSION_BLOCK + ivec3(gl_LocalInvocationID);
  BlockCache neighbour = no_block();  // the own block is read directly, others through this
  uint cube_case = 0u;
  for (int i = 0; i < 8; ++i) {
    uvec2 vox;
    ivec3 q = c + ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    if (block_of(q) == e.xyz) {
      vox = pool.voxels[uint(e.w) * uint(FUSION_BLOCK_VOXELS) + local_index(q)];
    } else if (!fetch_voxel(v, pool, q, neighbour, vox)) {
      return;
    }
    if (voxel_weight(vox) == 0u) return;
    if (voxel_tsdf(vox) < 0.0) cube_case |= 1u << i;
  }
  if (cube_case == 0u || cube_case == 255u) return;
  uint slot = atomicAdd(active_count, 1u);
  if (slot < p.capacity)
    active_cubes[slot] = uvec2(bi * uint(FUSION_BLOCK_VOXELS) + local_index(c), cube_case);
}
