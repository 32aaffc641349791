#pragma once
// A triangle mesh as plain arrays: the form in which gpu/ hands meshes to mesh/ (marching cubes
// output, per-vertex fitting) and readers and writers exchange them. It may be broken in every way
// a real scan is; mesh/ checks and repairs it.

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace fusion::proto {

using Vec3f = std::array<float, 3>;
using Triangle = std::array<std::uint32_t, 3>;

struct MeshArrays {
  std::vector<Vec3f> positions;  // metres (or the file's units)
  std::vector<Triangle> faces;   // indices into positions; empty for a point cloud
  std::vector<Vec3f> colors;     // RGB in [0, 1], one per position, or empty
  std::vector<Vec3f> normals;    // unit vertex normals, one per position, or empty

  std::size_t vertex_count() const { return positions.size(); }
  std::size_t face_count() const { return faces.size(); }
  bool has_colors() const { return !colors.empty(); }
  bool has_normals() const { return !normals.empty(); }
};

}  // namespace fusion::proto
