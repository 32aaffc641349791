#pragma once
// Edge adjacency of a triangle soup, built by sorting half-edges (cache-friendly for millions of
// faces), and a union-find: the shared machinery of check() and repair().

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <vector>

#include "mesh/arrays.hpp"

namespace fusion::mesh::topology {

struct HalfEdge {
  std::uint32_t lo, hi;  // endpoints, lo < hi
  std::uint32_t face;
  bool forward;  // the face runs lo -> hi along this edge
};

/// Half-edges grouped by undirected edge: group g is halfedges[start[g] .. start[g + 1]).
/// Edges of degenerate faces that repeat a vertex are left out.
struct Edges {
  std::vector<HalfEdge> halfedges;
  std::vector<std::uint32_t> start;
  std::size_t count() const { return start.empty() ? 0 : start.size() - 1; }
  std::uint32_t size(std::size_t g) const { return start[g + 1] - start[g]; }
  const HalfEdge* begin(std::size_t g) const { return halfedges.data() + start[g]; }
};

inline Edges build_edges(const std::vector<Triangle>& faces) {
  Edges e;
  e.halfedges.reserve(faces.size() * 3);
  for (std::uint32_t f = 0; f < faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t a = faces[f][k], b = faces[f][(k + 1) % 3];
      if (a == b) continue;
      e.halfedges.push_back({std::min(a, b), std::max(a, b), f, a < b});
    }
  std::sort(e.halfedges.begin(), e.halfedges.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.lo != y.lo ? x.lo < y.lo : x.hi != y.hi ? x.hi < y.hi : x.face < y.face;
  });
  for (std::uint32_t i = 0; i < e.halfedges.size(); ++i)
    if (i == 0 || e.halfedges[i].lo != e.halfedges[i - 1].lo ||
        e.halfedges[i].hi != e.halfedges[i - 1].hi)
      e.start.push_back(i);
  e.start.push_back(static_cast<std::uint32_t>(e.halfedges.size()));
  if (e.halfedges.empty()) e.start.clear();
  return e;
}

/// For each vertex, the first vertex with a bit-identical position (+0 and -0 are one).
std::vector<std::uint32_t> weld_map(const std::vector<Vec3f>& positions);

class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0u); }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a), b = find(b);
    if (a != b) parent_[std::max(a, b)] = std::min(a, b);
  }

 private:
  std::vector<std::uint32_t> parent_;
};

/// Index of vertex v's corner within face f (0..2); f must contain v.
inline int corner_of(const Triangle& f, std::uint32_t v) {
  return f[0] == v ? 0 : f[1] == v ? 1 : 2;
}

/// A consistent orientation found by walking faces across edges with exactly two faces (and not
/// in `cut`, when given).
struct Orientation {
  std::vector<std::uint8_t> flip;             // per face: 1 = reverse it
  std::vector<std::uint32_t> conflict_edges;  // edge groups where no consistent choice exists
  std::vector<std::uint32_t> component;       // per face, its component (through such edges)
  std::size_t components = 0;
  std::size_t non_orientable_components = 0;
};

inline Orientation orient(std::size_t face_count, const Edges& e,
                          const std::vector<std::uint8_t>* cut = nullptr) {
  // Face adjacency (CSR) over two-face edges: neighbour face and edge group.
  std::vector<std::uint32_t> degree(face_count + 1, 0);
  auto usable = [&](std::size_t g) {
    return e.size(g) == 2 && e.begin(g)[0].face != e.begin(g)[1].face && !(cut && (*cut)[g]);
  };
  for (std::size_t g = 0; g < e.count(); ++g)
    if (usable(g)) ++degree[e.begin(g)[0].face + 1], ++degree[e.begin(g)[1].face + 1];
  for (std::size_t f = 0; f < face_count; ++f) degree[f + 1] += degree[f];
  std::vector<std::uint32_t> fill(degree.begin(), degree.end() - 1);
  std::vector<std::uint32_t> adj_edge(degree[face_count]);
  for (std::uint32_t g = 0; g < e.count(); ++g)
    if (usable(g))
      adj_edge[fill[e.begin(g)[0].face]++] = g, adj_edge[fill[e.begin(g)[1].face]++] = g;

  Orientation o;
  o.flip.assign(face_count, 0);
  o.component.assign(face_count, UINT32_MAX);
  std::vector<std::uint32_t> stack;
  for (std::uint32_t seed = 0; seed < face_count; ++seed) {
    if (o.component[seed] != UINT32_MAX) continue;
    const auto comp = static_cast<std::uint32_t>(o.components++);
    bool conflict = false;
    o.component[seed] = comp;
    stack.push_back(seed);
    while (!stack.empty()) {
      std::uint32_t f = stack.back();
      stack.pop_back();
      for (std::uint32_t k = degree[f]; k < degree[f + 1]; ++k) {
        std::uint32_t g = adj_edge[k];
        const HalfEdge* h = e.begin(g);
        const HalfEdge& mine = h[0].face == f ? h[0] : h[1];
        const HalfEdge& other = h[0].face == f ? h[1] : h[0];
        // Consistent when, after flips, the two faces run along the edge in opposite directions.
        std::uint8_t want = static_cast<std::uint8_t>((mine.forward ^ o.flip[f]) == other.forward);
        if (o.component[other.face] == UINT32_MAX) {
          o.component[other.face] = comp;
          o.flip[other.face] = want;
          stack.push_back(other.face);
        } else if (o.flip[other.face] != want && f < other.face) {
          o.conflict_edges.push_back(g);
          conflict = true;
        }
      }
    }
    if (conflict) ++o.non_orientable_components;
  }
  return o;
}

}  // namespace fusion::mesh::topology
