// STL, ascii and binary. STL stores each triangle with its own three corners; the reader welds
// corners at bit-identical positions (+0 and -0 are one) so the mesh is indexed and connected.
// An ascii file may hold several "solid ... endsolid" blocks (one per part, as CAD tools export
// assemblies): all are read into one mesh.

#include <cstring>
#include <unordered_map>

#include "mesh/io_detail.hpp"

namespace fusion::mesh::detail {
namespace {

struct Key {
  std::uint32_t x, y, z;
  bool operator==(const Key&) const = default;
};
struct KeyHash {
  std::size_t operator()(const Key& k) const {
    std::uint64_t h = k.x * 0x9E3779B97F4A7C15ull;
    h ^= (k.y + 0x7F4A7C15ull + (h << 6) + (h >> 2)) * 0xBF58476D1CE4E5B9ull;
    h ^= (k.z + 0x94D049BBull + (h << 6) + (h >> 2)) * 0x94D049BB133111EBull;
    return static_cast<std::size_t>(h ^ (h >> 31));
  }
};

class Welder {
 public:
  explicit Welder(Arrays& m, std::size_t expected) : m_(m) { map_.reserve(expected); }
  std::uint32_t add(float x, float y, float z) {
    auto bits = [](float v) { return v == 0.0f ? 0u : std::bit_cast<std::uint32_t>(v); };
    Key k{bits(x), bits(y), bits(z)};
    auto [it, inserted] = map_.try_emplace(k, std::uint32_t(m_.positions.size()));
    if (inserted) m_.positions.push_back({x, y, z});
    return it->second;
  }

 private:
  Arrays& m_;
  std::unordered_map<Key, std::uint32_t, KeyHash> map_;
};

bool looks_binary(std::string_view data) {
  if (data.size() < 84) return false;
  std::uint32_t n;
  std::memcpy(&n, data.data() + 80, 4);
  return 84 + 50ull * n == data.size();
}

}  // namespace

ReadResult read_stl(std::string_view data, const std::string& name) {
  ReadResult out;
  out.format = Format::Stl;
  Arrays& m = out.mesh;
  // Binary files may start with "solid" too; their exact size gives them away.
  if (looks_binary(data)) {
    std::uint32_t n;
    std::memcpy(&n, data.data() + 80, 4);
    Welder weld(m, n / 2 + 16);
    m.faces.reserve(n);
    const char* p = data.data() + 84;
    for (std::uint32_t i = 0; i < n; ++i, p += 50) {
      float v[9];
      std::memcpy(v, p + 12, 36);
      m.faces.push_back(
          {weld.add(v[0], v[1], v[2]), weld.add(v[3], v[4], v[5]), weld.add(v[6], v[7], v[8])});
    }
    return out;
  }
  Lines lines(data, name);
  std::string_view line, tok;
  bool started = false;
  while (lines.next(line)) {
    Tokens t(line);
    if (!t.next(tok)) continue;
    if (tok == "solid") {
      started = true;
      break;
    }
    break;
  }
  if (!started) {
    if (data.size() >= 84)
      fail(name,
           "neither ascii STL ('solid') nor binary STL (the size does not match the "
           "triangle count in the header: truncated?)");
    fail(name, "not an STL file");
  }
  Welder weld(m, 1024);
  std::uint32_t corners[3];
  int corner = 0;
  bool in_solid = true, in_facet = false;
  std::size_t solids = 1;
  while (lines.next(line)) {
    Tokens t(line);
    if (!t.next(tok)) continue;
    if (!in_solid) {
      if (tok != "solid") {
        out.warnings.push_back("text after the last 'endsolid' ignored (line " +
                               std::to_string(lines.number()) + ": " + quote(line) + ")");
        break;
      }
      in_solid = true;
      ++solids;
    } else if (tok == "facet") {
      if (in_facet) lines.fail("'facet' inside a facet");
      in_facet = true;
      corner = 0;
    } else if (tok == "vertex") {
      if (!in_facet) lines.fail("'vertex' outside a facet");
      double v[3];
      for (double& x : v) {
        std::string_view num;
        if (!t.next(num) || !parse(num, x)) lines.fail("vertex needs three numbers");
      }
      if (corner >= 3) lines.fail("facet with more than 3 vertices");
      corners[corner++] = weld.add(float(v[0]), float(v[1]), float(v[2]));
    } else if (tok == "endfacet") {
      if (!in_facet || corner != 3) lines.fail("facet without exactly 3 vertices");
      m.faces.push_back({corners[0], corners[1], corners[2]});
      in_facet = false;
    } else if (tok == "endsolid") {
      if (in_facet) lines.fail("'endsolid' inside a facet");
      in_solid = false;
    } else if (tok != "outer" && tok != "endloop") {
      lines.fail("unexpected " + quote(tok));
    }
  }
  if (in_solid)
    fail(name, "truncated: no 'endsolid' (solid " + std::to_string(solids) + ", facet " +
                   std::to_string(m.faces.size()) + (in_facet ? " incomplete)" : ")"));
  return out;
}

std::string write_stl(const Arrays& m, const WriteOptions& o) {
  auto normal = [&](const Triangle& f) {
    const Vec3f &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
    float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    float v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    float n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    float l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (l > 0) n[0] /= l, n[1] /= l, n[2] /= l;
    return Vec3f{n[0], n[1], n[2]};
  };
  std::string out;
  if (o.ascii) {
    out.reserve(32 + m.faces.size() * 200);
    out += "solid fusiond\n";
    for (const Triangle& f : m.faces) {
      Vec3f n = normal(f);
      out += "facet normal ";
      for (int c = 0; c < 3; ++c) append_number(out, n[c]), out += c < 2 ? " " : "\n";
      out += " outer loop\n";
      for (int k = 0; k < 3; ++k) {
        out += "  vertex ";
        for (int c = 0; c < 3; ++c)
          append_number(out, m.positions[f[k]][c]), out += c < 2 ? " " : "\n";
      }
      out += " endloop\nendfacet\n";
    }
    out += "endsolid fusiond\n";
    return out;
  }
  out.reserve(84 + m.faces.size() * 50);
  std::string header = "binary STL written by fusiond";
  header.resize(80, ' ');
  out += header;
  append_raw(out, static_cast<std::uint32_t>(m.faces.size()));
  for (const Triangle& f : m.faces) {
    Vec3f n = normal(f);
    out.append(reinterpret_cast<const char*>(n.data()), 12);
    for (int k = 0; k < 3; ++k)
      out.append(reinterpret_cast<const char*>(m.positions[f[k]].data()), 12);
    append_raw(out, std::uint16_t(0));
  }
  return out;
}

}  // namespace fusion::mesh::detail
