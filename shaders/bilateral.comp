#version 450
// Edge-preserving bilateral filter of metric depth (KinectFusion's surface measurement).
// Invalid (0) pixels stay invalid and never contribute to a neighbour.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Src { float src[]; };
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform Push { BilateralParams p; };

void main() {
  ivec2 px = ivec2(gl_GlobalInvocationID.xy);
  ivec2 size = ivec2(p.width, p.height);
  if (px.x >= size.x || px.y >= size.y) return;
  float dc = src[px.y * size.x + px.x];
  if (dc <= 0.0) {
    dst[px.y * size.x + px.x] = 0.0;
    return;
  }
  ivec2 lo = max(px - ivec2(p.radius), ivec2(0));
  ivec2 hi = min(px + ivec2(p.radius), size - 1);
  float sum_w = 0.0;
  float sum_wd = 0.0;
  for (int y = lo.y; y <= hi.y; ++y) {
    for (int x = lo.x; x <= hi.x; ++x) {
      float d = src[y * size.x + x];
      if (d <= 0.0) continue;
      vec2 dp = vec2(x - px.x, y - px.y);
      float dz = d - dc;
      float w = exp(-dot(dp, dp) * p.inv_2sigma_space2 - dz * dz * p.inv_2sigma_depth2);
      sum_w += w;
      sum_wd += w * d;
    }
  }
  dst[px.y * size.x + px.x] = sum_wd / sum_w;  // sum_w >= 1: the centre itself has weight 1
}
