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

// --- least squares ------------------------------------------------------------------------
float M[36];
float rhs[6];

// M += w phi phi^T (upper triangle) and rhs += w z phi for phi = (x^2, xy, y^2, x, y, 1), written
// out so that M and rhs stay in registers (constant indices only).
void add_sample(float x, float y, float z, float w) {
  float p0 = x * x, p1 = x * y, p2 = y * y, p3 = x, p4 = y;
  float w0 = w * p0, w1 = w * p1, w2 = w * p2, w3 = w * p3, w4 = w * p4;
  rhs[0] += w0 * z;
  rhs[1] += w1 * z;
  rhs[2] += w2 * z;
  rhs[3] += w3 * z;
  rhs[4] += w4 * z;
  rhs[5] += w * z;
  M[0] += w0 * p0;
  M[1] += w0 * p1;
  M[2] += w0 * p2;
  M[3] += w0 * p3;
  M[4] += w0 * p4;
  M[5] += w0;
  M[7] += w1 * p1;
  M[8] += w1 * p2;
  M[9] += w1 * p3;
  M[10] += w1 * p4;
  M[11] += w1;
  M[14] += w2 * p2;
  M[15] += w2 * p3;
  M[16] += w2 * p4;
  M[17] += w2;
  M[21] += w3 * p3;
  M[22] += w3 * p4;
  M[23] += w3;
  M[28] += w4 * p4;
  M[29] += w4;
  M[35] += w;
}

// Unrolled solve_block(M, rhs, 0, beta) of mesh/fit_kernel.hpp, the same operations in the
// same order; constant indices keep every value in registers on SIMD drivers.
bool solve_quadric(out float beta[6]) {
  beta = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  if (!(M[0] > 0.0)) return false;
  if (!(M[7] > 0.0)) return false;
  if (!(M[14] > 0.0)) return false;
  if (!(M[21] > 0.0)) return false;
  if (!(M[28] > 0.0)) return false;
  if (!(M[35] > 0.0)) return false;
  float s0 = 1.0 / sqrt(M[0]);
  float s1 = 1.0 / sqrt(M[7]);
  float s2 = 1.0 / sqrt(M[14]);
  float s3 = 1.0 / sqrt(M[21]);
  float s4 = 1.0 / sqrt(M[28]);
  float s5 = 1.0 / sqrt(M[35]);
  float d0 = M[0] * s0 * s0;
  if (!(d0 >= kMinPivot)) return false;
  float l10 = M[1] * s0 * s1;
  l10 /= d0;
  float l20 = M[2] * s0 * s2;
  l20 /= d0;
  float l30 = M[3] * s0 * s3;
  l30 /= d0;
  float l40 = M[4] * s0 * s4;
  l40 /= d0;
  float l50 = M[5] * s0 * s5;
  l50 /= d0;
  float d1 = M[7] * s1 * s1;
  d1 -= l10 * l10 * d0;
  if (!(d1 >= kMinPivot)) return false;
  float l21 = M[8] * s1 * s2;
  l21 -= l20 * l10 * d0;
  l21 /= d1;
  float l31 = M[9] * s1 * s3;
  l31 -= l30 * l10 * d0;
  l31 /= d1;
  float l41 = M[10] * s1 * s4;
  l41 -= l40 * l10 * d0;
  l41 /= d1;
  float l51 = M[11] * s1 * s5;
  l51 -= l50 * l10 * d0;
  l51 /= d1;
  float d2 = M[14] * s2 * s2;
  d2 -= l20 * l20 * d0;
  d2 -= l21 * l21 * d1;
  if (!(d2 >= kMinPivot)) return false;
  float l32 = M[15] * s2 * s3;
  l32 -= l30 * l20 * d0;
  l32 -= l31 * l21 * d1;
  l32 /= d2;
  float l42 = M[16] * s2 * s4;
  l42 -= l40 * l20 * d0;
  l42 -= l41 * l21 * d1;
  l42 /= d2;
  float l52 = M[17] * s2 * s5;
  l52 -= l50 * l20 * d0;
  l52 -= l51 * l21 * d1;
  l52 /= d2;
  float d3 = M[21] * s3 * s3;
  d3 -= l30 * l30 * d0;
  d3 -= l31 * l31 * d1;
  d3 -= l32 * l32 * d2;
  if (!(d3 >= kMinPivot)) return false;
  float l43 = M[22] * s3 * s4;
  l43 -= l40 * l30 * d0;
  l43 -= l41 * l31 * d1;
  l43 -= l42 * l32 * d2;
  l43 /= d3;
  float l53 = M[23] * s3 * s5;
  l53 -= l50 * l30 * d0;
  l53 -= l51 * l31 * d1;
  l53 -= l52 * l32 * d2;
  l53 /= d3;
  float d4 = M[28] * s4 * s4;
  d4 -= l40 * l40 * d0;
  d4 -= l41 * l41 * d1;
  d4 -= l42 * l42 * d2;
  d4 -= l43 * l43 * d3;
  if (!(d4 >= kMinPivot)) return false;
  float l54 = M[29] * s4 * s5;
  l54 -= l50 * l40 * d0;
  l54 -= l51 * l41 * d1;
  l54 -= l52 * l42 * d2;
  l54 -= l53 * l43 * d3;
  l54 /= d4;
  float d5 = M[35] * s5 * s5;
  d5 -= l50 * l50 * d0;
  d5 -= l51 * l51 * d1;
  d5 -= l52 * l52 * d2;
  d5 -= l53 * l53 * d3;
  d5 -= l54 * l54 * d4;
  if (!(d5 >= kMinPivot)) return false;
  float y0 = rhs[0] * s0;
  float y1 = rhs[1] * s1;
  y1 -= l10 * y0;
  float y2 = rhs[2] * s2;
  y2 -= l20 * y0;
  y2 -= l21 * y1;
  float y3 = rhs[3] * s3;
  y3 -= l30 * y0;
  y3 -= l31 * y1;
  y3 -= l32 * y2;
  float y4 = rhs[4] * s4;
  y4 -= l40 * y0;
  y4 -= l41 * y1;
  y4 -= l42 * y2;
  y4 -= l43 * y3;
  float y5 = rhs[5] * s5;
  y5 -= l50 * y0;
  y5 -= l51 * y1;
  y5 -= l52 * y2;
  y5 -= l53 * y3;
  y5 -= l54 * y4;
  y0 /= d0;
  y1 /= d1;
  y2 /= d2;
  y3 /= d3;
  y4 /= d4;
  y5 /= d5;
  float b5 = y5;
  float b4 = y4;
  b4 -= l54 * b5;
  float b3 = y3;
  b3 -= l43 * b4;
  b3 -= l53 * b5;
  float b2 = y2;
  b2 -= l32 * b3;
  b2 -= l42 * b4;
  b2 -= l52 * b5;
  float b1 = y1;
  b1 -= l21 * b2;
  b1 -= l31 * b3;
  b1 -= l41 * b4;
  b1 -= l51 * b5;
  float b0 = y0;
  b0 -= l10 * b1;
  b0 -= l20 * b2;
  b0 -= l30 * b3;
  b0 -= l40 * b4;
  b0 -= l50 * b5;
  bool ok = finite1(b0 * s0) && finite1(b1 * s1) && finite1(b2 * s2) && finite1(b3 * s3) &&
            finite1(b4 * s4) && finite1(b5 * s5);
  if (!ok) return false;
  beta[0] = b0 * s0;
  beta[1] = b1 * s1;
  beta[2] = b2 * s2;
  beta[3] = b3 * s3;
  beta[4] = b4 * s4;
  beta[5] = b5 * s5;
  return true;
}

