#version 450
// Block allocation of the hashed volume: every valid depth pixel walks the part of its ray where
// a voxel could receive a TSDF value below 1 (camera depth within a truncation of the
// measurement) and inserts every block a voxel centre there may lie in. The walk samples the
// band at most two voxels apart and widens each sample by half the gap to the next one and by
// the pixel's footprint (a voxel that projects to this pixel lies within half a pixel of its
// ray), so no block that integration would give a value is missed. Neighbouring pixels walk
// together (main) and insert a block once (insert_once). Each entry touched this frame is
// listed once (its stamp is swapped to the frame number); inserted entries are listed with their
// keys for the host, which assigns their pool slots.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "interface.h"
#define FUSION_TABLE_BINDING 1
#define FUSION_TABLE_QUALIFIER /* plain loads: a stale one only sends a lane to the atomic path */
#include "hash_volume.glsl"

layout(local_size_x = 8, local_size_y = 8) in;
layout(std430, binding = 0) readonly buffer Params { HashAllocParams p; };
layout(std430, binding = 2) readonly buffer Depth { float depth_m[]; };
layout(std430, binding = 3) buffer Counters { uint counters[4]; };
layout(std430, binding = 4) writeonly buffer Inserted { uvec4 inserted[]; };  // index, key lo, hi
layout(std430, binding = 5) writeonly buffer Touched { uint touched[]; };     // entry indices

// The parameters, read once into registers: loads from the parameter buffer inside the walk's
// loops would be repeated per lane on SIMD drivers (lavapipe), and dominated the pass.
HashAllocParams q;

// Lists entry i as touched this frame unless its stamp (`seen`, as read) says it is already.
void touch(uint i, uint seen) {
  uint stamp = q.volume.stamp;
  if (seen == stamp) return;  // someone listed it already (a cheap early out)
  if (atomicExchange(entries[i].stamp, stamp) == stamp) return;
  uint n = atomicAdd(counters[FUSION_ALLOC_TOUCHED], 1u);
  if (n < q.touched_capacity) touched[n] = i;
}

void insert(ivec3 b) {
  if (!key_in_range(b)) {
    atomicAdd(counters[FUSION_ALLOC_OUTSIDE], 1u);
    return;
  }
  uint64_t key = block_key(b);
  uint mask = q.volume.table_mask;
  uint i = block_hash(b) & mask;
  for (int n = 0; n < FUSION_HASH_MAX_PROBE; ++n) {
    // Keys only ever go from empty to a block within a dispatch, so a plain read that sees a
    // key is final; an empty one is claimed by compare-and-swap. The whole entry is read at once
    // (one load per lane instead of three on SIMD drivers).
    HashEntry e = entries[i];
    uint64_t k = e.key;
    if (k == EMPTY_KEY) {
      k = atomicCompSwap(entries[i].key, EMPTY_KEY, key);
      if (k == EMPTY_KEY) {
        uint m = atomicAdd(counters[FUSION_ALLOC_NEW], 1u);
        if (m < q.new_capacity) inserted[m] = uvec4(i, uint(key), uint(key >> 32), 0u);
        touch(i, 0u);
        return;
      }
      e.stamp = 0u;  // another lane's block: its stamp is not known from this read
    }
    if (k == key) {
      touch(i, e.stamp);
      return;
    }
    i = (i + 1u) & mask;
  }
  atomicOr(counters[FUSION_ALLOC_OVERFLOW], 1u);
}

ivec3 bound_lo, bound_hi;  // of the optional bounds, in voxels
bool block_in_bounds(ivec3 b) {
  ivec3 lo = b * FUSION_BLOCK, hi = lo + FUSION_BLOCK;
  return all(lessThan(lo, bound_hi)) && all(greaterThan(hi, bound_lo));
}

// The last blocks this invocation inserted (neighbouring pixels' bands mostly share them), so a
// tile's pixels look each block up once rather than once per sample.
// Four named registers, not an array: a dynamically indexed private array lives in memory on
// SIMD drivers.
ivec3 recent0, recent1, recent2, recent3;

void insert_once(ivec3 b) {
  if (b == recent0 || b == recent1 || b == recent2 || b == recent3) return;
  recent3 = recent2;
  recent2 = recent1;
  recent1 = recent0;
  recent0 = b;
  if (block_in_bounds(b)) insert(b);
}

