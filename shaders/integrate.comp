#version 450
// Fuses one frame into the TSDF volume (KinectFusion's projective TSDF): every voxel of the
// frustum box projects into the depth image; where the measured depth d lies less than the
// truncation behind it, sdf = d - z (along the optical axis) updates the running averages.
// Each voxel is written by exactly one invocation, so no atomics are needed.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 8, local_size_y = 8, local_size_z = 4) in;
layout(std430, binding = 0) readonly buffer Params { IntegrateParams p; };
layout(std430, binding = 1) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 2) readonly buffer Color { uint rgba[]; };

void main() {
  uvec3 local = gl_GlobalInvocationID;
  if (local.x >= p.box_size_x || local.y >= p.box_size_y || local.z >= p.box_size_z) return;
  ivec3 vi = ivec3(local + uvec3(p.box_min_x, p.box_min_y, p.box_min_z));
  VolumeParams v = p.volume;
  vec3 world = vec3(v.origin_x, v.origin_y, v.origin_z) + (vec3(vi) + 0.5) * v.voxel_size;
  vec3 cam = vec3(dot(vec3(p.r00, p.r01, p.r02), world) + p.t0,
                  dot(vec3(p.r10, p.r11, p.r12), world) + p.t1,
                  dot(vec3(p.r20, p.r21, p.r22), world) + p.t2);
  if (cam.z <= 0.0) return;
  int u = int(round(p.fx * cam.x / cam.z + p.cx));
  int w = int(round(p.fy * cam.y / cam.z + p.cy));
  if (u < 0 || w < 0 || u >= int(p.width) || w >= int(p.height)) return;
  uint pix = uint(w) * p.width + uint(u);
  float d = depth_m[pix];
  if (d <= 0.0) return;
  float sdf = d - cam.z;
  if (sdf < -v.truncation) return;  // far behind the surface: occluded, leave it alone
  float tsdf = min(1.0, sdf / v.truncation);

  VoxelData data = volume_data(v);
  uint index = voxel_index(v, vi);
  uvec2 vox = data.voxels[index];
  uint weight = voxel_weight(vox);
  float fused = (voxel_tsdf(vox) * float(weight) + tsdf) / float(weight + 1u);
  uint new_weight = min(weight + 1u, p.max_weight);
  vec3 rgb = voxel_rgb(vox);
  uint cw = voxel_color_weight(vox);
  if (p.has_color != 0u && abs(sdf) < p.color_band) {
    uint c = rgba[pix];
    vec3 sample_rgb = vec3(float(c & 0xFFu), float((c >> 8) & 0xFFu), float((c >> 16) & 0xFFu));
    rgb = (rgb * float(cw) + sample_rgb) / float(cw + 1u);
    cw = min(cw + 1u, 255u);
  }
  data.voxels[index] = pack_voxel(fused, new_weight, rgb, cw);
}
