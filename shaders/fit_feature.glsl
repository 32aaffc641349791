// Crease and corner vertices.
// Pairs with mesh/fit_kernel_feature.hpp (the kernel's features): the same operations in the
// same order. Included by fit.comp, which defines the buffers, constants and helpers used here.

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
