// Mesh io against the dialects users' files come in: small files built here in the shapes other
// tools write (tristrip PLYs, big-endian scans, OBJ with materials and continuations, multi-part
// STL, keyword-less OFF, files with a UTF-8 byte order mark), each read checked against the
// counts it must give; and what read_mesh does with paths that are not mesh files.

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "mesh/io.hpp"

namespace fusion::mesh {
namespace {

namespace fs = std::filesystem;

const std::string kBom = "\xEF\xBB\xBF";

// Binary values in either byte order.
struct Bytes {
  bool big = false;
  std::string s;
  template <class T>
  Bytes& put(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    if (big) std::reverse(b, b + sizeof(T));
    s.append(b, sizeof(T));
    return *this;
  }
};

std::string error_of(const std::string& data, std::optional<Format> f, const std::string& name) {
  try {
    read_mesh(data, f, name);
  } catch (const FormatError& e) {
    return e.what();
  }
  return "(accepted)";
}

bool has_warning(const ReadResult& r, const std::string& needle) {
  return std::any_of(r.warnings.begin(), r.warnings.end(),
                     [&](const std::string& w) { return w.find(needle) != std::string::npos; });
}

// z of the (unnormalised) normal of face f: the sign says which way it winds seen from +z.
float winding_z(const Arrays& m, const Triangle& f) {
  const Vec3f &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
  return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
}

// Six vertices in two rows in the z = 0 plane: 0 (0,0) 1 (0,1) 2 (1,0) 3 (1,1) 4 (2,0) 5 (2,1).
const char* kStripVertices = "0 0 0\n0 1 0\n1 0 0\n1 1 0\n2 0 0\n2 1 0\n";

std::string strip_header(const char* format, const char* index_type, std::size_t vertices) {
  return std::string("ply\nformat ") + format + " 1.0\nelement vertex " + std::to_string(vertices) +
         "\nproperty float x\nproperty float y\nproperty float z\n"
         "element tristrips 1\nproperty list int " +
         index_type + " vertex_indices\nend_header\n";
}

TEST(PlyDialects, AsciiTristripsRestartAlternateAndSkipDegenerates) {
  // Strip 0 1 2 3, a restart, then 2 3 4 4 5 whose last two triangles repeat vertex 4.
  std::string f = strip_header("ascii", "int", 6) + kStripVertices + "10 0 1 2 3 -1 2 3 4 4 5\n";
  ReadResult r = read_mesh(f, std::nullopt, "strips.ply");
  EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}, {2, 1, 3}, {2, 3, 4}}));
  // One strip over all six vertices: four triangles, all wound the same way.
  std::string g = strip_header("ascii", "int", 6) + kStripVertices + "6 0 1 2 3 4 5\n";
  ReadResult s = read_mesh(g, std::nullopt, "strip.ply");
  ASSERT_EQ(s.mesh.faces.size(), 4u);
  for (const Triangle& t : s.mesh.faces) EXPECT_LT(winding_z(s.mesh, t), 0.0f);
}

TEST(PlyDialects, BinaryTristripsInBothByteOrders) {
  for (bool big : {false, true}) {
    Bytes b{big, strip_header(big ? "binary_big_endian" : "binary_little_endian", "uint", 6)};
    const float xy[6][2] = {{0, 0}, {0, 1}, {1, 0}, {1, 1}, {2, 0}, {2, 1}};
    for (const auto& p : xy) b.put(p[0]).put(p[1]).put(0.0f);
    // An unsigned index type writes the restart -1 as 4294967295.
    const std::uint32_t idx[] = {0, 1, 2, 3, 0xffffffffu, 2, 3, 4, 5};
    b.put(std::int32_t(9));
    for (std::uint32_t i : idx) b.put(i);
    ReadResult r = read_mesh(b.s, std::nullopt, big ? "be.ply" : "le.ply");
    EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}, {2, 1, 3}, {2, 3, 4}, {4, 3, 5}}))
        << (big ? "big endian" : "little endian");
  }
}

