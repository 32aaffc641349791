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

}  // namespace
}  // namespace fusion::mesh
