// Least-squares planes from raw moments (step 3 and the feature sides).
// Pairs with the section "plane fits" of mesh/fit_kernel.hpp: the same operations in the
// same order. Included by fit.comp, which defines the buffers, constants and helpers used here.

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
