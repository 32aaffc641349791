// OFF and its variants with the header keyword [ST][C][N]OFF: per-vertex normals (N) and colours
// (C: r g b [a], integers 0-255 or floats 0-1). Polygons are triangulated; face colours are
// ignored. COFF is what the thesis's tools write. The keyword is optional: a file may start
// with the counts line directly (plain OFF then).

#include <algorithm>
#include <vector>

#include "mesh/io_detail.hpp"

namespace fusion::mesh::detail {
namespace {

// The next non-empty, non-comment line.
bool content_line(Lines& lines, std::string_view& line) {
  while (lines.next(line)) {
    auto hash = line.find('#');
    if (hash != std::string_view::npos) line = line.substr(0, hash);
    Tokens t(line);
    std::string_view tok;
    if (t.next(tok)) return true;
  }
  return false;
}

}  // namespace

ReadResult read_off(std::string_view data, const std::string& name) {
  Lines lines(data, name);
  std::string_view line;
  if (!content_line(lines, line)) fail(name, "empty file");
  Tokens head(line);
  std::string_view kw, tok;
  head.next(kw);
  std::uint64_t first_count;
  const bool keyword = !parse(kw, first_count);
  bool colours = false, normals = false;
  if (keyword) {
    std::string_view k = kw;
    if (k.size() >= 2 && k.substr(0, 2) == "ST") k.remove_prefix(2);
    if (!k.empty() && k.front() == 'C') colours = true, k.remove_prefix(1);
    if (!k.empty() && k.front() == 'N') normals = true, k.remove_prefix(1);
    if (k != "OFF") fail(name, "not an OFF file (first keyword " + quote(kw) + ")");
  }

  // Counts may follow the keyword on the same line, or be the first line themselves.
  std::string_view counts_text = keyword ? head.rest() : line;
  Tokens probe(counts_text);
  if (!probe.next(tok)) {
    if (!content_line(lines, line)) fail(name, "truncated: no vertex and face counts");
    counts_text = line;
  }
  Tokens counts(counts_text);
  std::string_view a, b;
  std::uint64_t nv = 0, nf = 0;
  if (!counts.next(a) || !counts.next(b) || !parse(a, nv) || !parse(b, nf))
    lines.fail("expected 'vertices faces [edges]' counts");
  // Every vertex takes at least two characters per value, every face "3 a b c"; a count the
  // file cannot hold is refused before allocating for it.
  const std::uint64_t per_vertex = 2 * (3 + (normals ? 3 : 0) + (colours ? 3 : 0));
  if (nv > data.size() / per_vertex || nf > data.size() / 8)
    fail(name, "truncated: the header declares " + std::to_string(nv) + " vertices and " +
                   std::to_string(nf) + " faces, more than the file can hold");

  ReadResult out;
  out.format = Format::Off;
  Arrays& m = out.mesh;
  m.positions.resize(nv);
  if (normals) m.normals.resize(nv);
  std::vector<Vec3f> raw_colours;
  if (colours) raw_colours.resize(nv);
  bool fractional = false;
  double max_colour = 0;
  for (std::uint64_t i = 0; i < nv; ++i) {
    if (!content_line(lines, line))
      fail(name,
           "truncated: vertex " + std::to_string(i) + " of " + std::to_string(nv) + " is missing");
    Tokens t(line);
    double v[10];
    int n = 0;
    while (n < 10 && t.next(tok)) {
      if (!parse(tok, v[n]))
        lines.fail("vertex " + std::to_string(i) + ": " + quote(tok) + " is not a number");
      if (colours && n >= (normals ? 6 : 3) && tok.find_first_of(".eE") != std::string_view::npos)
        fractional = true;
      ++n;
    }
    int need = 3 + (normals ? 3 : 0) + (colours ? 3 : 0);
    if (n < need)
      lines.fail("vertex " + std::to_string(i) + " has " + std::to_string(n) +
                 " values, expected " + std::to_string(need));
    m.positions[i] = {float(v[0]), float(v[1]), float(v[2])};
    if (normals) m.normals[i] = {float(v[3]), float(v[4]), float(v[5])};
    if (colours) {
      int c0 = normals ? 6 : 3;
      raw_colours[i] = {float(v[c0]), float(v[c0 + 1]), float(v[c0 + 2])};
      max_colour = std::max({max_colour, v[c0], v[c0 + 1], v[c0 + 2]});
    }
  }
  if (colours) {
    // Integer colours (or any above 1) are 0-255; fractional ones up to 1 are already [0, 1].
    float s = (fractional && max_colour <= 1.0) ? 1.0f : 1.0f / 255.0f;
    m.colors.resize(nv);
    for (std::uint64_t i = 0; i < nv; ++i)
      m.colors[i] = {raw_colours[i][0] * s, raw_colours[i][1] * s, raw_colours[i][2] * s};
  }
  m.faces.reserve(nf);
  std::vector<std::uint32_t> poly;
  std::size_t small = 0, triangulated = 0;
  for (std::uint64_t i = 0; i < nf; ++i) {
    if (!content_line(lines, line))
      fail(name,
           "truncated: face " + std::to_string(i) + " of " + std::to_string(nf) + " is missing");
    Tokens t(line);
    std::uint64_t n = 0;
    if (!t.next(tok) || !parse(tok, n))
      lines.fail("face " + std::to_string(i) + ": bad vertex count");
    poly.clear();
    for (std::uint64_t j = 0; j < n; ++j) {
      std::int64_t idx;
      if (!t.next(tok))
        lines.fail("face " + std::to_string(i) + " has fewer than " + std::to_string(n) +
                   " indices");
      if (!parse(tok, idx) || idx < 0 || idx > 4294967295ll)
        lines.fail("face " + std::to_string(i) + ": " + quote(tok) + " is not a vertex index");
      poly.push_back(std::uint32_t(idx));
    }
    if (n < 3) {
      ++small;
      continue;
    }
    if (n > 3) ++triangulated;
    add_polygon(m, poly.data(), n);
  }
  polygon_warnings(out, small, triangulated);
  return out;
}

std::string write_off(const Arrays& m, const WriteOptions& o) {
  const bool colours = o.colors && m.has_colors();
  const bool normals = o.normals && m.has_normals();
  std::string out;
  out.reserve(32 + m.positions.size() * 40 + m.faces.size() * 24);
  out += colours ? "C" : "";
  out += normals ? "N" : "";
  out += "OFF\n";
  append_number(out, std::uint64_t(m.positions.size()));
  out += ' ';
  append_number(out, std::uint64_t(m.faces.size()));
  out += " 0\n";
  append_ascii_body(out, m, normals, colours, " 255");  // COFF colours carry alpha
  return out;
}

}  // namespace fusion::mesh::detail
