#version 450
// Runtime test: one invocation per workgroup records its global index, so a dispatch split past
// maxComputeWorkGroupCount must still cover every group exactly once.
layout(local_size_x = 1) in;
layout(std430, binding = 0) buffer Out { uint hits[]; };

void main() {
  uint i = gl_GlobalInvocationID.y * 70000u + gl_GlobalInvocationID.x;
  hits[i] += gl_GlobalInvocationID.x + 1u;
}
