#pragma once
// Reading and writing meshes in the formats users bring and viewers take: PLY (ascii, binary
// little and big endian), OFF/COFF, OBJ, STL (ascii and binary) and GLB (binary glTF 2.0,
// write only). Every read validates what it built (finite coordinates, indices in range) and
// fails with a FormatError naming the file, the element and where; it never crashes on garbage,
// empty or truncated input.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

enum class Format { Ply, Off, Obj, Stl, Glb };

/// "ply", "off", "obj", "stl", "glb".
const char* format_name(Format f);
/// The format named by a file's extension (case-insensitive; .coff is OFF); nullopt if unknown.
std::optional<Format> format_from_extension(const std::filesystem::path& path);
/// The format of a file's first bytes ("ply", "OFF"/"COFF", "solid"/binary STL, "glTF", OBJ
/// keywords); nullopt if none fits.
std::optional<Format> sniff_format(std::string_view head);

/// A file that cannot be read: what is wrong and where ("bunny.ply: vertex 12: ...").
class FormatError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ReadResult {
  Arrays mesh;
  Format format = Format::Ply;
  std::vector<std::string> warnings;  // e.g. polygons triangulated, lines or points skipped
};

/// Reads `data` (the whole file) in `format`, or in the sniffed format when unset. `name` is used
/// in messages.
ReadResult read_mesh(std::string_view data, std::optional<Format> format, const std::string& name);
/// Largest mesh file read_mesh reads (4 GiB); bigger ones are refused before reading.
inline constexpr std::uint64_t kMaxMeshFileBytes = std::uint64_t{4} << 30;

/// Reads a file; the format comes from the extension, else from the content. Anything but a
/// regular file (a directory, a FIFO, a device such as /dev/zero) is refused by name, before
/// reading; so is a file over kMaxMeshFileBytes. A leading UTF-8 byte order mark is skipped, here
/// and in the overload above.
ReadResult read_mesh(const std::filesystem::path& path);

struct WriteOptions {
  bool ascii = false;   // PLY and STL: ascii instead of binary
  bool normals = true;  // write vertex normals where the format has them and the mesh has them
  bool colors = true;   // write vertex colours where the format has them and the mesh has them
};

/// Serialises to `format`. STL has no vertex colours; GLB needs faces.
std::string write_mesh(const Arrays& mesh, Format format, const WriteOptions& options = {});
/// Writes a file in the format of its extension (FormatError if unknown), atomically: to a
/// temporary beside it, then renamed.
void write_mesh(const Arrays& mesh, const std::filesystem::path& path,
                const WriteOptions& options = {});

/// Throws FormatError when a coordinate, colour or normal is NaN/Inf or an index is out of range,
/// naming the first offender and how many there are.
void validate(const Arrays& mesh, const std::string& name);

}  // namespace fusion::mesh
