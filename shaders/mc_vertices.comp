#version 450
// Marching cubes, pass 3: one vertex per distinct edge id, where the TSDF crosses zero along the
// edge (linear interpolation), with the normal from the TSDF gradient and the colour
// interpolated between the edge's voxels. A TSDF of exactly 0 is nudged half a quantum outward
// (as classification treats it), so vertices never coincide at a corner.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Params { MarchingParams p; };
layout(std430, binding = 1) readonly buffer Edges { uint edge_id[]; };
layout(std430, binding = 2) writeonly buffer Positions { vec4 positions[]; };
layout(std430, binding = 3) writeonly buffer Normals { vec4 normals[]; };
layout(std430, binding = 4) writeonly buffer Colors { uint colors[]; };

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  VolumeParams v = p.volume;
  VoxelData data = volume_data(v);
  uint id = edge_id[i];
  uint voxel = id / 3u;
  uint axis = id % 3u;
  uint plane = v.res_x * v.res_y;
  ivec3 a = ivec3(voxel % v.res_x, (voxel / v.res_x) % v.res_y, voxel / plane);
  ivec3 step = ivec3(axis == 0u ? 1 : 0, axis == 1u ? 1 : 0, axis == 2u ? 1 : 0);
  uvec2 va = data.voxels[voxel_index(v, a)];
  uvec2 vb = data.voxels[voxel_index(v, a + step)];
  const float half_quantum = 0.5 / 32767.0;
  float fa = voxel_tsdf(va), fb = voxel_tsdf(vb);
  if (fa == 0.0) fa = half_quantum;
  if (fb == 0.0) fb = half_quantum;
  float t = clamp(fa / (fa - fb), 0.0, 1.0);
  vec3 g = vec3(a) + t * vec3(step);
  positions[i] = vec4(vec3(v.origin_x, v.origin_y, v.origin_z) + (g + 0.5) * v.voxel_size, 1.0);
  vec3 n;
  // At the volume's border the gradient is unavailable: fall back to the edge's own direction.
  if (!sample_normal(v, data, g, n)) n = vec3(step) * (fb > fa ? 1.0 : -1.0);
  normals[i] = vec4(n, 0.0);
  uint wa = voxel_color_weight(va), wb = voxel_color_weight(vb);
  vec3 rgb = vec3(128.0);
  if (wa > 0u && wb > 0u) rgb = mix(voxel_rgb(va), voxel_rgb(vb), t);
  else if (wa > 0u) rgb = voxel_rgb(va);
  else if (wb > 0u) rgb = voxel_rgb(vb);
  uvec3 c = uvec3(clamp(round(rgb), 0.0, 255.0));
  colors[i] = c.r | (c.g << 8) | (c.b << 16) | ((wa > 0u || wb > 0u) ? (255u << 24) : 0u);
}
