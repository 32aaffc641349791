#include "tests/reference/preprocess_ref.hpp"

#include <algorithm>
#include <cmath>

namespace fusion::reference {

std::vector<float> depth_to_meters(std::span<const std::uint16_t> raw, float depth_scale,
                                   float min_m, float max_m) {
  std::vector<float> out(raw.size());
  const float inv = 1.0f / depth_scale;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    float d = float(raw[i]) * inv;
    out[i] = (raw[i] == 0 || d < min_m || d > max_m) ? 0.0f : d;
  }
  return out;
}

std::vector<float> bilateral(std::span<const float> depth, std::uint32_t w, std::uint32_t h,
                             int radius, float sigma_space_px, float sigma_depth_m) {
  std::vector<float> out(depth.size(), 0.0f);
  const float is2 = 1.0f / (2 * sigma_space_px * sigma_space_px);
  const float id2 = 1.0f / (2 * sigma_depth_m * sigma_depth_m);
  const int W = int(w), H = int(h);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      float dc = depth[y * W + x];
      if (dc <= 0) continue;
      float sw = 0, swd = 0;
      for (int yy = std::max(0, y - radius); yy <= std::min(H - 1, y + radius); ++yy)
        for (int xx = std::max(0, x - radius); xx <= std::min(W - 1, x + radius); ++xx) {
          float d = depth[yy * W + xx];
          if (d <= 0) continue;
          float dx = float(xx - x), dy = float(yy - y), dz = d - dc;
          float wgt = std::exp(-(dx * dx + dy * dy) * is2 - dz * dz * id2);
          sw += wgt;
          swd += wgt * d;
        }
      out[y * W + x] = swd / sw;
    }
  return out;
}

std::vector<float> pyramid_down(std::span<const float> depth, std::uint32_t w, std::uint32_t h,
                                float max_diff_m) {
  const int W = int(w), H = int(h), w2 = W / 2, h2 = H / 2;
  std::vector<float> out(std::size_t(w2) * h2, 0.0f);
  for (int y = 0; y < h2; ++y)
    for (int x = 0; x < w2; ++x) {
      int cx = 2 * x, cy = 2 * y;
      float dc = depth[cy * W + cx];
      if (dc <= 0) continue;
      float sum = 0, count = 0;
      for (int yy = std::max(0, cy - 2); yy <= std::min(H - 1, cy + 2); ++yy)
        for (int xx = std::max(0, cx - 2); xx <= std::min(W - 1, cx + 2); ++xx) {
          float d = depth[yy * W + xx];
          if (d > 0 && std::abs(d - dc) < max_diff_m) {
            sum += d;
            count += 1;
          }
        }
      out[y * w2 + x] = sum / count;
    }
  return out;
}

std::vector<Vec4> vertex_map(std::span<const float> depth, const proto::Intrinsics& k) {
  std::vector<Vec4> out(depth.size(), Vec4{0, 0, 0, 0});
  for (std::uint32_t v = 0; v < k.height; ++v)
    for (std::uint32_t u = 0; u < k.width; ++u) {
      float d = depth[v * k.width + u];
      if (d > 0)
        out[v * k.width + u] = {(float(u) - k.cx) / k.fx * d, (float(v) - k.cy) / k.fy * d, d, 1};
    }
  return out;
}

std::vector<Vec4> normal_map(std::span<const Vec4> V, std::uint32_t w, std::uint32_t h) {
  std::vector<Vec4> out(V.size(), Vec4{0, 0, 0, 0});
  const int W = int(w), H = int(h);
  for (int y = 1; y < H - 1; ++y)
    for (int x = 1; x < W - 1; ++x) {
      int i = y * W + x;
      const Vec4 &c = V[i], &l = V[i - 1], &r = V[i + 1], &u = V[i - W], &d = V[i + W];
      if (!(c[3] > 0 && l[3] > 0 && r[3] > 0 && u[3] > 0 && d[3] > 0)) continue;
      float a[3] = {d[0] - u[0], d[1] - u[1], d[2] - u[2]};
      float b[3] = {r[0] - l[0], r[1] - l[1], r[2] - l[2]};
      float m[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0]};
      float len = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
      if (len > 0) out[i] = {m[0] / len, m[1] / len, m[2] / len, 1};
    }
  return out;
}

std::vector<Level> preprocess(std::span<const std::uint16_t> raw, float depth_scale,
                              const proto::Intrinsics& k, const gpu::PreprocessOptions& o) {
  std::vector<float> metric = depth_to_meters(raw, depth_scale, o.min_depth_m, o.max_depth_m);
  std::vector<Level> levels(o.levels);
  levels[0].intrinsics = k;
  levels[0].depth_m = o.filter ? bilateral(metric, k.width, k.height, o.bilateral_radius,
                                           o.sigma_space_px, o.sigma_depth_m)
                               : metric;
  for (int l = 1; l < o.levels; ++l) {
    const Level& src = levels[l - 1];
    levels[l].intrinsics = gpu::level_intrinsics(k, l);
    levels[l].depth_m = pyramid_down(src.depth_m, src.intrinsics.width, src.intrinsics.height,
                                     o.pyramid_max_diff_m);
  }
  for (Level& lv : levels) {
    lv.vertices = vertex_map(lv.depth_m, lv.intrinsics);
    lv.normals = normal_map(lv.vertices, lv.intrinsics.width, lv.intrinsics.height);
  }
  return levels;
}

}  // namespace fusion::reference
