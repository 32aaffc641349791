#include "mesh/repair.hpp"

#include <algorithm>
#include <cmath>

#include "mesh/topology.hpp"
#include "mesh/vec3.hpp"

namespace fusion::mesh {
namespace {

using namespace vec;

// A patch of at most this many faces hanging from a non-manifold edge, not needed there to
// continue the surface, is dropped rather than split off as a separate component.
constexpr std::uint32_t kMaxDanglingFaces = 16;
// Passes of dropping dangling patches (each may uncover more; real scans settle in one or two).
constexpr int kDropPasses = 8;

bool zero_area(const std::vector<Vec3f>& p, const Triangle& f) {
  double u[3], v[3];
  for (int k = 0; k < 3; ++k)
    u[k] = double(p[f[1]][k]) - p[f[0]][k], v[k] = double(p[f[2]][k]) - p[f[0]][k];
  return u[1] * v[2] - u[2] * v[1] == 0 && u[2] * v[0] - u[0] * v[2] == 0 &&
         u[0] * v[1] - u[1] * v[0] == 0;
}

void flip(Triangle& t) {
  std::swap(t[1], t[2]);
}

// Copies vertex v's attributes to a new vertex and returns its index.
std::uint32_t clone_vertex(Arrays& m, std::uint32_t v) {
  m.positions.push_back(m.positions[v]);
  if (m.has_colors()) m.colors.push_back(m.colors[v]);
  if (m.has_normals()) m.normals.push_back(m.normals[v]);
  return static_cast<std::uint32_t>(m.positions.size() - 1);
}

// Joins the corners of the faces of half-edges a and b at both ends of their edge.
void join_across(const Arrays& m, topology::UnionFind& corners, const topology::HalfEdge& a,
                 const topology::HalfEdge& b) {
  for (std::uint32_t v : {a.lo, a.hi})
    corners.unite(a.face * 3 + topology::corner_of(m.faces[a.face], v),
                  b.face * 3 + topology::corner_of(m.faces[b.face], v));
}

// Gives every fan of every vertex its own vertex, where fans are joined across two-face edges not
// in `cut` and across the half-edge pairs in `joins` (indices into e.halfedges: the sheets chosen
// at non-manifold edges). Returns the number of vertex copies made.
std::size_t split_fans(Arrays& m, const topology::Edges& e, const std::vector<std::uint8_t>& cut,
                       const std::vector<std::pair<std::uint32_t, std::uint32_t>>& joins = {}) {
  topology::UnionFind corners(m.faces.size() * 3);
  for (std::size_t g = 0; g < e.count(); ++g) {
    if (e.size(g) != 2 || cut[g]) continue;
    join_across(m, corners, e.begin(g)[0], e.begin(g)[1]);
  }
  for (auto [a, b] : joins) join_across(m, corners, e.halfedges[a], e.halfedges[b]);
  const std::size_t nv = m.positions.size();
  std::vector<std::uint32_t> first_root(nv, UINT32_MAX);
  std::vector<std::pair<std::uint32_t, std::uint32_t>> extra;  // (root, new vertex), per vertex
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> copies;
  std::size_t made = 0;
  for (std::uint32_t f = 0; f < m.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t v = m.faces[f][k];
      if (v >= nv) continue;  // already a copy made in this pass
      std::uint32_t root = corners.find(f * 3 + k);
      if (first_root[v] == UINT32_MAX) first_root[v] = root;
      if (first_root[v] == root) continue;
      if (copies.empty()) copies.resize(nv);
      auto& list = copies[v];
      auto it = std::find_if(list.begin(), list.end(), [&](auto& p) { return p.first == root; });
      std::uint32_t nvtx;
      if (it != list.end()) {
        nvtx = it->second;
      } else {
        nvtx = clone_vertex(m, v);
        list.push_back({root, nvtx});
        ++made;
      }
      m.faces[f][k] = nvtx;
    }
  return made;
}

// Patches: faces joined through two-face edges, the sheets that non-manifold edges separate.
// patch[f] is face f's patch, size[p] its face count.
struct Patches {
  std::vector<std::uint32_t> patch, size;
};

Patches find_patches(std::size_t faces, const topology::Edges& e) {
  topology::UnionFind uf(faces);
  for (std::size_t g = 0; g < e.count(); ++g)
    if (e.size(g) == 2) uf.unite(e.begin(g)[0].face, e.begin(g)[1].face);
  Patches p;
  p.patch.resize(faces);
  p.size.assign(faces, 0);
  for (std::uint32_t f = 0; f < faces; ++f) ++p.size[p.patch[f] = uf.find(f)];
  return p;
}

// The unit direction from edge h into its face, across the edge (its "wing").
D3 wing(const Arrays& m, const topology::HalfEdge& h) {
  const Triangle& t = m.faces[h.face];
  const std::uint32_t w = t[0] != h.lo && t[0] != h.hi   ? t[0]
                          : t[1] != h.lo && t[1] != h.hi ? t[1]
                                                         : t[2];
  const D3 a = to_d(m.positions[h.lo]), b = to_d(m.positions[h.hi]);
  const D3 d = scale(sub(b, a), 1 / norm(sub(b, a)));  // not degenerate: welded, positive area
  D3 x = sub(to_d(m.positions[w]), a);
  x = sub(x, scale(d, dot(x, d)));
  const double n = norm(x);
  return n > 0 ? scale(x, 1 / n) : D3{0, 0, 0};
}

// The decisions at the non-manifold edges of one pass.
struct Plan {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> joins;  // half-edge pairs kept as sheets
  std::vector<std::uint8_t> drop_patch;                        // per patch
  bool drops = false;
};

// Plans non-manifold edge g (see step 3 in repair()). `singles` is scratch space.
void plan_edge(const Arrays& m, const topology::Edges& e, std::size_t g, const Patches& p,
               Plan& plan, std::vector<std::uint32_t>& singles) {
  const std::uint32_t first = e.start[g], end = e.start[g + 1];
  auto patch_of = [&](std::uint32_t i) { return p.patch[e.halfedges[i].face]; };
  singles.clear();
  bool sheet = false;
  for (std::uint32_t i = first; i < end; ++i) {
    std::uint32_t same = 0, other = 0;
    for (std::uint32_t j = first; j < end; ++j)
      if (patch_of(j) == patch_of(i)) ++same, other = j != i ? j : other;
    if (same == 2) {
      sheet = true;
      if (i < other) plan.joins.push_back({i, other});  // one sheet passing through the edge
    } else {
      singles.push_back(i);
    }
  }
  // Pairs the two singles (from index `from` on) whose faces continue each other best (wings
  // most nearly opposite) and moves them to the front; returns false when fewer than two remain.
  auto pair_best = [&](std::size_t from) {
    if (singles.size() < from + 2) return false;
    double best = 2;
    std::size_t bi = from, bj = from + 1;
    for (std::size_t i = from; i < singles.size(); ++i)
      for (std::size_t j = i + 1; j < singles.size(); ++j) {
        const double c = dot(wing(m, e.halfedges[singles[i]]), wing(m, e.halfedges[singles[j]]));
        if (c < best) best = c, bi = i, bj = j;
      }
    std::swap(singles[from], singles[bi]);
    std::swap(singles[from + 1], singles[bj]);  // bj > bi >= from: not moved above
    plan.joins.push_back({singles[from], singles[from + 1]});
    return true;
  };
  std::size_t kept = 0;
  if (!sheet && pair_best(0)) kept = 2;  // no sheet passes through: the best two singles are one
  // The other singles: small patches dangle from the surface and go; large ones are paired among
  // themselves where they can be, or else split off along the edge.
  std::size_t at = kept;
  for (std::size_t i = kept; i < singles.size(); ++i) {
    const std::uint32_t q = patch_of(singles[i]);
    if (p.size[q] <= kMaxDanglingFaces) {
      plan.drop_patch[q] = 1, plan.drops = true;
    } else {
      singles[at++] = singles[i];
    }
  }
  singles.resize(at);
  for (std::size_t from = kept; pair_best(from); from += 2) {
  }
}

// Resolves the non-manifold edges: drops dangling patches (repeatedly, since each drop changes
// the edges), then splits the remaining sheets apart where they are manifold on their own.
void resolve_non_manifold_edges(Arrays& m, RepairReport& r) {
  std::vector<std::uint32_t> singles;
  for (int pass = 0; pass < kDropPasses; ++pass) {
    const topology::Edges e = topology::build_edges(m.faces);
    const Patches p = find_patches(m.faces.size(), e);
    Plan plan;
    plan.drop_patch.assign(m.faces.size(), 0);
    std::vector<std::uint8_t> cut(e.count(), 0);
    for (std::size_t g = 0; g < e.count(); ++g)
      if (e.size(g) > 2) cut[g] = 1, plan_edge(m, e, g, p, plan, singles);
    if (plan.drops) {
      std::vector<Triangle> rest;
      rest.reserve(m.faces.size());
      for (std::size_t f = 0; f < m.faces.size(); ++f) {
        if (plan.drop_patch[p.patch[f]])
          ++r.dropped_dangling_faces;
        else
          rest.push_back(m.faces[f]);
      }
      m.faces = std::move(rest);
      continue;
    }
    if (!plan.joins.empty()) r.split_vertices += split_fans(m, e, cut, plan.joins);
    return;
  }
}

// Connected components (through shared edges, as check() counts them) and boundary edges.
void surface_stats(const std::vector<Triangle>& faces, std::size_t& components,
                   std::size_t& boundary_edges) {
  const topology::Edges e = topology::build_edges(faces);
  topology::UnionFind uf(faces.size());
  boundary_edges = 0;
  for (std::size_t g = 0; g < e.count(); ++g) {
    boundary_edges += e.size(g) == 1;
    for (std::uint32_t k = 1; k < e.size(g); ++k) uf.unite(e.begin(g)[0].face, e.begin(g)[k].face);
  }
  components = 0;
  for (std::uint32_t f = 0; f < faces.size(); ++f) components += uf.find(f) == f;
}

}  // namespace

Arrays repair(const Arrays& in, RepairReport* report, const RepairOptions& options) {
  RepairReport r;
  Arrays m = in;

  // 1. Weld bit-identical positions.
  auto weld = topology::weld_map(m.positions);
  for (std::size_t i = 0; i < weld.size(); ++i) r.welded_vertices += weld[i] != i;
  for (Triangle& t : m.faces)
    for (auto& v : t) v = weld[v];
  surface_stats(m.faces, r.components_before, r.boundary_edges_before);

  // 2. Drop degenerate faces, then duplicates (same vertex set; the first one stays).
  std::vector<Triangle> kept;
  kept.reserve(m.faces.size());
  for (const Triangle& t : m.faces) {
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || zero_area(m.positions, t))
      ++r.dropped_degenerate_faces;
    else
      kept.push_back(t);
  }
  std::vector<std::pair<Triangle, std::uint32_t>> sorted(kept.size());
  for (std::uint32_t f = 0; f < kept.size(); ++f) {
    Triangle t = kept[f];
    std::sort(t.begin(), t.end());
    sorted[f] = {t, f};
  }
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::uint8_t> drop(kept.size(), 0);
  for (std::size_t i = 1; i < sorted.size(); ++i)
    if (sorted[i].first == sorted[i - 1].first) drop[sorted[i].second] = 1;
  m.faces.clear();
  for (std::size_t f = 0; f < kept.size(); ++f) {
    if (drop[f])
      ++r.dropped_duplicate_faces;
    else
      m.faces.push_back(kept[f]);
  }

