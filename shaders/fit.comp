#version 450
// One Jacobi step of quadric surface fitting with optimum (MIC) projection, one invocation per
// vertex: the GLSL transliteration of mesh/fit_kernel.hpp (the CPU oracle), which documents the
// maths step by step; keep the two in step. Positions are in fit space (xyz floats per vertex),
// read from `pos` and written to `out_pos`, so every vertex sees the previous step's positions.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#include "fit_interface.h"

layout(local_size_x = 64) in;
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
const uint kFixedFlags = FUSION_FIT_FLAG_BOUNDARY | FUSION_FIT_FLAG_ISOLATED |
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

void add_sample(float x, float y, float z, float w) {
  float phi[6] = float[6](x * x, x * y, y * y, x, y, 1.0);
  for (int i = 0; i < 6; ++i) {
    rhs[i] += w * phi[i] * z;
    for (int j = i; j < 6; ++j) M[i * 6 + j] += w * phi[i] * phi[j];
  }
}

// Solves the block [first, 6) of M beta = rhs, unit-diagonal column scaling and LDL^T.
bool solve_block(int first, out float beta[6]) {
  float s[6], L[36], D[6], y[6];
  for (int i = 0; i < 6; ++i) {
    beta[i] = 0.0;
    s[i] = 0.0;
    D[i] = 0.0;
    y[i] = 0.0;
  }
  for (int i = 0; i < 36; ++i) L[i] = 0.0;
  for (int i = first; i < 6; ++i) {
    float d = M[i * 6 + i];
    if (!(d > 0.0)) return false;
    s[i] = 1.0 / sqrt(d);
  }
  for (int j = first; j < 6; ++j) {
    float dj = M[j * 6 + j] * s[j] * s[j];
    for (int k = first; k < j; ++k) dj -= L[j * 6 + k] * L[j * 6 + k] * D[k];
    if (!(dj >= kMinPivot)) return false;
    D[j] = dj;
    for (int i = j + 1; i < 6; ++i) {
      float v = M[j * 6 + i] * s[j] * s[i];
      for (int k = first; k < j; ++k) v -= L[i * 6 + k] * L[j * 6 + k] * D[k];
      L[i * 6 + j] = v / dj;
    }
  }
  for (int i = first; i < 6; ++i) {
    float v = rhs[i] * s[i];
    for (int k = first; k < i; ++k) v -= L[i * 6 + k] * y[k];
    y[i] = v;
  }
  for (int i = first; i < 6; ++i) y[i] /= D[i];
  for (int i = 5; i >= first; --i) {
    float v = y[i];
    for (int k = i + 1; k < 6; ++k) v -= L[k * 6 + i] * beta[k];
    beta[i] = v;
  }
  bool ok = true;
  for (int i = first; i < 6; ++i) {
    beta[i] *= s[i];
    ok = ok && finite1(beta[i]);
  }
  if (!ok)
    for (int i = 0; i < 6; ++i) beta[i] = 0.0;
  return ok;
}

uint solve_height_field(uint count, out float beta[6]) {
  if (count >= 6u && solve_block(0, beta)) return FUSION_FIT_STATUS_QUADRIC;
  if (count >= 6u && solve_block(3, beta)) return FUSION_FIT_STATUS_PLANE;
  for (int i = 0; i < 6; ++i) beta[i] = 0.0;
  return FUSION_FIT_STATUS_TANGENT;
}

float eval_height(float beta[6], float x, float y) {
  return beta[0] * x * x + beta[1] * x * y + beta[2] * y * y + beta[3] * x + beta[4] * y + beta[5];
}

// The vertex's 1-ring as offsets from p in local units (divided by h), fetched once.
vec3 rl[kMaxRing];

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

void moments_add(inout Moments m, vec3 d) {
  m.n += 1.0;
  m.s += d;
  m.ss[0] += d.x * d.x;
  m.ss[1] += d.x * d.y;
  m.ss[2] += d.x * d.z;
  m.ss[3] += d.y * d.y;
  m.ss[4] += d.y * d.z;
  m.ss[5] += d.z * d.z;
}

