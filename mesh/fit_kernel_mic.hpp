#pragma once
// The maximum inscribed circle of mesh/fit_kernel.hpp (step 5), in its own header so that it pairs
// with shaders/fit_mic.glsl as the kernel's other sections pair with theirs. Included by
// fit_kernel.hpp after the constants it uses; not meant to be included alone.

#include <cmath>

namespace fusion::mesh::fitk {

// --- maximum inscribed circle (shaders/fit_mic.glsl) ----------------------------------------

// The optimum projection target in the plane: a centre (cx, cy) whose inscribed circle, radius
// r, in the closed polygon u_0..u_{n-1} (counter-clockwise; the inside of edge u_i -> u_{i+1} is
// on its left) is within kMicSlack of the largest, taking of those centres the one nearest to the
// reference point (px, py) (the vertex's current position).
//  - The largest radius: maximise r subject to s_i(c) = m_i.(c - u_i) >= r, m_i the edge's inward
//    unit normal. That linear programme's optimum r* is at a vertex of the polyhedron {(c, r)},
//    where three constraints are tight, so every triple of edges is solved (Cramer) and kept when
//    it satisfies all constraints (within kFeasibleTol).
//  - Why not the Chebyshev centre itself: it need not be unique and jumps with tiny changes of
//    the polygon (two nearly parallel edges, as in every regular grid's hexagon, leave a whole
//    segment of near-optimal centres), so Jacobi steps never settle. The set K = {c: s_i(c) >=
//    rho}, rho = r* - (kMicSlack |r*| + kFeasibleTol), is convex, contains a disc around the
//    optimum and moves continuously with the polygon, and so does the point of K nearest to
//    (px, py): that point itself when inside, else the foot of its perpendicular on an edge line
//    of K or a corner of K (two lines), whichever is feasible and nearest (O(n^3)).
//  - Non-convex (star-shaped) polygons: K lies in the polygon's kernel, so every triangle
//    (c, u_i, u_{i+1}) is positively oriented when r* > 0. r* <= 0 says the kernel is empty; c
//    then (nearly) minimises the largest violation.
// r = min_i s_i(c) >= rho. Edges shorter than kMinEdge are ignored. Returns false, c = 0 and
// r = 0, without three usable, non-parallel edges. O(n^4): fine for n <= kMaxRing.
inline bool mic_center(const float ux[kMaxRing], const float uy[kMaxRing], uint n, float px,
                       float py, float* cx, float* cy, float* r) {
  float mx[kMaxRing], my[kMaxRing], g[kMaxRing];
  uint m = 0;
  *cx = 0.0f;
  *cy = 0.0f;
  *r = 0.0f;
  if (n > kMaxRing) n = kMaxRing;
  for (uint i = 0; i < n; ++i) {
    const uint j = i + 1 < n ? i + 1 : 0u;
    const float dx = ux[j] - ux[i], dy = uy[j] - uy[i];
    const float len = std::sqrt(dx * dx + dy * dy);
    if (!(len > kMinEdge)) continue;
    mx[m] = -dy / len;
    my[m] = dx / len;
    g[m] = mx[m] * ux[i] + my[m] * uy[i];
    ++m;
  }
  if (m < 3) return false;
  // The optimum r* over the vertices of {(c, r): s_i(c) >= r}.
  float best = 0.0f;
  bool found = false;
  for (uint a = 0; a < m; ++a) {
    for (uint b = a + 1; b < m; ++b) {
      for (uint c = b + 1; c < m; ++c) {
        // [m_a -1; m_b -1; m_c -1] (x, y, r) = (g_a, g_b, g_c)
        const float det =
            mx[a] * (-my[b] + my[c]) - my[a] * (-mx[b] + mx[c]) - (mx[b] * my[c] - my[b] * mx[c]);
        if (!(std::fabs(det) > kMinDet)) continue;
        const float dxs =
            g[a] * (-my[b] + my[c]) - my[a] * (-g[b] + g[c]) - (g[b] * my[c] - my[b] * g[c]);
        const float dys =
            mx[a] * (-g[b] + g[c]) - g[a] * (-mx[b] + mx[c]) - (mx[b] * g[c] - g[b] * mx[c]);
        const float drs = mx[a] * (my[b] * g[c] - g[b] * my[c]) -
                          my[a] * (mx[b] * g[c] - g[b] * mx[c]) +
                          g[a] * (mx[b] * my[c] - my[b] * mx[c]);
        const float x = dxs / det, y = dys / det, rr = drs / det;
        if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(rr))) continue;
        if (found && !(rr > best)) continue;
        bool feasible = true;
        for (uint l = 0; l < m && feasible; ++l)
          feasible = mx[l] * x + my[l] * y - g[l] >= rr - kFeasibleTol;
        if (!feasible) continue;
        best = rr;
        found = true;
      }
    }
  }
  if (!found) return false;
  // The point of K = {c: s_i(c) >= rho} nearest to (px, py): (px, py) itself, the foot of its
  // perpendicular on an edge line of K, or a corner of K (two lines meeting).
  const float rho = best - (kMicSlack * std::fabs(best) + kFeasibleTol);
  float bx = 0.0f, by = 0.0f, bd = 3.0e38f;
  bool have = false;
  for (uint a = 0; a <= m; ++a) {
    for (uint b = a; b <= m; ++b) {
      float x = px, y = py;
      if (a < m && b == a) {  // foot on line a
        const float t = g[a] + rho - (mx[a] * px + my[a] * py);
        x = px + t * mx[a];
        y = py + t * my[a];
      } else if (a < m && b < m) {  // corner of lines a and b
        const float det = mx[a] * my[b] - my[a] * mx[b];
        if (!(std::fabs(det) > kMinDet)) continue;
        const float ga = g[a] + rho, gb = g[b] + rho;
        x = (ga * my[b] - my[a] * gb) / det;
        y = (mx[a] * gb - ga * mx[b]) / det;
      } else if (a < m) {
        continue;  // (a, m) pairs: nothing
      }
      if (!(std::isfinite(x) && std::isfinite(y))) continue;
      const float d = (x - px) * (x - px) + (y - py) * (y - py);
      if (have && !(d < bd)) continue;
      bool feasible = true;
      for (uint l = 0; l < m && feasible; ++l)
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
  for (uint l = 1; l < m; ++l) rad = std::fmin(rad, mx[l] * bx + my[l] * by - g[l]);
  if (!std::isfinite(rad)) return false;
  *cx = bx;
  *cy = by;
  *r = rad;
  return true;
}

}  // namespace fusion::mesh::fitk
