#pragma once
// Quality metrics of reconstructed meshes: surface-to-surface distances (through a BVH
// nearest-triangle index), vertex and face normals and their error against a reference, triangle
// shape (interior angle) statistics and HSI intensity histograms of vertex colours.
//
// Every function validates what it reads and throws std::invalid_argument naming the function,
// the argument and the offending face or vertex: indices out of range, non-finite coordinates of
// the vertices it uses, missing faces or colours. Geometry is computed in double.
//
// "Degenerate" below means a triangle with a repeated vertex index or with (numerically) zero
// area: twice its area is at most 1e-12 times its longest edge squared, i.e. its height over that
// edge is below 1e-12 of the edge (zero-length edges, coincident and collinear vertices).

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

// Nearest-surface queries against one triangle mesh: a bounding volume hierarchy over the
// triangles' boxes, built top-down with a binned surface-area-heuristic split (median split where
// the centroids coincide or the tree gets deep) into leaves of at most 4 triangles, traversed
// iteratively nearest child first and pruned by box distance. The closest point on a triangle is
// the exact Voronoi-region solution; triangles flatter than 1e-6 (height over longest edge),
// degenerate ones included, are measured as their three edges, which is off by at most that
// height. The index copies the geometry, so the mesh may change or go away afterwards; nearest()
// is const and may be called from several threads at once.
class TriangleIndex {
 public:
  struct Hit {
    double distance = 0;            // from the query to `point`
    std::uint32_t face = 0;         // index into the mesh's faces of the nearest triangle
    std::array<double, 3> point{};  // the closest point on that triangle
  };

  // Indexes `mesh`'s faces (its vertices that no face uses are ignored). Throws
  // std::invalid_argument when the mesh has no faces, a face's vertex index is out of range or a
  // face uses a vertex with a non-finite coordinate.
  explicit TriangleIndex(const Arrays& mesh);

  // The point of the surface closest to `p`. Where several triangles are equally close, the one
  // the traversal meets first wins (deterministic). Throws std::invalid_argument when `p` is not
  // finite.
  Hit nearest(const std::array<double, 3>& p) const;

  std::size_t face_count() const { return tris_.size(); }

 private:
  // 32 bytes; siblings are adjacent (an even index and the next), so visiting a node's children
  // touches one or two cache lines. Float bounds are exact: they are minima and maxima of the
  // mesh's float coordinates.
  struct alignas(32) Node {
    std::array<float, 3> lo, hi;  // bounds of everything below
    std::uint32_t first;          // leaf: first entry of tris_; inner: left child (right: +1)
    std::uint32_t count;          // leaf: number of triangles; inner: 0
  };
  struct Tri {
    std::array<float, 9> abc;  // the corners, as the mesh has them
    std::uint32_t face;
    std::uint32_t flat;  // nonzero: measured as its three edges
  };

  std::vector<Node> nodes_;
  std::vector<Tri> tris_;  // in leaf order
};

// Distances from sample points to a surface. rms = sqrt(mean of squared distances).
struct DistanceStats {
  double rms = 0, mean = 0, max = 0;
  std::size_t samples = 0;
};

// Both directions of a vertex-to-surface comparison of two meshes.
struct SurfaceDistance {
  DistanceStats a_to_b, b_to_a;
  // max(a_to_b.max, b_to_a.max): the symmetric Hausdorff distance as sampled at the vertices, or
  // the one-sided one where a direction was not measured.
  double hausdorff() const;
};

// Distances from every vertex of `a` (faces used or not) to the surface of `b` and from every
// vertex of `b` to the surface of `a`. A side without faces (a point cloud) can be a source but not
// a target: the direction towards it is left at samples = 0. Throws std::invalid_argument when
// neither has faces, on bad faces and on non-finite vertices. Queries run on up to 8 threads; the
// result does not depend on their number.
SurfaceDistance surface_distance(const Arrays& a, const Arrays& b);

// Distances from `points` to `target`'s surface; samples = 0 (all zero) for no points. Throws
// std::invalid_argument naming the first non-finite point. Up to 8 threads, deterministic.
DistanceStats distance_to_surface(const std::vector<std::array<float, 3>>& points,
                                  const TriangleIndex& target);

