#version 450
// Back-projection V(u, v) = D(u, v) * K^-1 [u, v, 1] in the camera frame (x right, y down,
// z forward). w = 1 marks a valid vertex, w = 0 (and xyz = 0) an invalid one.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 1) writeonly buffer Vertices { vec4 vertices[]; };
layout(push_constant) uniform Push { VertexMapParams p; };

void main() {
  uvec2 px = gl_GlobalInvocationID.xy;
  if (px.x >= p.width || px.y >= p.height) return;
  uint i = px.y * p.width + px.x;
  float d = depth_m[i];
  vec4 v = vec4(0.0);
  if (d > 0.0) {
    v = vec4((float(px.x) - p.cx) / p.fx * d, (float(px.y) - p.cy) / p.fy * d, d, 1.0);
  }
  vertices[i] = v;
}
