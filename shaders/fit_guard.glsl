// The bounded, flip-guarded move (step 6).
// Pairs with the section "flip guard" of mesh/fit_kernel.hpp: the same operations in the
// same order. Included by fit.comp, which defines the buffers, constants and helpers used here.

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
