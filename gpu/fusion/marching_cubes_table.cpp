#include "gpu/fusion/marching_cubes_table.hpp"

#include <algorithm>
#include <stdexcept>

namespace fusion::gpu::marching_cubes {
namespace {

std::array<Edge, 12> make_edges() {
  std::array<Edge, 12> out{};
  std::size_t n = 0;
  for (std::uint32_t c = 0; c < 8; ++c)
    for (std::uint32_t k = 0; k < 3; ++k)
      if (!(c & (1u << k))) out[n++] = {c, k};
  return out;
}

int edge_between(std::uint32_t a, std::uint32_t b) {
  std::uint32_t lo = a < b ? a : b, diff = a ^ b;
  std::uint32_t axis = diff == 1 ? 0 : diff == 2 ? 1 : 2;
  const auto& e = edges();
  for (int i = 0; i < 12; ++i)
    if (e[i].corner == lo && e[i].axis == axis) return i;
  throw std::logic_error("marching cubes: corners are not adjacent");
}

// Whether two edges lie in a common face of the cube.
bool share_face(int a, int b) {
  const Edge &ea = edges()[a], &eb = edges()[b];
  for (std::uint32_t j = 0; j < 3; ++j) {
    if (j == ea.axis || j == eb.axis) continue;
    if (((ea.corner >> j) & 1) == ((eb.corner >> j) & 1)) return true;
  }
  return false;
}

// The four corners of face (axis k, side s), counter-clockwise seen from outside the cube.
std::array<std::uint32_t, 4> face_corners(std::uint32_t k, std::uint32_t s) {
  std::uint32_t u = (k + 1) % 3, v = (k + 2) % 3;  // (u, v, k) is right-handed
  std::uint32_t base = s << k;
  std::array<std::uint32_t, 4> q = {base, base | (1u << u), base | (1u << u) | (1u << v),
                                    base | (1u << v)};
  // Counter-clockwise about +k; the face on side 0 looks along -k, so reverse it.
  if (s == 0) std::swap(q[1], q[3]);
  return q;
}

std::array<Case, 256> make_cases() {
  std::array<Case, 256> out;
  for (std::uint32_t c = 0; c < 256; ++c) {
    auto inside = [&](std::uint32_t corner) { return (c >> corner) & 1u; };
    std::array<int, 12> next;
    next.fill(-1);
    for (std::uint32_t k = 0; k < 3; ++k)
      for (std::uint32_t s = 0; s < 2; ++s) {
        auto q = face_corners(k, s);
        // Side i runs from q[i] to q[i+1]; an exit goes inside -> outside, an entry the reverse.
        for (int i = 0; i < 4; ++i) {
          bool exit = inside(q[i]) && !inside(q[(i + 1) % 4]);
          if (!exit) continue;
          // Join this exit to the nearest entry behind it: the inside corners between them are
          // cut off on their own, and the inside lies to the segment's left seen from outside.
          for (int back = 1; back < 4; ++back) {
            int j = (i - back + 4) % 4;
            if (!inside(q[j]) && inside(q[(j + 1) % 4])) {
              next[edge_between(q[i], q[(i + 1) % 4])] = edge_between(q[j], q[(j + 1) % 4]);
              break;
            }
          }
        }
      }
    std::array<bool, 12> used{};
    for (int start = 0; start < 12; ++start) {
      if (next[start] < 0 || used[start]) continue;
      std::vector<std::uint8_t> loop;
      for (int e = start; !used[e]; e = next[e]) {
        if (next[e] < 0) throw std::logic_error("marching cubes: open loop");
        used[e] = true;
        loop.push_back(static_cast<std::uint8_t>(e));
      }
      // Fan from the apex whose chords cross the cube's interior: a chord lying in a cube face
      // could be drawn by the neighbour across that face too, giving an edge four triangles.
      const std::size_t n = loop.size();
      std::size_t apex = 0;
      for (std::size_t a = 0; a < n; ++a) {
        bool ok = true;
        for (std::size_t i = 2; i + 1 < n && ok; ++i) ok = !share_face(loop[a], loop[(a + i) % n]);
        if (ok) {
          apex = a;
          break;
        }
      }
      std::rotate(loop.begin(), loop.begin() + static_cast<std::ptrdiff_t>(apex), loop.end());
      // The loop runs counter-clockwise around the inside seen from outside the cube, so its
      // natural fan faces the inside: reverse each triangle to face the outside.
      for (std::size_t i = 1; i + 1 < n; ++i)
        out[c].triangles.push_back({loop[0], loop[i + 1], loop[i]});
    }
    if (out[c].triangles.size() > kMaxTriangles)
      throw std::logic_error("marching cubes: too many triangles in a case");
  }
  return out;
}

}  // namespace

const std::array<Edge, 12>& edges() {
  static const std::array<Edge, 12> e = make_edges();
  return e;
}

const std::array<Case, 256>& cases() {
  static const std::array<Case, 256> c = make_cases();
  return c;
}

std::vector<std::uint32_t> gpu_table() {
  std::vector<std::uint32_t> t(256 * kWordsPerCase + 12, 0);
  for (std::uint32_t c = 0; c < 256; ++c) {
    const auto& tris = cases()[c].triangles;
    t[c * kWordsPerCase] = static_cast<std::uint32_t>(tris.size());
    for (std::size_t i = 0; i < tris.size(); ++i)
      for (int k = 0; k < 3; ++k) t[c * kWordsPerCase + 1 + 3 * i + k] = tris[i][k];
  }
  for (int e = 0; e < 12; ++e)
    t[256 * kWordsPerCase + e] = edges()[e].corner | edges()[e].axis << 3;
  return t;
}

}  // namespace fusion::gpu::marching_cubes
