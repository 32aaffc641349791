#version 450
// Depth ranges for the hashed volume's raycast (after InfiniTAM's min/max depth images): every
// resident block projects its eight corners into the camera and widens the [near, far] camera
// depths of the FUSION_RANGE_TILE^2-pixel tiles its bounding box covers. A ray then marches only
// between its tile's nearest and farthest block instead of through all the empty space.
// Depths are positive floats, whose bit patterns order as unsigned integers: atomicMin works.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

layout(local_size_x = 64) in;
layout(push_constant) uniform Push { HashRangeParams p; };
layout(std430, binding = 0) readonly buffer Slots { ivec4 slot_blocks[]; };  // x, y, z, resident
// Per tile the bits of the nearest depth and the complement of the farthest one's, both lowered
// by atomicMin from all ones (no block).
layout(std430, binding = 1) buffer Ranges { uvec2 ranges[]; };

void main() {
  HashRangeParams q = p;
  uint slot = gl_GlobalInvocationID.x;
  if (slot >= q.slots) return;
  ivec4 b = slot_blocks[slot];
  if (b.w == 0) return;
  float side = q.voxel_size * float(FUSION_BLOCK);
  vec3 lo = vec3(b.xyz) * side;
  float z_lo = 3.0e38, z_hi = 0.0;
  vec2 px_lo = vec2(3.0e38), px_hi = vec2(-3.0e38);
  bool behind = false;
  for (int i = 0; i < 8; ++i) {
    vec3 w = lo + side * vec3(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    vec3 c = vec3(q.r00 * w.x + q.r01 * w.y + q.r02 * w.z + q.t0,
                  q.r10 * w.x + q.r11 * w.y + q.r12 * w.z + q.t1,
                  q.r20 * w.x + q.r21 * w.y + q.r22 * w.z + q.t2);
    z_lo = min(z_lo, c.z);
    z_hi = max(z_hi, c.z);
    if (c.z <= q.near_m) {
      behind = true;
      continue;
    }
    vec2 uv = vec2(q.fx * c.x / c.z + q.cx, q.fy * c.y / c.z + q.cy);
    px_lo = min(px_lo, uv);
    px_hi = max(px_hi, uv);
  }
  if (z_hi <= q.near_m || z_lo > q.far_m) return;
  uvec2 tiles = uvec2(q.tiles_x, q.tiles_y);
  ivec2 t0 = ivec2(0), t1 = ivec2(tiles) - 1;
  if (!behind) {
    // Pixel centres sit at integers: pixel x is in tile floor(x / FUSION_RANGE_TILE).
    t0 = max(ivec2(floor(px_lo)) / FUSION_RANGE_TILE, ivec2(0));
    t1 = min(ivec2(ceil(px_hi)) / FUSION_RANGE_TILE, ivec2(tiles) - 1);
    if (any(lessThan(ivec2(ceil(px_hi)), ivec2(0))) || any(greaterThan(t0, t1))) return;
  }
  uint near_bits = floatBitsToUint(max(z_lo, q.near_m));
  uint far_bits = floatBitsToUint(min(z_hi, q.far_m));
  for (int ty = t0.y; ty <= t1.y; ++ty)
    for (int tx = t0.x; tx <= t1.x; ++tx) {
      uint t = uint(ty) * tiles.x + uint(tx);
      atomicMin(ranges[t].x, near_bits);
      atomicMin(ranges[t].y, ~far_bits);
    }
}
