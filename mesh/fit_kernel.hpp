#pragma once
// The per-vertex kernel of quadric surface fitting with optimum (MIC) projection: the maths that
// the CPU oracle (mesh/fit.cpp, fit_step_cpu) runs over every vertex and that a GLSL compute
// shader transliterates. It is written in the subset both languages share: float maths, 4-byte
// scalars, fixed-size local arrays, loops with compile-time bounds, no allocation, no recursion,
// no std containers, no exceptions. Buffers are plain pointers here (SSBOs in GLSL); the structs
// hold only 4-byte scalars, so std430 and C++ agree on every offset.
//
// Coordinates are in "fit space": (world - origin) / scale with scale = the input's mean edge
// length (FitInputs in mesh/fit.hpp), so one unit is one mean edge. Per vertex the kernel works in
// local units on top of that: offsets from the vertex divided by h, the mean length of its 1-ring
// spokes, so that the x^4 entries of the normal equations are O(1) whatever the mesh's size and
// sampling.
//
// One vertex p with ordered 1-ring q_0..q_{k-1} (counter-clockwise around the outward normal) and
// fit points F (1-ring, 2-ring, 3-ring in that order; FitVertex::fit_end marks where each ends):
//  1. h = mean |q_i - p|; nothing moves where h is not clearly above float resolution.
//  2. Base level: the first ring level whose points, p included, number at least min_fit_points
//     (by default 2 x 6, twice the quadric's unknowns), else the last level.
//  3. Normal n: with FitParams::frame_normals, the vertex's filtered normal (normals[v], the
//     host's bilateral filtering of the face normals, mesh/fit_normals.cpp) where it has length
//     above 0.5; else the plane fit (PCA) of p and the base level's points, the eigenvector of the
//     smallest eigenvalue of their covariance C, by 16 power iterations on trace(C) I - C started
//     from the 1-ring's vector area n0 = sum (q_i - p) x (q_{i+1} - p) (the area-weighted normal
//     of the 1-ring's faces, which does not depend on p); oriented along n0. Frame (e_x, e_y, n)
//     by the branch-free orthonormal basis of Duff et al. (2017).
//  4. Height field z = a x^2 + b xy + c y^2 + d x + e y + f by least squares over p and the fit
//     points in that frame, each weighted by exp(-(x^2 + y^2) weight_falloff) (a Gaussian of the
//     tangent-plane distance in units of h: near points decide the local shape, far ones only
//     steady it, which cuts the bias of a quadric over two rings of a curved surface): 6x6
//     normal equations, columns scaled to a unit diagonal, LDL^T; a
//     pivot below kMinPivot means ill-conditioned. Levels are added one at a time from the base
//     level on until the solve is well-conditioned. Fallbacks: the plane z = d x + e y + f (the
//     lower 3x3 block of the same equations, needing at least 6 points), then z = 0 (the tangent
//     plane through p: the vertex only slides).
//     With frame_normals (and a usable n), each sample's weight is also multiplied by
//     max(exp(-(1 - n.n_j) normal_falloff), kMinNormalWeight), n_j the fit point's filtered
//     normal (1 where that is not usable): points across a crease barely bend the quadric.
//     Robust refit (FitParams::robust_scale = c > 0, fit space): when the quadric was solved, each
//     sample's weight is multiplied by 1 / (1 + (r / c)^2) (Cauchy), r its residual to that
//     quadric, and the same samples are solved again (one IRLS step; the first fit stays where
//     the second is ill-conditioned). Points across a crease or an outlier then barely bend it.
//  5. The 1-ring projected to the tangent plane, u_i = ((q_i - p).e_x, (q_i - p).e_y) / h, and
//     its MIC centre c (mic_center(): of the centres whose inscribed circle in every edge's
//     half-plane is within kMicSlack of the largest, the one nearest to p, which keeps a
//     star-shaped non-convex ring's triangles (c, u_i, u_{i+1}) positively oriented; where the
//     kernel is empty the status says kStatusTangled).
//  6. New position p + h (c'_x e_x + c'_y e_y + z(c') n) with c' = relaxation c: the (damped) MIC
//     centre projected onto the quadric along the normal. The move is shortened to at most
//     max_move h, then halved (at most kGuardHalvings times, else undone) while it would leave
//     more incident triangles facing against n than there are now (commit_move()).
//  Crease vertices (anisotropic mode; FitFeature with sides = 2): the host marks which fit points
//  belong to which side (bits above kSideShift) and gives each side's mean normal N_s. Each side
//  gets a least-squares plane through p and its points (centroid, and the covariance's smallest
//  eigenvector by power iteration from N_s, which also orients it). p goes to the closest point
//  of the two planes' intersection line, then slides along the line (t = n_0 x n_1) relaxation
//  times the way to the projection of the midpoint of its two crease neighbours (the 1-D MIC).
//  Corner vertices (sides = 3) go to the three planes' intersection point. The plane solve is
//  damped (kFeatureDamping) so that noisy, nearly dependent planes cannot fling p away, and
//  nearly parallel ones (Gram determinant below kMinCornerDet, or below kMinPivot for a crease)
//  leave it fixed. The move is bounded and guarded as in step 6, against each incident triangle's
//  current normal (a feature's triangles have no common normal).
//  Boundary vertices (an open fan q_0 .. q_{k-1}, no closing triangle) go through steps 1-4 on
//  their one-sided neighbourhood and then move along n only, onto the quadric (c = 0 in step 6):
//  the boundary keeps its place within the surface but loses its noise across it. The flip
//  guard counts the open fan's triangles.
//  Fixed vertices (isolated, valence above kMaxRing, unresolvable features, and boundary ones
//  pinned by FitOptions::fix_boundary) stay.
// Any non-finite intermediate leaves the vertex where it was (kStatusRejected).

