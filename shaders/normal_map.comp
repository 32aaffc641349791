#version 450
// Normals from central differences of the vertex map: n = (V(v+1) - V(v-1)) x (V(u+1) - V(u-1)),
// which faces the camera (negative z for a surface seen head-on). Central rather than forward
// differences put the normal at the pixel itself, not half a pixel away. Invalid (w = 0) where
// the pixel or any of its four neighbours is invalid, and on the image border.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Vertices { vec4 vertices[]; };
layout(std430, binding = 1) writeonly buffer Normals { vec4 normals[]; };
layout(push_constant) uniform Push { NormalMapParams p; };

void main() {
  ivec2 px = ivec2(gl_GlobalInvocationID.xy);
  int w = int(p.width);
  int h = int(p.height);
  if (px.x >= w || px.y >= h) return;
  int i = px.y * w + px.x;
  vec4 n = vec4(0.0);
  if (px.x > 0 && px.y > 0 && px.x < w - 1 && px.y < h - 1) {
    vec4 c = vertices[i];
    vec4 l = vertices[i - 1];
    vec4 r = vertices[i + 1];
    vec4 u = vertices[i - w];
    vec4 d = vertices[i + w];
    if (c.w > 0.0 && l.w > 0.0 && r.w > 0.0 && u.w > 0.0 && d.w > 0.0) {
      vec3 m = cross(d.xyz - u.xyz, r.xyz - l.xyz);
      float len = length(m);
      if (len > 0.0) n = vec4(m / len, 1.0);
    }
  }
  normals[i] = n;
}
