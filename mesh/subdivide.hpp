#pragma once
// Modified butterfly subdivision (Dyn-Levin-Gregory 8-point rule with the Zorin-Schroeder-Sweldens
// rules at extraordinary vertices and the 4-point rule on boundaries) of an oriented manifold
// triangle mesh, with vertex colours carried by the same stencils. Interpolating: every level
// keeps the vertices it is given and adds one vertex per edge; every face splits into four.
//
// Conventions (omega is SubdivisionOptions::omega, the thesis' tension parameter; every point
// below is computed in double from the float arrays and stored as float):
//   mid = (a1 + a2) / 2 for the edge (a1, a2).
// - Regular interior edge (neither endpoint is an interior vertex of valence != 6):
//     x = mid + omega (2 (b1 + b2) - (c1 + c2 + c3 + c4))
//   with wings b1, b2 (the third corners of the edge's two faces) and tails c1..c4 (the third
//   corners of the faces across the wings' four other edges). omega = 1/16 gives the classic
//   weights 1/2, 1/8, -1/16; omega = 0 the midpoint. A tail across a boundary edge (u, w) of the
//   wing triangle (u, w, a) is synthesised by the parallelogram reflection u + w - a (as OpenMesh's
//   ModifiedButterflyT does), so a wing triangle alone reproduces the midpoint.
// - Interior extraordinary endpoint v of valence K != 6 (the Zorin-Schroeder-Sweldens rule), with
//   q_0 the edge's other endpoint and q_1..q_{K-1} the rest of v's ring in order:
//     x_v = 3/4 v + sum_j s_j q_j,  s_j = butterfly_vertex_weights(K)[j]
//   (K = 3: 5/12, -1/12, -1/12; K = 4: 3/8, 0, -1/8, 0; K >= 5: (1/4 + cos(2 pi j/K)
//   + 1/2 cos(4 pi j/K)) / K). These are weights for omega = 1/16; for other omega the rule is
//   blended with the midpoint, x = mid + 16 omega (x_v - mid), so that omega = 0 is the midpoint
//   everywhere. Both endpoints extraordinary: x_v is the average of the two one-sided rules.
//   Boundary vertices are never extraordinary centres: an interior edge between a boundary vertex
//   and a regular one, or between two boundary vertices, takes the 8-point rule above; between a
//   boundary vertex and an interior extraordinary one, that one's rule alone. The sums over the
//   ring are evaluated as a discrete Fourier series (all three cases have the form
//   (1/4 + cos(2 pi j/K) + beta cos(4 pi j/K)) / K with beta = 0, 1/4, 1/2), so a vertex of any
//   valence costs O(K) in all, not O(K^2).
// - Boundary edge (one face), with p0 the boundary neighbour of a1 before it and p3 that of a2
//   after it along the boundary loop (the 4-point rule -omega, 1/2 + omega, 1/2 + omega, -omega;
//   9/16 at omega = 1/16):
//     x = mid + omega (a1 + a2 - p0 - p3)
//   A single triangle's edges use its third corner as both p0 and p3.
// Every rule is an affine combination (weights sum to 1), so a planar mesh stays on its plane.
//
// Output layout of one level: vertices 0..V-1 are the input's, bit for bit (colours too); vertex
// V + e is the new vertex of edge e. Face f = (v0, v1, v2) of the input becomes faces 4f..4f+3:
//   4f + k = (v_k, m_k, m_{k+2 mod 3}) for k = 0, 1, 2, and 4f + 3 = (m0, m1, m2),
// where m_k is the new vertex on the edge (v_k, v_{k+1 mod 3}); all keep f's orientation.
// New colours use the position's stencil weights and are clamped to [0, 1]. If the input has
// normals, the output's are recomputed (mesh::vertex_normals: area-weighted); otherwise it has
// none.
//
// The topology is a compact half-edge structure (half-edge 3f + k runs from v_k to v_{k+1} of face
// f) built in linear time from the face array and validated; later levels derive theirs from the
// previous one. Edge points, faces and the next level's topology are computed on up to 8 threads;
// the result does not depend on their number.

#include <cstddef>
#include <vector>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

struct SubdivisionOptions {
  int iterations = 1;       // levels of subdivision, >= 0; 0 returns the (checked) input as it is
  double omega = 1.0 / 16;  // tension, in [0, 1/8]; 1/16 is the classic butterfly, 0 the midpoint
  // Refuse (std::invalid_argument) an output of more faces than this. Peak memory is about 50
  // bytes per output face with colours and normals (measured: 97 MB above the input for 2M), so
  // the default 2^26 faces (33M vertices) needs about 3.5 GB. 2^31 faces is the hard limit.
  std::size_t max_output_faces = std::size_t(1) << 26;
};

struct SubdivisionReport {
  std::size_t vertices_before = 0, faces_before = 0, edges_before = 0;
  std::size_t vertices_after = 0, faces_after = 0;
  int iterations = 0;
  std::size_t extraordinary_vertices = 0;  // interior vertices of valence != 6, of the input
  std::size_t boundary_edges = 0;          // edges with one face, of the input
};

/// The modified butterfly subdivision of `mesh` (see above). The input must be an oriented
/// manifold triangle mesh, as mesh::manifold_mesh() + to_arrays() or mesh::repair() give; vertices
/// no face uses are kept and get nothing new. Throws std::invalid_argument naming the problem: bad
/// options (iterations < 0, omega not finite or outside [0, 1/8]); colours or normals that are not
/// one per vertex; a non-finite coordinate or colour; a face index out of range; a face repeating
/// a vertex; an edge of more than two faces; two faces running along an edge the same way; a
/// vertex whose faces form more than one fan; an interior vertex with only two faces; no faces
/// (with iterations > 0); an output over max_output_faces; a new vertex that does not fit a float.
Arrays butterfly_subdivide(const Arrays& mesh, const SubdivisionOptions& options = {},
                           SubdivisionReport* report = nullptr);

/// The Zorin-Schroeder-Sweldens weights s_0..s_{K-1} of an interior extraordinary vertex of valence
/// K >= 3 (s_0 on the edge's other endpoint; the centre's weight is 3/4 and they sum to 1/4).
/// Throws std::invalid_argument for K < 3.
std::vector<double> butterfly_vertex_weights(int valence);

}  // namespace fusion::mesh