// Unrolled solve_block(M, rhs, 3, beta) of mesh/fit_kernel.hpp, the same operations in the
// same order; constant indices keep every value in registers on SIMD drivers.
bool solve_plane(out float beta[6]) {
  beta = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  if (!(M[21] > 0.0)) return false;
  if (!(M[28] > 0.0)) return false;
  if (!(M[35] > 0.0)) return false;
  float s3 = 1.0 / sqrt(M[21]);
  float s4 = 1.0 / sqrt(M[28]);
  float s5 = 1.0 / sqrt(M[35]);
  float d3 = M[21] * s3 * s3;
  if (!(d3 >= kMinPivot)) return false;
  float l43 = M[22] * s3 * s4;
  l43 /= d3;
  float l53 = M[23] * s3 * s5;
  l53 /= d3;
  float d4 = M[28] * s4 * s4;
  d4 -= l43 * l43 * d3;
  if (!(d4 >= kMinPivot)) return false;
  float l54 = M[29] * s4 * s5;
  l54 -= l53 * l43 * d3;
  l54 /= d4;
  float d5 = M[35] * s5 * s5;
  d5 -= l53 * l53 * d3;
  d5 -= l54 * l54 * d4;
  if (!(d5 >= kMinPivot)) return false;
  float y3 = rhs[3] * s3;
  float y4 = rhs[4] * s4;
  y4 -= l43 * y3;
  float y5 = rhs[5] * s5;
  y5 -= l53 * y3;
  y5 -= l54 * y4;
  y3 /= d3;
  y4 /= d4;
  y5 /= d5;
  float b5 = y5;
  float b4 = y4;
  b4 -= l54 * b5;
  float b3 = y3;
  b3 -= l43 * b4;
  b3 -= l53 * b5;
  bool ok = finite1(b3 * s3) && finite1(b4 * s4) && finite1(b5 * s5);
  if (!ok) return false;
  beta[3] = b3 * s3;
  beta[4] = b4 * s4;
  beta[5] = b5 * s5;
  return true;
}

