#version 450
// Moves whole blocks of the hashed volume's pool (HashBlockOpParams): clears new blocks, copies
// blocks swapped back in from a staging area, and copies blocks being swapped out to one. One
// workgroup per listed slot; staging item i holds the i-th listed block.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"

layout(local_size_x = 64) in;
layout(push_constant) uniform Push { HashBlockOpParams p; };
layout(std430, binding = 0) readonly buffer Slots { uint slots[]; };
layout(buffer_reference, std430, buffer_reference_align = 8) buffer Voxels { uvec2 voxels[]; };

void main() {
  uint i = gl_WorkGroupID.x;
  if (i >= p.count) return;
  Voxels pool = Voxels(uvec2(p.pool_lo, p.pool_hi));
  uint dst = slots[i] * uint(FUSION_BLOCK_VOXELS);
  uint src = i * uint(FUSION_BLOCK_VOXELS);
  for (uint k = gl_LocalInvocationID.x; k < uint(FUSION_BLOCK_VOXELS); k += 64u) {
    if (p.mode == 0u) {
      pool.voxels[dst + k] = uvec2(0u);
    } else {
      Voxels staging = Voxels(uvec2(p.staging_lo, p.staging_hi));
      if (p.mode == 1u)
        pool.voxels[dst + k] = staging.voxels[src + k];
      else
        staging.voxels[src + k] = pool.voxels[dst + k];
    }
  }
}
