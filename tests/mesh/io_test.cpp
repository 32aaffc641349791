// Mesh io: round trips through every format, other tools' conventions, and broken input.

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cstring>
#include <filesystem>
#include <random>
#include <set>

#include <nlohmann/json.hpp>

#include "mesh/io.hpp"
#include "tests/mesh/samples.hpp"

namespace fusion::mesh {
namespace {

// Faces as position triples, rotated to start at the smallest, so meshes whose vertex order
// differs (STL welds in face order) compare equal when their geometry is.
std::multiset<std::array<float, 9>> geometry(const Arrays& m) {
  std::multiset<std::array<float, 9>> out;
  for (const Triangle& f : m.faces) {
    std::array<std::array<float, 3>, 3> c = {m.positions[f[0]], m.positions[f[1]],
                                             m.positions[f[2]]};
    std::rotate(c.begin(), std::min_element(c.begin(), c.end()), c.end());
    out.insert({c[0][0], c[0][1], c[0][2], c[1][0], c[1][1], c[1][2], c[2][0], c[2][1], c[2][2]});
  }
  return out;
}

Arrays sample() {
  Arrays m = test::cube();
  // Awkward floats: exact round trips must not depend on short decimal representations.
  for (auto& p : m.positions)
    for (auto& x : p) x = x * 0.7310585786f + 1e-7f * 3.0f - 0.123456789f;
  for (const auto& p : m.positions) {
    float l = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    m.normals.push_back({p[0] / l, p[1] / l, p[2] / l});
  }
  return m;
}

// Colours stored as bytes come back within half a step (plus float rounding at a step's middle).
constexpr float kByteStep = 0.5f / 255 + 1e-6f;

struct Case {
  Format format;
  bool ascii;
  bool colours;  // format keeps vertex colours
  float colour_tolerance;
};

class RoundTrip : public ::testing::TestWithParam<Case> {};

TEST_P(RoundTrip, KeepsPositionsFacesAndColours) {
  const Case c = GetParam();
  Arrays m = sample();
  WriteOptions o;
  o.ascii = c.ascii;
  std::string bytes = write_mesh(m, c.format, o);
  ReadResult r = read_mesh(bytes, std::nullopt, "roundtrip");  // format sniffed
  EXPECT_EQ(r.format, c.format);
  const Arrays& back = r.mesh;
  if (c.format == Format::Stl) {
    EXPECT_EQ(back.positions.size(), m.positions.size()) << "STL corners were welded";
    EXPECT_EQ(geometry(back), geometry(m));
    return;
  }
  ASSERT_EQ(back.positions.size(), m.positions.size());
  for (std::size_t i = 0; i < m.positions.size(); ++i)
    for (int k = 0; k < 3; ++k)
      EXPECT_EQ(std::bit_cast<std::uint32_t>(back.positions[i][k]),
                std::bit_cast<std::uint32_t>(m.positions[i][k]))
          << "vertex " << i;
  EXPECT_EQ(back.faces, m.faces);
  ASSERT_EQ(back.has_colors(), c.colours);
  if (c.colours) {
    for (std::size_t i = 0; i < m.colors.size(); ++i)
      for (int k = 0; k < 3; ++k)
        EXPECT_NEAR(back.colors[i][k], m.colors[i][k], c.colour_tolerance);
  }
  ASSERT_TRUE(back.has_normals());
  for (std::size_t i = 0; i < m.normals.size(); ++i)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(back.normals[i][k], m.normals[i][k]);
}

INSTANTIATE_TEST_SUITE_P(Formats, RoundTrip,
                         ::testing::Values(Case{Format::Ply, false, true, kByteStep},
                                           Case{Format::Ply, true, true, kByteStep},
                                           Case{Format::Off, true, true, kByteStep},
                                           Case{Format::Obj, true, true, 0},
                                           Case{Format::Stl, false, false, 0},
                                           Case{Format::Stl, true, false, 0}),
                         [](const auto& info) {
                           return std::string(format_name(info.param.format)) +
                                  (info.param.ascii ? "_ascii" : "_binary");
                         });

template <class T>
void put_be(std::string& s, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

TEST(PlyRead, BigEndianDoublesUcharColoursAndVertexIndex) {
  std::string f =
      "ply\r\nformat binary_big_endian 1.0\r\ncomment made by another tool\r\n"
      "element vertex 3\r\nproperty double x\r\nproperty double y\r\nproperty double z\r\n"
      "property float confidence\r\nproperty uchar red\r\nproperty uchar green\r\n"
      "property uchar blue\r\nproperty uchar alpha\r\n"
      "element face 1\r\nproperty list uchar uint vertex_index\r\nproperty uchar flags\r\n"
      "element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\nend_header\r\n";
  const double xyz[3][3] = {{0.5, -1.25, 2}, {1, 0, 0}, {0, 1, 1e-3}};
  const std::uint8_t rgb[3][3] = {{255, 0, 51}, {0, 255, 0}, {10, 20, 30}};
  for (int i = 0; i < 3; ++i) {
    for (double v : xyz[i]) put_be(f, v);
    put_be(f, 0.9f);
    for (auto c : rgb[i]) f += char(c);
    f += char(128);
  }
  f += char(3);
  for (std::uint32_t i : {0u, 1u, 2u}) put_be(f, i);
  f += char(7);
  put_be(f, std::int32_t(0));
  put_be(f, std::int32_t(1));
  ReadResult r = read_mesh(f, std::nullopt, "be.ply");
  ASSERT_EQ(r.mesh.positions.size(), 3u);
  EXPECT_EQ(r.mesh.positions[0][1], -1.25f);
  EXPECT_EQ(r.mesh.positions[2][2], 1e-3f);
  ASSERT_TRUE(r.mesh.has_colors());
  EXPECT_FLOAT_EQ(r.mesh.colors[0][0], 1.0f);
  EXPECT_FLOAT_EQ(r.mesh.colors[0][2], 0.2f);
  EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}}));
}