float eval_height(float beta[6], float x, float y) {
  return beta[0] * x * x + beta[1] * x * y + beta[2] * y * y + beta[3] * x + beta[4] * y + beta[5];
}

// Lavapipe (and other SIMD drivers without divergence analysis) runs every loop iteration with
// exec-mask bookkeeping and keeps any array indexed by a run-time value in memory, read and written
// lane by lane. So the 1-ring lives in kMaxRing = 16 slots that are only ever indexed by literals:
// FIT_RING16(OP) runs OP(i) for the pipeline's slots i < kRingSlots, each a straight-line copy;
// slots past the ring's k entries are computed too and ignored by the caller. mesh/fit_kernel.hpp
// loops over 0..k-1; the arithmetic and its order are the same.
#define FIT_RING16(OP) \
  FIT_LIVE(0, OP) FIT_LIVE(1, OP) FIT_LIVE(2, OP) FIT_LIVE(3, OP)     \
  FIT_LIVE(4, OP) FIT_LIVE(5, OP) FIT_LIVE(6, OP) FIT_LIVE(7, OP)     \
  FIT_LIVE(8, OP) FIT_LIVE(9, OP) FIT_LIVE(10, OP) FIT_LIVE(11, OP)   \
  FIT_LIVE(12, OP) FIT_LIVE(13, OP) FIT_LIVE(14, OP) FIT_LIVE(15, OP)
// OP(i) where this pipeline has slot i: a branch on a specialization constant, folded away.
#define FIT_SLOT_LIVE(i) (uint(i) < kRingSlots)
#define FIT_LIVE(i, OP) \
  if (FIT_SLOT_LIVE(i)) {  \
    OP(i)                  \
  }
float ring16_check[kMaxRing == 16u ? 1 : -1];  // FIT_RING16 must cover FUSION_FIT_MAX_RING

// The vertex's 1-ring as offsets from p in local units (divided by h), fetched once.
vec3 rl[kMaxRing];

// The first kFitCache fit points of the vertex as offsets from p in local units, fetched once
// for both the plane fit and the height field (a fetch from a buffer at a per-invocation address
// is a lane-by-lane loop on SIMD drivers; a register is not). Literal indices only, as rl[].
const uint kFitCache = 24u;
#define FIT_CACHE24(OP)                                                                  \
  OP(0) OP(1) OP(2) OP(3) OP(4) OP(5) OP(6) OP(7) OP(8) OP(9) OP(10) OP(11) OP(12) OP(13) \
  OP(14) OP(15) OP(16) OP(17) OP(18) OP(19) OP(20) OP(21) OP(22) OP(23)
vec3 fc[kFitCache];

// rl[k - 1] and rl[slot] without a run-time index.
vec3 ring_last(uint k) {
  vec3 last = rl[0];
#define FIT_LAST(i) last = uint(i) < k ? rl[i] : last;
  FIT_RING16(FIT_LAST)
  return last;
}
vec3 ring_slot(uint slot) {
  vec3 q = rl[0];
#define FIT_SLOT(i) q = slot == uint(i) ? rl[i] : q;
  FIT_RING16(FIT_SLOT)
  return q;
}
// rl[i + 1] for literal i, wrapping to rl[0] at the ring's end.
#define FIT_NEXT(i, k) (uint(i) + 1u < (k) ? rl[min(i + 1, 15)] : rl[0])

// --- maximum inscribed circle (see mic_center() in mesh/fit_kernel.hpp) --------------------
float ux[kMaxRing], uy[kMaxRing];

