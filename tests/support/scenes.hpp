#pragma once
// Analytic scenes rendered into depth images for tests: exact ray intersections, so vertex and
// normal maps have ground truth. (The product's own synthetic scenes with trajectories and the
// Kinect noise model arrive with fusion; these cover the camera frame only.)

#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <random>
#include <vector>

#include "proto/frame.hpp"

namespace fusion::test {

using Vec3 = std::array<double, 3>;

inline double dot(const Vec3& a, const Vec3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline Vec3 sub(const Vec3& a, const Vec3& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
inline Vec3 scale(const Vec3& a, double s) {
  return {a[0] * s, a[1] * s, a[2] * s};
}
inline double norm(const Vec3& a) {
  return std::sqrt(dot(a, a));
}
inline Vec3 normalized(const Vec3& a) {
  return scale(a, 1.0 / norm(a));
}

/// A surface in the camera frame (x right, y down, z forward).
class Surface {
 public:
  virtual ~Surface() = default;
  /// Depth (z) where the ray through (1, rx, ry) scaled to z = 1 first hits the surface.
  virtual std::optional<double> depth_along(const Vec3& ray) const = 0;
  /// Unsigned distance from p to the surface.
  virtual double distance(const Vec3& p) const = 0;
  /// Unit normal at (or nearest to) p, facing the camera at the origin.
  virtual Vec3 normal(const Vec3& p) const = 0;
};

/// The plane n.X + d = 0: n is its unit normal facing the camera, d > 0 the camera's distance
/// from it.
class Plane : public Surface {
 public:
  Plane(Vec3 n, double d) : n_(normalized(n)), d_(d) {}
  std::optional<double> depth_along(const Vec3& r) const override {
    double den = dot(n_, r);
    if (std::abs(den) < 1e-12) return std::nullopt;
    double t = -d_ / den;
    if (t <= 0) return std::nullopt;
    return t;
  }
  double distance(const Vec3& p) const override { return std::abs(dot(n_, p) + d_); }
  Vec3 normal(const Vec3&) const override { return n_; }

 private:
  Vec3 n_;
  double d_;
};

class Sphere : public Surface {
 public:
  Sphere(Vec3 c, double r) : c_(c), r_(r) {}
  std::optional<double> depth_along(const Vec3& r) const override {
    double a = dot(r, r), b = -2 * dot(r, c_), cc = dot(c_, c_) - r_ * r_;
    double disc = b * b - 4 * a * cc;
    if (disc < 0) return std::nullopt;
    double t = (-b - std::sqrt(disc)) / (2 * a);
    if (t <= 0) return std::nullopt;
    return t;
  }
  double distance(const Vec3& p) const override { return std::abs(norm(sub(p, c_)) - r_); }
  Vec3 normal(const Vec3& p) const override { return normalized(sub(p, c_)); }

 private:
  Vec3 c_;
  double r_;
};

/// Two fronto-parallel planes: z = near left of column `split`, z = far from it on.
class Step : public Surface {
 public:
  Step(const proto::Intrinsics& k, std::uint32_t split, double near, double far)
      : x_split_((split - 0.5 - k.cx) / k.fx), near_(near), far_(far) {}
  std::optional<double> depth_along(const Vec3& r) const override {
    return r[0] < x_split_ ? near_ : far_;
  }
  double distance(const Vec3& p) const override {
    return std::min(std::abs(p[2] - near_), std::abs(p[2] - far_));
  }
  Vec3 normal(const Vec3&) const override { return {0, 0, -1}; }

 private:
  double x_split_, near_, far_;
};

/// The ray through pixel (u, v), scaled to z = 1.
inline Vec3 pixel_ray(const proto::Intrinsics& k, double u, double v) {
  return {(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0};
}

/// Renders raw uint16 depth at `depth_scale` units per metre; misses and depths beyond the
/// uint16 range are 0. With sigma_m > 0, adds Gaussian depth noise (fixed seed).
inline std::vector<std::uint16_t> render(const Surface& s, const proto::Intrinsics& k,
                                         double depth_scale, double sigma_m = 0,
                                         unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma_m > 0 ? sigma_m : 1.0);
  std::vector<std::uint16_t> out(std::size_t(k.width) * k.height, 0);
  for (std::uint32_t v = 0; v < k.height; ++v)
    for (std::uint32_t u = 0; u < k.width; ++u) {
      auto z = s.depth_along(pixel_ray(k, u, v));
      if (!z) continue;
      double d = *z + (sigma_m > 0 ? noise(rng) : 0.0);
      double raw = std::round(d * depth_scale);
      if (raw >= 1 && raw <= 65535) out[std::size_t(v) * k.width + u] = std::uint16_t(raw);
    }
  return out;
}

}  // namespace fusion::test
