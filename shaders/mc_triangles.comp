#version 450
// Marching cubes, pass 2: each active cube writes its triangles' corners as global edge ids,
// 3 * (index of the edge's lower voxel) + axis: every cube owns the +x, +y, +z edges of its
// lower corner, so cubes sharing an edge name it alike and the host welds vertices by id.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Params { MarchingParams p; };
layout(std430, binding = 1) readonly buffer Active { uvec2 active_cubes[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint first_triangle[]; };
layout(std430, binding = 3) readonly buffer Table { uint table[]; };
layout(std430, binding = 4) writeonly buffer Corners { uint corner_edge[]; };

const uint WORDS_PER_CASE = FUSION_MC_WORDS_PER_CASE;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  VolumeParams v = p.volume;
  uint cube = active_cubes[i].x;
  uint cube_case = active_cubes[i].y;
  uint plane = v.res_x * v.res_y;
  ivec3 c = ivec3(cube % v.res_x, (cube / v.res_x) % v.res_y, cube / plane);
  uint base = cube_case * WORDS_PER_CASE;
  uint n = table[base];
  uint out_base = first_triangle[i] * 3u;
  for (uint k = 0u; k < 3u * n; ++k) {
    uint e = table[base + 1u + k];
    uint desc = table[256u * WORDS_PER_CASE + e];
    uint corner = desc & 7u;
    uint axis = desc >> 3;
    ivec3 lower = c + ivec3(corner & 1u, (corner >> 1) & 1u, (corner >> 2) & 1u);
    corner_edge[out_base + k] = voxel_index(v, lower) * 3u + axis;
  }
}