bool mic_center(uint n, float px, float py, out float cx, out float cy, out float r) {
  float mx[kMaxRing], my[kMaxRing], g[kMaxRing];
  uint m = 0u;
  cx = 0.0;
  cy = 0.0;
  r = 0.0;
  if (n > kMaxRing) n = kMaxRing;
  for (uint i = 0u; i < n; ++i) {
    uint j = i + 1u < n ? i + 1u : 0u;
    float dx = ux[j] - ux[i], dy = uy[j] - uy[i];
    float len = sqrt(dx * dx + dy * dy);
    if (!(len > kMinEdge)) continue;
    mx[m] = -dy / len;
    my[m] = dx / len;
    g[m] = mx[m] * ux[i] + my[m] * uy[i];
    ++m;
  }
  if (m < 3u) return false;
  float best = 0.0;
  bool found = false;
  for (uint a = 0u; a < m; ++a) {
    for (uint b = a + 1u; b < m; ++b) {
      for (uint c = b + 1u; c < m; ++c) {
        float det =
            mx[a] * (-my[b] + my[c]) - my[a] * (-mx[b] + mx[c]) - (mx[b] * my[c] - my[b] * mx[c]);
        if (!(abs(det) > kMinDet)) continue;
        float dxs =
            g[a] * (-my[b] + my[c]) - my[a] * (-g[b] + g[c]) - (g[b] * my[c] - my[b] * g[c]);
        float dys =
            mx[a] * (-g[b] + g[c]) - g[a] * (-mx[b] + mx[c]) - (mx[b] * g[c] - g[b] * mx[c]);
        float drs = mx[a] * (my[b] * g[c] - g[b] * my[c]) - my[a] * (mx[b] * g[c] - g[b] * mx[c]) +
                    g[a] * (mx[b] * my[c] - my[b] * mx[c]);
        float x = dxs / det, y = dys / det, rr = drs / det;
        if (!(finite1(x) && finite1(y) && finite1(rr))) continue;
        if (found && !(rr > best)) continue;
        bool feasible = true;
        for (uint l = 0u; l < m && feasible; ++l)
          feasible = mx[l] * x + my[l] * y - g[l] >= rr - kFeasibleTol;
        if (!feasible) continue;
        best = rr;
        found = true;
      }
    }
  }
  if (!found) return false;
  float rho = best - (kMicSlack * abs(best) + kFeasibleTol);
  float bx = 0.0, by = 0.0, bd = 3.0e38;
  bool have = false;
  for (uint a = 0u; a <= m; ++a) {
    for (uint b = a; b <= m; ++b) {
      float x = px, y = py;
      if (a < m && b == a) {
        float t = g[a] + rho - (mx[a] * px + my[a] * py);
        x = px + t * mx[a];
        y = py + t * my[a];
      } else if (a < m && b < m) {
        float det = mx[a] * my[b] - my[a] * mx[b];
        if (!(abs(det) > kMinDet)) continue;
        float ga = g[a] + rho, gb = g[b] + rho;
        x = (ga * my[b] - my[a] * gb) / det;
        y = (mx[a] * gb - ga * mx[b]) / det;
      } else if (a < m) {
        continue;
      }
      if (!(finite1(x) && finite1(y))) continue;
      float d = (x - px) * (x - px) + (y - py) * (y - py);
      if (have && !(d < bd)) continue;
      bool feasible = true;
      for (uint l = 0u; l < m && feasible; ++l)
        feasible = mx[l] * x + my[l] * y - g[l] >= rho - kFeasibleTol;
      if (!feasible) continue;
      bx = x;
      by = y;
      bd = d;
      have = true;
    }
  }
  if (!have) return false;
  float rad = mx[0] * bx + my[0] * by - g[0];
  for (uint l = 1u; l < m; ++l) rad = min(rad, mx[l] * bx + my[l] * by - g[l]);
  if (!finite1(rad)) return false;
  cx = bx;
  cy = by;
  r = rad;
  return true;
}

// mic_center() for rings of at most 8 edges, unrolled over literal slots (see FIT_RING16): the
// same candidates in the same order with the same tests, as selects instead of branches. An edge
// too short to use keeps its slot with a half-plane every point satisfies (0, 0, -3e38) and
// `usable` cleared, so the triples and pairs that involve it are skipped. In the 6-slot pipeline
// the candidates with slots 6 and 7 are compiled out (FIT_SLOT_LIVE): 20 triples instead of 56.
float mx8[8], my8[8], g8[8];
uint usable8;

#define MIC8_SIDE(l, x, y, t) \
  (!FIT_SLOT_LIVE(l) || mx8[l] * (x) + my8[l] * (y) - g8[l] >= (t) - kFeasibleTol)
#define MIC8_FEASIBLE(x, y, t)                                                          \
  (MIC8_SIDE(0, x, y, t) && MIC8_SIDE(1, x, y, t) && MIC8_SIDE(2, x, y, t) &&           \
   MIC8_SIDE(3, x, y, t) && MIC8_SIDE(4, x, y, t) && MIC8_SIDE(5, x, y, t) &&           \
   MIC8_SIDE(6, x, y, t) && MIC8_SIDE(7, x, y, t))