  // 3. Non-manifold edges, without shredding the surface. The faces at such an edge are grouped
  // by patch (faces joined through two-face edges). A patch with two faces there is a sheet
  // passing through the edge: kept whole. Where no sheet passes, the two faces that continue
  // each other best (most nearly opposite across the edge) are kept as one. Every other face
  // whose patch is small (kMaxDanglingFaces) dangles: its patch is dropped. Large ones are paired
  // the same way or split off. Then each vertex gets one copy per fan (a true manifold split).
  resolve_non_manifold_edges(m, r);

  // 4. Orient and split what is left. Edges with more than two faces, and edges where no
  // consistent orientation exists (Moebius-like), are cut; each fan of faces around a vertex
  // then gets its own vertex (this also separates bowties). A cut edge whose faces stay joined
  // around both ends survives a pass; a few passes settle it, and what is left (rare) loses its
  // extra faces.
  std::vector<std::uint8_t> flipped(m.faces.size(), 0);
  for (int pass = 0; pass < 4; ++pass) {
    topology::Edges e = topology::build_edges(m.faces);
    std::vector<std::uint8_t> cut(e.count(), 0);
    bool non_manifold = false;
    for (std::size_t g = 0; g < e.count(); ++g)
      if (e.size(g) > 2) cut[g] = 1, non_manifold = true;
    topology::Orientation o = topology::orient(m.faces.size(), e, &cut);
    for (std::size_t f = 0; f < m.faces.size(); ++f)
      if (o.flip[f]) flip(m.faces[f]), flipped[f] ^= 1;
    for (auto g : o.conflict_edges) cut[g] = 1;
    // Splitting also separates bowties: fans that meet at a vertex but share no edge.
    std::size_t made = split_fans(m, e, cut);
    r.split_vertices += made;
    if (made == 0 && !non_manifold && o.conflict_edges.empty()) break;
    if (pass == 3) {
      // Last resort: keep the first two faces of any edge that still has more.
      topology::Edges e2 = topology::build_edges(m.faces);
      std::vector<std::uint8_t> gone(m.faces.size(), 0);
      for (std::size_t g = 0; g < e2.count(); ++g)
        for (std::uint32_t k = 2; k < e2.size(g); ++k) gone[e2.begin(g)[k].face] = 1;
      std::vector<Triangle> rest;
      for (std::size_t f = 0; f < m.faces.size(); ++f) {
        if (gone[f])
          ++r.dropped_non_manifold_faces;
        else
          rest.push_back(m.faces[f]);
      }
      m.faces = std::move(rest);
      flipped.resize(m.faces.size());
    }
  }

