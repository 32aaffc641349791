// TSDF volume access shared by integrate, raycast and marching cubes (layout in interface.h).
// Include after interface.h; needs GL_EXT_buffer_reference and GL_EXT_buffer_reference_uvec2.
#ifndef FUSION_VOLUME_GLSL
#define FUSION_VOLUME_GLSL

#include "tsdf_voxel.glsl"

layout(buffer_reference, std430, buffer_reference_align = 8) buffer VoxelData { uvec2 voxels[]; };

VoxelData volume_data(VolumeParams v) { return VoxelData(uvec2(v.address_lo, v.address_hi)); }

uint voxel_index(VolumeParams v, ivec3 p) {
  return (uint(p.z) * v.res_y + uint(p.y)) * v.res_x + uint(p.x);
}

bool in_volume(VolumeParams v, ivec3 p) {
  return all(greaterThanEqual(p, ivec3(0))) && p.x < int(v.res_x) && p.y < int(v.res_y) &&
         p.z < int(v.res_z);
}

// The occupancy brick of voxel p (see FUSION_BRICK) and the brick grid's size.
uvec3 brick_grid(VolumeParams v) {
  return (uvec3(v.res_x, v.res_y, v.res_z) + uint(FUSION_BRICK - 1)) / uint(FUSION_BRICK);
}
uint brick_index(VolumeParams v, ivec3 p) {
  uvec3 b = uvec3(p) / uint(FUSION_BRICK), n = brick_grid(v);
  return (b.z * n.y + b.y) * n.x + b.x;
}

// Position in voxel coordinates (voxel centres at integers) of a world point.
vec3 to_grid(VolumeParams v, vec3 world) {
  return (world - vec3(v.origin_x, v.origin_y, v.origin_z)) / v.voxel_size - 0.5;
}

// Trilinear TSDF at grid position g; false where g is outside the grid or a corner is unobserved.
bool sample_tsdf(VolumeParams v, VoxelData data, vec3 g, out float tsdf) {
  ivec3 b = ivec3(floor(g));
  if (b.x < 0 || b.y < 0 || b.z < 0 || b.x + 1 >= int(v.res_x) || b.y + 1 >= int(v.res_y) ||
      b.z + 1 >= int(v.res_z))
    return false;
  vec3 f = g - vec3(b);
  float c[8];
  for (int i = 0; i < 8; ++i) {
    uvec2 vox = data.voxels[voxel_index(v, b + ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1))];
    if (voxel_weight(vox) == 0u) return false;
    c[i] = voxel_tsdf(vox);
  }
  float x00 = mix(c[0], c[1], f.x), x10 = mix(c[2], c[3], f.x);
  float x01 = mix(c[4], c[5], f.x), x11 = mix(c[6], c[7], f.x);
  tsdf = mix(mix(x00, x10, f.y), mix(x01, x11, f.y), f.z);
  return true;
}

// Unit normal (pointing out of the surface, toward positive TSDF) at grid position g from central
// differences of the trilinear TSDF one voxel apart; false where a sample is unavailable.
bool sample_normal(VolumeParams v, VoxelData data, vec3 g, out vec3 n) {
  float xp, xm, yp, ym, zp, zm;
  if (!sample_tsdf(v, data, g + vec3(1, 0, 0), xp) || !sample_tsdf(v, data, g - vec3(1, 0, 0), xm) ||
      !sample_tsdf(v, data, g + vec3(0, 1, 0), yp) || !sample_tsdf(v, data, g - vec3(0, 1, 0), ym) ||
      !sample_tsdf(v, data, g + vec3(0, 0, 1), zp) || !sample_tsdf(v, data, g - vec3(0, 0, 1), zm))
    return false;
  vec3 d = vec3(xp - xm, yp - ym, zp - zm);
  float len = length(d);
  if (len <= 0.0) return false;
  n = d / len;
  return true;
}

// Trilinear colour of the observed corners around g (nearest-weighted); false if none has colour.
bool sample_rgb(VolumeParams v, VoxelData data, vec3 g, out vec3 rgb) {
  ivec3 b = ivec3(floor(g));
  vec3 f = g - vec3(b);
  vec3 sum = vec3(0.0);
  float wsum = 0.0;
  for (int i = 0; i < 8; ++i) {
    ivec3 o = ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    ivec3 p = b + o;
    if (!in_volume(v, p)) continue;
    uvec2 vox = data.voxels[voxel_index(v, p)];
    if (voxel_color_weight(vox) == 0u) continue;
    vec3 w3 = mix(vec3(1.0) - f, f, vec3(o));
    float w = w3.x * w3.y * w3.z;
    sum += w * voxel_rgb(vox);
    wsum += w;
  }
  if (wsum <= 0.0) return false;
  rgb = sum / wsum;
  return true;
}

#endif