#define MIC8_EDGE(i) if (FIT_SLOT_LIVE(i)) MIC8_EDGE_BODY(i)
#define MIC8_EDGE_BODY(i)                                                                     \
  {                                                                                      \
    float x0 = ux[i], y0 = uy[i];                                                        \
    float x1 = uint(i) + 1u < n ? ux[i + 1] : ux[0], y1 = uint(i) + 1u < n ? uy[i + 1] : uy[0]; \
    float dx = x1 - x0, dy = y1 - y0;                                                    \
    float len = sqrt(dx * dx + dy * dy);                                                 \
    bool use = uint(i) < n && len > kMinEdge;                                            \
    mx8[i] = use ? -dy / len : 0.0;                                                      \
    my8[i] = use ? dx / len : 0.0;                                                       \
    g8[i] = use ? mx8[i] * x0 + my8[i] * y0 : -3.0e38;                                   \
    usable8 |= use ? 1u << i : 0u;                                                       \
    m += use ? 1u : 0u;                                                                  \
  }
#define MIC8_TRIPLE(a, b, c) if (FIT_SLOT_LIVE(c)) MIC8_TRIPLE_BODY(a, b, c)
#define MIC8_TRIPLE_BODY(a, b, c)                                                                 \
  {                                                                                               \
    float det = mx8[a] * (-my8[b] + my8[c]) - my8[a] * (-mx8[b] + mx8[c]) -                       \
                (mx8[b] * my8[c] - my8[b] * mx8[c]);                                              \
    float dxs = g8[a] * (-my8[b] + my8[c]) - my8[a] * (-g8[b] + g8[c]) -                          \
                (g8[b] * my8[c] - my8[b] * g8[c]);                                                \
    float dys = mx8[a] * (-g8[b] + g8[c]) - g8[a] * (-mx8[b] + mx8[c]) -                          \
                (mx8[b] * g8[c] - g8[b] * mx8[c]);                                                \
    float drs = mx8[a] * (my8[b] * g8[c] - g8[b] * my8[c]) -                                      \
                my8[a] * (mx8[b] * g8[c] - g8[b] * mx8[c]) +                                      \
                g8[a] * (mx8[b] * my8[c] - my8[b] * mx8[c]);                                      \
    float x = dxs / det, y = dys / det, rr = drs / det;                                           \
    const uint bits = (1u << a) | (1u << b) | (1u << c);                                          \
    bool take = (usable8 & bits) == bits && abs(det) > kMinDet && finite1(x) && finite1(y) &&     \
                finite1(rr) && (!found || rr > best) && MIC8_FEASIBLE(x, y, rr);                  \
    best = take ? rr : best;                                                                      \
    found = found || take;                                                                        \
  }
#define MIC8_TAKE(x, y, ok)                                                               \
  {                                                                                       \
    float d = ((x) - px) * ((x) - px) + ((y) - py) * ((y) - py);                          \
    bool take = (ok) && finite1(x) && finite1(y) && (!have || d < bd) && MIC8_FEASIBLE(x, y, rho); \
    bx = take ? (x) : bx;                                                                 \
    by = take ? (y) : by;                                                                 \
    bd = take ? d : bd;                                                                   \
    have = have || take;                                                                  \
  }
#define MIC8_FOOT(a) if (FIT_SLOT_LIVE(a)) MIC8_FOOT_BODY(a)
#define MIC8_FOOT_BODY(a)                                                           \
  {                                                                            \
    float t = g8[a] + rho - (mx8[a] * px + my8[a] * py);                       \
    float x = px + t * mx8[a], y = py + t * my8[a];                            \
    MIC8_TAKE(x, y, (usable8 & (1u << a)) != 0u)                               \
  }
#define MIC8_CORNER(a, b) if (FIT_SLOT_LIVE(b)) MIC8_CORNER_BODY(a, b)
#define MIC8_CORNER_BODY(a, b)                                                      \
  {                                                                            \
    float det = mx8[a] * my8[b] - my8[a] * mx8[b];                             \
    float ga = g8[a] + rho, gb = g8[b] + rho;                                  \
    float x = (ga * my8[b] - my8[a] * gb) / det;                               \
    float y = (mx8[a] * gb - ga * mx8[b]) / det;                               \
    const uint bits = (1u << a) | (1u << b);                                   \
    MIC8_TAKE(x, y, (usable8 & bits) == bits && abs(det) > kMinDet)            \
  }

