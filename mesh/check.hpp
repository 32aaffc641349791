#pragma once
// Checks a triangle soup for everything that breaks topological algorithms or viewers, without
// changing it. OpenMesh's importer hides most of this (it duplicates vertices of faces that do
// not fit and drops faces with repeated vertices, logging only to omerr), so every load runs
// these checks itself. Fatal problems (NaN, indices out of range) are io's validate(); here is
// what real scans carry and repair() can fix.

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

struct CheckReport {
  std::size_t vertices = 0, faces = 0, edges = 0;
  std::size_t degenerate_faces = 0;    // a vertex repeated, or zero area
  std::size_t duplicate_faces = 0;     // same three vertices as an earlier face
  std::size_t duplicate_vertices = 0;  // same position as an earlier vertex
  std::size_t unreferenced_vertices = 0;
  std::size_t boundary_edges = 0;         // edges with one face
  std::size_t non_manifold_edges = 0;     // edges with more than two faces
  std::size_t non_manifold_vertices = 0;  // vertices whose faces form more than one fan
  std::size_t inconsistent_edges = 0;     // two faces run along the edge the same way
  std::size_t components = 0;             // connected through shared edges
  std::size_t non_orientable_components = 0;

  // The first offender of each kind (face or vertex index), for messages.
  std::optional<std::size_t> first_degenerate_face, first_duplicate_face, first_duplicate_vertex,
      first_unreferenced_vertex, first_non_manifold_edge_face, first_non_manifold_vertex,
      first_inconsistent_edge_face;

  bool manifold() const { return non_manifold_edges == 0 && non_manifold_vertices == 0; }
  bool oriented() const { return inconsistent_edges == 0; }
  bool closed() const { return boundary_edges == 0 && faces > 0; }
  /// Manifold, consistently oriented, no degenerate or duplicate faces: safe for subdivision and
  /// fitting as it is.
  bool clean() const {
    return manifold() && oriented() && degenerate_faces == 0 && duplicate_faces == 0 &&
           non_orientable_components == 0;
  }
  /// One line per problem found, each naming the count and the first offender.
  std::vector<std::string> problems() const;
};

CheckReport check(const Arrays& mesh);

nlohmann::json to_json(const CheckReport& report);

}  // namespace fusion::mesh
