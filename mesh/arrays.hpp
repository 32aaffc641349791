#pragma once
// A triangle mesh as plain arrays: what readers produce, writers consume, checks inspect and gpu/
// hands over (marching cubes output, per-vertex fitting). It may be broken in every way a real
// scan is (non-manifold, inconsistently oriented, with duplicate vertices); mesh/model.hpp turns
// a repaired one into an OpenMesh mesh for topological work.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace fusion::mesh {

using Vec3f = std::array<float, 3>;
using Triangle = std::array<std::uint32_t, 3>;

struct Arrays {
  std::vector<Vec3f> positions;  // metres (or the file's units)
  std::vector<Triangle> faces;   // indices into positions; empty for a point cloud
  std::vector<Vec3f> colors;     // RGB in [0, 1], one per position, or empty
  std::vector<Vec3f> normals;    // unit vertex normals, one per position, or empty

  std::size_t vertex_count() const { return positions.size(); }
  std::size_t face_count() const { return faces.size(); }
  bool has_colors() const { return !colors.empty(); }
  bool has_normals() const { return !normals.empty(); }
};

}  // namespace fusion::mesh