bool mic_center8(uint n, float px, float py, out float cx, out float cy, out float r) {
  uint m = 0u;
  usable8 = 0u;
  cx = 0.0;
  cy = 0.0;
  r = 0.0;
  MIC8_EDGE(0) MIC8_EDGE(1) MIC8_EDGE(2) MIC8_EDGE(3)
  MIC8_EDGE(4) MIC8_EDGE(5) MIC8_EDGE(6) MIC8_EDGE(7)
  if (m < 3u) return false;
  float best = 0.0;
  bool found = false;
  MIC8_TRIPLE(0, 1, 2) MIC8_TRIPLE(0, 1, 3) MIC8_TRIPLE(0, 1, 4) MIC8_TRIPLE(0, 1, 5)
  MIC8_TRIPLE(0, 1, 6) MIC8_TRIPLE(0, 1, 7) MIC8_TRIPLE(0, 2, 3) MIC8_TRIPLE(0, 2, 4)
  MIC8_TRIPLE(0, 2, 5) MIC8_TRIPLE(0, 2, 6) MIC8_TRIPLE(0, 2, 7) MIC8_TRIPLE(0, 3, 4)
  MIC8_TRIPLE(0, 3, 5) MIC8_TRIPLE(0, 3, 6) MIC8_TRIPLE(0, 3, 7) MIC8_TRIPLE(0, 4, 5)
  MIC8_TRIPLE(0, 4, 6) MIC8_TRIPLE(0, 4, 7) MIC8_TRIPLE(0, 5, 6) MIC8_TRIPLE(0, 5, 7)
  MIC8_TRIPLE(0, 6, 7) MIC8_TRIPLE(1, 2, 3) MIC8_TRIPLE(1, 2, 4) MIC8_TRIPLE(1, 2, 5)
  MIC8_TRIPLE(1, 2, 6) MIC8_TRIPLE(1, 2, 7) MIC8_TRIPLE(1, 3, 4) MIC8_TRIPLE(1, 3, 5)
  MIC8_TRIPLE(1, 3, 6) MIC8_TRIPLE(1, 3, 7) MIC8_TRIPLE(1, 4, 5) MIC8_TRIPLE(1, 4, 6)
  MIC8_TRIPLE(1, 4, 7) MIC8_TRIPLE(1, 5, 6) MIC8_TRIPLE(1, 5, 7) MIC8_TRIPLE(1, 6, 7)
  MIC8_TRIPLE(2, 3, 4) MIC8_TRIPLE(2, 3, 5) MIC8_TRIPLE(2, 3, 6) MIC8_TRIPLE(2, 3, 7)
  MIC8_TRIPLE(2, 4, 5) MIC8_TRIPLE(2, 4, 6) MIC8_TRIPLE(2, 4, 7) MIC8_TRIPLE(2, 5, 6)
  MIC8_TRIPLE(2, 5, 7) MIC8_TRIPLE(2, 6, 7) MIC8_TRIPLE(3, 4, 5) MIC8_TRIPLE(3, 4, 6)
  MIC8_TRIPLE(3, 4, 7) MIC8_TRIPLE(3, 5, 6) MIC8_TRIPLE(3, 5, 7) MIC8_TRIPLE(3, 6, 7)
  MIC8_TRIPLE(4, 5, 6) MIC8_TRIPLE(4, 5, 7) MIC8_TRIPLE(4, 6, 7) MIC8_TRIPLE(5, 6, 7)
  if (!found) return false;
  float rho = best - (kMicSlack * abs(best) + kFeasibleTol);
  float bx = 0.0, by = 0.0, bd = 3.0e38;
  bool have = false;
  MIC8_FOOT(0) MIC8_CORNER(0, 1) MIC8_CORNER(0, 2) MIC8_CORNER(0, 3) MIC8_CORNER(0, 4)
  MIC8_CORNER(0, 5) MIC8_CORNER(0, 6) MIC8_CORNER(0, 7)
  MIC8_FOOT(1) MIC8_CORNER(1, 2) MIC8_CORNER(1, 3) MIC8_CORNER(1, 4) MIC8_CORNER(1, 5)
  MIC8_CORNER(1, 6) MIC8_CORNER(1, 7)
  MIC8_FOOT(2) MIC8_CORNER(2, 3) MIC8_CORNER(2, 4) MIC8_CORNER(2, 5) MIC8_CORNER(2, 6)
  MIC8_CORNER(2, 7)
  MIC8_FOOT(3) MIC8_CORNER(3, 4) MIC8_CORNER(3, 5) MIC8_CORNER(3, 6) MIC8_CORNER(3, 7)
  MIC8_FOOT(4) MIC8_CORNER(4, 5) MIC8_CORNER(4, 6) MIC8_CORNER(4, 7)
  MIC8_FOOT(5) MIC8_CORNER(5, 6) MIC8_CORNER(5, 7)
  MIC8_FOOT(6) MIC8_CORNER(6, 7)
  MIC8_FOOT(7)
  MIC8_TAKE(px, py, true)
  if (!have) return false;
  float rad = 3.0e38;
#define MIC8_RADIUS(l) \
  if (FIT_SLOT_LIVE(l)) rad = min(rad, mx8[l] * bx + my8[l] * by - g8[l]);
  MIC8_RADIUS(0) MIC8_RADIUS(1) MIC8_RADIUS(2) MIC8_RADIUS(3)
  MIC8_RADIUS(4) MIC8_RADIUS(5) MIC8_RADIUS(6) MIC8_RADIUS(7)
  if (!finite1(rad)) return false;
  cx = bx;
  cy = by;
  r = rad;
  return true;
}