TEST(PlyDialects, OneLongStripLikeAScan) {
  // A 2 x 20000 grid as one strip of 40000 indices (a scan's strip far exceeds the 1e6-free
  // list lengths of faces): 39998 triangles.
  const std::uint32_t columns = 20000;
  Bytes b{false, strip_header("binary_little_endian", "int", 2 * columns)};
  for (std::uint32_t c = 0; c < columns; ++c)
    for (float y : {0.0f, 1.0f}) b.put(float(c)).put(y).put(0.0f);
  b.put(std::int32_t(2 * columns));
  for (std::uint32_t i = 0; i < 2 * columns; ++i) b.put(std::int32_t(i));
  ReadResult r = read_mesh(b.s, std::nullopt, "scan.ply");
  EXPECT_EQ(r.mesh.positions.size(), 40000u);
  EXPECT_EQ(r.mesh.faces.size(), 39998u);
}

TEST(PlyDialects, VertexIndexOrIndicesAndColourTypes) {
  // uchar, ushort and float colours; face lists named either way; big-endian ushort colours.
  const std::string head =
      "ply\nformat ascii 1.0\nelement vertex 3\n"
      "property float x\nproperty float y\nproperty float z\n";
  const std::string tail = "element face 1\nproperty list uchar int ";
  struct Case {
    const char* type;
    const char* list_name;
    const char* values;
    float expected_red;
  } cases[] = {{"uchar", "vertex_indices", "51", 0.2f},
               {"ushort", "vertex_index", "32768", 32768.0f / 65535.0f},
               {"float", "vertex_indices", "0.25", 0.25f}};
  for (const Case& c : cases) {
    std::string t = std::string(c.type);
    std::string f = head + "property " + t + " red\nproperty " + t + " green\nproperty " + t +
                    " blue\n" + tail + c.list_name + "\nend_header\n";
    for (int i = 0; i < 3; ++i)
      f += std::to_string(i) + " " + std::to_string(i == 2) + " 0 " + c.values + " 0 0\n";
    f += "3 0 1 2\n";
    ReadResult r = read_mesh(f, std::nullopt, "colours.ply");
    ASSERT_EQ(r.mesh.faces.size(), 1u) << c.type << " " << c.list_name;
    ASSERT_TRUE(r.mesh.has_colors()) << c.type;
    EXPECT_FLOAT_EQ(r.mesh.colors[2][0], c.expected_red) << c.type;
  }
  Bytes b{true,
          "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\n"
          "property float y\nproperty float z\nproperty ushort red\nproperty ushort green\n"
          "property ushort blue\nelement face 1\nproperty list uchar int vertex_index\n"
          "end_header\n"};
  for (int i = 0; i < 3; ++i)
    b.put(float(i))
        .put(float(i == 2))
        .put(0.0f)
        .put(std::uint16_t(65535))
        .put(std::uint16_t(0))
        .put(std::uint16_t(13107));
  b.s += char(3);
  b.put(std::int32_t(0)).put(std::int32_t(1)).put(std::int32_t(2));
  ReadResult r = read_mesh(b.s, std::nullopt, "be16.ply");
  EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}}));
  EXPECT_FLOAT_EQ(r.mesh.colors[1][0], 1.0f);
  EXPECT_FLOAT_EQ(r.mesh.colors[1][2], 0.2f);
}

TEST(ObjDialects, MaterialsGroupsNegativeIndicesAndContinuations) {
  const std::string f =
      "mtllib scan.mtl\ng part1\nusemtl red\nv 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nvt 1 0\n"
      "vt 1 1\nvn 0 0 1\ns 1\nf 1/1/1 2/2/1 3/3/1\ng part2\nusemtl blue\nv 0 1 0\n"
      "f -4/1 -2/3 -1/1\no other\nv 2 0 0 \\\n  \nf 2 5 \\\n 3\n";
  ReadResult r = read_mesh(f, std::nullopt, "parts.obj");
  EXPECT_EQ(r.mesh.positions.size(), 5u);
  EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}, {0, 2, 3}, {1, 4, 2}}));
  EXPECT_EQ(r.mesh.positions[4], (Vec3f{2, 0, 0}));
  // A continuation inside a vertex: "v 1 \\\n 2 3" is one vertex at (1, 2, 3).
  ReadResult c = read_mesh("v 1 \\\n2 3\nv 0 0 0\nv 0 1 0\nf 1 2 3\n", Format::Obj, "cont.obj");
  ASSERT_EQ(c.mesh.positions.size(), 3u);
  EXPECT_EQ(c.mesh.positions[0], (Vec3f{1, 2, 3}));
}

