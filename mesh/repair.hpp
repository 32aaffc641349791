#pragma once
// Repair of a triangle soup into a mesh that subdivision and fitting can use: weld duplicate
// vertices, drop degenerate and duplicate faces, orient consistently, split non-manifold edges
// and vertices into separate sheets, drop unreferenced vertices, and turn closed components
// outward. Works on a copy; the report says what changed.

#include <cstddef>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

struct RepairReport {
  std::size_t welded_vertices = 0;
  std::size_t dropped_degenerate_faces = 0;
  std::size_t dropped_duplicate_faces = 0;
  std::size_t flipped_faces = 0;
  std::size_t split_vertices = 0;              // vertex copies added to separate non-manifold fans
  std::size_t dropped_non_manifold_faces = 0;  // faces no split could fit (rare)
  std::size_t removed_unreferenced_vertices = 0;
  bool changed() const {
    return welded_vertices || dropped_degenerate_faces || dropped_duplicate_faces ||
           flipped_faces || split_vertices || dropped_non_manifold_faces ||
           removed_unreferenced_vertices;
  }
  /// One line per change, e.g. "welded 12 duplicate vertices".
  std::vector<std::string> changes() const;
};

struct RepairOptions {
  /// Turn closed components with negative signed volume inside out. Right for meshes whose
  /// orientation means nothing; wrong where it does (marching-cubes output faces the observed
  /// free space, and a closed cavity must keep facing into itself).
  bool outward = true;
};

/// A repaired copy of `mesh`: check(result).clean() holds. Colours and normals follow their
/// vertices (split copies keep them).
Arrays repair(const Arrays& mesh, RepairReport* report = nullptr,
              const RepairOptions& options = {});

nlohmann::json to_json(const RepairReport& report);

}  // namespace fusion::mesh
