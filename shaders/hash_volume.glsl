// Hashed TSDF volume access shared by the hash_*.comp kernels (layout in interface.h). Include
// after interface.h; kernels that look blocks up define FUSION_TABLE_BINDING (and optionally
// FUSION_TABLE_QUALIFIER) first.
// needs GL_EXT_shader_explicit_arithmetic_types_int64, GL_EXT_buffer_reference and
// GL_EXT_buffer_reference_uvec2.
#ifndef FUSION_HASH_VOLUME_GLSL
#define FUSION_HASH_VOLUME_GLSL

#include "tsdf_voxel.glsl"

layout(buffer_reference, std430, buffer_reference_align = 8) buffer BlockPool { uvec2 voxels[]; };

const uint64_t EMPTY_KEY = 0xFFFFFFFFFFFFFFFFul;

BlockPool pool_of(HashVolumeParams v) { return BlockPool(uvec2(v.pool_lo, v.pool_hi)); }

bool key_in_range(ivec3 b) {
  return all(lessThan(abs(b), ivec3(FUSION_BLOCK_COORD_LIMIT)));
}
uint64_t block_key(ivec3 b) {
  uvec3 u = uvec3(b + ivec3(FUSION_BLOCK_COORD_LIMIT));
  return uint64_t(u.x) | (uint64_t(u.y) << 21) | (uint64_t(u.z) << 42);
}
// The home entry of a block (before masking); gpu/fusion/block_table.cpp computes the same.
uint block_hash(ivec3 b) {
  return (uint(b.x) * 73856093u) ^ (uint(b.y) * 19349669u) ^ (uint(b.z) * 83492791u);
}
// Block of a voxel (floor division: >> is arithmetic on int) and the voxel's index inside it.
ivec3 block_of(ivec3 voxel) { return voxel >> 3; }
uint local_index(ivec3 voxel) {
  ivec3 l = voxel & 7;
  return uint((l.z * FUSION_BLOCK + l.y) * FUSION_BLOCK + l.x);
}
ivec3 local_coords(uint i) { return ivec3(i & 7u, (i >> 3) & 7u, i >> 6); }

bool is_resident(uint slot) { return slot < FUSION_SLOT_FIRST_SPECIAL; }

// Voxel coordinates of a world point and back.
vec3 world_to_grid(HashVolumeParams v, vec3 world) { return world / v.voxel_size - 0.5; }
vec3 grid_to_world(HashVolumeParams v, vec3 g) { return (g + 0.5) * v.voxel_size; }

bool in_bounds(HashVolumeParams v, ivec3 voxel) {
  return all(greaterThanEqual(voxel, ivec3(v.bound_min_x, v.bound_min_y, v.bound_min_z))) &&
         all(lessThan(voxel, ivec3(v.bound_max_x, v.bound_max_y, v.bound_max_z)));
}

// What follows reads the hash table, bound at FUSION_TABLE_BINDING by kernels that look blocks up.
#ifdef FUSION_TABLE_BINDING
#ifndef FUSION_TABLE_QUALIFIER
#define FUSION_TABLE_QUALIFIER readonly
#endif
struct HashEntry {
  uint64_t key;
  uint slot;
  uint stamp;
};
layout(std430, binding = FUSION_TABLE_BINDING) FUSION_TABLE_QUALIFIER buffer HashTable {
  HashEntry entries[];
};

// The entry's slot of block b, or FUSION_SLOT_NONE when the table has no such block.
uint find_slot(HashVolumeParams v, ivec3 b) {
  if (!key_in_range(b)) return FUSION_SLOT_NONE;
  uint64_t key = block_key(b);
  uint i = block_hash(b) & v.table_mask;
  for (int n = 0; n < FUSION_HASH_MAX_PROBE; ++n) {
    uint64_t k = entries[i].key;
    if (k == key) return entries[i].slot;
    if (k == EMPTY_KEY) break;
    i = (i + 1u) & v.table_mask;
  }
  return FUSION_SLOT_NONE;
}

