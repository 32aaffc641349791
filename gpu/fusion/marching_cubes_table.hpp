#pragma once
// The marching-cubes case table, generated rather than transcribed: for each of the 256 inside/
// outside patterns of a cube's corners, the sign-changing edges on each face are joined into
// segments (on a face with two diagonal inside corners, each inside corner is cut off alone, a
// rule both cubes sharing the face agree on, so the surface has no cracks), the segments chain
// into loops around the cube, and each loop is fanned into triangles facing the outside.

#include <array>
#include <cstdint>
#include <vector>

namespace fusion::gpu::marching_cubes {

/// Corner i of a cube sits at (i & 1, (i >> 1) & 1, (i >> 2) & 1).
/// Edge e joins corner edge_corner(e) to that corner plus one step along edge_axis(e).
struct Edge {
  std::uint32_t corner;
  std::uint32_t axis;
};
const std::array<Edge, 12>& edges();

/// Triangles of one case as triples of edge numbers, facing the outside (positive side).
struct Case {
  std::vector<std::array<std::uint8_t, 3>> triangles;
};
/// Case c has corner i inside (negative) when bit i of c is set.
const std::array<Case, 256>& cases();

/// The table as the shaders read it: per case kWordsPerCase words (triangle count, then up to
/// kMaxTriangles * 3 edge numbers), then 12 words describing the edges (corner | axis << 3).
constexpr std::uint32_t kMaxTriangles = 12;
constexpr std::uint32_t kWordsPerCase = 1 + 3 * kMaxTriangles;
std::vector<std::uint32_t> gpu_table();

}  // namespace fusion::gpu::marching_cubes
