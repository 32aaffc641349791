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

layout(local_size_x = 16, local_size_y = 16) in;
layout(std430, binding = 0) readonly buffer Params { IcpParams p; };
layout(std430, binding = 1) readonly buffer Vertices { vec4 cur_vertices[]; };
layout(std430, binding = 2) readonly buffer Normals { vec4 cur_normals[]; };
layout(std430, binding = 3) readonly buffer ModelVertices { vec4 model_vertices[]; };
layout(std430, binding = 4) readonly buffer ModelNormals { vec4 model_normals[]; };
layout(std430, binding = 5) writeonly buffer Partials { float partials[]; };

const uint N = FUSION_ICP_TERMS;
const uint THREADS = 256u;
// All 30 terms reduce together (30 x 256 floats = 30 KiB of the 32 KiB guaranteed): one tree of
// eight barrier-separated levels instead of one tree per term.
shared float sums[N * THREADS];

void main() {
  uvec2 px = gl_GlobalInvocationID.xy * p.stride;
  uint lid = gl_LocalInvocationIndex;
  float row[7];  // a[0..5], b
  bool inlier = false;
  bool valid = false;
  for (int k = 0; k < 7; ++k) row[k] = 0.0;
  if (px.x < p.width && px.y < p.height) {
    uint i = px.y * p.width + px.x;
    vec4 v4 = cur_vertices[i];
    vec4 n4 = cur_normals[i];
    valid = v4.w > 0.0 && n4.w > 0.0;
    if (valid) {
      mat3 R = mat3(vec3(p.r00, p.r10, p.r20), vec3(p.r01, p.r11, p.r21), vec3(p.r02, p.r12, p.r22));
      vec3 t = vec3(p.t0, p.t1, p.t2);
      vec3 s = R * v4.xyz + t;  // world
      vec3 mc = vec3(dot(vec3(p.m00, p.m01, p.m02), s) + p.mt0,
                     dot(vec3(p.m10, p.m11, p.m12), s) + p.mt1,
                     dot(vec3(p.m20, p.m21, p.m22), s) + p.mt2);
      if (mc.z > 0.0) {
        int u = int(round(p.fx * mc.x / mc.z + p.cx));
        int w = int(round(p.fy * mc.y / mc.z + p.cy));
        if (u >= 0 && w >= 0 && u < int(p.model_width) && w < int(p.model_height)) {
          uint j = uint(w) * p.model_width + uint(u);
          vec4 d4 = model_vertices[j];
          vec4 m4 = model_normals[j];
          if (d4.w > 0.0 && m4.w > 0.0 && distance(d4.xyz, s) <= p.max_distance_m &&
              dot(R * n4.xyz, m4.xyz) >= p.min_normal_cos) {
            // Into the current camera frame: R^T (x - t).
            vec3 q = transpose(R) * (d4.xyz - t);
            vec3 n = transpose(R) * m4.xyz;
            vec3 c = cross(v4.xyz, n);
            row[0] = c.x; row[1] = c.y; row[2] = c.z;
            row[3] = n.x; row[4] = n.y; row[5] = n.z;
            row[6] = dot(n, q - v4.xyz);
            inlier = true;
          }
        }
      }
    }
  }
  // This invocation's terms: A^T A upper triangle row by row with A^T b after each row's last
  // element (b = 6), then the squared residual and the inlier flag.
  uint term = 0u;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 7; ++b) sums[(term++) * THREADS + lid] = row[a] * row[b];
  sums[(term++) * THREADS + lid] = row[6] * row[6];
  sums[(term++) * THREADS + lid] = inlier ? 1.0 : 0.0;
  sums[term * THREADS + lid] = valid ? 1.0 : 0.0;
  barrier();  // every invocation's terms are in shared memory before the tree
  for (uint stride = THREADS / 2u; stride > 0u; stride >>= 1) {
    if (lid < stride)
      for (uint k = 0u; k < N; ++k) sums[k * THREADS + lid] += sums[k * THREADS + lid + stride];
    barrier();  // this level's sums are complete before the next level reads them
  }
  uint group = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
  if (lid < N) partials[group * N + lid] = sums[lid * THREADS];
}