#include <cmath>
#include <cstdint>

#include "shaders/fit_interface.h"

namespace fusion::mesh::fitk {

// The structs, flags, status bits and thresholds are the GPU contract (shaders/fit_interface.h),
// named here as the C++ side uses them.
using uint = std::uint32_t;
using FitVertex = shader::FitVertex;
using FitFeature = shader::FitFeature;
using FitParams = shader::FitParams;

constexpr uint kMaxRing = FUSION_FIT_MAX_RING;
constexpr uint kMaxFit = FUSION_FIT_MAX_FIT;
constexpr uint kMaxLevels = FUSION_FIT_MAX_LEVELS;
constexpr uint kQuadricUnknowns = 6;
constexpr uint kSideShift = FUSION_FIT_SIDE_SHIFT;
constexpr uint kIndexMask = (1u << kSideShift) - 1u;
constexpr uint kNoFeature = FUSION_FIT_NO_FEATURE;

constexpr int kPowerIterations = FUSION_FIT_POWER_ITERATIONS;
constexpr float kMinPivot = FUSION_FIT_MIN_PIVOT;
constexpr float kMinEdge = FUSION_FIT_MIN_EDGE;
constexpr float kMinDet = FUSION_FIT_MIN_DET;
constexpr float kFeasibleTol = FUSION_FIT_FEASIBLE_TOL;
constexpr float kMicSlack = FUSION_FIT_MIC_SLACK;
constexpr float kMinCornerDet = FUSION_FIT_MIN_CORNER_DET;
constexpr float kMinScaleRel = FUSION_FIT_MIN_SCALE_REL;
constexpr float kFeatureDamping = FUSION_FIT_FEATURE_DAMPING;
constexpr int kGuardHalvings = FUSION_FIT_GUARD_HALVINGS;
constexpr float kMinNormalWeight = FUSION_FIT_MIN_NORMAL_WEIGHT;

constexpr uint kFlagBoundary = FUSION_FIT_FLAG_BOUNDARY;
constexpr uint kFlagIsolated = FUSION_FIT_FLAG_ISOLATED;
constexpr uint kFlagHighValence = FUSION_FIT_FLAG_HIGH_VALENCE;
constexpr uint kFlagFixedFeature = FUSION_FIT_FLAG_FIXED_FEATURE;
constexpr uint kFlagCrease = FUSION_FIT_FLAG_CREASE;
constexpr uint kFlagCorner = FUSION_FIT_FLAG_CORNER;
constexpr uint kFlagPinned = FUSION_FIT_FLAG_PINNED;
constexpr uint kFlagRingLeads = FUSION_FIT_FLAG_RING_LEADS;
constexpr uint kFlagFixedMask = kFlagPinned | kFlagIsolated | kFlagHighValence | kFlagFixedFeature;

constexpr uint kStatusFixed = FUSION_FIT_STATUS_FIXED;
constexpr uint kStatusQuadric = FUSION_FIT_STATUS_QUADRIC;
constexpr uint kStatusPlane = FUSION_FIT_STATUS_PLANE;
constexpr uint kStatusTangent = FUSION_FIT_STATUS_TANGENT;
constexpr uint kStatusFeature = FUSION_FIT_STATUS_FEATURE;
constexpr uint kStatusTangled = FUSION_FIT_STATUS_TANGLED;
constexpr uint kStatusClamped = FUSION_FIT_STATUS_CLAMPED;
constexpr uint kStatusRejected = FUSION_FIT_STATUS_REJECTED;
constexpr uint kStatusDegenerate = FUSION_FIT_STATUS_DEGENERATE;
constexpr uint kStatusGuarded = FUSION_FIT_STATUS_GUARDED;

// --- small vector helpers ---------------------------------------------------------------------

inline float dot3(const float a[3], const float b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline void cross3(const float a[3], const float b[3], float out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}
inline bool finite3(const float a[3]) {
  return std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]);
}
// Offset of point `idx` from p, divided by h.
inline void local_offset(const float* pos, uint idx, const float p[3], float inv_h, float out[3]) {
  out[0] = (pos[3 * idx + 0] - p[0]) * inv_h;
  out[1] = (pos[3 * idx + 1] - p[1]) * inv_h;
  out[2] = (pos[3 * idx + 2] - p[2]) * inv_h;
}

