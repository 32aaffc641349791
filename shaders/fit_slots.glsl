// The literal-indexed 1-ring slots and fit-point cache of fit.comp (GLSL shaping only).
// No counterpart in mesh/fit_kernel.hpp, whose loops over 0..k-1 these slots unroll; included by
// fit.comp before the sections that read rl[] and fc[].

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
// Their normal weights (normal_weight(); 1 without), fetched once for both height-field fits.
float fw[kFitCache];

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
