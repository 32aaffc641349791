#version 450
// Model maps seen from a camera over the hashed volume: as raycast.comp, each pixel's ray marches
// the TSDF (coarse steps through free space, finer ones in a surface's band) to the first + to -
// zero crossing, refined by a secant step; absent blocks are left in one step at their far face.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 5
#include "hash_volume.glsl"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Params { HashRaycastParams p; };
layout(std430, binding = 1) writeonly buffer Vertices { vec4 vertices[]; };
layout(std430, binding = 2) writeonly buffer Normals { vec4 normals[]; };
layout(std430, binding = 3) writeonly buffer Depth { float depth_m[]; };
layout(std430, binding = 4) writeonly buffer Colors { uint colors[]; };
layout(std430, binding = 6) readonly buffer Ranges { uvec2 ranges[]; };  // hash_ranges.comp

void main() {
  // The parameters in registers: reads of the parameter buffer inside the march would be
  // repeated per lane on SIMD drivers (lavapipe).
  const HashRaycastParams q = p;
  uvec2 px = gl_GlobalInvocationID.xy;
  if (px.x >= q.width || px.y >= q.height) return;
  uint i = px.y * q.width + px.x;
  vertices[i] = vec4(0.0);
  normals[i] = vec4(0.0);
  depth_m[i] = 0.0;
  colors[i] = 0u;

  HashVolumeParams v = q.volume;
  BlockPool pool = pool_of(v);
  mat3 R = mat3(vec3(q.r00, q.r10, q.r20), vec3(q.r01, q.r11, q.r21), vec3(q.r02, q.r12, q.r22));
  vec3 origin = vec3(q.t0, q.t1, q.t2);
  // Ray parameter t is the camera depth z: point = origin + t * dir.
  vec3 dir = R * vec3((float(px.x) - q.cx) / q.fx, (float(px.y) - q.cy) / q.fy, 1.0);
  float dir_len = length(dir);
  float coarse = q.coarse_step / dir_len;
  vec3 g0 = world_to_grid(v, origin), gd = dir / v.voxel_size;
  BlockCache cache = no_block();
  // March only between the nearest and farthest resident block this pixel's tile sees.
  uvec2 range = ranges[(px.y / uint(FUSION_RANGE_TILE)) * q.range_tiles_x + px.x / uint(FUSION_RANGE_TILE)];
  if (range.y == 0xFFFFFFFFu) return;
  float t = max(q.near_m, uintBitsToFloat(range.x) - v.voxel_size);
  float t_end = min(q.far_m, uintBitsToFloat(~range.y) + v.voxel_size);
  float prev_t = t;
  float prev_f = 0.0;
  bool have_prev = false;
  for (int step = 0; step < 8192 && t <= t_end; ++step) {
    vec3 g = g0 + t * gd;
    ivec3 nearest = ivec3(round(g));
    uvec2 vox;
    if (!fetch_voxel(v, pool, nearest, cache, vox)) {
      // No block here: no surface, so leave it. Its voxels span grid [8b - 0.5, 8b + 7.5] per
      // axis (rounding decided the block, so exit by that box).
      vec3 b_lo = vec3(block_of(nearest) * FUSION_BLOCK) - 0.5;
      vec3 b_hi = b_lo + float(FUSION_BLOCK);
      vec3 bound = mix(b_lo, b_hi, greaterThan(gd, vec3(0.0)));
      float t_next = 3.0e38;
      for (int a = 0; a < 3; ++a)
        if (gd[a] != 0.0) t_next = min(t_next, (bound[a] - g0[a]) / gd[a]);
      have_prev = false;
      t = max(t_next + 1e-3 * v.voxel_size / dir_len, t + 1e-4);
      continue;
    }
    if (voxel_weight(vox) == 0u || voxel_tsdf(vox) >= 1.0) {
      have_prev = voxel_weight(vox) != 0u;
      prev_f = 1.0;
      prev_t = t;
      t += coarse;
      continue;
    }
    float f;
    bool ok = sample_tsdf_h(v, pool, g, cache, f);
    if (ok && have_prev) {
      if (prev_f > 0.0 && f <= 0.0) {
        float th = prev_t + (t - prev_t) * prev_f / (prev_f - f);
        float fm;
        if ((t - prev_t) * dir_len > 1.5 * q.fine_step &&
            sample_tsdf_h(v, pool, world_to_grid(v, origin + th * dir), cache, fm)) {
          if (fm > 0.0)
            th = th + (t - th) * fm / (fm - f);
          else
            th = prev_t + (th - prev_t) * prev_f / (prev_f - fm);
        }
        vec3 hit = origin + th * dir;
        vec3 gh = world_to_grid(v, hit);
        vec3 n;
        if (q.with_normals == 0u || sample_normal_h(v, pool, gh, cache, n)) {
          vertices[i] = vec4(hit, 1.0);
          if (q.with_normals != 0u) normals[i] = vec4(n, 1.0);
          depth_m[i] = th;
          vec3 rgb;
          if (q.with_colors != 0u && sample_rgb_h(v, pool, gh, cache, rgb)) {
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
    t += (ok && f < 1.0) ? max(q.fine_step, f * q.band_step) / dir_len : coarse;
  }
}