// Orthonormal e_x, e_y with (e_x, e_y, n) right-handed, for a unit n (Duff et al., "Building an
// Orthonormal Basis, Revisited", JCGT 2017).
inline void tangent_frame(const float n[3], float ex[3], float ey[3]) {
  const float sign = n[2] >= 0.0f ? 1.0f : -1.0f;
  const float a = -1.0f / (sign + n[2]);
  const float b = n[0] * n[1] * a;
  ex[0] = 1.0f + sign * n[0] * n[0] * a;
  ex[1] = sign * b;
  ex[2] = -sign * n[0];
  cross3(n, ex, ey);
}

// --- least squares (shaders/fit_quadric.glsl) -----------------------------------------------

// Adds the sample z = f(x, y) to the normal equations M beta = b of the basis
// (x^2, xy, y^2, x, y, 1); only M's upper triangle (row-major 6x6) is written.
inline void add_sample(float M[36], float b[6], float x, float y, float z, float w = 1.0f) {
  const float phi[6] = {x * x, x * y, y * y, x, y, 1.0f};
  for (int i = 0; i < 6; ++i) {
    b[i] += w * phi[i] * z;
    for (int j = i; j < 6; ++j) M[i * 6 + j] += w * phi[i] * phi[j];
  }
}

// Solves the block [first, 6) of M beta = b (upper triangle of M read) with the columns scaled to
// a unit diagonal and LDL^T; beta's other entries become 0. Returns false, beta all 0, when a
// diagonal entry is not positive or a pivot falls below kMinPivot (ill-conditioned).
inline bool solve_block(const float M[36], const float b[6], int first, float beta[6]) {
  float s[6], L[36], D[6], y[6];
  for (int i = 0; i < 6; ++i) {
    beta[i] = 0.0f;
    s[i] = 0.0f;
    D[i] = 0.0f;
    y[i] = 0.0f;
  }
  for (int i = 0; i < 36; ++i) L[i] = 0.0f;
  for (int i = first; i < 6; ++i) {
    const float d = M[i * 6 + i];
    if (!(d > 0.0f)) return false;
    s[i] = 1.0f / std::sqrt(d);
  }
  // L D L^T of A = S M S (unit diagonal); L[i][j] for i > j.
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
  for (int i = first; i < 6; ++i) {  // L y = S b
    float v = b[i] * s[i];
    for (int k = first; k < i; ++k) v -= L[i * 6 + k] * y[k];
    y[i] = v;
  }
  for (int i = first; i < 6; ++i) y[i] /= D[i];
  for (int i = 5; i >= first; --i) {  // L^T w = y, beta = S w
    float v = y[i];
    for (int k = i + 1; k < 6; ++k) v -= L[k * 6 + i] * beta[k];
    beta[i] = v;
  }
  bool ok = true;
  for (int i = first; i < 6; ++i) {
    beta[i] *= s[i];
    ok = ok && std::isfinite(beta[i]);
  }
  if (!ok)
    for (int i = 0; i < 6; ++i) beta[i] = 0.0f;
  return ok;
}