TEST(ObjDialects, FacesWithTwoCornersAreSkippedLikePlyAndOff) {
  const std::string expected = "1 faces with fewer than 3 vertices skipped";
  ReadResult obj = read_mesh("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nf 1 2 3\n", Format::Obj, "a.obj");
  ReadResult off =
      read_mesh("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n3 0 1 2\n", std::nullopt, "a.off");
  ReadResult ply = read_mesh(
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n2 0 1\n3 0 1 2\n",
      std::nullopt, "a.ply");
  for (const ReadResult* r : {&obj, &off, &ply}) {
    EXPECT_EQ(r->mesh.faces, (std::vector<Triangle>{{0, 1, 2}})) << format_name(r->format);
    EXPECT_TRUE(has_warning(*r, expected)) << format_name(r->format);
  }
}

TEST(StlDialects, SeveralSolidsAreAllRead) {
  const std::string facet = "facet normal 0 0 1\n outer loop\n";
  std::string f = "solid part_a\n" + facet +
                  "  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\n"
                  "endsolid part_a\n\nsolid part_b\n" +
                  facet + "  vertex 1 0 0\n  vertex 1 1 0\n  vertex 0 1 0\n endloop\nendfacet\n" +
                  facet +
                  "  vertex 5 5 5\n  vertex 6 5 5\n  vertex 5 6 5\n endloop\nendfacet\n"
                  "endsolid part_b\n";
  ReadResult r = read_mesh(f, std::nullopt, "assembly.stl");
  EXPECT_EQ(r.mesh.faces.size(), 3u);
  EXPECT_EQ(r.mesh.positions.size(), 7u);  // the first two solids share an edge: welded
  EXPECT_TRUE(r.warnings.empty());
  // A second solid left open is a truncated file, named as such.
  EXPECT_NE(error_of(f + "solid part_c\n" + facet, std::nullopt, "open.stl").find("solid 3"),
            std::string::npos);
}

TEST(StlDialects, BinaryTwoTrianglesWelded) {
  Bytes b{false, std::string(80, ' ')};
  b.s.replace(0, 3, kBom);  // a header that starts like a BOM is still a binary header
  b.put(std::uint32_t(2));
  const float tris[2][9] = {{0, 0, 0, 1, 0, 0, 0, 1, 0}, {1, 0, 0, 1, 1, 0, 0, 1, 0}};
  for (const auto& t : tris) {
    b.put(0.0f).put(0.0f).put(1.0f);
    for (float v : t) b.put(v);
    b.put(std::uint16_t(0));
  }
  ReadResult r = read_mesh(b.s, std::nullopt, "two.stl");
  EXPECT_EQ(r.mesh.positions.size(), 4u);
  EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}, {1, 3, 2}}));
}

TEST(OffDialects, CoffWithAlphaAndOffWithoutKeyword) {
  ReadResult coff =
      read_mesh("COFF\n3 1 0\n0 0 0 255 0 0 128\n1 0 0 0 255 0 0\n0 1 0 0 0 51 255\n3 0 1 2\n",
                std::nullopt, "alpha.coff");
  ASSERT_TRUE(coff.mesh.has_colors());
  EXPECT_FLOAT_EQ(coff.mesh.colors[0][0], 1.0f);
  EXPECT_FLOAT_EQ(coff.mesh.colors[2][2], 0.2f);
  const std::string bare = "4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n";
  for (std::optional<Format> f : {std::optional<Format>(), std::optional<Format>(Format::Off)}) {
    ReadResult r = read_mesh(bare, f, "bare.off");
    EXPECT_EQ(r.format, Format::Off);
    EXPECT_EQ(r.mesh.positions.size(), 4u);
    EXPECT_EQ(r.mesh.faces, (std::vector<Triangle>{{0, 1, 2}, {0, 2, 3}}));
  }
  // Two counts only (no edge count), after a comment.
  EXPECT_EQ(read_mesh("# tool\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", Format::Off, "two.off")
                .mesh.faces.size(),
            1u);
}