// --- plane fits -----------------------------------------------------------------------------
struct Moments {
  float n;
  vec3 s;
  float ss[6];  // xx, xy, xz, yy, yz, zz
};

void moments_clear(inout Moments m) {
  m.n = 0.0;
  m.s = vec3(0.0);
  for (int k = 0; k < 6; ++k) m.ss[k] = 0.0;
}

// Weight w is 1 or 0 (an empty cache slot, see fc[]): the sums are then exactly the CPU's.
void moments_add(inout Moments m, vec3 d, float w) {
  m.n += w;
  m.s += w * d;
  m.ss[0] += w * d.x * d.x;
  m.ss[1] += w * d.x * d.y;
  m.ss[2] += w * d.x * d.z;
  m.ss[3] += w * d.y * d.y;
  m.ss[4] += w * d.y * d.z;
  m.ss[5] += w * d.z * d.z;
}

// Least-squares plane: centroid c and the smallest-spread unit normal, by power iteration from
// `start` (which also orients it); `start` itself where that fails.
void moments_plane(Moments m, vec3 start, out vec3 n, out vec3 c) {
  float inv = m.n > 0.0 ? 1.0 / m.n : 0.0;
  c = m.s * inv;
  // The covariance's rows (symmetric), as named values rather than an indexed array.
  vec3 c0 = vec3(m.ss[0] * inv - c.x * c.x, m.ss[1] * inv - c.x * c.y, m.ss[2] * inv - c.x * c.z);
  vec3 c1 = vec3(m.ss[1] * inv - c.x * c.y, m.ss[3] * inv - c.y * c.y, m.ss[4] * inv - c.y * c.z);
  vec3 c2 = vec3(m.ss[2] * inv - c.x * c.z, m.ss[4] * inv - c.y * c.z, m.ss[5] * inv - c.z * c.z);
  float tr = c0.x + c1.y + c2.z;
  vec3 v = start;
  for (int it = 0; it < kPowerIterations; ++it) {
    vec3 w = vec3(tr * v.x - (c0.x * v.x + c0.y * v.y + c0.z * v.z),
                  tr * v.y - (c1.x * v.x + c1.y * v.y + c1.z * v.z),
                  tr * v.z - (c2.x * v.x + c2.y * v.y + c2.z * v.z));
    float len = sqrt(dot(w, w));
    if (!(len > 0.0) || !finite1(len)) break;
    v = w / len;
  }
  if (dot(v, start) < 0.0) v = -v;
  float len = sqrt(dot(v, v));
  if (!(len > 0.5) || !finite3(v)) {
    n = start;
    return;
  }
  n = v / len;
}

// Incident triangles (p + h delta, q_i, q_{i+1}) facing against their reference: `ref` for all
// (use_ref), else each triangle's own normal with the vertex at p. Local units.
bool facing_against(vec3 a, vec3 b, vec3 delta, vec3 ref, bool use_ref) {
  vec3 r = use_ref ? ref : cross(a, b);
  vec3 c = cross(a - delta, b - delta);
  return dot(r, r) > 0.0 && !(dot(c, r) > 0.0);
}

uint negative_triangles(FitVertex V, vec3 delta, vec3 ref, bool use_ref) {
  uint k = V.ring_count;
  // A boundary vertex's fan is open: no closing triangle (q_{k-1}, q_0).
  bool open = (V.flags & FUSION_FIT_FLAG_BOUNDARY) != 0u;
  uint neg = !open && facing_against(ring_last(k), rl[0], delta, ref, use_ref) ? 1u : 0u;
#define FIT_NEGATIVE(i) \
  neg += uint(i) + 1u < k && facing_against(rl[i], FIT_NEXT(i, k), delta, ref, use_ref) ? 1u : 0u;
  FIT_RING16(FIT_NEGATIVE)
  return neg;
}