// Unit vertex normals, the sum of the adjacent faces' cross products (area-weighted, following
// each face's winding); {0,0,0} for vertices without non-degenerate faces or whose sum vanishes.
std::vector<std::array<float, 3>> vertex_normals(const Arrays& m);

// Unit face normals following the winding (right-hand rule); {0,0,0} for degenerate faces.
std::vector<std::array<float, 3>> face_normals(const Arrays& m);

// Angles, in degrees, between vertex normals and the reference surface's normals.
struct NormalError {
  double mean_deg = 0, rms_deg = 0, max_deg = 0, p95_deg = 0;  // p95: nearest rank, as p5 below
  std::size_t samples = 0;
};

// For each vertex of `mesh`, the angle between its normal (mesh.normals if present, else
// vertex_normals(mesh)) and the face normal of the nearest triangle of `reference`. Vertices with
// a zero or non-finite normal, or whose nearest reference triangle is degenerate, are skipped. With
// `ignore_orientation` each angle a becomes min(a, 180 - a). Throws std::invalid_argument when
// `reference` has no faces, mesh.normals is neither empty nor one per vertex, and on bad faces or
// non-finite vertices.
NormalError normal_error(const Arrays& mesh, const Arrays& reference,
                         bool ignore_orientation = false);

// For each non-degenerate face of `mesh`, the angle between its normal and the face normal of the
// reference triangle nearest its centroid; faces whose nearest reference triangle is degenerate are
// skipped; samples = 0 for a mesh without faces. Throws as normal_error() and when `mesh` has bad
// faces.
NormalError face_normal_error(const Arrays& mesh, const Arrays& reference,
                              bool ignore_orientation = false);

// Interior angles of a mesh's triangles, in degrees, over its non-degenerate triangles.
struct AngleStats {
  double min_deg = 0, max_deg = 0;  // smallest and largest interior angle of any triangle
  double mean_min_deg = 0;          // mean over triangles of each one's smallest angle
  double p5_min_deg = 0;            // 5th percentile of those, nearest rank: the ceil(0.05 n)-th
                                    // smallest of the n per-triangle minimum angles
  // Per-triangle minimum angles in 5-degree bins [0,5), [5,10), ..., [55,60]; 60 goes into the
  // last bin, and an angle within 1e-9 degrees below a bin edge goes above it (so that an exact
  // 45 computed as 44.999999999999993 lands in [45,50)).
  std::array<std::size_t, 12> min_angle_histogram{};
  std::size_t degenerate = 0;  // degenerate faces, excluded from everything else
  std::size_t triangles = 0;   // non-degenerate faces measured (the histogram's total)
};

// Angle statistics of `m`'s faces; all zero for a mesh without non-degenerate faces. Throws
// std::invalid_argument on bad faces.
AngleStats angle_stats(const Arrays& m);

// The intensity bin of one colour: clamp(round(255 I), 0, 255) with I = (R + G + B) / 3 computed
// in double (halves round up: 0.5 -> 128). The binning of the histograms below and of
// mesh/equalize.hpp.
int intensity_bin(const Vec3f& rgb);

// Each vertex's one-third share of the areas of the faces using it (0 for a vertex no face uses),
// so that the shares sum to the mesh's total area; degenerate faces add 0. Throws
// std::invalid_argument on a face with an out-of-range index or a non-finite vertex.
std::vector<double> vertex_areas(const Arrays& m);

// Histogram of the HSI intensity I = (R + G + B) / 3 of the vertex colours, one count per vertex,
// bin = clamp(round(255 I), 0, 255) (halves round up: 0.5 -> 128). Throws std::invalid_argument
// when the mesh has no colours, not one per vertex, or a non-finite one.
std::array<std::uint64_t, 256> intensity_histogram(const Arrays& m);

// The same histogram with each vertex weighted by vertex_areas(), so that the weights sum to the
// mesh's total area (all zero without faces). Throws as
// intensity_histogram() and on bad faces.
std::array<double, 256> intensity_histogram_weighted(const Arrays& m);

}  // namespace fusion::mesh
