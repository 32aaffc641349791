#pragma once
// Repair of a triangle soup into a mesh that subdivision and fitting can use: weld duplicate
// vertices, drop degenerate and duplicate faces, resolve non-manifold edges keeping the surface
// whole (small patches dangling from them are dropped, sheets that merely touch are split
// apart; see repair.cpp step 3), orient consistently, split non-manifold vertices into their
// fans, drop unreferenced vertices, and turn closed components outward. Works on a copy; the
// report says what changed, and how many components and boundary edges the surface had before
// (after welding) and after.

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
  std::size_t dropped_dangling_faces = 0;  // faces of small patches hanging from non-manifold edges
  // Connected components (through shared edges) and boundary edges (one face) of the welded
  // input and of the result: what repair cost the surface.
  std::size_t components_before = 0, components_after = 0;
  std::size_t boundary_edges_before = 0, boundary_edges_after = 0;
  bool changed() const {
    return welded_vertices || dropped_degenerate_faces || dropped_duplicate_faces ||
           flipped_faces || split_vertices || dropped_non_manifold_faces ||
           removed_unreferenced_vertices || dropped_dangling_faces;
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