  // 5. Closed components face outward (positive signed volume).
  if (options.outward) {
    topology::Edges e = topology::build_edges(m.faces);
    topology::Orientation o = topology::orient(m.faces.size(), e);
    std::vector<double> volume(o.components, 0.0);
    std::vector<std::uint8_t> open(o.components, 0);
    for (std::size_t g = 0; g < e.count(); ++g)
      if (e.size(g) == 1) open[o.component[e.begin(g)[0].face]] = 1;
    for (std::size_t f = 0; f < m.faces.size(); ++f) {
      const Vec3f &a = m.positions[m.faces[f][0]], &b = m.positions[m.faces[f][1]],
                  &c = m.positions[m.faces[f][2]];
      volume[o.component[f]] += (double(a[0]) * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
                                 double(a[1]) * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
                                 double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) /
                                6.0;
    }
    for (std::size_t f = 0; f < m.faces.size(); ++f)
      if (!open[o.component[f]] && volume[o.component[f]] < 0) flip(m.faces[f]), flipped[f] ^= 1;
  }
  for (auto f : flipped) r.flipped_faces += f;

  // 6. Drop unreferenced vertices, keeping order.
  std::vector<std::uint32_t> remap(m.positions.size(), UINT32_MAX);
  for (const Triangle& t : m.faces)
    for (auto v : t) remap[v] = 0;
  Arrays out;
  for (std::uint32_t v = 0; v < m.positions.size(); ++v) {
    if (remap[v] == UINT32_MAX) {
      // Welded-away duplicates are counted as welded, not as unreferenced.
      if (v >= weld.size() || weld[v] == v) ++r.removed_unreferenced_vertices;
      continue;
    }
    remap[v] = static_cast<std::uint32_t>(out.positions.size());
    out.positions.push_back(m.positions[v]);
    if (m.has_colors()) out.colors.push_back(m.colors[v]);
    if (m.has_normals()) out.normals.push_back(m.normals[v]);
  }
  out.faces = std::move(m.faces);
  for (Triangle& t : out.faces)
    for (auto& v : t) v = remap[v];
  surface_stats(out.faces, r.components_after, r.boundary_edges_after);
  if (report) *report = r;
  return out;
}

