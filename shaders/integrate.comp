#version 450
// Fuses one frame into the TSDF volume (KinectFusion's projective TSDF): every voxel of the
// frustum box projects into the depth image; where the measured depth d lies less than the
// truncation behind it, sdf = d - z (along the optical axis) updates the running averages.
// Each voxel is written by exactly one invocation, so no atomics are needed for voxels; bricks
// that receive a value below 1 are marked occupied (atomically: many columns share a brick).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 8, local_size_y = 8) in;
layout(std430, binding = 0) readonly buffer Params { IntegrateParams p; };
layout(std430, binding = 1) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 2) readonly buffer Color { uint rgba[]; };
layout(std430, binding = 3) coherent buffer Bricks { uint bricks[]; };

// One invocation per (x, y) column of the box, walking z: the camera-frame position advances by
// one column of R per voxel, as in PCL kinfu's tsdf23.
void main() {
  uvec2 local = gl_GlobalInvocationID.xy;
  if (local.x >= p.box_size_x || local.y >= p.box_size_y) return;
  VolumeParams v = p.volume;
  VoxelData data = volume_data(v);
  ivec3 vi = ivec3(local + uvec2(p.box_min_x, p.box_min_y), int(p.box_min_z));
  vec3 world = vec3(v.origin_x, v.origin_y, v.origin_z) + (vec3(vi) + 0.5) * v.voxel_size;
  vec3 cam = vec3(dot(vec3(p.r00, p.r01, p.r02), world) + p.t0,
                  dot(vec3(p.r10, p.r11, p.r12), world) + p.t1,
                  dot(vec3(p.r20, p.r21, p.r22), world) + p.t2);
  vec3 dz = vec3(p.r02, p.r12, p.r22) * v.voxel_size;  // camera-frame step of one voxel in z
  // The column enters and leaves the frustum (and the depth range) where linear functions of k
  // change sign: clip the walk to that range, keeping one voxel of slack for rounding (every
  // voxel is still tested below).
  float k_lo = 0.0, k_hi = float(p.box_size_z) - 1.0;
  float w_lo = -0.5, w_hi = float(p.width) - 0.5, h_lo = -0.5, h_hi = float(p.height) - 0.5;
  vec4 f0[6] = vec4[6](vec4(0), vec4(0), vec4(0), vec4(0), vec4(0), vec4(0));
  // Each constraint is a.cam + b >= 0, with (a, b) in xyz, w.
  f0[0] = vec4(p.fx, 0.0, p.cx - w_lo, 0.0);   // u >= -0.5
  f0[1] = vec4(-p.fx, 0.0, w_hi - p.cx, 0.0);  // u <= width - 0.5
  f0[2] = vec4(0.0, p.fy, p.cy - h_lo, 0.0);
  f0[3] = vec4(0.0, -p.fy, h_hi - p.cy, 0.0);
  f0[4] = vec4(0.0, 0.0, 1.0, -p.near_m);      // z >= near
  f0[5] = vec4(0.0, 0.0, -1.0, p.far_m);       // z <= far
  for (int c = 0; c < 6; ++c) {
    float a0 = dot(f0[c].xyz, cam) + f0[c].w;
    float a1 = dot(f0[c].xyz, dz);
    if (a1 == 0.0) {
      if (a0 < 0.0) return;
    } else if (a1 > 0.0) {
      k_lo = max(k_lo, floor(-a0 / a1) - 1.0);
    } else {
      k_hi = min(k_hi, ceil(-a0 / a1) + 1.0);
    }
  }
  if (k_lo > k_hi) return;
  uint k0 = uint(k_lo);
  cam += float(k0) * dz;
  uint plane = v.res_x * v.res_y;
  uint index = voxel_index(v, vi) + k0 * plane;
  for (uint k = k0; k <= uint(k_hi); ++k, cam += dz, index += plane) {
    if (cam.z <= 0.0) continue;
    int u = int(round(p.fx * cam.x / cam.z + p.cx));
    int w = int(round(p.fy * cam.y / cam.z + p.cy));
    if (u < 0 || w < 0 || u >= int(p.width) || w >= int(p.height)) continue;
    uint pix = uint(w) * p.width + uint(u);
    float d = depth_m[pix];
    if (d <= 0.0) continue;
    float sdf = d - cam.z;
    if (sdf < -v.truncation) continue;  // far behind the surface: occluded, leave it alone
    uvec2 vox = data.voxels[index];
    bool colour = p.has_color != 0u && abs(sdf) < p.color_band;
    uint c = colour ? rgba[pix] : 0u;
    if (!fuse_voxel(vox, sdf, v.truncation, p.max_weight, colour, c)) continue;
    data.voxels[index] = vox;
    if (voxel_tsdf(vox) < 1.0) {
      uint b = brick_index(v, ivec3(vi.xy, int(p.box_min_z + k)));
      if (bricks[b] == 0u) atomicOr(bricks[b], 1u);
    }
  }
}
