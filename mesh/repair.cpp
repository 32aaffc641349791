#include "mesh/repair.hpp"

#include <algorithm>
#include <cmath>

#include "mesh/topology.hpp"

namespace fusion::mesh {
namespace {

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

// Gives every fan of every vertex its own vertex, where fans are joined only across two-face
// edges not in `cut`. Returns the number of vertex copies made.
std::size_t split_fans(Arrays& m, const topology::Edges& e, const std::vector<std::uint8_t>& cut) {
  topology::UnionFind corners(m.faces.size() * 3);
  for (std::size_t g = 0; g < e.count(); ++g) {
    if (e.size(g) != 2 || cut[g]) continue;
    const topology::HalfEdge* h = e.begin(g);
    for (std::uint32_t v : {h[0].lo, h[0].hi})
      corners.unite(h[0].face * 3 + topology::corner_of(m.faces[h[0].face], v),
                    h[1].face * 3 + topology::corner_of(m.faces[h[1].face], v));
  }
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

}  // namespace

Arrays repair(const Arrays& in, RepairReport* report, const RepairOptions& options) {
  RepairReport r;
  Arrays m = in;

  // 1. Weld bit-identical positions.
  auto weld = topology::weld_map(m.positions);
  for (std::size_t i = 0; i < weld.size(); ++i) r.welded_vertices += weld[i] != i;
  for (Triangle& t : m.faces)
    for (auto& v : t) v = weld[v];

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

  // 3. Orient and split. Edges with more than two faces, and edges where no consistent
  // orientation exists (Moebius-like), are cut; each fan of faces around a vertex then gets its
  // own vertex. A cut edge whose faces stay joined around both ends survives a pass; a few passes
  // settle it, and what is left (rare) loses its extra faces.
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

  // 4. Closed components face outward (positive signed volume).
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

  // 5. Drop unreferenced vertices, keeping order.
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
  add(split_vertices, "vertex copies added to split non-manifold edges and vertices:");
  add(dropped_non_manifold_faces, "dropped faces no split could fit:");
  add(removed_unreferenced_vertices, "removed unreferenced vertices:");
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
          {"changes", r.changes()}};
}

}  // namespace fusion::mesh
