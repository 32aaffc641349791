#version 450
// One step of projective point-to-plane ICP (KinectFusion): each current-frame pixel, moved by
// the current estimate, is projected into the model maps raycast at the previous pose; pairs
// too far apart or with normals too different are rejected; the rest add their row
// [v x n, n] . x = n . (p - v) of the linearised system, all in the current camera frame (v the
// current vertex, p and n the model point and normal brought into that frame). Each workgroup
// sums its rows in shared memory in a fixed tree order (deterministic for any subgroup size) and
// writes one partial; the host adds the partials in double and solves.
#extension GL_GOOGLE_include_directive : require
#include "interface.h"

// Each invocation first accumulates the terms of a BLOCK x BLOCK set of samples privately (in a
// fixed order), so the shared-memory tree runs once per 64 * BLOCK^2 samples instead of once per
// 256: on a CPU driver the tree and its barriers, not the arithmetic, were most of the cost.
// BLOCK is a specialization constant; samples are interleaved (invocation lx takes columns
// lx, lx + 8, ...) so neighbouring invocations still read neighbouring pixels.
layout(local_size_x = 8, local_size_y = 8) in;
layout(constant_id = 0) const uint BLOCK = 4u;
layout(std430, binding = 0) readonly buffer Params { IcpParams p; };
layout(std430, binding = 1) readonly buffer Vertices { vec4 cur_vertices[]; };
layout(std430, binding = 2) readonly buffer Normals { vec4 cur_normals[]; };
layout(std430, binding = 3) readonly buffer ModelVertices { vec4 model_vertices[]; };
layout(std430, binding = 4) readonly buffer ModelNormals { vec4 model_normals[]; };
layout(std430, binding = 5) writeonly buffer Partials { float partials[]; };

const uint N = FUSION_ICP_TERMS;
const uint THREADS = 64u;
// All 30 terms reduce together: one tree of six barrier-separated levels.
shared float sums[N * THREADS];

// Adds sample `px`'s terms to acc: A^T A upper triangle row by row with A^T b after each row's
// last element (b = 6), then the squared residual, the inlier flag and the valid flag.
void accumulate(uvec2 px, mat3 R, vec3 t, inout float acc[N]) {
  if (px.x >= p.width || px.y >= p.height) return;
  uint i = px.y * p.width + px.x;
  vec4 v4 = cur_vertices[i];
  vec4 n4 = cur_normals[i];
  if (!(v4.w > 0.0 && n4.w > 0.0)) return;
  acc[N - 1u] += 1.0;  // valid
  vec3 s = R * v4.xyz + t;  // world
  vec3 mc = vec3(dot(vec3(p.m00, p.m01, p.m02), s) + p.mt0,
                 dot(vec3(p.m10, p.m11, p.m12), s) + p.mt1,
                 dot(vec3(p.m20, p.m21, p.m22), s) + p.mt2);
  if (!(mc.z > 0.0)) return;
  int u = int(round(p.fx * mc.x / mc.z + p.cx));
  int w = int(round(p.fy * mc.y / mc.z + p.cy));
  if (u < 0 || w < 0 || u >= int(p.model_width) || w >= int(p.model_height)) return;
  uint j = uint(w) * p.model_width + uint(u);
  vec4 d4 = model_vertices[j];
  vec4 m4 = model_normals[j];
  if (!(d4.w > 0.0 && m4.w > 0.0 && distance(d4.xyz, s) <= p.max_distance_m &&
        dot(R * n4.xyz, m4.xyz) >= p.min_normal_cos))
    return;
  // Into the current camera frame: R^T (x - t).
  vec3 q = transpose(R) * (d4.xyz - t);
  vec3 n = transpose(R) * m4.xyz;
  vec3 c = cross(v4.xyz, n);
  float row[7] = float[7](c.x, c.y, c.z, n.x, n.y, n.z, dot(n, q - v4.xyz));
  uint term = 0u;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 7; ++b) acc[term++] += row[a] * row[b];
  acc[term++] += row[6] * row[6];
  acc[term] += 1.0;  // inlier
}

void main() {
  uint lid = gl_LocalInvocationIndex;
  mat3 R = mat3(vec3(p.r00, p.r10, p.r20), vec3(p.r01, p.r11, p.r21), vec3(p.r02, p.r12, p.r22));
  vec3 t = vec3(p.t0, p.t1, p.t2);
  float acc[N];
  for (uint k = 0u; k < N; ++k) acc[k] = 0.0;
  uvec2 base = gl_WorkGroupID.xy * (8u * BLOCK) + gl_LocalInvocationID.xy;
  for (uint by = 0u; by < BLOCK; ++by)
    for (uint bx = 0u; bx < BLOCK; ++bx)
      accumulate((base + 8u * uvec2(bx, by)) * p.stride, R, t, acc);
  for (uint k = 0u; k < N; ++k) sums[k * THREADS + lid] = acc[k];
  barrier();  // every invocation's terms are in shared memory before the tree
  for (uint stride = THREADS / 2u; stride > 0u; stride >>= 1) {
    if (lid < stride)
      for (uint k = 0u; k < N; ++k) sums[k * THREADS + lid] += sums[k * THREADS + lid + stride];
    barrier();  // this level's sums are complete before the next level reads them
  }
  uint group = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
  if (lid < N) partials[group * N + lid] = sums[lid * THREADS];
}
