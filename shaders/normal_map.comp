#version 450
// Normals from central differences of the vertex map: n = (V(v+1) - V(v-1)) x (V(u+1) - V(u-1)),
// which faces the camera (negative z for a surface seen head-on). Central rather than forward
// differences put the normal at the pixel itself, not half a pixel away. Invalid (w = 0) where
// the pixel or any of its four neighbours is invalid, and on the image border.
//
// The four neighbours' vertices are back-projected here from their depths exactly as
// vertex_map.comp does (the same float operations, so the same values): one float read per
// neighbour instead of a vec4, which on SIMD drivers (lavapipe) made this pass 10x the cost of
// the vertex map.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 1) writeonly buffer Normals { vec4 normals[]; };
layout(push_constant) uniform Push { NormalMapParams p; };

vec3 vertex_at(ivec2 q, float d) {
  return vec3((float(q.x) - p.cx) / p.fx * d, (float(q.y) - p.cy) / p.fy * d, d);
}

void main() {
  ivec2 px = ivec2(gl_GlobalInvocationID.xy);
  int w = int(p.width);
  int h = int(p.height);
  if (px.x >= w || px.y >= h) return;
  int i = px.y * w + px.x;
  vec4 n = vec4(0.0);
  if (px.x > 0 && px.y > 0 && px.x < w - 1 && px.y < h - 1) {
    float c = depth_m[i];
    float l = depth_m[i - 1];
    float r = depth_m[i + 1];
    float u = depth_m[i - w];
    float d = depth_m[i + w];
    if (c > 0.0 && l > 0.0 && r > 0.0 && u > 0.0 && d > 0.0) {
      vec3 m = cross(vertex_at(px + ivec2(0, 1), d) - vertex_at(px - ivec2(0, 1), u),
                     vertex_at(px + ivec2(1, 0), r) - vertex_at(px - ivec2(1, 0), l));
      float len = length(m);
      if (len > 0.0) n = vec4(m / len, 1.0);
    }
  }
  normals[i] = n;
}
