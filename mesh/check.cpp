#include "mesh/check.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <unordered_map>

#include "mesh/topology.hpp"

namespace fusion::mesh {
namespace {

bool zero_area(const Arrays& m, const Triangle& f) {
  const Vec3f &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
  double u[3], v[3];
  for (int k = 0; k < 3; ++k) u[k] = double(b[k]) - a[k], v[k] = double(c[k]) - a[k];
  double x = u[1] * v[2] - u[2] * v[1], y = u[2] * v[0] - u[0] * v[2],
         z = u[0] * v[1] - u[1] * v[0];
  return x == 0 && y == 0 && z == 0;
}

struct PositionKey {
  std::uint32_t x, y, z;
  bool operator==(const PositionKey&) const = default;
};
struct PositionHash {
  std::size_t operator()(const PositionKey& k) const {
    std::uint64_t h = (std::uint64_t(k.x) << 32 | k.y) * 0x9E3779B97F4A7C15ull;
    h ^= (h >> 29) + k.z * 0xBF58476D1CE4E5B9ull;
    return static_cast<std::size_t>(h ^ (h >> 32));
  }
};

}  // namespace

std::vector<std::uint32_t> topology::weld_map(const std::vector<Vec3f>& positions) {
  std::unordered_map<PositionKey, std::uint32_t, PositionHash> first;
  first.reserve(positions.size());
  std::vector<std::uint32_t> map(positions.size());
  auto bits = [](float v) { return v == 0.0f ? 0u : std::bit_cast<std::uint32_t>(v); };
  for (std::uint32_t i = 0; i < positions.size(); ++i) {
    const Vec3f& p = positions[i];
    map[i] = first.try_emplace(PositionKey{bits(p[0]), bits(p[1]), bits(p[2])}, i).first->second;
  }
  return map;
}

CheckReport check(const Arrays& m) {
  CheckReport r;
  r.vertices = m.positions.size();
  r.faces = m.faces.size();

  auto weld = topology::weld_map(m.positions);
  for (std::size_t i = 0; i < weld.size(); ++i)
    if (weld[i] != i && r.duplicate_vertices++ == 0) r.first_duplicate_vertex = i;

  std::vector<std::uint8_t> referenced(m.positions.size(), 0);
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    const Triangle& t = m.faces[f];
    for (auto v : t) referenced[v] = 1;
    bool degenerate = t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || zero_area(m, t);
    if (degenerate && r.degenerate_faces++ == 0) r.first_degenerate_face = f;
  }
  for (std::size_t v = 0; v < referenced.size(); ++v)
    if (!referenced[v] && r.unreferenced_vertices++ == 0) r.first_unreferenced_vertex = v;

  // Duplicate faces: the same vertex set, whatever the order.
  std::vector<std::pair<Triangle, std::uint32_t>> sorted(m.faces.size());
  for (std::uint32_t f = 0; f < m.faces.size(); ++f) {
    Triangle t = m.faces[f];
    std::sort(t.begin(), t.end());
    sorted[f] = {t, f};
  }
  std::sort(sorted.begin(), sorted.end());
  std::optional<std::size_t> first_dup;
  for (std::size_t i = 1; i < sorted.size(); ++i)
    if (sorted[i].first == sorted[i - 1].first) {
      ++r.duplicate_faces;
      if (!first_dup || sorted[i].second < *first_dup) first_dup = sorted[i].second;
    }
  r.first_duplicate_face = first_dup;

  topology::Edges edges = topology::build_edges(m.faces);
  r.edges = edges.count();
  for (std::size_t g = 0; g < edges.count(); ++g) {
    const topology::HalfEdge* h = edges.begin(g);
    std::uint32_t n = edges.size(g);
    if (n == 1) ++r.boundary_edges;
    if (n > 2 && r.non_manifold_edges++ == 0) r.first_non_manifold_edge_face = h[0].face;
    if (n == 2 && h[0].forward == h[1].forward && r.inconsistent_edges++ == 0)
      r.first_inconsistent_edge_face = std::min(h[0].face, h[1].face);
  }

