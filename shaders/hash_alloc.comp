#version 450
// Block allocation of the hashed volume: every valid depth pixel walks the part of its ray where
// a voxel could receive a TSDF value below 1 (camera depth within a truncation of the
// measurement) and inserts every block a voxel centre there may lie in. The walk samples the
// band at most a voxel apart and widens each sample by the gap to the next one and by the
// pixel's footprint (a voxel that projects to this pixel lies within half a pixel of its ray),
// so no block that integration would give a value is missed. Each entry touched this frame is
// listed once (its stamp is swapped to the frame number); inserted entries are listed with their
// keys for the host, which assigns their pool slots.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 1
#define FUSION_TABLE_QUALIFIER coherent
#include "hash_volume.glsl"

layout(local_size_x = 8, local_size_y = 8) in;
layout(std430, binding = 0) readonly buffer Params { HashAllocParams p; };
layout(std430, binding = 2) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 3) coherent buffer Counters { uint counters[4]; };
layout(std430, binding = 4) writeonly buffer Inserted { uvec4 inserted[]; };  // index, key lo, hi
layout(std430, binding = 5) writeonly buffer Touched { uint touched[]; };     // entry indices

void touch(uint i) {
  uint stamp = p.volume.stamp;
  if (entries[i].stamp == stamp) return;  // someone listed it already (a cheap early out)
  if (atomicExchange(entries[i].stamp, stamp) == stamp) return;
  uint n = atomicAdd(counters[FUSION_ALLOC_TOUCHED], 1u);
  if (n < p.touched_capacity) touched[n] = i;
}

void insert(ivec3 b) {
  if (!key_in_range(b)) {
    atomicAdd(counters[FUSION_ALLOC_OUTSIDE], 1u);
    return;
  }
  uint64_t key = block_key(b);
  uint mask = p.volume.table_mask;
  uint i = block_hash(b) & mask;
  for (int n = 0; n < FUSION_HASH_MAX_PROBE; ++n) {
    // Keys only ever go from empty to a block within a dispatch, so a plain read that sees a
    // key is final; an empty one is claimed by compare-and-swap.
    uint64_t k = entries[i].key;
    if (k == EMPTY_KEY) {
      k = atomicCompSwap(entries[i].key, EMPTY_KEY, key);
      if (k == EMPTY_KEY) {
        uint m = atomicAdd(counters[FUSION_ALLOC_NEW], 1u);
        if (m < p.new_capacity) inserted[m] = uvec4(i, uint(key), uint(key >> 32), 0u);
        touch(i);
        return;
      }
    }
    if (k == key) {
      touch(i);
      return;
    }
    i = (i + 1u) & mask;
  }
  atomicOr(counters[FUSION_ALLOC_OVERFLOW], 1u);
}

bool block_in_bounds(ivec3 b) {
  ivec3 lo = b * FUSION_BLOCK, hi = lo + FUSION_BLOCK;
  return all(lessThan(lo, ivec3(p.volume.bound_max_x, p.volume.bound_max_y, p.volume.bound_max_z))) &&
         all(greaterThan(hi, ivec3(p.volume.bound_min_x, p.volume.bound_min_y, p.volume.bound_min_z)));
}

void main() {
  uvec2 px = gl_GlobalInvocationID.xy;
  if (px.x >= p.width || px.y >= p.height) return;
  float d = depth_m[px.y * p.width + px.x];
  if (d <= 0.0) return;
  HashVolumeParams v = p.volume;
  vec3 ray = vec3((float(px.x) - p.cx) / p.fx, (float(px.y) - p.cy) / p.fy, 1.0);
  float z0 = max(d - v.truncation, 1e-3), z1 = d + v.truncation;
  int n = max(1, int(ceil((z1 - z0) / v.voxel_size)));
  float dz = (z1 - z0) / float(n);
  float block_m = v.voxel_size * float(FUSION_BLOCK);
  float footprint = 0.5 * length(vec2(1.0 / p.fx, 1.0 / p.fy));
  // Voxel centres sit at (i + 0.5) * voxel_size: block b holds centres in [b, b + 1) * block_m.
  ivec3 last_lo = ivec3(0x7FFFFFFF), last_hi = ivec3(0x7FFFFFFF);
  for (int k = 0; k <= n; ++k) {
    float z = z0 + float(k) * dz;
    vec3 c = z * ray;
    vec3 w = vec3(p.r00 * c.x + p.r01 * c.y + p.r02 * c.z + p.t0,
                  p.r10 * c.x + p.r11 * c.y + p.r12 * c.z + p.t1,
                  p.r20 * c.x + p.r21 * c.y + p.r22 * c.z + p.t2);
    float r = 0.5 * dz * length(ray) + z * footprint + 1e-3 * v.voxel_size;
    ivec3 lo = ivec3(floor((w - r) / block_m)), hi = ivec3(floor((w + r) / block_m));
    for (int bz = lo.z; bz <= hi.z; ++bz)
      for (int by = lo.y; by <= hi.y; ++by)
        for (int bx = lo.x; bx <= hi.x; ++bx) {
          ivec3 b = ivec3(bx, by, bz);
          if (all(greaterThanEqual(b, last_lo)) && all(lessThanEqual(b, last_hi))) continue;
          if (block_in_bounds(b)) insert(b);
        }
    last_lo = lo;
    last_hi = hi;
  }
}
