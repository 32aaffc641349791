// PLY: ascii, binary_little_endian and binary_big_endian; any scalar type for any property;
// vertex x/y/z, red/green/blue[/alpha] (integer types scaled by their maximum, floats as is),
// nx/ny/nz; face lists named vertex_indices or vertex_index, and triangle strips (element
// tristrips, -1 restarting a strip); other elements and properties skipped. A file with vertices
// and no faces (KinectFusion's point export) reads as points.

#include <algorithm>
#include <array>
#include <limits>
#include <optional>
#include <vector>

#include "mesh/io_detail.hpp"

namespace fusion::mesh::detail {
namespace {

enum class Type { I8, U8, I16, U16, I32, U32, F32, F64 };

std::optional<Type> type_from(std::string_view s) {
  if (s == "char" || s == "int8") return Type::I8;
  if (s == "uchar" || s == "uint8") return Type::U8;
  if (s == "short" || s == "int16") return Type::I16;
  if (s == "ushort" || s == "uint16") return Type::U16;
  if (s == "int" || s == "int32") return Type::I32;
  if (s == "uint" || s == "uint32") return Type::U32;
  if (s == "float" || s == "float32") return Type::F32;
  if (s == "double" || s == "float64") return Type::F64;
  return std::nullopt;
}

std::size_t size_of(Type t) {
  switch (t) {
    case Type::I8:
    case Type::U8:
      return 1;
    case Type::I16:
    case Type::U16:
      return 2;
    case Type::I32:
    case Type::U32:
    case Type::F32:
      return 4;
    case Type::F64:
      return 8;
  }
  return 0;
}

bool is_integer(Type t) {
  return t != Type::F32 && t != Type::F64;
}

// Scale that maps an integer colour channel's maximum to 1.
double colour_scale(Type t) {
  switch (t) {
    case Type::U8:
    case Type::I8:
      return 1.0 / 255.0;
    case Type::U16:
    case Type::I16:
      return 1.0 / 65535.0;
    case Type::U32:
    case Type::I32:
      return 1.0 / 4294967295.0;
    default:
      return 1.0;
  }
}

struct Property {
  std::string name;
  Type type = Type::F32;
  bool list = false;
  Type count_type = Type::U8;
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> props;
};

enum class Encoding { Ascii, Little, Big };

template <class T>
T load(const char* p, bool swap) {
  T v;
  if (!swap) {
    std::memcpy(&v, p, sizeof(T));
    return v;
  }
  char b[sizeof(T)];
  for (std::size_t i = 0; i < sizeof(T); ++i) b[i] = p[sizeof(T) - 1 - i];
  std::memcpy(&v, b, sizeof(T));
  return v;
}

double load_scalar(Type t, const char* p, bool swap) {
  switch (t) {
    case Type::I8:
      return static_cast<std::int8_t>(*p);
    case Type::U8:
      return static_cast<std::uint8_t>(*p);
    case Type::I16:
      return load<std::int16_t>(p, swap);
    case Type::U16:
      return load<std::uint16_t>(p, swap);
    case Type::I32:
      return load<std::int32_t>(p, swap);
    case Type::U32:
      return load<std::uint32_t>(p, swap);
    case Type::F32:
      return load<float>(p, swap);
    case Type::F64:
      return load<double>(p, swap);
  }
  return 0;
}

// Where each vertex property goes: 0-2 position, 3-5 colour, 6 alpha (ignored), 7-9 normal.
int vertex_slot(const std::string& n) {
  static const char* names[][3] = {{"x", "", ""},
                                   {"y", "", ""},
                                   {"z", "", ""},
                                   {"red", "r", "diffuse_red"},
                                   {"green", "g", "diffuse_green"},
                                   {"blue", "b", "diffuse_blue"},
                                   {"alpha", "a", "diffuse_alpha"},
                                   {"nx", "normal_x", ""},
                                   {"ny", "normal_y", ""},
                                   {"nz", "normal_z", ""}};
  for (int s = 0; s < 10; ++s)
    for (const char* alias : names[s])
      if (*alias && n == alias) return s;
  return -1;
}

// A list's length as read; anything but a whole number in 0..max is a corrupt file.
std::uint64_t list_length(double n, const std::string& file, const std::string& what,
                          std::uint64_t index, double max = 1e6) {
  if (!(n >= 0 && n <= max) || n != std::floor(n))
    fail(file,
         what + " " + std::to_string(index) + " has an invalid list length " + number_text(n));
  return static_cast<std::uint64_t>(n);
}

// Marks a strip restart (-1, or its unsigned 32-bit image) among a strip's indices; never a
// vertex index, since a file holds at most 2^32 - 1 vertices.
constexpr std::uint32_t kRestart = 0xffffffffu;

// Appends the triangles of the strips in `idx` (restarts between them): triangle k of a strip
// v0 v1 v2 ... is (v_k, v_k+1, v_k+2) for even k and (v_k+1, v_k, v_k+2) for odd k, so that all
// face the same way. Triangles with a repeated corner, which strips use to join, are skipped.
void add_strips(Arrays& m, const std::vector<std::uint32_t>& idx) {
  std::size_t run = 0;  // vertices so far in the current strip
  for (std::size_t j = 0; j < idx.size(); ++j) {
    if (idx[j] == kRestart) {
      run = 0;
      continue;
    }
    if (run >= 2) {
      std::uint32_t a = idx[j - 2], b = idx[j - 1], c = idx[j];
      if (run % 2) std::swap(a, b);
      if (a != b && b != c && a != c) m.faces.push_back({a, b, c});
    }
    ++run;
  }
}

// Values of an element in file order, from either encoding.
class ValueSource {
 public:
  ValueSource(std::string_view body, Encoding enc, const std::string& name)
      : body_(body), enc_(enc), name_(name), tokens_(body) {}

