// The maximum inscribed circle of the projected 1-ring (step 5).
// Pairs with mesh/fit_kernel_mic.hpp (the kernel's maximum inscribed circle): the same operations
// in the same order. Included by fit.comp, which defines the buffers, constants and helpers used.

// --- maximum inscribed circle (mic_center() in mesh/fit_kernel_mic.hpp) --------------------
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
