#version 450
// Model maps seen from a camera: each pixel's ray marches the TSDF (coarse steps through empty or
// unobserved space, fine steps near surfaces) to the first + to - zero crossing, refined by linear
// interpolation. Outputs world-frame vertices and normals (w = 1 hit, 0 none), the camera depth and
// the surface colour. A - to + crossing is a back face: no hit.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#include "volume.glsl"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Params { RaycastParams p; };
layout(std430, binding = 1) writeonly buffer Vertices { vec4 vertices[]; };
layout(std430, binding = 2) writeonly buffer Normals { vec4 normals[]; };
layout(std430, binding = 3) writeonly buffer Depth { float depth_m[]; };
layout(std430, binding = 4) writeonly buffer Colors { uint colors[]; };
layout(std430, binding = 5) readonly buffer Bricks { uint bricks[]; };

void main() {
  // The parameters in registers: reads of the parameter buffer inside the march would be
  // repeated per lane on SIMD drivers (lavapipe).
  const RaycastParams q = p;
  uvec2 px = gl_GlobalInvocationID.xy;
  if (px.x >= q.width || px.y >= q.height) return;
  uint i = px.y * q.width + px.x;
  vertices[i] = vec4(0.0);
  normals[i] = vec4(0.0);
  depth_m[i] = 0.0;
  colors[i] = 0u;

  VolumeParams v = q.volume;
  VoxelData data = volume_data(v);
  mat3 R = mat3(vec3(q.r00, q.r10, q.r20), vec3(q.r01, q.r11, q.r21), vec3(q.r02, q.r12, q.r22));
  vec3 origin = vec3(q.t0, q.t1, q.t2);
  // Ray parameter t is the camera depth z: point = origin + t * dir.
  vec3 dir = R * vec3((float(px.x) - q.cx) / q.fx, (float(px.y) - q.cy) / q.fy, 1.0);
  float dir_len = length(dir);

  // Clip [near, far] to the volume box (slab test).
  vec3 lo = vec3(v.origin_x, v.origin_y, v.origin_z);
  vec3 hi = lo + vec3(v.res_x, v.res_y, v.res_z) * v.voxel_size;
  vec3 inv = 1.0 / dir;
  vec3 t0 = (lo - origin) * inv, t1 = (hi - origin) * inv;
  vec3 tmin = min(t0, t1), tmax = max(t0, t1);
  float t_enter = max(max(tmin.x, tmin.y), max(tmin.z, q.near_m));
  float t_exit = min(min(tmax.x, tmax.y), min(tmax.z, q.far_m));
  if (t_enter >= t_exit) return;

  float coarse = q.coarse_step / dir_len;
  // The ray in grid coordinates, g(t) = g0 + t * gd, for leaving unoccupied bricks in one step.
  vec3 g0 = to_grid(v, origin), gd = dir / v.voxel_size;
  float t = t_enter;
  float prev_t = t;
  float prev_f = 0.0;
  bool have_prev = false;
  for (int step = 0; step < 8192 && t <= t_exit; ++step) {
    vec3 g = to_grid(v, origin + t * dir);
    // One voxel read decides whether this is empty or unobserved space, where the eight-voxel
    // trilinear sample is not needed: saturated TSDF (1) or weight 0.
    ivec3 nearest = ivec3(round(g));
    if (in_volume(v, nearest)) {
      if (bricks[brick_index(v, nearest)] == 0u) {
        // No voxel of this brick was ever in a band: no surface, so leave it. Its voxels span
        // grid [8b - 0.5, 8b + 7.5] per axis (rounding decided the brick, so exit by that box).
        vec3 b_lo = vec3((nearest / FUSION_BRICK) * FUSION_BRICK) - 0.5;
        vec3 b_hi = b_lo + float(FUSION_BRICK);
        vec3 bound = mix(b_lo, b_hi, greaterThan(gd, vec3(0.0)));
        float t_next = 3.0e38;
        for (int a = 0; a < 3; ++a)
          if (gd[a] != 0.0) t_next = min(t_next, (bound[a] - g0[a]) / gd[a]);
        have_prev = false;
        t = max(t_next + 1e-3 * v.voxel_size / dir_len, t + 1e-4);
        continue;
      }
      uvec2 vox = data.voxels[voxel_index(v, nearest)];
      if (voxel_weight(vox) == 0u || voxel_tsdf(vox) >= 1.0) {
        have_prev = voxel_weight(vox) != 0u;
        prev_f = 1.0;
        prev_t = t;
        t += coarse;
        continue;
      }
    }
    float f;
    bool ok = sample_tsdf(v, data, g, f);
    if (ok && have_prev) {
      if (prev_f > 0.0 && f <= 0.0) {
        float th = prev_t + (t - prev_t) * prev_f / (prev_f - f);
        // A long bracketing step: one secant refinement with the sample at the first estimate.
        float fm;
        if ((t - prev_t) * dir_len > 1.5 * q.fine_step &&
            sample_tsdf(v, data, to_grid(v, origin + th * dir), fm)) {
          if (fm > 0.0)
            th = th + (t - th) * fm / (fm - f);
          else
            th = prev_t + (th - prev_t) * prev_f / (prev_f - fm);
        }
        vec3 hit = origin + th * dir;
        vec3 g = to_grid(v, hit);
        vec3 n;
        if (q.with_normals == 0u || sample_normal(v, data, g, n)) {
          vertices[i] = vec4(hit, 1.0);
          if (q.with_normals != 0u) normals[i] = vec4(n, 1.0);
          depth_m[i] = th;
          vec3 rgb;
          if (q.with_colors != 0u && sample_rgb(v, data, g, rgb)) {
            uvec3 c = uvec3(clamp(round(rgb), 0.0, 255.0));
            colors[i] = c.r | (c.g << 8) | (c.b << 16) | (255u << 24);
          }
        }
        return;
      }
      if (prev_f < 0.0 && f > 0.0) return;  // left a surface from behind: a back face
    }
    have_prev = ok;
    prev_f = f;
    prev_t = t;
    // Saturated or unobserved space is at least a truncation from any surface seen so far; in the
    // band the TSDF says roughly how far the surface is.
    t += (ok && f < 1.0) ? max(q.fine_step, f * q.band_step) / dir_len : coarse;
  }
}
