#version 450
// One step of projective point-to-plane ICP (KinectFusion): each current-frame pixel, moved by
// the current estimate, is projected into the model maps raycast at the previous pose; pairs
// too far apart or with normals too different are rejected; the rest add their row
// [v x n, n] . x = n . (p - v) of the linearised system, all in the current camera frame (v the
// current vertex, p and n the model point and normal brought into that frame). Both points are
// back-projected from their depth maps here (see IcpParams). Each workgroup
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
layout(std430, binding = 1) readonly buffer Depths { float cur_depths[]; };
layout(std430, binding = 2) readonly buffer Normals { vec4 cur_normals[]; };
layout(std430, binding = 3) readonly buffer ModelDepths { float model_depths[]; };
layout(std430, binding = 4) readonly buffer ModelNormals { vec4 model_normals[]; };
layout(std430, binding = 5) writeonly buffer Partials { float partials[]; };

const uint N = FUSION_ICP_TERMS;
const uint THREADS = 64u;
// All 30 terms reduce together: one tree of six barrier-separated levels.
shared float sums[N * THREADS];

// Adds sample `px`'s terms to acc: A^T A upper triangle row by row with A^T b after each row's
// last element (b = 6), then the squared residual, the inlier flag and the valid flag. Normals
// are read as xyz only (zero where invalid: the maps write vec4(0) there), so each costs three
// reads, not four.
void accumulate(uvec2 px, IcpParams q, mat3 M, vec3 mt, mat3 C, vec3 ct, inout float acc[N]) {
  if (px.x >= q.width || px.y >= q.height) return;
  uint i = px.y * q.width + px.x;
  float dv = cur_depths[i];
  vec3 nv = cur_normals[i].xyz;
  if (!(dv > 0.0) || nv == vec3(0.0)) return;
  acc[N - 1u] += 1.0;  // valid
  vec3 v = vec3((float(px.x) - q.cur_cx) / q.cur_fx * dv, (float(px.y) - q.cur_cy) / q.cur_fy * dv,
                dv);
  vec3 mc = M * v + mt;  // in the model camera
  if (!(mc.z > 0.0)) return;
  int u = int(round(q.fx * mc.x / mc.z + q.cx));
  int w = int(round(q.fy * mc.y / mc.z + q.cy));
  if (u < 0 || w < 0 || u >= int(q.model_width) || w >= int(q.model_height)) return;
  uint j = uint(w) * q.model_width + uint(u);
  float dm = model_depths[j];
  vec3 nm = model_normals[j].xyz;
  if (!(dm > 0.0) || nm == vec3(0.0)) return;
  // The model point and normal in the current camera frame.
  vec3 pm = vec3((float(u) - q.cx) / q.fx * dm, (float(w) - q.cy) / q.fy * dm, dm);
  vec3 qc = C * pm + ct;
  vec3 n = C * nm;
  if (!(distance(qc, v) <= q.max_distance_m && dot(nv, n) >= q.min_normal_cos)) return;
  vec3 c = cross(v, n);
  float row[7] = float[7](c.x, c.y, c.z, n.x, n.y, n.z, dot(n, qc - v));
  uint term = 0u;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 7; ++b) acc[term++] += row[a] * row[b];
  acc[term++] += row[6] * row[6];
  acc[term] += 1.0;  // inlier
}

void main() {
  uint lid = gl_LocalInvocationIndex;
  // The parameters in registers: reads of the parameter buffer inside the loops below would be
  // repeated per lane on SIMD drivers (lavapipe).
  const IcpParams q = p;
  mat3 M = mat3(vec3(q.m00, q.m10, q.m20), vec3(q.m01, q.m11, q.m21), vec3(q.m02, q.m12, q.m22));
  vec3 mt = vec3(q.mt0, q.mt1, q.mt2);
  mat3 C = mat3(vec3(q.c00, q.c10, q.c20), vec3(q.c01, q.c11, q.c21), vec3(q.c02, q.c12, q.c22));
  vec3 ct = vec3(q.ct0, q.ct1, q.ct2);
  float acc[N];
  for (uint k = 0u; k < N; ++k) acc[k] = 0.0;
  uvec2 base = gl_WorkGroupID.xy * (8u * BLOCK) + gl_LocalInvocationID.xy;
  for (uint by = 0u; by < BLOCK; ++by)
    for (uint bx = 0u; bx < BLOCK; ++bx)
      accumulate((base + 8u * uvec2(bx, by)) * q.stride, q, M, mt, C, ct, acc);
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
