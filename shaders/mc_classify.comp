#version 450
// Marching cubes, pass 1: find the active cubes (every corner observed, corners on both sides of
// the surface) and append (cube, case) to a list. Corner i is inside when its TSDF is negative;
// TSDF = 0 counts as outside, so no surface vertex lands exactly on a corner. Cubes with an
// unobserved corner are skipped: their zero weight is no surface, and fusing them would raise
// walls between seen and unseen space. The append order is not fixed; the host sorts the list.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 4) in;
layout(std430, binding = 0) readonly buffer Params { MarchingParams p; };
layout(std430, binding = 1) buffer Counter { uint active_count; };
layout(std430, binding = 2) writeonly buffer Active { uvec2 active_cubes[]; };

void main() {
  VolumeParams v = p.volume;
  ivec3 c = ivec3(gl_GlobalInvocationID);
  if (c.x + 1 >= int(v.res_x) || c.y + 1 >= int(v.res_y) || c.z + 1 >= int(v.res_z)) return;
  VoxelData data = volume_data(v);
  uint cube_case = 0u;
  for (int i = 0; i < 8; ++i) {
    uvec2 vox = data.voxels[voxel_index(v, c + ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1))];
    if (voxel_weight(vox) == 0u) return;
    if (voxel_tsdf(vox) < 0.0) cube_case |= 1u << i;
  }
  if (cube_case == 0u || cube_case == 255u) return;
  uint slot = atomicAdd(active_count, 1u);
  if (slot < p.capacity) active_cubes[slot] = uvec2(voxel_index(v, c), cube_case);
}