std::vector<std::string> RepairReport::changes() const {
  std::vector<std::string> out;
  auto add = [&](std::size_t n, const char* what) {
    if (n) out.push_back(std::string(what) + " " + std::to_string(n));
  };
  add(welded_vertices, "welded duplicate vertices:");
  add(dropped_degenerate_faces, "dropped degenerate faces:");
  add(dropped_duplicate_faces, "dropped duplicate faces:");
  add(flipped_faces, "flipped faces to a consistent orientation:");
  add(dropped_dangling_faces, "dropped faces of patches dangling from non-manifold edges:");
  add(split_vertices, "vertex copies added to split non-manifold edges and vertices:");
  add(dropped_non_manifold_faces, "dropped faces no split could fit:");
  add(removed_unreferenced_vertices, "removed unreferenced vertices:");
  if (changed())
    out.push_back("surface: components " + std::to_string(components_before) + " -> " +
                  std::to_string(components_after) + ", boundary edges " +
                  std::to_string(boundary_edges_before) + " -> " +
                  std::to_string(boundary_edges_after));
  return out;
}

nlohmann::json to_json(const RepairReport& r) {
  return {{"welded_vertices", r.welded_vertices},
          {"dropped_degenerate_faces", r.dropped_degenerate_faces},
          {"dropped_duplicate_faces", r.dropped_duplicate_faces},
          {"flipped_faces", r.flipped_faces},
          {"split_vertices", r.split_vertices},
          {"dropped_non_manifold_faces", r.dropped_non_manifold_faces},
          {"removed_unreferenced_vertices", r.removed_unreferenced_vertices},
          {"dropped_dangling_faces", r.dropped_dangling_faces},
          {"components_before", r.components_before},
          {"components_after", r.components_after},
          {"boundary_edges_before", r.boundary_edges_before},
          {"boundary_edges_after", r.boundary_edges_after},
          {"changes", r.changes()}};
}

}  // namespace fusion::mesh