// Bounds |delta| by max_move (local units), then halves it (at most kGuardHalvings times, else
// undoes it) while it would leave more incident triangles facing against their reference than
// now; writes p + h delta and returns the status bits it adds.
uint commit_move(FitVertex V, vec3 p, float h, float max_move, vec3 ref, bool use_ref, vec3 delta,
                 inout vec3 result) {
  uint status = 0u;
  float len = sqrt(dot(delta, delta));
  if (!finite1(len)) return FUSION_FIT_STATUS_REJECTED;
  if (len > max_move) {
    delta *= max_move / len;
    status |= FUSION_FIT_STATUS_CLAMPED;
  }
  uint before = negative_triangles(V, vec3(0.0), ref, use_ref);
  bool ok = false;
  for (int t = 0; t <= kGuardHalvings && !ok; ++t) {
    ok = negative_triangles(V, delta, ref, use_ref) <= before;
    if (!ok) {
      delta *= 0.5;
      status |= FUSION_FIT_STATUS_GUARDED;
    }
  }
  if (!ok) return status;
  vec3 q = p + h * delta;
  if (!finite3(q)) return FUSION_FIT_STATUS_REJECTED;
  result = q;
  return status;
}

vec3 feature_normal(FitFeature F, uint s) {
  return vec3(F.normal[3u * s], F.normal[3u * s + 1u], F.normal[3u * s + 2u]);
}

float det3(float A[9]) {
  return A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
         A[2] * (A[3] * A[7] - A[4] * A[6]);
}

// Crease and corner vertices.
uint fit_feature(FitVertex V, FitFeature F, vec3 p, float h, inout vec3 result) {
  float inv_h = 1.0 / h;
  uint sides = F.sides == 3u ? 3u : 2u;
  Moments mom[3];
  for (uint s = 0u; s < 3u; ++s) {
    moments_clear(mom[s]);
    moments_add(mom[s], vec3(0.0), 1.0);
  }
  for (uint j = V.fit_begin; j < V.fit_end2; ++j) {
    uint e = fit[j];
    vec3 d = (position(e & kIndexMask) - p) * inv_h;
    for (uint s = 0u; s < sides; ++s)
      if (((e >> kSideShift) & (1u << s)) != 0u) moments_add(mom[s], d, 1.0);
  }
  vec3 N[3];
  float off[3];
  for (uint s = 0u; s < 3u; ++s) {
    off[s] = 0.0;
    N[s] = vec3(0.0);
    if (s >= sides) continue;
    vec3 c;
    moments_plane(mom[s], feature_normal(F, s), N[s], c);
    off[s] = dot(N[s], c);
  }
  float G[9];
  for (uint s = 0u; s < 3u; ++s)
    for (uint t = 0u; t < 3u; ++t)
      G[s * 3u + t] = (s < sides && t < sides) ? dot(N[s], N[t]) : (s == t ? 1.0 : 0.0);
  float det0 = det3(G);
  if (!(det0 > (sides == 3u ? kMinCornerDet : kMinPivot)))
    return FUSION_FIT_STATUS_FEATURE | FUSION_FIT_STATUS_FIXED;
  // Damped (Tikhonov) so that noisy, nearly dependent planes cannot fling p away.
  for (uint s = 0u; s < sides; ++s) G[s * 3u + s] += kFeatureDamping;
  float det = det3(G);
  float alpha[3];
  for (uint c = 0u; c < 3u; ++c) {  // Cramer: replace column c by off
    float A[9] = G;
    for (uint rr = 0u; rr < 3u; ++rr) A[rr * 3u + c] = off[rr];
    alpha[c] = det3(A) / det;
  }
  vec3 delta = vec3(0.0);
  for (uint s = 0u; s < sides; ++s) delta += alpha[s] * N[s];
  if (sides == 2u && F.crease_slot0 < V.ring_count && F.crease_slot1 < V.ring_count) {
    vec3 qa = ring_slot(F.crease_slot0);
    vec3 qb = ring_slot(F.crease_slot1);
    vec3 mid = 0.5 * (qa + qb) - delta;
    vec3 t = cross(N[0], N[1]);
    float tl = sqrt(dot(t, t));
    t = tl > 1e-3 ? t / tl : vec3(F.direction[0], F.direction[1], F.direction[2]);
    delta += params.relaxation * dot(mid, t) * t;
  }
  return FUSION_FIT_STATUS_FEATURE |
         commit_move(V, p, h, params.max_move, vec3(0.0), false, delta, result);
}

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
  {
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

  // 4. Height field over the base level, growing levels while ill-conditioned.
  M = float[36](0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  //
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  rhs = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  float beta[6] = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  add_sample(0.0, 0.0, 0.0, 1.0);
#define FIT_HEIGHT(i) height_sample(fc[i], FIT_ON(i), n, ex, ey);
  FIT_CACHE24(FIT_HEIGHT)
  uint status = 0u;
  uint start = cache_end;
  for (uint l = base; l < kMaxLevels; ++l) {
    uint end = level_end(V, l);
    for (uint j = start; j < end; ++j) height_sample(fit_offset(j, p, inv_h), 1.0, n, ex, ey);
    start = end;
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
