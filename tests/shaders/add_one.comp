#version 450
// Runtime test: data[i] += 1 in place, so N chained dispatches give N only when each one sees
// the previous one's writes.
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer Data { uint data[]; };
layout(push_constant) uniform Push { uint count; } push;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i < push.count) data[i] += 1u;
}
