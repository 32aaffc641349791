#version 450
// One Jacobi step of quadric surface fitting with optimum (MIC) projection, one invocation per
// vertex: the GLSL transliteration of mesh/fit_kernel.hpp (the CPU oracle), which documents the
// maths step by step; keep the two in step. Same operations in the same order, but shaped for
// SIMD drivers such as lavapipe, which run a whole group through every branch (a masked-off
// block still costs its instructions), keep run-time-indexed arrays in memory, and fetch from a
// buffer at a per-invocation address lane by lane (the dominant cost: about 25 cycles a lane on
// a Zen 3 host). So the 6x6 normal equations and their LDL^T solve are written out; the 1-ring
// lives in literal-indexed slots (FIT_RING16) and the first fit points in a literal-indexed cache
// (fc[]), each fetched once; the host sorts the vertices by valence into pipelines specialised
// for rings of up to 6, 8 and 16 (kRingSlots), so that unused slots and MIC candidates are
// compiled out; and crease/corner vertices have their own specialised pass. On lavapipe (2
// cores, AMD EPYC host) that took a 1M-vertex step from 0.82 to about 2 million vertex updates
// per second, 1.7x the CPU oracle on 2 threads (tests/bench/fit.cpp). Positions are in fit space
// (xyz floats per vertex), read from `pos` and written to `out_pos`, so every vertex sees the
// previous step's positions.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "fit_interface.h"

