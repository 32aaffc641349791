#version 450
// Marching cubes over the hashed volume, pass 2: each active cube writes its triangles' corners
// as edge ids (interface.h, HashMarchParams): an edge is named by its lower voxel's block id and
// place in the block, so the cubes on both sides of a block seam name a shared edge alike.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 6
#include "hash_volume.glsl"

layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Params { HashMarchParams p; };
layout(std430, binding = 1) readonly buffer Blocks { ivec4 blocks[]; };
layout(std430, binding = 2) readonly buffer Active { uvec2 active_cubes[]; };
layout(std430, binding = 3) readonly buffer Offsets { uint first_triangle[]; };
layout(std430, binding = 4) readonly buffer Table { uint table[]; };
layout(std430, binding = 5) writeonly buffer Corners { uint corner_edge[]; };
layout(std430, binding = 7) readonly buffer SlotBlocks { uint slot_block[]; };

const uint WORDS_PER_CASE = FUSION_MC_WORDS_PER_CASE;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  HashVolumeParams v = p.volume;
  uint packed = active_cubes[i].x;
  uint cube_case = active_cubes[i].y;
  ivec4 e = blocks[packed / uint(FUSION_BLOCK_VOXELS)];
  ivec3 c = e.xyz * FUSION_BLOCK + local_coords(packed % uint(FUSION_BLOCK_VOXELS));
  BlockCache cache = BlockCache(e.xyz, uint(e.w));
  uint base = cube_case * WORDS_PER_CASE;
  uint n = table[base];
  uint out_base = first_triangle[i] * 3u;
  for (uint k = 0u; k < 3u * n; ++k) {
    uint edge = table[base + 1u + k];
    uint desc = table[256u * WORDS_PER_CASE + edge];
    uint corner = desc & 7u;
    uint axis = desc >> 3;
    ivec3 lower = c + ivec3(corner & 1u, (corner >> 1) & 1u, (corner >> 2) & 1u);
    ivec3 b = block_of(lower);
    if (b != cache.block) {
      cache.block = b;
      cache.slot = find_slot(v, b);  // resident: classification read this corner
    }
    uint id = slot_block[cache.slot] * uint(FUSION_BLOCK_VOXELS) + local_index(lower);
    corner_edge[out_base + k] = id * 3u + axis;
  }
}
