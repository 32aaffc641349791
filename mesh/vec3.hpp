#pragma once
// Double-precision 3-vectors for the mesh algorithms (metrics, checks) and their tests.

#include <array>
#include <cmath>

#include "mesh/arrays.hpp"

namespace fusion::mesh::vec {

using D3 = std::array<double, 3>;

inline D3 to_d(const Vec3f& v) {
  return {v[0], v[1], v[2]};
}
inline D3 sub(const D3& a, const D3& b) {
  return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
inline D3 add(const D3& a, const D3& b) {
  return {a[0] + b[0], a[1] + b[1], a[2] + b[2]};
}
inline D3 scale(const D3& a, double s) {
  return {a[0] * s, a[1] * s, a[2] * s};
}
inline double dot(const D3& a, const D3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline D3 cross(const D3& a, const D3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline double norm(const D3& a) {
  return std::sqrt(dot(a, a));
}
inline double dist2(const D3& a, const D3& b) {
  D3 d = sub(a, b);
  return dot(d, d);
}
/// Angle between two non-zero vectors in degrees, accurate near 0 and 180 too.
inline double angle_deg(const D3& u, const D3& v) {
  return std::atan2(norm(cross(u, v)), dot(u, v)) * (180.0 / 3.14159265358979323846);
}

}  // namespace fusion::mesh::vec