// The fallback chain of step 4 for accumulated equations of `count` samples: the quadric when
// well-conditioned, else the plane when there are at least 6 samples, else z = 0. Returns
// kStatusQuadric, kStatusPlane or kStatusTangent.
inline uint solve_height_field(const float M[36], const float b[6], uint count, float beta[6]) {
  if (count >= kQuadricUnknowns && solve_block(M, b, 0, beta)) return kStatusQuadric;
  if (count >= 2u * 3u && solve_block(M, b, 3, beta)) return kStatusPlane;
  for (int i = 0; i < 6; ++i) beta[i] = 0.0f;
  return kStatusTangent;
}

inline float eval_height(const float beta[6], float x, float y) {
  return beta[0] * x * x + beta[1] * x * y + beta[2] * y * y + beta[3] * x + beta[4] * y + beta[5];
}

// --- maximum inscribed circle: mesh/fit_kernel_mic.hpp (shaders/fit_mic.glsl) --------------

}  // namespace fusion::mesh::fitk

#include "mesh/fit_kernel_mic.hpp"

namespace fusion::mesh::fitk {

// --- plane fits (shaders/fit_plane.glsl) ----------------------------------------------------

// Raw moments of a point set (local units) for a plane fit: count, sums, sums of products.
struct Moments {
  float n;
  float s[3];
  float ss[6];  // xx, xy, xz, yy, yz, zz
};
inline void moments_clear(Moments& m) {
  m.n = 0.0f;
  for (int k = 0; k < 3; ++k) m.s[k] = 0.0f;
  for (int k = 0; k < 6; ++k) m.ss[k] = 0.0f;
}
inline void moments_add(Moments& m, const float d[3]) {
  m.n += 1.0f;
  for (int k = 0; k < 3; ++k) m.s[k] += d[k];
  m.ss[0] += d[0] * d[0];
  m.ss[1] += d[0] * d[1];
  m.ss[2] += d[0] * d[2];
  m.ss[3] += d[1] * d[1];
  m.ss[4] += d[1] * d[2];
  m.ss[5] += d[2] * d[2];
}

// Least-squares plane of the points: their centroid, and the unit normal of smallest spread (the
// covariance's smallest eigenvector, by kPowerIterations power iterations on trace(C) I - C
// started from `start`, which also orients it). Where the points do not determine a direction
// (all in one place, or on a line along which start has no component) the result stays near
// `start`; a non-finite or vanishing iterate returns `start` itself. Returns the centroid in c.
inline void moments_plane(const Moments& m, const float start[3], float n[3], float c[3]) {
  const float inv = m.n > 0.0f ? 1.0f / m.n : 0.0f;
  for (int k = 0; k < 3; ++k) c[k] = m.s[k] * inv;
  const float C[9] = {
      m.ss[0] * inv - c[0] * c[0], m.ss[1] * inv - c[0] * c[1], m.ss[2] * inv - c[0] * c[2],
      m.ss[1] * inv - c[0] * c[1], m.ss[3] * inv - c[1] * c[1], m.ss[4] * inv - c[1] * c[2],
      m.ss[2] * inv - c[0] * c[2], m.ss[4] * inv - c[1] * c[2], m.ss[5] * inv - c[2] * c[2]};
  const float tr = C[0] + C[4] + C[8];
  float v[3] = {start[0], start[1], start[2]};
  for (int it = 0; it < kPowerIterations; ++it) {
    float w[3];
    for (int a = 0; a < 3; ++a)
      w[a] = tr * v[a] - (C[a * 3 + 0] * v[0] + C[a * 3 + 1] * v[1] + C[a * 3 + 2] * v[2]);
    const float len = std::sqrt(dot3(w, w));
    if (!(len > 0.0f) || !std::isfinite(len)) break;
    for (int a = 0; a < 3; ++a) v[a] = w[a] / len;
  }
  if (dot3(v, start) < 0.0f)
    for (int a = 0; a < 3; ++a) v[a] = -v[a];
  const float len = std::sqrt(dot3(v, v));
  if (!(len > 0.5f) || !finite3(v)) {
    for (int a = 0; a < 3; ++a) n[a] = start[a];
    return;
  }
  for (int a = 0; a < 3; ++a) n[a] = v[a] / len;
}

// --- flip guard (shaders/fit_guard.glsl) ----------------------------------------------------

// How many incident triangles (p + h delta, q_i, q_{i+1}) of an interior vertex face against
// their reference: `ref` for all (use_ref), else each triangle's own normal with the vertex at p.
// Local units (delta and the offsets divided by h).
inline uint negative_triangles(const FitVertex& V, const uint* ring, const float* pos,
                               const float p[3], float inv_h, const float delta[3],
                               const float ref[3], bool use_ref) {
  uint neg = 0;
  const uint k = V.ring_count;
  // A boundary vertex's fan is open: q_0 .. q_{k-1} without the closing (q_{k-1}, q_0).
  const uint first = (V.flags & kFlagBoundary) != 0u ? 1u : 0u;
  float a[3];
  local_offset(pos, ring[V.ring_begin + (first == 1u ? 0u : k - 1u)], p, inv_h, a);
  for (uint i = first; i < k; ++i) {
    float b[3];
    local_offset(pos, ring[V.ring_begin + i], p, inv_h, b);
    float r[3], c[3];
    if (use_ref) {
      r[0] = ref[0];
      r[1] = ref[1];
      r[2] = ref[2];
    } else {
      cross3(a, b, r);
    }
    const float am[3] = {a[0] - delta[0], a[1] - delta[1], a[2] - delta[2]};
    const float bm[3] = {b[0] - delta[0], b[1] - delta[1], b[2] - delta[2]};
    cross3(am, bm, c);
    if (dot3(r, r) > 0.0f && !(dot3(c, r) > 0.0f)) ++neg;
    for (int t = 0; t < 3; ++t) a[t] = b[t];
  }
  return neg;
}

// Finishes a move of p by h delta (delta in local units): shortens it to max_move h, then halves
// it (at most kGuardHalvings times, else undoes it) while it would leave more incident triangles
// facing against their reference (see negative_triangles()) than p does now. Writes the result
// to out and returns the status bits it adds.
inline uint commit_move(const FitVertex& V, const uint* ring, const float* pos, const float p[3],
                        float h, float max_move, const float ref[3], bool use_ref, float delta[3],
                        float out[3]) {
  uint status = 0;
  const float len = std::sqrt(dot3(delta, delta));
  if (!std::isfinite(len)) return kStatusRejected;
  if (len > max_move) {
    const float f = max_move / len;
    for (int k = 0; k < 3; ++k) delta[k] *= f;
    status |= kStatusClamped;
  }
  const float inv_h = 1.0f / h;
  const float zero[3] = {0.0f, 0.0f, 0.0f};
  const uint before = negative_triangles(V, ring, pos, p, inv_h, zero, ref, use_ref);
  bool ok = false;
  for (int t = 0; t <= kGuardHalvings && !ok; ++t) {
    ok = negative_triangles(V, ring, pos, p, inv_h, delta, ref, use_ref) <= before;
    if (!ok) {
      for (int k = 0; k < 3; ++k) delta[k] *= 0.5f;
      status |= kStatusGuarded;
    }
  }
  if (!ok) return status;
  float q[3];
  for (int k = 0; k < 3; ++k) q[k] = p[k] + h * delta[k];
  if (!finite3(q)) return kStatusRejected;
  for (int k = 0; k < 3; ++k) out[k] = q[k];
  return status;
}

// --- features: mesh/fit_kernel_feature.hpp (shaders/fit_feature.glsl) ----------------------

}  // namespace fusion::mesh::fitk

