#version 450
// Edge-preserving bilateral filter of metric depth (KinectFusion's surface measurement).
// Invalid (0) pixels stay invalid and never contribute to a neighbour.
//
// Built for SIMD drivers (lavapipe), where per-lane memory reads, not the arithmetic, are the
// cost: each 16x16 workgroup copies its 64x16-pixel tile plus a RADIUS-pixel apron into shared
// memory (0 outside the image, so the border needs no test), and each invocation filters four
// neighbouring pixels of a row at once as a vec4, sliding a four-wide window along each row of
// the window: one read per tap column serves four pixels, and every loop has uniform bounds.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(constant_id = 0) const int RADIUS = 6;
layout(std430, binding = 0) readonly buffer Src { float src[]; };
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform Push { BilateralParams p; };

const int TILE_W = 64, TILE_H = 16;  // pixels per workgroup; 4 per invocation along x
const int SIDE_X = TILE_W + 2 * RADIUS, SIDE_Y = TILE_H + 2 * RADIUS;
shared float tile[SIDE_X * SIDE_Y];

void main() {
  const ivec2 size = ivec2(p.width, p.height);
  const float inv_ss = p.inv_2sigma_space2, inv_sd = p.inv_2sigma_depth2;
  const ivec2 origin = ivec2(gl_WorkGroupID.xy) * ivec2(TILE_W, TILE_H) - RADIUS;
  for (int k = int(gl_LocalInvocationIndex); k < SIDE_X * SIDE_Y; k += 256) {
    ivec2 q = origin + ivec2(k % SIDE_X, k / SIDE_X);
    bool inside = all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, size));
    tile[k] = inside ? src[q.y * size.x + q.x] : 0.0;
  }
  barrier();  // the whole tile is loaded before any invocation reads its neighbours

  const ivec2 l = ivec2(gl_LocalInvocationID.x * 4u, gl_LocalInvocationID.y);
  const int centre = (l.y + RADIUS) * SIDE_X + l.x + RADIUS;
  const vec4 dc = vec4(tile[centre], tile[centre + 1], tile[centre + 2], tile[centre + 3]);
  vec4 sum_w = vec4(0.0);
  vec4 sum_wd = vec4(0.0);
  for (int dy = -RADIUS; dy <= RADIUS; ++dy) {
    const int row = centre + dy * SIDE_X - RADIUS;  // the window's first column
    vec4 d = vec4(tile[row], tile[row + 1], tile[row + 2], tile[row + 3]);
    [[unroll]] for (int dx = -RADIUS; dx <= RADIUS; ++dx) {
      vec4 dz = d - dc;
      vec4 w = exp(-float(dx * dx + dy * dy) * inv_ss - dz * dz * inv_sd);
      w = mix(vec4(0.0), w, greaterThan(d, vec4(0.0)));
      sum_w += w;
      sum_wd += w * d;
      d = vec4(d.yzw, tile[row + dx + RADIUS + 4]);  // slide one column right
    }
  }
  // sum_w >= 1 where the centre is valid: the centre itself has weight 1.
  const vec4 out4 = mix(vec4(0.0), sum_wd / max(sum_w, vec4(1e-30)), greaterThan(dc, vec4(0.0)));
  const ivec2 px = ivec2(gl_WorkGroupID.xy) * ivec2(TILE_W, TILE_H) + l;
  if (px.y >= size.y) return;
  for (int c = 0; c < 4; ++c)
    if (px.x + c < size.x) dst[px.y * size.x + px.x + c] = out4[c];
}