// The last block looked up, so that a ray or a cube inside one block costs one lookup.
struct BlockCache {
  ivec3 block;
  uint slot;
};
BlockCache no_block() { return BlockCache(ivec3(0x7FFFFFFF), FUSION_SLOT_NONE); }

// The voxel at voxel coordinates p; false where its block is not resident.
bool fetch_voxel(HashVolumeParams v, BlockPool pool, ivec3 p, inout BlockCache c, out uvec2 vox) {
  ivec3 b = block_of(p);
  if (b != c.block) {
    c.block = b;
    c.slot = find_slot(v, b);
  }
  vox = uvec2(0u);
  if (!is_resident(c.slot)) return false;
  vox = pool.voxels[c.slot * uint(FUSION_BLOCK_VOXELS) + local_index(p)];
  return true;
}

// Trilinear TSDF at grid position g; false where a corner is absent or unobserved.
bool sample_tsdf_h(HashVolumeParams v, BlockPool pool, vec3 g, inout BlockCache c,
                   out float tsdf) {
  ivec3 b = ivec3(floor(g));
  vec3 f = g - vec3(b);
  float s[8];
  tsdf = 0.0;
  for (int i = 0; i < 8; ++i) {
    uvec2 vox;
    if (!fetch_voxel(v, pool, b + ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1), c, vox)) return false;
    if (voxel_weight(vox) == 0u) return false;
    s[i] = voxel_tsdf(vox);
  }
  float x00 = mix(s[0], s[1], f.x), x10 = mix(s[2], s[3], f.x);
  float x01 = mix(s[4], s[5], f.x), x11 = mix(s[6], s[7], f.x);
  tsdf = mix(mix(x00, x10, f.y), mix(x01, x11, f.y), f.z);
  return true;
}

// Unit normal (out of the surface) from central differences one voxel apart; false where a
// sample is unavailable.
bool sample_normal_h(HashVolumeParams v, BlockPool pool, vec3 g, inout BlockCache c,
                     out vec3 n) {
  float xp, xm, yp, ym, zp, zm;
  n = vec3(0.0);
  if (!sample_tsdf_h(v, pool, g + vec3(1, 0, 0), c, xp) ||
      !sample_tsdf_h(v, pool, g - vec3(1, 0, 0), c, xm) ||
      !sample_tsdf_h(v, pool, g + vec3(0, 1, 0), c, yp) ||
      !sample_tsdf_h(v, pool, g - vec3(0, 1, 0), c, ym) ||
      !sample_tsdf_h(v, pool, g + vec3(0, 0, 1), c, zp) ||
      !sample_tsdf_h(v, pool, g - vec3(0, 0, 1), c, zm))
    return false;
  vec3 d = vec3(xp - xm, yp - ym, zp - zm);
  float len = length(d);
  if (len <= 0.0) return false;
  n = d / len;
  return true;
}

// Trilinear colour of the coloured corners around g; false if none has colour.
bool sample_rgb_h(HashVolumeParams v, BlockPool pool, vec3 g, inout BlockCache c, out vec3 rgb) {
  ivec3 b = ivec3(floor(g));
  vec3 f = g - vec3(b);
  vec3 sum = vec3(0.0);
  float wsum = 0.0;
  rgb = vec3(0.0);
  for (int i = 0; i < 8; ++i) {
    ivec3 o = ivec3(i & 1, (i >> 1) & 1, (i >> 2) & 1);
    uvec2 vox;
    if (!fetch_voxel(v, pool, b + o, c, vox) || voxel_color_weight(vox) == 0u) continue;
    vec3 w3 = mix(vec3(1.0) - f, f, vec3(o));
    float w = w3.x * w3.y * w3.z;
    sum += w * voxel_rgb(vox);
    wsum += w;
  }
  if (wsum <= 0.0) return false;
  rgb = sum / wsum;
  return true;
}

#endif  // FUSION_TABLE_BINDING

#endif