TEST(PlyRead, AsciiFloatColoursPolygonsAndPointClouds) {
  std::string f =
      "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
      "property float z\nproperty float red\nproperty float green\nproperty float blue\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0 0.25 0.5 1\n1 0 0 0 0 0\n1 1 0 1 1 1\n0 1 0 0.5 0.5 0.5\n4 0 1 2 3\n";
  ReadResult r = read_mesh(f, Format::Ply, "ascii.ply");
  EXPECT_EQ(r.mesh.faces.size(), 2u);  // the quad, triangulated
  EXPECT_FLOAT_EQ(r.mesh.colors[0][1], 0.5f);
  EXPECT_FALSE(r.warnings.empty());

  std::string points =
      "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n0 0 0\n1 2 3\n";
  ReadResult p = read_mesh(points, std::nullopt, "kinfu.ply");
  EXPECT_EQ(p.mesh.positions.size(), 2u);
  EXPECT_TRUE(p.mesh.faces.empty());
}

TEST(OffRead, VariantsCommentsAndColourScales) {
  std::string ints =
      "# a comment\nCOFF 3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n";
  ReadResult a = read_mesh(ints, std::nullopt, "ints.off");
  EXPECT_EQ(a.format, Format::Off);
  EXPECT_FLOAT_EQ(a.mesh.colors[1][1], 1.0f);
  std::string floats = "COFF\n3 1 0\n0 0 0 0.5 0 0 1\n1 0 0 0 0.25 0 1\n0 1 0 0 0 1.0 1\n3 0 1 2\n";
  ReadResult b = read_mesh(floats, std::nullopt, "floats.off");
  EXPECT_FLOAT_EQ(b.mesh.colors[0][0], 0.5f);
  EXPECT_FLOAT_EQ(b.mesh.colors[1][1], 0.25f);
  std::string quad = "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
  EXPECT_EQ(read_mesh(quad, std::nullopt, "quad.off").mesh.faces.size(), 2u);
}

