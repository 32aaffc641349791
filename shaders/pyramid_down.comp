#version 450
// One pyramid level down: pixel (x, y) averages the valid depths of the 5x5 source window
// centred on (2x, 2y) that lie within max_diff_m of the centre depth (PCL kinfu's pyrDown).
// The window is symmetric about 2x, so the next level's intrinsics are exactly fx/2, cx/2.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Src { float src[]; };
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
layout(push_constant) uniform Push { PyramidParams p; };

void main() {
  ivec2 px = ivec2(gl_GlobalInvocationID.xy);
  if (px.x >= int(p.dst_width) || px.y >= int(p.dst_height)) return;
  ivec2 size = ivec2(p.src_width, p.src_height);
  ivec2 c = 2 * px;
  float dc = src[c.y * size.x + c.x];
  float result = 0.0;
  if (dc > 0.0) {
    ivec2 lo = max(c - 2, ivec2(0));
    ivec2 hi = min(c + 2, size - 1);
    float sum = 0.0;
    float count = 0.0;
    for (int y = lo.y; y <= hi.y; ++y) {
      for (int x = lo.x; x <= hi.x; ++x) {
        float d = src[y * size.x + x];
        if (d > 0.0 && abs(d - dc) < p.max_diff_m) {
          sum += d;
          count += 1.0;
        }
      }
    }
    result = sum / count;  // count >= 1: the centre passes its own test
  }
  dst[px.y * p.dst_width + px.x] = result;
}