#include "mesh/fit_kernel_feature.hpp"

namespace fusion::mesh::fitk {

// --- the kernel (shaders/fit.comp) ----------------------------------------------------------

// The normal weight of fit point `idx` for a vertex of filtered normal n (step 4); 1 where the
// point's filtered normal is not usable (length up to 0.5: a boundary vertex's, kept at 0). At
// least kMinNormalWeight: with nearly all points weighted down to nothing (a coarse, strongly
// curved ring) the normal equations turn so ill-conditioned that float rounding decides.
inline float normal_weight(const float* normals, uint idx, const float n[3], float falloff) {
  const float nj[3] = {normals[3 * idx], normals[3 * idx + 1], normals[3 * idx + 2]};
  if (!(dot3(nj, nj) > 0.25f)) return 1.0f;
  return std::fmax(std::exp(-(1.0f - dot3(n, nj)) * falloff), kMinNormalWeight);
}

// The robust refit of step 4: the samples of p and fit points [first, end) again, each weight
// times 1 / (1 + (r / c)^2) with r its residual to the quadric beta (local units, c =
// params.robust_scale / h); beta becomes the refit where that is well-conditioned.
// `normals` is null where the normal weights are off.
inline void robust_refit(const FitParams& params, const uint* fit, const float* pos,
                         const float* normals, const float p[3], float inv_h, uint first, uint end,
                         const float n[3], const float ex[3], const float ey[3], float beta[6]) {
  const float c = params.robust_scale * inv_h;
  const float inv_c2 = 1.0f / (c * c);
  float M[36], b[6], refit[6];
  for (int i = 0; i < 36; ++i) M[i] = 0.0f;
  for (int i = 0; i < 6; ++i) b[i] = 0.0f;
  const float r0 = beta[5];  // p's residual: 0 - z(0, 0)
  add_sample(M, b, 0.0f, 0.0f, 0.0f, 1.0f / (1.0f + r0 * r0 * inv_c2));
  for (uint j = first; j < end; ++j) {
    float d[3];
    local_offset(pos, fit[j] & kIndexMask, p, inv_h, d);
    const float x = dot3(d, ex), y = dot3(d, ey), z = dot3(d, n);
    const float r = z - eval_height(beta, x, y);
    float w = std::exp(-(x * x + y * y) * params.weight_falloff);
    if (normals != nullptr)
      w *= normal_weight(normals, fit[j] & kIndexMask, n, params.normal_falloff);
    add_sample(M, b, x, y, z, w / (1.0f + r * r * inv_c2));
  }
  if (solve_block(M, b, 0, refit))
    for (int i = 0; i < 6; ++i) beta[i] = refit[i];
}

// One Jacobi update of vertex v: reads `pos` (fit space, xyz per vertex), writes its new position
// to out[0..2] (the old one where it stays) and returns kStatus* bits. `features` may be null
// when no vertex has a feature.
// Whether fit_vertex() leaves V where it is (kStatusFixed): flagged fixed, or a fan too small to
// fit (an open one needs 2 neighbours, a closed one 3), or a ring over kMaxRing.
inline bool kernel_fixed(const FitVertex& V) {
  const bool open = (V.flags & kFlagBoundary) != 0u;
  return (V.flags & kFlagFixedMask) != 0u || V.ring_count < (open ? 2u : 3u) ||
         V.ring_count > kMaxRing;
}

// `normals` (xyz per vertex) is read only with params.frame_normals and may be null otherwise.
inline uint fit_vertex(uint v, const FitParams& params, const FitVertex* vertices, const uint* ring,
                       const uint* fit, const FitFeature* features, const float* pos,
                       float out[3], const float* normals = nullptr) {
  const FitVertex V = vertices[v];
  const float p[3] = {pos[3 * v], pos[3 * v + 1], pos[3 * v + 2]};
  out[0] = p[0];
  out[1] = p[1];
  out[2] = p[2];
  if (kernel_fixed(V)) return kStatusFixed;
  const bool open = (V.flags & kFlagBoundary) != 0u;
  const uint k = V.ring_count;

  // 1. Local scale.
  float h = 0.0f;
  for (uint i = 0; i < k; ++i) {
    float d[3];
    local_offset(pos, ring[V.ring_begin + i], p, 1.0f, d);
    h += std::sqrt(dot3(d, d));
  }
  h /= float(k);
  const float mag = std::fmax(std::fabs(p[0]), std::fmax(std::fabs(p[1]), std::fabs(p[2])));
  if (!std::isfinite(h) || !(h > kMinScaleRel * (1.0f + mag))) return kStatusDegenerate;
  const float inv_h = 1.0f / h;
  const float max_move = params.max_move;

  if ((V.flags & (kFlagCrease | kFlagCorner)) != 0u && features != nullptr &&
      V.feature != kNoFeature)
    return fit_feature(V, features[V.feature], ring, fit, pos, p, h, max_move, params.relaxation,
                       out);

  // 2. Base level.
  const uint ends[kMaxLevels] = {V.fit_end0, V.fit_end1, V.fit_end2};
  uint base = kMaxLevels - 1u;
  for (uint l = 0; l < kMaxLevels; ++l) {
    if (ends[l] - V.fit_begin + 1u >= params.min_fit_points) {
      base = l;
      break;
    }
  }

  // 3. Normal and frame.
  float n0[3] = {0.0f, 0.0f, 0.0f};
  {
    const uint first = open ? 1u : 0u;  // an open fan has no closing triangle
    float a[3];
    local_offset(pos, ring[V.ring_begin + (open ? 0u : k - 1u)], p, inv_h, a);
    for (uint i = first; i < k; ++i) {
      float b[3], c[3];
      local_offset(pos, ring[V.ring_begin + i], p, inv_h, b);
      cross3(a, b, c);
      for (int t = 0; t < 3; ++t) n0[t] += c[t];
      for (int t = 0; t < 3; ++t) a[t] = b[t];
    }
  }
  float area = std::sqrt(dot3(n0, n0));
  bool flat_ring = !(area > 1e-6f) || !std::isfinite(area);
  if (flat_ring) {
    n0[0] = 0.0f;
    n0[1] = 0.0f;
    n0[2] = 1.0f;
  } else {
    for (int t = 0; t < 3; ++t) n0[t] /= area;
  }
  float n[3], ex[3], ey[3];
  bool filtered = false;
  if (params.frame_normals != 0u && normals != nullptr) {
    const float f[3] = {normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]};
    const float len = std::sqrt(dot3(f, f));
    filtered = len > 0.5f && std::isfinite(len);
    for (int t = 0; t < 3 && filtered; ++t) n[t] = f[t] / len;
  }
  if (!filtered) {
    Moments mom;
    moments_clear(mom);
    const float origin[3] = {0.0f, 0.0f, 0.0f};
    moments_add(mom, origin);
    for (uint j = V.fit_begin; j < ends[base]; ++j) {
      float d[3];
      local_offset(pos, fit[j] & kIndexMask, p, inv_h, d);
      moments_add(mom, d);
    }
    float centroid[3];
    moments_plane(mom, n0, n, centroid);
  }
  tangent_frame(n, ex, ey);
  const bool weigh_normals = filtered && params.normal_falloff > 0.0f;

