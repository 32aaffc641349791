#version 450
// Runtime test: out_u[i] = i * MULTIPLIER + push.add, out_f[i] = i * SCALE, for i < push.count.
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint MULTIPLIER = 1;
layout(constant_id = 1) const float SCALE = 1.0;
layout(std430, binding = 0) writeonly buffer OutU { uint out_u[]; };
layout(std430, binding = 1) writeonly buffer OutF { float out_f[]; };
layout(push_constant) uniform Push { uint count; uint add; } push;

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= push.count) return;
  out_u[i] = i * MULTIPLIER + push.add;
  out_f[i] = float(i) * SCALE;
}
