#include "mesh/io.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <system_error>

#include "mesh/io_detail.hpp"

namespace fusion::mesh {

const char* format_name(Format f) {
  switch (f) {
    case Format::Ply:
      return "ply";
    case Format::Off:
      return "off";
    case Format::Obj:
      return "obj";
    case Format::Stl:
      return "stl";
    case Format::Glb:
      return "glb";
  }
  return "?";
}

std::optional<Format> format_from_extension(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".ply") return Format::Ply;
  if (ext == ".off" || ext == ".coff") return Format::Off;
  if (ext == ".obj") return Format::Obj;
  if (ext == ".stl") return Format::Stl;
  if (ext == ".glb") return Format::Glb;
  return std::nullopt;
}

namespace {

// Binary STL has no magic: its size, 84 + 50 bytes per triangle counted at byte 80, tells it.
bool binary_stl_size(std::string_view data) {
  if (data.size() < 84) return false;
  std::uint32_t n;
  std::memcpy(&n, data.data() + 80, 4);
  return 84 + 50ull * n == data.size();
}

// The text without a leading UTF-8 byte order mark; a binary STL (whose 80-byte header may start
// with anything) is left whole.
std::string_view without_bom(std::string_view data) {
  if (data.substr(0, detail::kUtf8Bom.size()) == detail::kUtf8Bom && !binary_stl_size(data))
    data.remove_prefix(detail::kUtf8Bom.size());
  return data;
}

// OFF without its optional keyword starts with "vertices faces [edges]".
bool counts_line(std::string_view line) {
  detail::Tokens t(line);
  std::string_view tok;
  int n = 0;
  std::uint64_t v;
  while (t.next(tok)) {
    if (!detail::parse(tok, v)) return false;
    ++n;
  }
  return n == 2 || n == 3;
}

}  // namespace

std::optional<Format> sniff_format(std::string_view head) {
  const std::string_view raw = head;
  head = without_bom(head);
  auto starts = [&](std::string_view s) { return head.substr(0, s.size()) == s; };
  if (starts("ply\n") || starts("ply\r\n")) return Format::Ply;
  if (starts("glTF")) return Format::Glb;
  if (binary_stl_size(raw)) return Format::Stl;
  // First token of the first non-comment line.
  detail::Lines lines(head.substr(0, 4096), "");
  std::string_view line, tok;
  while (lines.next(line)) {
    detail::Tokens t(line);
    if (!t.next(tok)) continue;
    if (tok.front() == '#') continue;
    if (tok == "solid") return Format::Stl;
    std::string_view k = tok;
    if (k.substr(0, 2) == "ST") k.remove_prefix(2);
    if (!k.empty() && k.front() == 'C') k.remove_prefix(1);
    if (!k.empty() && k.front() == 'N') k.remove_prefix(1);
    if (k == "OFF" || counts_line(line)) return Format::Off;
    if (tok == "v" || tok == "vn" || tok == "vt" || tok == "f" || tok == "o" || tok == "g" ||
        tok == "mtllib" || tok == "usemtl" || tok == "s")
      return Format::Obj;
    return std::nullopt;
  }
  return std::nullopt;
}

void validate(const Arrays& m, const std::string& name) {
  auto finite = [](const Vec3f& v) {
    return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
  };
  auto check_vec = [&](const std::vector<Vec3f>& vs, const char* what) {
    std::size_t bad = 0, first = 0;
    for (std::size_t i = 0; i < vs.size(); ++i)
      if (!finite(vs[i]) && bad++ == 0) first = i;
    if (bad)
      detail::fail(name, std::to_string(bad) + " vertices have a NaN or infinite " + what +
                             " (first: vertex " + std::to_string(first) + ")");
  };
  check_vec(m.positions, "coordinate");
  check_vec(m.colors, "colour");
  check_vec(m.normals, "normal");
  if (!m.colors.empty() && m.colors.size() != m.positions.size())
    detail::fail(name, "colour count does not match vertex count");
  if (!m.normals.empty() && m.normals.size() != m.positions.size())
    detail::fail(name, "normal count does not match vertex count");
  const std::size_t n = m.positions.size();
  std::size_t bad = 0, first = 0;
  std::uint32_t first_index = 0;
  for (std::size_t f = 0; f < m.faces.size(); ++f)
    for (std::uint32_t i : m.faces[f])
      if (i >= n && bad++ == 0) first = f, first_index = i;
  if (bad)
    detail::fail(name, std::to_string(bad) + " face indices are out of range (first: face " +
                           std::to_string(first) + " refers to vertex " +
                           std::to_string(first_index) + ", but there are " + std::to_string(n) +
                           " vertices)");
}

