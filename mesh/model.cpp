#include "mesh/model.hpp"

#include <OpenMesh/Core/System/omstream.hh>

#include <stdexcept>
#include <vector>

namespace fusion::mesh {

TriMesh to_openmesh(const Arrays& a) {
  TriMesh m;
  m.reserve(a.positions.size(), a.faces.size() * 3 / 2, a.faces.size());
  std::vector<TriMesh::VertexHandle> vh(a.positions.size());
  for (std::size_t i = 0; i < a.positions.size(); ++i) {
    const Vec3f& p = a.positions[i];
    vh[i] = m.add_vertex(TriMesh::Point(p[0], p[1], p[2]));
    if (a.has_colors())
      m.set_color(vh[i], TriMesh::Color(a.colors[i][0], a.colors[i][1], a.colors[i][2]));
  }
  // add_face reports refusals on omerr; fusiond reports them as exceptions instead.
  struct Quiet {
    Quiet() { omerr().disable(); }
    ~Quiet() { omerr().enable(); }
  } quiet;
  for (std::size_t f = 0; f < a.faces.size(); ++f) {
    const Triangle& t = a.faces[f];
    if (t[0] >= vh.size() || t[1] >= vh.size() || t[2] >= vh.size())
      throw std::invalid_argument("face " + std::to_string(f) + " refers to a missing vertex");
    // add_face refuses (and logs to omerr) faces that would make the mesh non-manifold; check()
    // and repair() exist so that this never happens on their output.
    if (!m.add_face(vh[t[0]], vh[t[1]], vh[t[2]]).is_valid())
      throw std::invalid_argument("face " + std::to_string(f) +
                                  " makes the mesh non-manifold or flips its orientation; "
                                  "repair the mesh first");
  }
  m.update_face_normals();
  if (a.has_normals()) {
    for (std::size_t i = 0; i < a.normals.size(); ++i)
      m.set_normal(vh[i], TriMesh::Normal(a.normals[i][0], a.normals[i][1], a.normals[i][2]));
  } else {
    m.update_vertex_normals();
  }
  return m;
}

Arrays to_arrays(const TriMesh& m, bool with_colors, bool with_normals) {
  Arrays a;
  std::vector<std::uint32_t> index(m.n_vertices(), UINT32_MAX);
  for (auto v : m.vertices()) {
    if (m.has_vertex_status() && m.status(v).deleted()) continue;
    index[v.idx()] = static_cast<std::uint32_t>(a.positions.size());
    const auto& p = m.point(v);
    a.positions.push_back({p[0], p[1], p[2]});
    if (with_colors) {
      const auto& c = m.color(v);
      a.colors.push_back({c[0], c[1], c[2]});
    }
    if (with_normals) {
      const auto& n = m.normal(v);
      a.normals.push_back({n[0], n[1], n[2]});
    }
  }
  a.faces.reserve(m.n_faces());
  for (auto f : m.faces()) {
    if (m.has_face_status() && m.status(f).deleted()) continue;
    Triangle t;
    int k = 0;
    for (auto v : m.fv_range(f)) t[k++] = index[v.idx()];
    a.faces.push_back(t);
  }
  return a;
}

ManifoldInput manifold_mesh(const Arrays& arrays, bool strict) {
  if (arrays.faces.empty())
    throw std::invalid_argument(
        "the mesh has no faces (a point cloud, such as KinectFusion's point export); this "
        "operation needs a triangle mesh");
  ManifoldInput in;
  in.before = check(arrays);
  if (in.before.clean() && in.before.unreferenced_vertices == 0) {
    in.mesh = to_openmesh(arrays);
    return in;
  }
  if (strict) {
    std::string msg = "the mesh needs repair (--strict refuses it):";
    for (const auto& p : in.before.problems()) msg += "\n  " + p;
    throw std::invalid_argument(msg);
  }
  Arrays fixed = repair(arrays, &in.repair);
  in.mesh = to_openmesh(fixed);
  return in;
}

}  // namespace fusion::mesh