  // 4. Height field, growing levels from the base one while ill-conditioned.
  float M[36], b[6], beta[6];
  for (int i = 0; i < 36; ++i) M[i] = 0.0f;
  for (int i = 0; i < 6; ++i) {
    b[i] = 0.0f;
    beta[i] = 0.0f;
  }
  add_sample(M, b, 0.0f, 0.0f, 0.0f);
  uint count = 1;
  uint used_end = V.fit_begin;  // one past the last fit point in the equations
  uint status = 0;
  uint start = V.fit_begin;
  for (uint l = 0; l < kMaxLevels; ++l) {
    for (uint j = start; j < ends[l]; ++j) {
      float d[3];
      local_offset(pos, fit[j] & kIndexMask, p, inv_h, d);
      const float x = dot3(d, ex), y = dot3(d, ey);
      float w = std::exp(-(x * x + y * y) * params.weight_falloff);
      if (weigh_normals)
        w *= normal_weight(normals, fit[j] & kIndexMask, n, params.normal_falloff);
      add_sample(M, b, x, y, dot3(d, n), w);
      ++count;
    }
    start = ends[l];
    used_end = ends[l];
    if (l < base) continue;
    // The last level with points decides with the fallbacks; earlier ones only take the quadric.
    if (l + 1u == kMaxLevels || ends[l] == V.fit_end2) {
      status = solve_height_field(M, b, count, beta);
      break;
    }
    if (solve_block(M, b, 0, beta)) {
      status = kStatusQuadric;
      break;
    }
  }
  if (status == kStatusQuadric && params.robust_scale > 0.0f)
    robust_refit(params, fit, pos, weigh_normals ? normals : nullptr, p, inv_h, V.fit_begin,
                 used_end, n, ex, ey, beta);