  /// The next value, of type t in binary files; `what` and `index` name it in errors.
  double next(Type t, const char* what, std::uint64_t index) {
    if (enc_ == Encoding::Ascii) {
      std::string_view tok;
      if (!tokens_.next(tok)) fail(name_, "truncated: " + label(what, index) + " is missing");
      double v;
      if (!parse(tok, v)) fail(name_, label(what, index) + ": " + quote(tok) + " is not a number");
      return v;
    }
    std::size_t n = size_of(t);
    if (pos_ + n > body_.size()) fail(name_, "truncated: " + label(what, index) + " is cut off");
    double v = load_scalar(t, body_.data() + pos_, enc_ == Encoding::Big);
    pos_ += n;
    return v;
  }
  /// Bytes not yet consumed.
  std::size_t remaining() const {
    return enc_ == Encoding::Ascii ? tokens_.rest().size() : body_.size() - pos_;
  }
  bool at_end() {
    if (enc_ != Encoding::Ascii) return pos_ >= body_.size();
    std::string_view tok;
    Tokens copy = tokens_;
    return !copy.next(tok);
  }

 private:
  static std::string label(const char* what, std::uint64_t index) {
    return std::string(what) + " " + std::to_string(index);
  }
  std::string_view body_;
  Encoding enc_;
  const std::string& name_;
  Tokens tokens_;
  std::size_t pos_ = 0;
};

}  // namespace

ReadResult read_ply(std::string_view data, const std::string& name) {
  Lines lines(data, name);
  std::string_view line;
  if (!lines.next(line) || line != "ply") fail(name, "not a PLY file (no 'ply' magic line)");
  if (data.find("end_header") == std::string_view::npos)
    fail(name, "truncated header: no end_header");
  std::optional<Encoding> enc;
  std::vector<Element> elements;
  bool ended = false;
  while (lines.next(line)) {
    Tokens t(line);
    std::string_view kw;
    if (!t.next(kw)) continue;
    if (kw == "comment" || kw == "obj_info") continue;
    if (kw == "end_header") {
      ended = true;
      break;
    }
    std::string_view a, b, c, d;
    if (kw == "format") {
      if (!t.next(a)) lines.fail("format line without an encoding");
      if (a == "ascii")
        enc = Encoding::Ascii;
      else if (a == "binary_little_endian")
        enc = Encoding::Little;
      else if (a == "binary_big_endian")
        enc = Encoding::Big;
      else
        lines.fail("unknown PLY encoding " + quote(a));
    } else if (kw == "element") {
      Element e;
      if (!t.next(a) || !t.next(b) || !parse(b, e.count))
        lines.fail("element line needs a name and a count");
      e.name = a;
      elements.push_back(std::move(e));
    } else if (kw == "property") {
      if (elements.empty()) lines.fail("property before any element");
      Property p;
      if (!t.next(a)) lines.fail("property line without a type");
      if (a == "list") {
        if (!t.next(b) || !t.next(c) || !t.next(d))
          lines.fail("list property needs two types and a name");
        auto ct = type_from(b), it = type_from(c);
        if (!ct || !it) lines.fail("unknown type in list property " + quote(d));
        if (!is_integer(*ct)) lines.fail("list count type must be an integer type");
        p.list = true;
        p.count_type = *ct;
        p.type = *it;
        p.name = d;
      } else {
        if (!t.next(b)) lines.fail("property line without a name");
        auto ty = type_from(a);
        if (!ty) lines.fail("unknown property type " + quote(a));
        p.type = *ty;
        p.name = b;
      }
      elements.back().props.push_back(std::move(p));
    } else {
      lines.fail("unexpected header line " + quote(line));
    }
  }
  if (!ended) fail(name, "truncated header: no end_header");
  if (!enc) fail(name, "header has no format line");

  ReadResult out;
  out.format = Format::Ply;
  Arrays& m = out.mesh;
  ValueSource src(lines.rest(), *enc, name);
  bool have_vertices = false;
  std::size_t dropped_small = 0, triangulated = 0;

  for (const Element& e : elements) {
    const std::string ename = e.name;
    // A count the rest of the file cannot hold is a truncated or corrupt file; refuse it before
    // allocating for it.
    std::uint64_t min_bytes = 0;
    for (const Property& p : e.props)
      min_bytes += *enc == Encoding::Ascii ? 1 : size_of(p.list ? p.count_type : p.type);
    if (min_bytes && e.count > (src.remaining() + 1) / min_bytes)
      fail(name, "truncated: the header declares " + std::to_string(e.count) + " " + quote(ename) +
                     " elements but the file ends before them");
    // An element without properties holds no data, whatever its count: nothing to loop over.
    if (e.props.empty() && ename != "vertex" && ename != "face") continue;
    if (ename == "vertex") {
      if (have_vertices) fail(name, "more than one vertex element");
      have_vertices = true;
      std::vector<int> slots;
      std::array<bool, 10> has{};
      for (const Property& p : e.props) {
        int s = p.list ? -1 : vertex_slot(p.name);
        if (s >= 0 && has[s]) fail(name, "vertex property " + quote(p.name) + " appears twice");
        if (s >= 0) has[s] = true;
        slots.push_back(s);
      }
      if (!has[0] || !has[1] || !has[2]) fail(name, "vertex element lacks x, y or z");
      bool colours = has[3] && has[4] && has[5];
      bool normals = has[7] && has[8] && has[9];
      if (e.count > (1ull << 32) - 1)
        fail(name, "too many vertices (" + std::to_string(e.count) + ")");
      m.positions.resize(e.count);
      if (colours) m.colors.resize(e.count);
      if (normals) m.normals.resize(e.count);
      std::vector<double> scale(e.props.size(), 1.0);
      for (std::size_t k = 0; k < e.props.size(); ++k)
        if (slots[k] >= 3 && slots[k] <= 5) scale[k] = colour_scale(e.props[k].type);
      for (std::uint64_t i = 0; i < e.count; ++i) {
        double v[10] = {};
        for (std::size_t k = 0; k < e.props.size(); ++k) {
          const Property& p = e.props[k];
          if (p.list) {
            auto n = list_length(src.next(p.count_type, "vertex", i), name, "vertex", i);
            for (std::uint64_t j = 0; j < n; ++j) src.next(p.type, "vertex", i);
            continue;
          }
          double x = src.next(p.type, "vertex", i);
          if (slots[k] >= 0) v[slots[k]] = x * scale[k];
        }
        m.positions[i] = {float(v[0]), float(v[1]), float(v[2])};
        if (colours) m.colors[i] = {float(v[3]), float(v[4]), float(v[5])};
        if (normals) m.normals[i] = {float(v[7]), float(v[8]), float(v[9])};
      }
    } else if (ename == "face" || ename == "tristrips") {
      const bool strips = ename == "tristrips";
      int list_index = -1;
      for (std::size_t k = 0; k < e.props.size(); ++k)
        if (e.props[k].list &&
            (e.props[k].name == "vertex_indices" || e.props[k].name == "vertex_index"))
          list_index = int(k);
      if (list_index < 0 && e.count > 0)
        fail(name, ename + " element has no vertex_indices (or vertex_index) list");
      if (!strips) m.faces.reserve(m.faces.size() + e.count);
      const char* what = strips ? "tristrips" : "face";
      std::vector<std::uint32_t> poly;
      for (std::uint64_t i = 0; i < e.count; ++i) {
        for (std::size_t k = 0; k < e.props.size(); ++k) {
          const Property& p = e.props[k];
          if (!p.list) {
            src.next(p.type, what, i);
            continue;
          }
          const bool indices = int(k) == list_index;
          // One strip can hold a whole scan; it is bounded by the bytes left, not by 1e6.
          const double max = strips && indices ? double(src.remaining()) : 1e6;
          auto n = static_cast<std::size_t>(
              list_length(src.next(p.count_type, what, i), name, what, i, max));
          poly.clear();
          for (std::size_t j = 0; j < n; ++j) {
            double idx = src.next(p.type, what, i);
            if (!indices) continue;
            if (strips && (idx == -1 || idx == 4294967295.0)) {
              poly.push_back(kRestart);
              continue;
            }
            if (idx < 0 || idx != std::floor(idx) || idx >= 4294967295.0)
              fail(name, std::string(what) + " " + std::to_string(i) + ": index " +
                             number_text(idx) + " is not a vertex index");
            poly.push_back(static_cast<std::uint32_t>(idx));
          }
          if (!indices) continue;
          if (strips) {
            add_strips(m, poly);
            continue;
          }
          if (n < 3) {
            ++dropped_small;
            continue;
          }
          if (n > 3) ++triangulated;
          add_polygon(m, poly.data(), n);
        }
      }
    } else {
      // Unknown element (edges, materials, camera...): read past it. Its name, from the file,
      // is quoted in messages.
      const std::string what = quote(ename);
      for (std::uint64_t i = 0; i < e.count; ++i)
        for (const Property& p : e.props) {
          if (p.list) {
            auto n = list_length(src.next(p.count_type, what.c_str(), i), name, what, i);
            for (std::uint64_t j = 0; j < n; ++j) src.next(p.type, what.c_str(), i);
          } else {
            src.next(p.type, what.c_str(), i);
          }
        }
    }
  }
  if (!have_vertices) fail(name, "no vertex element");
  polygon_warnings(out, dropped_small, triangulated);
  return out;
}

std::string write_ply(const Arrays& m, const WriteOptions& o) {
  const bool colours = o.colors && m.has_colors();
  const bool normals = o.normals && m.has_normals();
  std::string out;
  out.reserve(256 + m.positions.size() * (12 + (normals ? 12 : 0) + (colours ? 3 : 0)) +
              m.faces.size() * 13);
  out += "ply\nformat ";
  out += o.ascii ? "ascii" : "binary_little_endian";
  out += " 1.0\ncomment written by fusiond\nelement vertex ";
  append_number(out, std::uint64_t(m.positions.size()));
  out += "\nproperty float x\nproperty float y\nproperty float z\n";
  if (normals) out += "property float nx\nproperty float ny\nproperty float nz\n";
  if (colours) out += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  out += "element face ";
  append_number(out, std::uint64_t(m.faces.size()));
  out += "\nproperty list uchar int vertex_indices\nend_header\n";
  if (o.ascii) {
    append_ascii_body(out, m, normals, colours);
    return out;
  }
  static_assert(std::endian::native == std::endian::little, "binary writers assume little endian");
  // Sized once, filled through a cursor: no per-value appends on the hot path.
  const std::size_t vertex_bytes = 12 + (normals ? 12 : 0) + (colours ? 3 : 0);
  const std::size_t header = out.size();
  out.resize(header + m.positions.size() * vertex_bytes + m.faces.size() * 13);
  char* p = out.data() + header;
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    std::memcpy(p, m.positions[i].data(), 12), p += 12;
    if (normals) std::memcpy(p, m.normals[i].data(), 12), p += 12;
    if (colours)
      for (int c = 0; c < 3; ++c) *p++ = static_cast<char>(to_u8(m.colors[i][c]));
  }
  for (const Triangle& f : m.faces) {
    *p++ = char(3);
    std::memcpy(p, f.data(), 12), p += 12;  // uint32 indices < 2^31 are their int32 selves
  }
  return out;
}

}  // namespace fusion::mesh::detail
