// Wavefront OBJ: v x y z [w] or v x y z r g b (the common colour extension), vn, f with v, v/vt,
// v//vn or v/vt/vn corners and negative (relative) indices; polygons triangulated, faces with
// fewer than 3 corners skipped with a warning (as PLY and OFF do); a line ending in '\' goes on
// on the next; groups, materials, texture coordinates, lines and points ignored.

#include <vector>

#include "mesh/io_detail.hpp"

namespace fusion::mesh::detail {

ReadResult read_obj(std::string_view data, const std::string& name) {
  Lines lines(data, name);
  ReadResult out;
  out.format = Format::Obj;
  Arrays& m = out.mesh;
  std::vector<Vec3f> colours, vn;
  std::vector<std::int64_t> normal_of;  // vn index per vertex, -1 unset
  std::size_t coloured = 0, too_small = 0, triangulated = 0, skipped_elements = 0;
  std::vector<std::uint32_t> poly;
  std::string joined;  // a statement continued over several lines
  std::string_view line, kw, tok;
  while (lines.next(line)) {
    if (!line.empty() && line.back() == '\\') {
      joined.clear();
      bool more = true;
      while (more) {
        more = !line.empty() && line.back() == '\\';
        joined.append(line.substr(0, line.size() - (more ? 1 : 0)));
        joined += ' ';
        if (more && !lines.next(line)) break;
      }
      line = joined;
    }
    Tokens t(line);
    if (!t.next(kw) || kw.front() == '#') continue;
    if (kw == "v") {
      double v[7];
      int n = 0;
      while (n < 7 && t.next(tok)) {
        if (!parse(tok, v[n]))
          lines.fail("vertex " + std::to_string(m.positions.size()) + ": " + quote(tok) +
                     " is not a number");
        ++n;
      }
      if (n < 3)
        lines.fail("vertex " + std::to_string(m.positions.size()) +
                   " has fewer than 3 coordinates");
      m.positions.push_back({float(v[0]), float(v[1]), float(v[2])});
      if (n >= 6) {
        colours.push_back({float(v[3]), float(v[4]), float(v[5])});
        ++coloured;
      } else {
        colours.push_back({0, 0, 0});
      }
    } else if (kw == "vn") {
      double v[3];
      for (double& x : v)
        if (!t.next(tok) || !parse(tok, x)) lines.fail("vn needs three numbers");
      vn.push_back({float(v[0]), float(v[1]), float(v[2])});
    } else if (kw == "f") {
      poly.clear();
      while (t.next(tok)) {
        std::string_view vi = tok.substr(0, tok.find('/'));
        std::int64_t idx;
        if (!parse(vi, idx) || idx == 0)
          lines.fail("face corner " + quote(tok) + " has no valid vertex index");
        std::int64_t abs_idx = idx > 0 ? idx - 1 : std::int64_t(m.positions.size()) + idx;
        if (abs_idx < 0 || abs_idx > 4294967295ll)
          lines.fail("face corner " + quote(tok) + " refers before the first vertex");
        poly.push_back(std::uint32_t(abs_idx));
        auto s2 = tok.rfind('/');
        if (s2 != std::string_view::npos && tok.find('/') != s2) {  // v/vt/vn or v//vn
          std::int64_t ni;
          if (parse(tok.substr(s2 + 1), ni) && ni != 0) {
            std::int64_t an = ni > 0 ? ni - 1 : std::int64_t(vn.size()) + ni;
            if (normal_of.size() < m.positions.size()) normal_of.resize(m.positions.size(), -1);
            if (abs_idx < std::int64_t(normal_of.size()) && an >= 0) normal_of[abs_idx] = an;
          }
        }
      }
      if (poly.size() < 3) {
        ++too_small;
        continue;
      }
      if (poly.size() > 3) ++triangulated;
      add_polygon(m, poly.data(), poly.size());
    } else if (kw == "l" || kw == "p") {
      ++skipped_elements;
    }
    // vt, o, g, s, usemtl, mtllib and anything else carry nothing fusiond keeps.
  }
  if (coloured == m.positions.size() && coloured > 0) {
    m.colors = std::move(colours);
  } else if (coloured > 0) {
    out.warnings.push_back(std::to_string(coloured) + " of " + std::to_string(m.positions.size()) +
                           " vertices have colours; colours dropped");
  }
  if (!vn.empty() && !normal_of.empty()) {
    normal_of.resize(m.positions.size(), -1);
    bool all = true;
    for (auto n : normal_of) all = all && n >= 0 && n < std::int64_t(vn.size());
    if (all) {
      m.normals.resize(m.positions.size());
      for (std::size_t i = 0; i < m.positions.size(); ++i) m.normals[i] = vn[normal_of[i]];
    }
  }
  polygon_warnings(out, too_small, triangulated);
  if (skipped_elements)
    out.warnings.push_back(std::to_string(skipped_elements) + " line/point elements skipped");
  return out;
}

std::string write_obj(const Arrays& m, const WriteOptions& o) {
  const bool colours = o.colors && m.has_colors();
  const bool normals = o.normals && m.has_normals();
  std::string out;
  out.reserve(64 + m.positions.size() * (colours ? 60 : 36) + m.faces.size() * 30);
  out += "# written by fusiond\n";
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    out += 'v';
    for (int c = 0; c < 3; ++c) out += ' ', append_number(out, m.positions[i][c]);
    if (colours)
      for (int c = 0; c < 3; ++c) out += ' ', append_number(out, m.colors[i][c]);
    out += '\n';
  }
  if (normals)
    for (const Vec3f& n : m.normals) {
      out += "vn";
      for (int c = 0; c < 3; ++c) out += ' ', append_number(out, n[c]);
      out += '\n';
    }
  for (const Triangle& f : m.faces) {
    out += 'f';
    for (int c = 0; c < 3; ++c) {
      out += ' ';
      append_number(out, std::uint64_t(f[c]) + 1);
      if (normals) out += "//", append_number(out, std::uint64_t(f[c]) + 1);
    }
    out += '\n';
  }
  return out;
}

}  // namespace fusion::mesh::detail