  // 5. MIC of the projected 1-ring.
  float ux[kMaxRing], uy[kMaxRing];
  for (uint i = 0; i < kMaxRing; ++i) {
    ux[i] = 0.0f;
    uy[i] = 0.0f;
  }
  float signed_area = 0.0f;
  for (uint i = 0; i < k; ++i) {
    float d[3];
    local_offset(pos, ring[V.ring_begin + i], p, inv_h, d);
    ux[i] = dot3(d, ex);
    uy[i] = dot3(d, ey);
  }
  for (uint i = 0; i < k; ++i) {
    const uint j = i + 1u < k ? i + 1u : 0u;
    signed_area += ux[i] * uy[j] - ux[j] * uy[i];
  }
  float cx = 0.0f, cy = 0.0f, rad = 0.0f;
  if (open) {
    // Boundary: no tangential move (the boundary stays where it is within the surface), only
    // onto the quadric along n.
  } else if (!flat_ring && signed_area > 0.0f &&
             mic_center(ux, uy, k, 0.0f, 0.0f, &cx, &cy, &rad)) {
    if (!(rad > 0.0f)) status |= kStatusTangled;
  } else {
    cx = 0.0f;
    cy = 0.0f;
    status |= kStatusTangled;
  }

  // 6. Onto the quadric along n, bounded.
  cx *= params.relaxation;
  cy *= params.relaxation;
  const float z = eval_height(beta, cx, cy);
  float delta[3];
  for (int t = 0; t < 3; ++t) delta[t] = cx * ex[t] + cy * ey[t] + z * n[t];
  return status | commit_move(V, ring, pos, p, h, max_move, n, true, delta, out);
}

}  // namespace fusion::mesh::fitk
