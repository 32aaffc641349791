// GLB (binary glTF 2.0) for browsers: one mesh, one triangle primitive with POSITION (with the
// min/max the spec requires), NORMAL (unit), COLOR_0 (float RGB) and uint32 indices. glTF vertex
// colours are linear, fusiond's are sRGB, so colours are converted on the way out.

#include <cmath>
#include <limits>

#include <nlohmann/json.hpp>

#include "mesh/io_detail.hpp"

namespace fusion::mesh::detail {
namespace {

float srgb_to_linear(float c) {
  c = std::clamp(c, 0.0f, 1.0f);
  return c <= 0.04045f ? c / 12.92f : std::pow((c + 0.055f) / 1.055f, 2.4f);
}

void pad(std::string& s, char with) {
  while (s.size() % 4) s += with;
}

}  // namespace

std::string write_glb(const Arrays& m, const WriteOptions& o) {
  if (m.faces.empty())
    throw FormatError("GLB: the mesh has no faces (a point cloud cannot be written as GLB)");
  const bool colours = o.colors && m.has_colors();
  const bool normals = o.normals && m.has_normals();
  const std::size_t nv = m.positions.size();
  std::string bin;
  bin.reserve(nv * 12 * (1 + normals + colours) + m.faces.size() * 12);
  nlohmann::json views = nlohmann::json::array(), accessors = nlohmann::json::array();
  nlohmann::json attributes;

  auto add_view = [&](std::size_t offset, std::size_t length, int target) {
    views.push_back(
        {{"buffer", 0}, {"byteOffset", offset}, {"byteLength", length}, {"target", target}});
    return views.size() - 1;
  };

  std::array<float, 3> lo, hi;
  lo.fill(std::numeric_limits<float>::max());
  hi.fill(std::numeric_limits<float>::lowest());
  for (const Vec3f& p : m.positions)
    for (int c = 0; c < 3; ++c) lo[c] = std::min(lo[c], p[c]), hi[c] = std::max(hi[c], p[c]);
  std::size_t off = bin.size();
  bin.append(reinterpret_cast<const char*>(m.positions.data()), nv * 12);
  accessors.push_back({{"bufferView", add_view(off, nv * 12, 34962)},
                       {"componentType", 5126},
                       {"count", nv},
                       {"type", "VEC3"},
                       {"min", lo},
                       {"max", hi}});
  attributes["POSITION"] = accessors.size() - 1;

  if (normals) {
    off = bin.size();
    for (const Vec3f& n : m.normals) {
      float l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      Vec3f u = (l > 0 && std::isfinite(l)) ? Vec3f{n[0] / l, n[1] / l, n[2] / l} : Vec3f{0, 0, 1};
      bin.append(reinterpret_cast<const char*>(u.data()), 12);
    }
    accessors.push_back({{"bufferView", add_view(off, nv * 12, 34962)},
                         {"componentType", 5126},
                         {"count", nv},
                         {"type", "VEC3"}});
    attributes["NORMAL"] = accessors.size() - 1;
  }
  if (colours) {
    off = bin.size();
    for (const Vec3f& c : m.colors) {
      Vec3f l{srgb_to_linear(c[0]), srgb_to_linear(c[1]), srgb_to_linear(c[2])};
      bin.append(reinterpret_cast<const char*>(l.data()), 12);
    }
    accessors.push_back({{"bufferView", add_view(off, nv * 12, 34962)},
                         {"componentType", 5126},
                         {"count", nv},
                         {"type", "VEC3"}});
    attributes["COLOR_0"] = accessors.size() - 1;
  }
  off = bin.size();
  bin.append(reinterpret_cast<const char*>(m.faces.data()), m.faces.size() * 12);
  accessors.push_back({{"bufferView", add_view(off, m.faces.size() * 12, 34963)},
                       {"componentType", 5125},
                       {"count", m.faces.size() * 3},
                       {"type", "SCALAR"}});
  const std::size_t indices = accessors.size() - 1;
  pad(bin, '\0');

  nlohmann::json gltf = {
      {"asset", {{"version", "2.0"}, {"generator", "fusiond"}}},
      {"scene", 0},
      {"scenes", {{{"nodes", {0}}}}},
      {"nodes", {{{"mesh", 0}}}},
      {"meshes",
       {{{"primitives", {{{"attributes", attributes}, {"indices", indices}, {"mode", 4}}}}}}},
      {"buffers", {{{"byteLength", bin.size()}}}},
      {"bufferViews", views},
      {"accessors", accessors}};
  std::string json = gltf.dump();
  pad(json, ' ');

  std::string out;
  out.reserve(12 + 8 + json.size() + 8 + bin.size());
  append_raw(out, std::uint32_t(0x46546C67));  // "glTF"
  append_raw(out, std::uint32_t(2));
  append_raw(out, std::uint32_t(12 + 8 + json.size() + 8 + bin.size()));
  append_raw(out, std::uint32_t(json.size()));
  append_raw(out, std::uint32_t(0x4E4F534A));  // "JSON"
  out += json;
  append_raw(out, std::uint32_t(bin.size()));
  append_raw(out, std::uint32_t(0x004E4942));  // "BIN\0"
  out += bin;
  return out;
}

}  // namespace fusion::mesh::detail