// Walks the band of depths [z_lo - truncation, z_hi + truncation] along the ray through the
// (sub)pixel (u, v) for every pixel within `radius_px` of it (in x and y): samples at most two
// voxels apart, each widened by half the gap to the next sample and by the lateral distance at
// its depth between this ray and any of those pixels' rays.
void walk(float u, float v, float z_lo, float z_hi, float radius_px) {
  HashVolumeParams hv = q.volume;
  vec3 ray = vec3((u - q.cx) / q.fx, (v - q.cy) / q.fy, 1.0);
  float z0 = max(z_lo - hv.truncation, 1e-3), z1 = z_hi + hv.truncation;
  int n = max(1, int(ceil((z1 - z0) / (2.0 * hv.voxel_size))));
  float dz = (z1 - z0) / float(n);
  float block_m = hv.voxel_size * float(FUSION_BLOCK);
  float lateral = radius_px * length(vec2(1.0 / q.fx, 1.0 / q.fy));
  float ray_len = length(ray);
  // Voxel centres sit at (i + 0.5) * voxel_size: block b holds centres in [b, b + 1) * block_m.
  for (int k = 0; k <= n; ++k) {
    float z = z0 + float(k) * dz;
    vec3 c = z * ray;
    vec3 w = vec3(q.r00 * c.x + q.r01 * c.y + q.r02 * c.z + q.t0,
                  q.r10 * c.x + q.r11 * c.y + q.r12 * c.z + q.t1,
                  q.r20 * c.x + q.r21 * c.y + q.r22 * c.z + q.t2);
    float r = 0.5 * dz * ray_len + z * lateral + 1e-3 * hv.voxel_size;
    ivec3 lo = ivec3(floor((w - r) / block_m)), hi = ivec3(floor((w + r) / block_m));
    for (int bz = lo.z; bz <= hi.z; ++bz)
      for (int by = lo.y; by <= hi.y; ++by)
        for (int bx = lo.x; bx <= hi.x; ++bx) insert_once(ivec3(bx, by, bz));
  }
}

// The depth range [lo, hi] of the valid pixels in [x0, x1) x [y0, y1); hi = 0 when none is.
vec2 depth_range(uint x0, uint y0, uint x1, uint y1) {
  float lo = 3.0e38, hi = 0.0;
  for (uint y = y0; y < y1; ++y)
    for (uint x = x0; x < x1; ++x) {
      float d = depth_m[y * q.width + x];
      if (d > 0.0) lo = min(lo, d), hi = max(hi, d);
    }
  return vec2(lo, hi);
}

// Walks the pixels [x0, x1) x [y0, y1) together when their depths lie within two truncations of
// each other (along the central ray, widened by their half size), else each on its own.
bool walk_together(uint x0, uint y0, uint x1, uint y1, vec2 range) {
  if (range.y == 0.0) return true;
  if (range.y - range.x > 2.0 * q.volume.truncation) return false;
  walk(0.5 * float(x0 + x1 - 1u), 0.5 * float(y0 + y1 - 1u), range.x, range.y,
       0.5 * float(max(x1 - x0, y1 - y0)));
  return true;
}

// One invocation per FUSION_ALLOC_TILE^2 pixels, in quarters: a tile (or else a quarter) whose
// depths lie within two truncations of each other walks once; a quarter across a depth edge walks
// each pixel (a voxel projecting to a pixel lies within half a pixel of its ray).
void main() {
  q = p;
  HashVolumeParams v = q.volume;
  bound_lo = ivec3(v.bound_min_x, v.bound_min_y, v.bound_min_z);
  bound_hi = ivec3(v.bound_max_x, v.bound_max_y, v.bound_max_z);
  recent0 = recent1 = recent2 = recent3 = ivec3(0x7FFFFFFF);
  uvec2 tile = gl_GlobalInvocationID.xy * uint(FUSION_ALLOC_TILE);
  if (tile.x >= q.width || tile.y >= q.height) return;
  uvec2 end = min(tile + uvec2(FUSION_ALLOC_TILE), uvec2(q.width, q.height));
  uvec2 mid = min(tile + uvec2(FUSION_ALLOC_TILE / 2), end);
  vec2 r00 = depth_range(tile.x, tile.y, mid.x, mid.y);
  vec2 r10 = depth_range(mid.x, tile.y, end.x, mid.y);
  vec2 r01 = depth_range(tile.x, mid.y, mid.x, end.y);
  vec2 r11 = depth_range(mid.x, mid.y, end.x, end.y);
  vec2 all_range = vec2(min(min(r00.x, r10.x), min(r01.x, r11.x)),
                        max(max(r00.y, r10.y), max(r01.y, r11.y)));
  if (walk_together(tile.x, tile.y, end.x, end.y, all_range)) return;
  for (int quarter = 0; quarter < 4; ++quarter) {
    uvec2 lo = uvec2(quarter % 2 == 0 ? tile.x : mid.x, quarter < 2 ? tile.y : mid.y);
    uvec2 hi = uvec2(quarter % 2 == 0 ? mid.x : end.x, quarter < 2 ? mid.y : end.y);
    vec2 range = quarter == 0 ? r00 : quarter == 1 ? r10 : quarter == 2 ? r01 : r11;
    if (walk_together(lo.x, lo.y, hi.x, hi.y, range)) continue;
    for (uint y = lo.y; y < hi.y; ++y)
      for (uint x = lo.x; x < hi.x; ++x) {
        float d = depth_m[y * q.width + x];
        if (d > 0.0) walk(float(x), float(y), d, d, 0.5);
      }
  }
}
