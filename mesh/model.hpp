#pragma once
// The mesh model for topological work: an OpenMesh triangle mesh with per-vertex colours and
// normals and per-face normals, and conversion from/to plain arrays so gpu/ never sees OpenMesh.

#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>

#include <string>

#include "mesh/arrays.hpp"
#include "mesh/check.hpp"
#include "mesh/repair.hpp"

namespace fusion::mesh {

struct MeshTraits : public OpenMesh::DefaultTraits {
  using Point = OpenMesh::Vec3f;
  using Normal = OpenMesh::Vec3f;
  using Color = OpenMesh::Vec3f;  // RGB in [0, 1]
  VertexAttributes(OpenMesh::Attributes::Normal | OpenMesh::Attributes::Color);
  FaceAttributes(OpenMesh::Attributes::Normal);
};

using TriMesh = OpenMesh::TriMesh_ArrayKernelT<MeshTraits>;

/// Builds an OpenMesh mesh from a clean (manifold, oriented) soup; throws std::invalid_argument
/// naming the first face that does not fit otherwise. Normals are taken from the arrays or
/// computed; `has_colors` on the result is arrays.has_colors().
TriMesh to_openmesh(const Arrays& arrays);

/// The arrays of an OpenMesh mesh (vertex order kept; deleted elements skipped).
Arrays to_arrays(const TriMesh& mesh, bool with_colors = true, bool with_normals = true);

/// What an operation that needs a manifold does with its input: the repaired mesh and what the
/// repair changed. With `strict`, a mesh that is not clean is refused (std::invalid_argument
/// listing its problems) instead of repaired.
struct ManifoldInput {
  TriMesh mesh;
  CheckReport before;
  RepairReport repair;
};
ManifoldInput manifold_mesh(const Arrays& arrays, bool strict);

}  // namespace fusion::mesh