TEST(ObjRead, CornersNegativeIndicesColoursAndPolygons) {
  std::string f =
      "# exported\r\nmtllib x.mtl\r\no thing\r\nv 0 0 0 1 0 0\r\nv 1 0 0 0 1 0\r\nv 1 1 0 0 0 1\r\n"
      "v 0 1 0 1 1 1\r\nvt 0 0\r\nvn 0 0 1\r\nusemtl m\r\ns off\r\nf 1/1/1 2/1/1 3/1/1 4/1/1\r\n"
      "f -4//1 -2//1 -1//1\r\nl 1 2\r\n";
  ReadResult r = read_mesh(f, std::nullopt, "x.obj");
  EXPECT_EQ(r.format, Format::Obj);
  EXPECT_EQ(r.mesh.faces.size(), 3u);
  EXPECT_EQ(r.mesh.faces[2], (Triangle{0, 2, 3}));
  ASSERT_TRUE(r.mesh.has_colors());
  EXPECT_EQ(r.mesh.colors[2][2], 1.0f);
  ASSERT_TRUE(r.mesh.has_normals());
  EXPECT_EQ(r.mesh.normals[0][2], 1.0f);
}

TEST(StlRead, BinaryStartingWithSolidIsStillBinary) {
  Arrays m = test::cube();
  std::string bytes = write_mesh(m, Format::Stl);
  std::memcpy(bytes.data(), "solid but binary", 16);
  ReadResult r = read_mesh(bytes, std::nullopt, "tricky.stl");
  EXPECT_EQ(r.mesh.positions.size(), 8u);
  EXPECT_EQ(r.mesh.faces.size(), 12u);
}

TEST(GlbWrite, IsAValidContainerWithTheMeshInIt) {
  Arrays m = sample();
  std::string g = write_mesh(m, Format::Glb);
  ASSERT_GE(g.size(), 28u);
  std::uint32_t magic, version, length, json_len, json_type;
  std::memcpy(&magic, g.data(), 4);
  std::memcpy(&version, g.data() + 4, 4);
  std::memcpy(&length, g.data() + 8, 4);
  std::memcpy(&json_len, g.data() + 12, 4);
  std::memcpy(&json_type, g.data() + 16, 4);
  EXPECT_EQ(magic, 0x46546C67u);
  EXPECT_EQ(version, 2u);
  EXPECT_EQ(length, g.size());
  EXPECT_EQ(json_type, 0x4E4F534Au);
  EXPECT_EQ(json_len % 4, 0u);
  auto j = nlohmann::json::parse(g.substr(20, json_len));
  const auto& prim = j["meshes"][0]["primitives"][0];
  const auto& pos = j["accessors"][prim["attributes"]["POSITION"].get<int>()];
  EXPECT_EQ(pos["count"], 8);
  EXPECT_TRUE(pos.contains("min") && pos.contains("max"));
  EXPECT_TRUE(prim["attributes"].contains("COLOR_0"));
  EXPECT_TRUE(prim["attributes"].contains("NORMAL"));
  EXPECT_EQ(j["accessors"][prim["indices"].get<int>()]["count"], 36);
  std::uint32_t bin_len;
  std::memcpy(&bin_len, g.data() + 20 + json_len, 4);
  EXPECT_EQ(j["buffers"][0]["byteLength"], bin_len);
  EXPECT_EQ(20 + json_len + 8 + bin_len, g.size());
  Arrays points = m;
  points.faces.clear();
  EXPECT_THROW(write_mesh(points, Format::Glb), FormatError);
}

