#version 450
// Marching cubes over the hashed volume, pass 3: one vertex per distinct edge id, where the TSDF
// crosses zero along the edge, with the normal from the TSDF gradient and the interpolated colour
// (as mc_vertices.comp; the edge's far voxel may lie in the next block).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 5
#include "hash_volume.glsl"

layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Params { HashMarchParams p; };
layout(std430, binding = 1) readonly buffer Edges { uint edge_id[]; };
layout(std430, binding = 2) writeonly buffer Positions { vec4 positions[]; };
layout(std430, binding = 3) writeonly buffer Normals { vec4 normals[]; };
layout(std430, binding = 4) writeonly buffer Colors { uint colors[]; };
layout(std430, binding = 6) readonly buffer BlockInfo { ivec4 block_info[]; };  // by block id

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  HashVolumeParams v = p.volume;
  BlockPool pool = pool_of(v);
  uint id = edge_id[i];
  uint axis = id % 3u;
  uint voxel = id / 3u;
  ivec4 info = block_info[voxel / uint(FUSION_BLOCK_VOXELS)];
  ivec3 a = info.xyz * FUSION_BLOCK + local_coords(voxel % uint(FUSION_BLOCK_VOXELS));
  ivec3 step = ivec3(axis == 0u ? 1 : 0, axis == 1u ? 1 : 0, axis == 2u ? 1 : 0);
  BlockCache cache = BlockCache(info.xyz, uint(info.w));
  uvec2 va, vb;
  fetch_voxel(v, pool, a, cache, va);
  fetch_voxel(v, pool, a + step, cache, vb);
  const float half_quantum = 0.5 / 32767.0;
  float fa = voxel_tsdf(va), fb = voxel_tsdf(vb);
  if (fa == 0.0) fa = half_quantum;
  if (fb == 0.0) fb = half_quantum;
  float t = clamp(fa / (fa - fb), 0.0, 1.0);
  vec3 g = vec3(a) + t * vec3(step);
  positions[i] = vec4(grid_to_world(v, g), 1.0);
  vec3 n;
  // Where the gradient is unavailable (next to unobserved space): the edge's own direction.
  if (!sample_normal_h(v, pool, g, cache, n)) n = vec3(step) * (fb > fa ? 1.0 : -1.0);
  normals[i] = vec4(n, 0.0);
  uint wa = voxel_color_weight(va), wb = voxel_color_weight(vb);
  vec3 rgb = vec3(128.0);
  if (wa > 0u && wb > 0u) rgb = mix(voxel_rgb(va), voxel_rgb(vb), t);
  else if (wa > 0u) rgb = voxel_rgb(va);
  else if (wb > 0u) rgb = voxel_rgb(vb);
  uvec3 c = uvec3(clamp(round(rgb), 0.0, 255.0));
  colors[i] = c.r | (c.g << 8) | (c.b << 16) | ((wa > 0u || wb > 0u) ? (255u << 24) : 0u);
}
