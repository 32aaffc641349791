// The height-field least squares of fit.comp (step 4): normal equations, LDL^T solves.
// Pairs with the section "least squares" of mesh/fit_kernel.hpp: the same operations in the
// same order. Included by fit.comp, which defines the buffers, constants and helpers used here.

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