TEST(BomDialects, EveryTextFormatSkipsIt) {
  const std::string obj = "v 5 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  ReadResult o = read_mesh(kBom + obj, std::nullopt, "bom.obj");
  ASSERT_EQ(o.mesh.positions.size(), 3u);
  EXPECT_EQ(o.mesh.positions[0], (Vec3f{5, 0, 0}));
  EXPECT_EQ(o.mesh.faces, (std::vector<Triangle>{{0, 1, 2}}));
  const std::string off = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  const std::string stl =
      "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
      "endloop\nendfacet\nendsolid x\n";
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
  for (const std::string* text : {&off, &stl, &ply}) {
    for (std::optional<Format> f : {std::optional<Format>(), sniff_format(*text)}) {
      ReadResult r = read_mesh(kBom + *text, f, "bom");
      EXPECT_EQ(r.mesh.positions.size(), 3u) << text->substr(0, 5);
      EXPECT_EQ(r.mesh.faces.size(), 1u) << text->substr(0, 5);
    }
  }
}

TEST(MessageText, IntegersAsIntegersAndGarbageEscaped) {
  // A binary face list whose uint count reads 4294967295.
  Bytes b{false,
          "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
          "property float y\nproperty float z\nelement face 1\n"
          "property list uint int vertex_indices\nend_header\n"};
  for (int i = 0; i < 9; ++i) b.put(0.0f);
  b.put(std::uint32_t(0xffffffffu));
  b.s += std::string(64, '\0');
  std::string e = error_of(b.s, std::nullopt, "len.ply");
  EXPECT_NE(e.find("invalid list length 4294967295"), std::string::npos) << e;
  EXPECT_EQ(e.find("4294967295."), std::string::npos) << e;
  std::string idx = error_of(
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar float vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n",
      std::nullopt, "idx.ply");
  EXPECT_NE(idx.find("index 1.5 is not"), std::string::npos) << idx;
  // Binary garbage echoed from a header: escaped, and cut short.
  std::string junk =
      "ply\nformat ascii 1.0\n\x01\x02\xff" + std::string(500, '\x80') + "\nend_header\n";
  std::string g = error_of(junk, Format::Ply, "junk.ply");
  EXPECT_NE(g.find("'\\x01\\x02\\xff\\x80"), std::string::npos) << g;
  EXPECT_LT(g.size(), 120u) << g;
  EXPECT_TRUE(std::all_of(g.begin(), g.end(), [](char c) { return c >= 0x20 && c < 0x7f; }));
}

class PathChecks : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::temp_directory_path() / ("fusion-dialects-" + std::to_string(::getpid()));
    fs::create_directories(dir);
  }
  void TearDown() override { fs::remove_all(dir); }
  std::string error_of_path(const fs::path& p) {
    try {
      read_mesh(p);
    } catch (const FormatError& e) {
      return e.what();
    }
    return "(accepted)";
  }
  fs::path dir;
};

TEST_F(PathChecks, DirectoryFifoDeviceAndHugeFileAreRefusedByName) {
  fs::create_directory(dir / "dir.ply");
  std::string d = error_of_path(dir / "dir.ply");
  EXPECT_NE(d.find((dir / "dir.ply").string() + ": is a directory"), std::string::npos) << d;

  // A FIFO with no writer: refused at once, not waited on. Should the read block, a writer
  // opening and closing it after 3 s lets it end, so the test fails instead of hanging.
  const fs::path fifo = dir / "pipe.obj";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  std::atomic<bool> done{false};
  std::thread unblock([&] {
    for (int i = 0; i < 30 && !done; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (!done) ::close(::open(fifo.c_str(), O_RDWR));
  });
  auto t0 = std::chrono::steady_clock::now();
  std::string p = error_of_path(fifo);
  done = true;
  unblock.join();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 1.0);
  EXPECT_NE(p.find("is a named pipe (FIFO)"), std::string::npos) << p;

  if (fs::exists("/dev/zero")) {
    std::string z = error_of_path("/dev/zero");
    EXPECT_NE(z.find("/dev/zero: is a character device"), std::string::npos) << z;
  }

  // A sparse file one byte over the limit: refused from its size, nothing read.
  const fs::path huge = dir / "huge.ply";
  { std::ofstream(huge).put('p'); }
  fs::resize_file(huge, kMaxMeshFileBytes + 1);
  std::string h = error_of_path(huge);
  EXPECT_NE(h.find("is 4294967297 bytes, more than the 4 GiB"), std::string::npos) << h;
}

}  // namespace
}  // namespace fusion::mesh