void expect_error(const std::string& data, std::optional<Format> f, const std::string& needle) {
  try {
    read_mesh(data, f, "bad");
    ADD_FAILURE() << "accepted: expected an error containing '" << needle << "'";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(BrokenInput, EachKindGivesItsError) {
  expect_error("", std::nullopt, "empty");
  expect_error(std::string("\x01\x02garbage\xff", 11), std::nullopt, "unrecognised");
  std::string ply = write_mesh(test::cube(), Format::Ply);
  expect_error(ply.substr(0, ply.size() - 7), std::nullopt, "truncated");
  expect_error(ply.substr(0, 40), std::nullopt, "truncated header");
  expect_error(
      "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n",
      std::nullopt, "declares 4000000000");
  expect_error(
      "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n0 0 0\n1 nan 0\n",
      std::nullopt, "first: vertex 1");
  expect_error("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", std::nullopt,
               "face 0 refers to vertex 7");
  expect_error("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", std::nullopt,
               "face 1 of 2 is missing");
  expect_error("v 0 0 0\nv 1 0 0\nf 1 2 0\n", Format::Obj, "no valid vertex index");
  expect_error("v 0 0 0\nf 1 2 3\n", Format::Obj, "out of range");
  std::string stl = write_mesh(test::cube(), Format::Stl);
  expect_error(stl.substr(0, stl.size() - 10), Format::Stl, "truncated");
  expect_error("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n", Format::Stl, "truncated");
  expect_error("ply\nformat ascii 1.0\nelement vertex 1\nproperty float q\nend_header\n1\n",
               std::nullopt, "lacks x, y or z");
}

TEST(BrokenInput, HostileCountsAndTokensStayCheap) {
  // An element without properties but with an absurd count holds no data: no loop over it.
  std::string empty_element =
      "ply\nformat ascii 1.0\nelement junk 1000000000000000000\nelement vertex 1\n"
      "property float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
  EXPECT_EQ(read_mesh(empty_element, std::nullopt, "junk.ply").mesh.positions.size(), 1u);
  // A list length that is not a whole number in range.
  expect_error(
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\nnan 0 1 2\n",
      std::nullopt, "invalid list length");
  // Counts the file cannot hold are refused before anything is allocated for them.
  expect_error("CNOFF 25000000 0\n" + std::string(1000, 'x'), std::nullopt, "more than the file");
  // A megabyte "token" is quoted, not copied whole into the message.
  try {
    read_mesh("OFF\n1 0 0\n" + std::string(1 << 20, '7') + "x 0 0\n", std::nullopt, "long.off");
    ADD_FAILURE() << "accepted a garbage coordinate";
  } catch (const FormatError& e) {
    EXPECT_LT(std::string(e.what()).size(), 200u) << std::string(e.what()).substr(0, 200);
  }
}

TEST(BrokenInput, RandomCorruptionNeverCrashes) {
  // Each mutation must either read or throw FormatError; the sanitizer build catches the rest.
  std::mt19937 rng(42);
  for (Format f : {Format::Ply, Format::Off, Format::Obj, Format::Stl}) {
    WriteOptions o;
    o.ascii = f == Format::Stl;
    const std::string good = write_mesh(test::cube(), f, o);
    for (int trial = 0; trial < 300; ++trial) {
      std::string bad = good;
      int edits = 1 + int(rng() % 8);
      for (int e = 0; e < edits; ++e) {
        std::size_t at = rng() % bad.size();
        switch (rng() % 3) {
          case 0:
            bad[at] = char(rng());
            break;
          case 1:
            bad.erase(at, 1 + rng() % 16);
            break;
          default:
            bad = bad.substr(0, at) + "0123456789 -\n.e"[rng() % 15] + bad.substr(at);
        }
        if (bad.empty()) bad.push_back('x');
      }
      try {
        read_mesh(bad, f, "mutated");
      } catch (const FormatError&) {
      }
    }
  }
}

TEST(Files, ExtensionsAtomicWritesAndMissingFiles) {
  auto dir = std::filesystem::temp_directory_path() / ("fusion-io-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  Arrays m = test::cube();
  for (const char* name : {"a.ply", "b.OFF", "c.coff", "d.obj", "e.stl", "f.glb"}) {
    write_mesh(m, dir / name);
    EXPECT_TRUE(std::filesystem::exists(dir / name)) << name;
  }
  EXPECT_EQ(read_mesh(dir / "c.coff").mesh.faces.size(), 12u);
  // Content beats a wrong extension.
  std::filesystem::copy_file(dir / "d.obj", dir / "wrong.ply");
  EXPECT_EQ(read_mesh(dir / "wrong.ply").format, Format::Obj);
  EXPECT_THROW(write_mesh(m, dir / "x.xyz"), FormatError);
  EXPECT_THROW(read_mesh(dir / "missing.ply"), FormatError);
  std::size_t leftovers = 0;
  for (auto& e : std::filesystem::directory_iterator(dir))
    leftovers += e.path().string().find(".tmp") != std::string::npos;
  EXPECT_EQ(leftovers, 0u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fusion::mesh