  // Fans: a vertex's face corners, joined across the two-face edges at that vertex. More than one
  // fan at a vertex (a bowtie, or sheets meeting at a non-manifold edge) is non-manifold.
  topology::UnionFind corners(m.faces.size() * 3);
  for (std::size_t g = 0; g < edges.count(); ++g) {
    if (edges.size(g) != 2) continue;
    const topology::HalfEdge* h = edges.begin(g);
    for (std::uint32_t v : {h[0].lo, h[0].hi})
      corners.unite(h[0].face * 3 + topology::corner_of(m.faces[h[0].face], v),
                    h[1].face * 3 + topology::corner_of(m.faces[h[1].face], v));
  }
  std::vector<std::uint32_t> fan_of(m.positions.size(), UINT32_MAX);
  std::vector<std::uint8_t> flagged(m.positions.size(), 0);
  for (std::uint32_t f = 0; f < m.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      std::uint32_t v = m.faces[f][k];
      if (m.faces[f][(k + 1) % 3] == v || m.faces[f][(k + 2) % 3] == v) continue;  // degenerate
      std::uint32_t root = corners.find(f * 3 + k);
      if (fan_of[v] == UINT32_MAX)
        fan_of[v] = root;
      else if (fan_of[v] != root && !flagged[v]) {
        flagged[v] = 1;
        if (r.non_manifold_vertices++ == 0 || v < *r.first_non_manifold_vertex)
          r.first_non_manifold_vertex = v;
      }
    }

  topology::Orientation o = topology::orient(m.faces.size(), edges);
  // Components through any shared edge, manifold or not.
  topology::UnionFind comp(m.faces.size());
  for (std::size_t g = 0; g < edges.count(); ++g)
    for (std::uint32_t k = 1; k < edges.size(g); ++k)
      comp.unite(edges.begin(g)[0].face, edges.begin(g)[k].face);
  for (std::uint32_t f = 0; f < m.faces.size(); ++f)
    if (comp.find(f) == f) ++r.components;
  r.non_orientable_components = o.non_orientable_components;
  return r;
}

std::vector<std::string> CheckReport::problems() const {
  std::vector<std::string> out;
  auto add = [&](std::size_t n, const char* what, const std::optional<std::size_t>& first,
                 const char* kind) {
    if (!n) return;
    std::string s = std::to_string(n) + " " + what;
    if (first) s += " (first: " + std::string(kind) + " " + std::to_string(*first) + ")";
    out.push_back(s);
  };
  add(degenerate_faces, "degenerate faces (repeated vertex or zero area)", first_degenerate_face,
      "face");
  add(duplicate_faces, "duplicate faces", first_duplicate_face, "face");
  add(duplicate_vertices, "duplicate vertices", first_duplicate_vertex, "vertex");
  add(non_manifold_edges, "non-manifold edges (more than two faces)", first_non_manifold_edge_face,
      "face");
  add(non_manifold_vertices, "non-manifold vertices", first_non_manifold_vertex, "vertex");
  add(inconsistent_edges, "edges with inconsistent orientation", first_inconsistent_edge_face,
      "face");
  add(non_orientable_components, "non-orientable components", std::nullopt, "");
  add(unreferenced_vertices, "unreferenced vertices", first_unreferenced_vertex, "vertex");
  return out;
}

nlohmann::json to_json(const CheckReport& r) {
  auto opt = [](const std::optional<std::size_t>& v) -> nlohmann::json {
    return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
  };
  return {{"vertices", r.vertices},
          {"faces", r.faces},
          {"edges", r.edges},
          {"boundary_edges", r.boundary_edges},
          {"components", r.components},
          {"manifold", r.manifold()},
          {"oriented", r.oriented()},
          {"closed", r.closed()},
          {"clean", r.clean()},
          {"degenerate_faces", r.degenerate_faces},
          {"duplicate_faces", r.duplicate_faces},
          {"duplicate_vertices", r.duplicate_vertices},
          {"unreferenced_vertices", r.unreferenced_vertices},
          {"non_manifold_edges", r.non_manifold_edges},
          {"non_manifold_vertices", r.non_manifold_vertices},
          {"inconsistent_edges", r.inconsistent_edges},
          {"non_orientable_components", r.non_orientable_components},
          {"first",
           {{"degenerate_face", opt(r.first_degenerate_face)},
            {"duplicate_face", opt(r.first_duplicate_face)},
            {"duplicate_vertex", opt(r.first_duplicate_vertex)},
            {"unreferenced_vertex", opt(r.first_unreferenced_vertex)},
            {"non_manifold_edge_face", opt(r.first_non_manifold_edge_face)},
            {"non_manifold_vertex", opt(r.first_non_manifold_vertex)},
            {"inconsistent_edge_face", opt(r.first_inconsistent_edge_face)}}},
          {"problems", r.problems()}};
}

}  // namespace fusion::mesh