ReadResult read_mesh(std::string_view data, std::optional<Format> format, const std::string& name) {
  if (data.empty()) detail::fail(name, "empty file");
  data = without_bom(data);
  if (!format) format = sniff_format(data);
  if (!format) detail::fail(name, "unrecognised mesh format (expected PLY, OFF, OBJ or STL)");
  ReadResult r;
  switch (*format) {
    case Format::Ply:
      r = detail::read_ply(data, name);
      break;
    case Format::Off:
      r = detail::read_off(data, name);
      break;
    case Format::Obj:
      r = detail::read_obj(data, name);
      break;
    case Format::Stl:
      r = detail::read_stl(data, name);
      break;
    case Format::Glb:
      detail::fail(name, "reading GLB is not supported (fusiond writes GLB for browsers)");
  }
  if (r.mesh.positions.empty()) detail::fail(name, "the file holds no vertices");
  validate(r.mesh, name);
  return r;
}

namespace {

const char* file_kind(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a named pipe (FIFO)";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

// Closes a file descriptor on every path out.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

// The whole of a regular file of at most kMaxMeshFileBytes. The file is opened without blocking
// (a FIFO would wait for a writer forever) and checked through its descriptor, so what is read is
// what was checked.
std::string read_regular_file(const std::filesystem::path& path) {
  const std::string name = path.string();
  Fd f;
  f.fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (f.fd < 0) detail::fail(name, "cannot open: " + std::string(std::strerror(errno)));
  struct stat st {};
  if (::fstat(f.fd, &st) != 0)
    detail::fail(name, "cannot stat: " + std::string(std::strerror(errno)));
  if (!S_ISREG(st.st_mode))
    detail::fail(name, std::string("is ") + file_kind(st.st_mode) + ", not a mesh file");
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (size > kMaxMeshFileBytes)
    detail::fail(name, "is " + std::to_string(size) + " bytes, more than the " +
                           std::to_string(kMaxMeshFileBytes >> 30) + " GiB a mesh file may have");
  ::fcntl(f.fd, F_SETFL, ::fcntl(f.fd, F_GETFL) & ~O_NONBLOCK);
  std::string data(static_cast<std::size_t>(size), '\0');
  std::size_t got = 0;
  while (got < data.size()) {
    const ssize_t n = ::read(f.fd, data.data() + got, data.size() - got);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) detail::fail(name, "read error: " + std::string(std::strerror(errno)));
    if (n == 0) break;  // shrank while being read: what is there is read, and checked as usual
    got += static_cast<std::size_t>(n);
  }
  data.resize(got);
  return data;
}

}  // namespace

ReadResult read_mesh(const std::filesystem::path& path) {
  const std::string name = path.string();
  const std::string data = read_regular_file(path);
  auto ext = format_from_extension(path);
  if (ext && *ext != Format::Glb) {
    // A wrong extension is common (an OFF saved as .ply); trust the content when it is clear.
    auto sniffed = sniff_format(data);
    return read_mesh(data, sniffed ? sniffed : ext, name);
  }
  return read_mesh(data, std::nullopt, name);
}

std::string write_mesh(const Arrays& mesh, Format format, const WriteOptions& options) {
  validate(mesh, "mesh to write");
  switch (format) {
    case Format::Ply:
      return detail::write_ply(mesh, options);
    case Format::Off:
      return detail::write_off(mesh, options);
    case Format::Obj:
      return detail::write_obj(mesh, options);
    case Format::Stl:
      return detail::write_stl(mesh, options);
    case Format::Glb:
      return detail::write_glb(mesh, options);
  }
  return {};
}

void write_mesh(const Arrays& mesh, const std::filesystem::path& path,
                const WriteOptions& options) {
  auto format = format_from_extension(path);
  if (!format)
    throw FormatError(path.string() + ": unknown extension (use .ply, .off, .obj, .stl or .glb)");
  std::string bytes = write_mesh(mesh, *format, options);
  std::filesystem::path tmp = path;
  tmp += ".tmp" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw FormatError(path.string() + ": cannot write: " + std::strerror(errno));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw FormatError(path.string() + ": write failed (disk full?)");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    throw FormatError(path.string() + ": cannot replace: " + ec.message());
  }
}

}  // namespace fusion::mesh