// Least-squares plane: centroid c and the smallest-spread unit normal, by power iteration from
// `start` (which also orients it); `start` itself where that fails.
void moments_plane(Moments m, vec3 start, out vec3 n, out vec3 c) {
  float inv = m.n > 0.0 ? 1.0 / m.n : 0.0;
  c = m.s * inv;
  float C[9] = float[9](
      m.ss[0] * inv - c.x * c.x, m.ss[1] * inv - c.x * c.y, m.ss[2] * inv - c.x * c.z,
      m.ss[1] * inv - c.x * c.y, m.ss[3] * inv - c.y * c.y, m.ss[4] * inv - c.y * c.z,
      m.ss[2] * inv - c.x * c.z, m.ss[4] * inv - c.y * c.z, m.ss[5] * inv - c.z * c.z);
  float tr = C[0] + C[4] + C[8];
  vec3 v = start;
  for (int it = 0; it < kPowerIterations; ++it) {
    vec3 w;
    for (int a = 0; a < 3; ++a)
      w[a] = tr * v[a] - (C[a * 3 + 0] * v.x + C[a * 3 + 1] * v.y + C[a * 3 + 2] * v.z);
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
uint negative_triangles(FitVertex V, vec3 delta, vec3 ref, bool use_ref) {
  uint neg = 0u;
  uint k = V.ring_count;
  vec3 a = rl[k - 1u];
  for (uint i = 0u; i < k; ++i) {
    vec3 b = rl[i];
    vec3 r = use_ref ? ref : cross(a, b);
    vec3 c = cross(a - delta, b - delta);
    if (dot(r, r) > 0.0 && !(dot(c, r) > 0.0)) ++neg;
    a = b;
  }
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
    moments_add(mom[s], vec3(0.0));
  }
  for (uint j = V.fit_begin; j < V.fit_end2; ++j) {
    uint e = fit[j];
    vec3 d = (position(e & kIndexMask) - p) * inv_h;
    for (uint s = 0u; s < sides; ++s)
      if (((e >> kSideShift) & (1u << s)) != 0u) moments_add(mom[s], d);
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
    vec3 qa = rl[F.crease_slot0];
    vec3 qb = rl[F.crease_slot1];
    vec3 mid = 0.5 * (qa + qb) - delta;
    vec3 t = cross(N[0], N[1]);
    float tl = sqrt(dot(t, t));
    t = tl > 1e-3 ? t / tl : vec3(F.direction[0], F.direction[1], F.direction[2]);
    delta += params.relaxation * dot(mid, t) * t;
  }
  return FUSION_FIT_STATUS_FEATURE |
         commit_move(V, p, h, params.max_move, vec3(0.0), false, delta, result);
}

uint fit_vertex(uint v, inout vec3 result) {
  FitVertex V = vertices[v];
  vec3 p = position(v);
  result = p;
  if ((V.flags & kFixedFlags) != 0u || V.ring_count < 3u || V.ring_count > kMaxRing)
    return FUSION_FIT_STATUS_FIXED;
  uint k = V.ring_count;

  // 1. Local scale.
  float h = 0.0;
  for (uint i = 0u; i < k; ++i) {
    rl[i] = position(ring[V.ring_begin + i]) - p;
    h += length(rl[i]);
  }
  h /= float(k);
  float mag = max(abs(p.x), max(abs(p.y), abs(p.z)));
  if (!finite1(h) || !(h > kMinScaleRel * (1.0 + mag))) return FUSION_FIT_STATUS_DEGENERATE;
  float inv_h = 1.0 / h;
  for (uint i = 0u; i < k; ++i) rl[i] *= inv_h;

  if ((V.flags & (FUSION_FIT_FLAG_CREASE | FUSION_FIT_FLAG_CORNER)) != 0u &&
      V.feature != FUSION_FIT_NO_FEATURE)
    return fit_feature(V, features[V.feature], p, h, result);

  // 2. Base level.
  uint ends[3] = uint[3](V.fit_end0, V.fit_end1, V.fit_end2);
  uint base = kMaxLevels - 1u;
  for (uint l = 0u; l < kMaxLevels; ++l) {
    if (ends[l] - V.fit_begin + 1u >= params.min_fit_points) {
      base = l;
      break;
    }
  }

  // 3. Normal and frame.
  vec3 n0 = vec3(0.0);
  {
    vec3 a = rl[k - 1u];
    for (uint i = 0u; i < k; ++i) {
      vec3 b = rl[i];
      n0 += cross(a, b);
      a = b;
    }
  }
  float area = sqrt(dot(n0, n0));
  bool flat_ring = !(area > 1e-6) || !finite1(area);
  if (flat_ring)
    n0 = vec3(0.0, 0.0, 1.0);
  else
    n0 /= area;
  vec3 n, ex, ey;
  {
    Moments mom;
    moments_clear(mom);
    moments_add(mom, vec3(0.0));
    for (uint j = V.fit_begin; j < ends[base]; ++j)
      moments_add(mom, (position(fit[j] & kIndexMask) - p) * inv_h);
    vec3 mean_point;
    moments_plane(mom, n0, n, mean_point);
  }
  tangent_frame(n, ex, ey);

  // 4. Height field, growing levels from the base one while ill-conditioned.
  for (int i = 0; i < 36; ++i) M[i] = 0.0;
  for (int i = 0; i < 6; ++i) rhs[i] = 0.0;
  float beta[6] = float[6](0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
  add_sample(0.0, 0.0, 0.0, 1.0);
  uint count = 1u;
  uint status = 0u;
  uint start = V.fit_begin;
  for (uint l = 0u; l < kMaxLevels; ++l) {
    for (uint j = start; j < ends[l]; ++j) {
      vec3 d = (position(fit[j] & kIndexMask) - p) * inv_h;
      float x = dot(d, ex), y = dot(d, ey);
      add_sample(x, y, dot(d, n), exp(-(x * x + y * y) * params.weight_falloff));
      ++count;
    }
    start = ends[l];
    if (l < base) continue;
    if (l + 1u == kMaxLevels || ends[l] == V.fit_end2) {
      status = solve_height_field(count, beta);
      break;
    }
    if (solve_block(0, beta)) {
      status = FUSION_FIT_STATUS_QUADRIC;
      break;
    }
  }

  // 5. MIC of the projected 1-ring.
  for (uint i = 0u; i < kMaxRing; ++i) {
    ux[i] = 0.0;
    uy[i] = 0.0;
  }
  float signed_area = 0.0;
  for (uint i = 0u; i < k; ++i) {
    vec3 d = rl[i];
    ux[i] = dot(d, ex);
    uy[i] = dot(d, ey);
  }
  for (uint i = 0u; i < k; ++i) {
    uint j = i + 1u < k ? i + 1u : 0u;
    signed_area += ux[i] * uy[j] - ux[j] * uy[i];
  }
  float cx = 0.0, cy = 0.0, rad = 0.0;
  if (!flat_ring && signed_area > 0.0 && mic_center(k, 0.0, 0.0, cx, cy, rad)) {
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
  uint v = gl_GlobalInvocationID.x;
  if (v >= params.vertex_count) return;
  vec3 result;
  uint status = fit_vertex(v, result);
  out_pos[3u * v] = result.x;
  out_pos[3u * v + 1u] = result.y;
  out_pos[3u * v + 2u] = result.z;
  status_out[v] = status;
}
