#version 450
// Raw uint16 depth -> metres. Two raw values per 32-bit word (little endian: pixel 2k in the low
// half), so the shader needs no 16-bit storage feature. Zero and out-of-range depths become 0.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer RawDepth { uint raw_words[]; };
layout(std430, binding = 1) writeonly buffer Depth { float depth_m[]; };
layout(push_constant) uniform Push { DepthToMetersParams p; };

void main() {
  uvec2 px = gl_GlobalInvocationID.xy;
  if (px.x >= p.width || px.y >= p.height) return;
  uint i = px.y * p.width + px.x;
  uint word = raw_words[i >> 1];
  uint raw = (i & 1u) == 0u ? (word & 0xFFFFu) : (word >> 16);
  float d = float(raw) * p.inv_depth_scale;
  depth_m[i] = (raw == 0u || d < p.min_depth_m || d > p.max_depth_m) ? 0.0 : d;
}
