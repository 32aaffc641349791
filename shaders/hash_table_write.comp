#version 450
// Sets the slots of listed hash-table entries: the host's slot assignments for inserted blocks,
// blocks swapped back in and blocks swapped out (FUSION_SLOT_HOST).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#include "interface.h"

struct HashEntry {
  uint64_t key;
  uint slot;
  uint stamp;
};
layout(local_size_x = 64) in;
layout(push_constant) uniform Push { HashTableWriteParams p; };
layout(std430, binding = 0) readonly buffer Writes { uvec2 writes[]; };  // entry index, slot
layout(std430, binding = 1) buffer HashTable { HashEntry entries[]; };

void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.count) return;
  entries[writes[i].x].slot = writes[i].y;
}
