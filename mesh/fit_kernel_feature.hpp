#pragma once
// Crease and corner vertices of mesh/fit_kernel.hpp (anisotropic mode), in their own header so
// that they pair with shaders/fit_feature.glsl. Included by fit_kernel.hpp after the plane fits
// and the flip guard they use; not meant to be included alone.

#include <cmath>

namespace fusion::mesh::fitk {

// --- features (shaders/fit_feature.glsl) ----------------------------------------------------

// Crease and corner vertices (see the header comment).
inline uint fit_feature(const FitVertex& V, const FitFeature& F, const uint* ring, const uint* fit,
                        const float* pos, const float p[3], float h, float max_move,
                        float relaxation, float out[3]) {
  const float inv_h = 1.0f / h;
  const uint sides = F.sides == 3u ? 3u : 2u;
  Moments mom[3];
  const float origin[3] = {0.0f, 0.0f, 0.0f};
  for (uint s = 0; s < 3; ++s) {
    moments_clear(mom[s]);
    moments_add(mom[s], origin);  // p itself is on every side
  }
  for (uint j = V.fit_begin; j < V.fit_end2; ++j) {
    const uint e = fit[j];
    float d[3];
    local_offset(pos, e & kIndexMask, p, inv_h, d);
    for (uint s = 0; s < sides; ++s)
      if (((e >> kSideShift) & (1u << s)) != 0u) moments_add(mom[s], d);
  }
  // Side planes n_s.x = off_s (local units, p at the origin), normals started from the host's.
  float N[9], off[3];
  for (uint s = 0; s < 3; ++s) {
    off[s] = 0.0f;
    for (int k = 0; k < 3; ++k) N[3 * s + k] = 0.0f;
    if (s >= sides) continue;
    float c[3];
    moments_plane(mom[s], &F.normal[3 * s], &N[3 * s], c);
    off[s] = dot3(&N[3 * s], c);
  }
  // delta = sum_s alpha_s n_s with G alpha = off, G the Gram matrix n_s.n_t: the point of the
  // planes' intersection (line or point) closest to p.
  float G[9];
  for (uint s = 0; s < 3; ++s)
    for (uint t = 0; t < 3; ++t)
      G[s * 3 + t] = (s < sides && t < sides) ? dot3(&N[3 * s], &N[3 * t]) : (s == t ? 1.0f : 0.0f);
  const float det0 = G[0] * (G[4] * G[8] - G[5] * G[7]) - G[1] * (G[3] * G[8] - G[5] * G[6]) +
                     G[2] * (G[3] * G[7] - G[4] * G[6]);
  if (!(det0 > (sides == 3u ? kMinCornerDet : kMinPivot))) return kStatusFeature | kStatusFixed;
  // Damped: delta = N^T (N N^T + lambda I)^-1 off minimises sum_s (n_s.delta - off_s)^2 +
  // lambda |delta|^2, which keeps noisy, nearly dependent planes from flinging p away.
  for (uint s = 0; s < sides; ++s) G[s * 3 + s] += kFeatureDamping;
  const float det = G[0] * (G[4] * G[8] - G[5] * G[7]) - G[1] * (G[3] * G[8] - G[5] * G[6]) +
                    G[2] * (G[3] * G[7] - G[4] * G[6]);
  float alpha[3];
  for (int c = 0; c < 3; ++c) {  // Cramer: replace column c by off
    float A[9];
    for (int k = 0; k < 9; ++k) A[k] = G[k];
    for (int rr = 0; rr < 3; ++rr) A[rr * 3 + c] = off[rr];
    alpha[c] = (A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
                A[2] * (A[3] * A[7] - A[4] * A[6])) /
               det;
  }
  float delta[3] = {0.0f, 0.0f, 0.0f};
  for (uint s = 0; s < sides; ++s)
    for (int k = 0; k < 3; ++k) delta[k] += alpha[s] * N[3 * s + k];
  if (sides == 2u && F.crease_slot0 < V.ring_count && F.crease_slot1 < V.ring_count) {
    float qa[3], qb[3];
    local_offset(pos, ring[V.ring_begin + F.crease_slot0], p, inv_h, qa);
    local_offset(pos, ring[V.ring_begin + F.crease_slot1], p, inv_h, qb);
    float mid[3];
    for (int k = 0; k < 3; ++k) mid[k] = 0.5f * (qa[k] + qb[k]) - delta[k];
    // The crease direction of the fitted planes (the host's where they are parallel).
    float t[3];
    cross3(&N[0], &N[3], t);
    const float tl = std::sqrt(dot3(t, t));
    for (int k = 0; k < 3; ++k) t[k] = tl > 1e-3f ? t[k] / tl : F.direction[k];
    const float slide = relaxation * dot3(mid, t);
    for (int k = 0; k < 3; ++k) delta[k] += slide * t[k];
  }
  return kStatusFeature | commit_move(V, ring, pos, p, h, max_move, origin, false, delta, out);
}

}  // namespace fusion::mesh::fitk
