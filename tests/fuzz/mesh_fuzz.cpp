// Mesh files users upload or convert (mesh/io.cpp: PLY, OFF, OBJ, STL): each input read once in
// the format its bytes sniff as and once forced to the format its size picks, then, when read,
// written back as binary PLY and read again. The contract: a FormatError, or a valid mesh that
// survives the round trip with its counts.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <optional>
#include <string_view>

#include "mesh/io.hpp"

using namespace fusion::mesh;

namespace {

void read_and_round_trip(std::string_view bytes, std::optional<Format> format) {
  ReadResult r;
  try {
    r = read_mesh(bytes, format, "fuzz");
  } catch (const FormatError&) {
    return;
  }
  validate(r.mesh, "fuzz (as read)");
  const std::string ply = write_mesh(r.mesh, Format::Ply);
  const ReadResult back = read_mesh(ply, Format::Ply, "fuzz (written)");
  if (back.mesh.vertex_count() != r.mesh.vertex_count() ||
      back.mesh.face_count() != r.mesh.face_count())
    std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  read_and_round_trip(bytes, std::nullopt);
  constexpr Format kForced[] = {Format::Ply, Format::Off, Format::Obj, Format::Stl};
  read_and_round_trip(bytes, kForced[size % 4]);
  return 0;
}