layout(local_size_x = 64) in;
// Every pipeline fits the vertices of its push.list. The feature pass fits the crease and corner
// vertices; the others every other vertex. Lavapipe runs both sides of every branch for a whole
// SIMD group, so one kernel for both would pay the feature path's three plane fits everywhere.
layout(constant_id = 0) const bool kFeaturePass = false;
// Ring slots of this pipeline: 6, 8 or 16 (FUSION_FIT_MAX_RING). The host sorts the vertices into
// lists by valence and runs each list through the pipeline of the smallest class that holds it,
// so the slots (and the MIC candidates) a class cannot use are compiled out, not run masked off.
layout(constant_id = 1) const uint kRingSlots = 16u;
layout(push_constant) uniform Push { FitPush push; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer VertexArray {
  FitVertex v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer UintArray {
  uint v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer FeatureArray {
  FitFeature v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer FloatArray {
  float v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer FloatOut {
  float v[];
};
layout(buffer_reference, std430, buffer_reference_align = 4) writeonly buffer UintOut {
  uint v[];
};

#define params push.params
#define vertices VertexArray(uvec2(push.vertices_lo, push.vertices_hi)).v
#define ring UintArray(uvec2(push.ring_lo, push.ring_hi)).v
#define fit UintArray(uvec2(push.fit_lo, push.fit_hi)).v
#define features FeatureArray(uvec2(push.features_lo, push.features_hi)).v
#define pos FloatArray(uvec2(push.in_lo, push.in_hi)).v
#define out_pos FloatOut(uvec2(push.out_lo, push.out_hi)).v
#define status_out UintOut(uvec2(push.status_lo, push.status_hi)).v
#define list UintArray(uvec2(push.list_lo, push.list_hi)).v
#define normals FloatArray(uvec2(push.normals_lo, push.normals_hi)).v

const uint kMaxRing = FUSION_FIT_MAX_RING;
const uint kMaxLevels = FUSION_FIT_MAX_LEVELS;
const uint kSideShift = FUSION_FIT_SIDE_SHIFT;
const uint kIndexMask = (1u << kSideShift) - 1u;
const int kPowerIterations = FUSION_FIT_POWER_ITERATIONS;
const float kMinPivot = FUSION_FIT_MIN_PIVOT;
const float kMinEdge = FUSION_FIT_MIN_EDGE;
const float kMinDet = FUSION_FIT_MIN_DET;
const float kFeasibleTol = FUSION_FIT_FEASIBLE_TOL;
const float kMicSlack = FUSION_FIT_MIC_SLACK;
const float kMinCornerDet = FUSION_FIT_MIN_CORNER_DET;
const float kMinScaleRel = FUSION_FIT_MIN_SCALE_REL;
const float kFeatureDamping = FUSION_FIT_FEATURE_DAMPING;
const int kGuardHalvings = FUSION_FIT_GUARD_HALVINGS;
const float kMinNormalWeight = FUSION_FIT_MIN_NORMAL_WEIGHT;
const uint kFixedFlags = FUSION_FIT_FLAG_PINNED | FUSION_FIT_FLAG_ISOLATED |
                         FUSION_FIT_FLAG_HIGH_VALENCE | FUSION_FIT_FLAG_FIXED_FEATURE;

// Finite by the exponent bits: immune to a compiler that assumes no NaNs.
bool finite1(float x) { return (floatBitsToUint(x) & 0x7f800000u) != 0x7f800000u; }
bool finite3(vec3 v) { return finite1(v.x) && finite1(v.y) && finite1(v.z); }

vec3 position(uint i) { return vec3(pos[3u * i], pos[3u * i + 1u], pos[3u * i + 2u]); }

// Orthonormal e_x, e_y with (e_x, e_y, n) right-handed (Duff et al. 2017).
void tangent_frame(vec3 n, out vec3 ex, out vec3 ey) {
  float s = n.z >= 0.0 ? 1.0 : -1.0;
  float a = -1.0 / (s + n.z);
  float b = n.x * n.y * a;
  ex = vec3(1.0 + s * n.x * n.x * a, s * b, -s * n.x);
  ey = cross(n, ex);
}

#include "fit_quadric.glsl"
#include "fit_slots.glsl"
#include "fit_mic.glsl"
#include "fit_plane.glsl"
#include "fit_guard.glsl"
#include "fit_feature.glsl"

// Fit point j as an offset from p in local units.
vec3 fit_offset(uint j, vec3 p, float inv_h) {
  return (position(fit[j] & kIndexMask) - p) * inv_h;
}

// The height-field sample of offset d (weight w: 1, or 0 for an empty cache slot, which adds
// exact zeros so that the sums equal the CPU's one-point-at-a-time loop).
void height_sample(vec3 d, float w, vec3 n, vec3 ex, vec3 ey) {
  float x = dot(d, ex), y = dot(d, ey);
  add_sample(x, y, dot(d, n), w * exp(-(x * x + y * y) * params.weight_falloff));
}

// normal_weight() of mesh/fit_kernel.hpp: fit point idx for a vertex of filtered normal n.
float normal_weight(uint idx, vec3 n) {
  vec3 nj = vec3(normals[3u * idx], normals[3u * idx + 1u], normals[3u * idx + 2u]);
  if (!(dot(nj, nj) > 0.25)) return 1.0;
  return max(exp(-(1.0 - dot(n, nj)) * params.normal_falloff), kMinNormalWeight);
}

// The robust refit of step 4 (robust_refit() in mesh/fit_kernel.hpp): p and the fit points up to
// used_end again, each weight times 1 / (1 + (r / c)^2), r its residual to beta; the cached ones
// from fc[] (all of them are among the used points), the rest fetched again.
void robust_sample(vec3 d, float w, float beta[6], float inv_c2, vec3 n, vec3 ex, vec3 ey) {
  float x = dot(d, ex), y = dot(d, ey), z = dot(d, n);
  float r = z - eval_height(beta, x, y);
  add_sample(x, y, z, w * exp(-(x * x + y * y) * params.weight_falloff) / (1.0 + r * r * inv_c2));
}

void robust_refit(FitVertex V, vec3 p, float inv_h, uint cache_end, uint used_end, vec3 n,
                  vec3 ex, vec3 ey, bool weigh_normals, inout float beta[6]) {
  float c = params.robust_scale * inv_h;
  float inv_c2 = 1.0 / (c * c);
  M = float[36](0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  rhs = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  float r0 = beta[5];  // p's residual: 0 - z(0, 0)
  add_sample(0.0, 0.0, 0.0, 1.0 / (1.0 + r0 * r0 * inv_c2));
#define FIT_ROBUST(i)                                                                       \
  robust_sample(fc[i], (V.fit_begin + uint(i) < cache_end ? 1.0 : 0.0) * fw[i], beta, inv_c2, n, \
                ex, ey);
  FIT_CACHE24(FIT_ROBUST)
  for (uint j = cache_end; j < used_end; ++j) {
    float w = weigh_normals ? normal_weight(fit[j] & kIndexMask, n) : 1.0;
    robust_sample(fit_offset(j, p, inv_h), w, beta, inv_c2, n, ex, ey);
  }
  float refit[6];
  if (solve_quadric(refit)) beta = refit;
}

// One past the last fit point of ring level l (a select, not an indexed array: see add_sample).
uint level_end(FitVertex V, uint l) {
  return l == 0u ? V.fit_end0 : l == 1u ? V.fit_end1 : V.fit_end2;
}

uint fit_vertex(uint v, FitVertex V, inout vec3 result) {
  vec3 p = position(v);
  result = p;
  bool open = (V.flags & FUSION_FIT_FLAG_BOUNDARY) != 0u;
  if ((V.flags & kFixedFlags) != 0u || V.ring_count < (open ? 2u : 3u) ||
      V.ring_count > kRingSlots)
    return FUSION_FIT_STATUS_FIXED;
  uint k = V.ring_count;

  // 1. Local scale.
  float h = 0.0;
#define FIT_FETCH(i)                                         \
  if (uint(i) < k) {                                         \
    rl[i] = position(ring[V.ring_begin + uint(i)]) - p;      \
    h += length(rl[i]);                                      \
  } else {                                                   \
    rl[i] = rl[max(i - 1, 0)];                               \
  }
  FIT_RING16(FIT_FETCH)
  h /= float(k);
  float mag = max(abs(p.x), max(abs(p.y), abs(p.z)));
  if (!finite1(h) || !(h > kMinScaleRel * (1.0 + mag))) return FUSION_FIT_STATUS_DEGENERATE;
  float inv_h = 1.0 / h;
#define FIT_SCALE(i) rl[i] *= inv_h;
  FIT_RING16(FIT_SCALE)

  if (kFeaturePass) return fit_feature(V, features[V.feature], p, h, result);

  // 2. Base level.
  uint base = kMaxLevels - 1u;
  for (uint l = 0u; l < kMaxLevels; ++l) {
    if (level_end(V, l) - V.fit_begin + 1u >= params.min_fit_points) {
      base = l;
      break;
    }
  }

  // 3. Normal and frame.
  vec3 n0 = open ? vec3(0.0) : cross(ring_last(k), rl[0]);  // an open fan does not close
#define FIT_AREA_VECTOR(i) n0 += uint(i) + 1u < k ? cross(rl[i], FIT_NEXT(i, k)) : vec3(0.0);
  FIT_RING16(FIT_AREA_VECTOR)
  float area = sqrt(dot(n0, n0));
  bool flat_ring = !(area > 1e-6) || !finite1(area);
  if (flat_ring)
    n0 = vec3(0.0, 0.0, 1.0);
  else
    n0 /= area;
  uint base_end = level_end(V, base);
  uint cache_end = min(base_end, V.fit_begin + kFitCache);
  bool ring_leads = (V.flags & FUSION_FIT_FLAG_RING_LEADS) != 0u;  // then fit_end0 >= begin + k
#define FIT_LOAD(i)                                      \
  if (FIT_SLOT_LIVE(i) && ring_leads && uint(i) < k)     \
    fc[i] = rl[min(i, 15)];                              \
  else if (V.fit_begin + uint(i) < cache_end)            \
    fc[i] = fit_offset(V.fit_begin + uint(i), p, inv_h); \
  else                                                   \
    fc[i] = vec3(0.0);
  FIT_CACHE24(FIT_LOAD)
#define FIT_ON(i) (V.fit_begin + uint(i) < cache_end ? 1.0 : 0.0)
  vec3 n, ex, ey;
  bool filtered = false;
  if (params.frame_normals != 0u) {
    vec3 f = vec3(normals[3u * v], normals[3u * v + 1u], normals[3u * v + 2u]);
    float len = sqrt(dot(f, f));
    filtered = len > 0.5 && finite1(len);
    if (filtered) n = f / len;
  }
  if (!filtered) {
    Moments mom;
    moments_clear(mom);
    moments_add(mom, vec3(0.0), 1.0);
#define FIT_MOMENTS(i) moments_add(mom, fc[i], FIT_ON(i));
    FIT_CACHE24(FIT_MOMENTS)
    for (uint j = cache_end; j < base_end; ++j) moments_add(mom, fit_offset(j, p, inv_h), 1.0);
    vec3 mean_point;
    moments_plane(mom, n0, n, mean_point);
  }
  tangent_frame(n, ex, ey);
  bool weigh_normals = filtered && params.normal_falloff > 0.0;
#define FIT_NORMAL_WEIGHT(i)                                      \
  fw[i] = weigh_normals && V.fit_begin + uint(i) < cache_end      \
              ? normal_weight(fit[V.fit_begin + uint(i)] & kIndexMask, n) \
              : 1.0;
  FIT_CACHE24(FIT_NORMAL_WEIGHT)

  // 4. Height field over the base level, growing levels while ill-conditioned.
  M = float[36](0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  rhs = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  float beta[6] = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  add_sample(0.0, 0.0, 0.0, 1.0);
#define FIT_HEIGHT(i) height_sample(fc[i], FIT_ON(i) * fw[i], n, ex, ey);
  FIT_CACHE24(FIT_HEIGHT)
  uint status = 0u;
  uint start = cache_end;
  uint used_end = cache_end;  // one past the last fit point in the equations
  for (uint l = base; l < kMaxLevels; ++l) {
    uint end = level_end(V, l);
    for (uint j = start; j < end; ++j) {
      float w = weigh_normals ? normal_weight(fit[j] & kIndexMask, n) : 1.0;
      height_sample(fit_offset(j, p, inv_h), w, n, ex, ey);
    }
    start = end;
    used_end = end;
    uint count = 1u + end - V.fit_begin;
    // The last level with points takes the fallbacks; earlier ones only the quadric (one call
    // site per solve keeps the shader small).
    bool last = l + 1u == kMaxLevels || end == V.fit_end2;
    if ((!last || count >= 6u) && solve_quadric(beta)) {
      status = FUSION_FIT_STATUS_QUADRIC;
      break;
    }
    if (last) {
      status = count >= 6u && solve_plane(beta) ? FUSION_FIT_STATUS_PLANE
                                                : FUSION_FIT_STATUS_TANGENT;
      break;
    }
  }

  if (status == FUSION_FIT_STATUS_QUADRIC && params.robust_scale > 0.0)
    robust_refit(V, p, inv_h, cache_end, used_end, n, ex, ey, weigh_normals, beta);

  // 5. MIC of the projected 1-ring.
#define FIT_PROJECT(i)                            \
  ux[i] = uint(i) < k ? dot(rl[i], ex) : 0.0;     \
  uy[i] = uint(i) < k ? dot(rl[i], ey) : 0.0;
  FIT_RING16(FIT_PROJECT)
  float signed_area = 0.0;
#define FIT_SIGNED_AREA(i)                                                          \
  {                                                                                 \
    float xj = uint(i) + 1u < k ? ux[min(i + 1, 15)] : ux[0];                       \
    float yj = uint(i) + 1u < k ? uy[min(i + 1, 15)] : uy[0];                       \
    signed_area += uint(i) < k ? ux[i] * yj - xj * uy[i] : 0.0;                     \
  }
  FIT_RING16(FIT_SIGNED_AREA)
  float cx = 0.0, cy = 0.0, rad = 0.0;
  // Rings of up to 8 (nearly all) take the unrolled MIC, larger ones the general one.
  bool mic = false;
  if (open) {
    // Boundary: no tangential move, only onto the quadric along n.
  } else if (!flat_ring && signed_area > 0.0) {
    if (kRingSlots <= 8u)
      mic = mic_center8(k, 0.0, 0.0, cx, cy, rad);
    else
      mic = mic_center(k, 0.0, 0.0, cx, cy, rad);
  }
  if (open) {
  } else if (mic) {
    if (!(rad > 0.0)) status |= FUSION_FIT_STATUS_TANGLED;
  } else {
    cx = 0.0;
    cy = 0.0;
    status |= FUSION_FIT_STATUS_TANGLED;
  }

  // 6. Onto the quadric along n, bounded.
  cx *= params.relaxation;
  cy *= params.relaxation;
  float z = eval_height(beta, cx, cy);
  vec3 delta = cx * ex + cy * ey + z * n;
  return status | commit_move(V, p, h, params.max_move, n, true, delta, result);
}

void main() {
  if (gl_GlobalInvocationID.x >= push.list_count) return;
  uint v = list[gl_GlobalInvocationID.x];
  FitVertex V = vertices[v];
  vec3 result;
  uint status = fit_vertex(v, V, result);
  out_pos[3u * v] = result.x;
  out_pos[3u * v + 1u] = result.y;
  out_pos[3u * v + 2u] = result.z;
  status_out[v] = status;
}
