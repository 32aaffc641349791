#pragma once
// Parsing helpers shared by the format readers (internal to mesh/).

#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <system_error>

#include "mesh/io.hpp"

namespace fusion::mesh::detail {

[[noreturn]] inline void fail(const std::string& name, const std::string& what) {
  throw FormatError(name + ": " + what);
}

/// Bytes from a file for an error message, quoted, at most about 40 characters (a corrupt file
/// can hold megabytes in one "token"), with anything but printable ASCII written as \xNN so
/// binary garbage never reaches a terminal raw.
inline std::string quote(std::string_view tok) {
  constexpr std::size_t kShown = 40;
  static constexpr char kHex[] = "0123456789abcdef";
  // Appended piece by piece: GCC 12 warns falsely (-Wrestrict) on "'" + std::string(...).
  std::string out;
  out.reserve(kShown + 8);
  out += '\'';
  std::size_t i = 0;
  for (; i < tok.size() && out.size() <= kShown; ++i) {
    const auto c = static_cast<unsigned char>(tok[i]);
    if (c >= 0x20 && c < 0x7f && c != '\\') {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  if (i < tok.size()) out += "...";
  out += '\'';
  return out;
}

/// A number read from a file, for a message: whole numbers as integers ("4294967295", not
/// "4294967295.000000"), others in their shortest form ("0.5", "-nan").
inline std::string number_text(double v) {
  if (std::isfinite(v) && v == std::floor(v) && std::fabs(v) < 9.007199254740992e15)
    return std::to_string(static_cast<long long>(v));
  char buf[32];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, p);
}

/// The UTF-8 byte order mark some Windows tools put before text.
inline constexpr std::string_view kUtf8Bom = "\xEF\xBB\xBF";

inline bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
}

/// Lines of a text file, with '\r' stripped and 1-based line numbers for messages.
class Lines {
 public:
  Lines(std::string_view data, std::string name)
      : p_(data.data()), end_(p_ + data.size()), name_(std::move(name)) {}
  /// The next line, false at the end of the data.
  bool next(std::string_view& line) {
    if (p_ >= end_) return false;
    const char* nl = static_cast<const char*>(std::memchr(p_, '\n', end_ - p_));
    const char* e = nl ? nl : end_;
    line = std::string_view(p_, e - p_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    p_ = nl ? nl + 1 : end_;
    ++number_;
    return true;
  }
  std::size_t number() const { return number_; }
  /// What is left after the last line returned.
  std::string_view rest() const { return {p_, std::size_t(end_ - p_)}; }
  [[noreturn]] void fail(const std::string& what) const {
    detail::fail(name_, "line " + std::to_string(number_) + ": " + what);
  }
  const std::string& name() const { return name_; }

 private:
  const char* p_;
  const char* end_;
  std::string name_;
  std::size_t number_ = 0;
};

/// Whitespace-separated tokens of one line (or of any text).
class Tokens {
 public:
  explicit Tokens(std::string_view s) : s_(s) {}
  bool next(std::string_view& tok) {
    while (i_ < s_.size() && is_space(s_[i_])) ++i_;
    if (i_ >= s_.size()) return false;
    std::size_t j = i_;
    while (j < s_.size() && !is_space(s_[j])) ++j;
    tok = s_.substr(i_, j - i_);
    i_ = j;
    return true;
  }
  std::string_view rest() const { return i_ < s_.size() ? s_.substr(i_) : std::string_view{}; }
  std::size_t offset() const { return i_; }

 private:
  std::string_view s_;
  std::size_t i_ = 0;
};

/// Parses a whole token as a number; false if it is not one.
template <class T>
bool parse(std::string_view tok, T& out) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  const char* b = tok.data();
  const char* e = b + tok.size();
  auto [p, ec] = std::from_chars(b, e, out);
  return ec == std::errc() && p == e;
}

/// Shortest text that reads back as exactly `v`.
inline void append_number(std::string& out, float v) {
  char buf[32];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, p);
}
inline void append_number(std::string& out, std::uint64_t v) {
  char buf[32];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, p);
}

template <class T>
void append_raw(std::string& out, T v) {
  static_assert(std::is_trivially_copyable_v<T>);
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out.append(b, sizeof(T));
}

inline std::uint8_t to_u8(float c) {
  if (!(c > 0)) return 0;
  if (c >= 1) return 255;
  return static_cast<std::uint8_t>(c * 255.0f + 0.5f);  // c in (0, 1): rounds to nearest
}

ReadResult read_ply(std::string_view data, const std::string& name);
ReadResult read_off(std::string_view data, const std::string& name);
ReadResult read_obj(std::string_view data, const std::string& name);
ReadResult read_stl(std::string_view data, const std::string& name);
std::string write_ply(const Arrays& m, const WriteOptions& o);
std::string write_off(const Arrays& m, const WriteOptions& o);
std::string write_obj(const Arrays& m, const WriteOptions& o);
std::string write_stl(const Arrays& m, const WriteOptions& o);
std::string write_glb(const Arrays& m, const WriteOptions& o);

/// Appends the fan triangulation of polygon `idx[0..n)` to `faces`.
inline void add_polygon(Arrays& m, const std::uint32_t* idx, std::size_t n) {
  for (std::size_t k = 1; k + 1 < n; ++k) m.faces.push_back({idx[0], idx[k], idx[k + 1]});
}

/// The ascii body shared by PLY and OFF: per vertex "x y z [nx ny nz] [r g b]<colour_suffix>"
/// (shortest round-trip floats, colours as bytes), then per face "3 a b c".
inline void append_ascii_body(std::string& out, const Arrays& m, bool normals, bool colours,
                              const char* colour_suffix = "") {
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    for (int c = 0; c < 3; ++c) {
      if (c) out += ' ';
      append_number(out, m.positions[i][c]);
    }
    if (normals)
      for (int c = 0; c < 3; ++c) out += ' ', append_number(out, m.normals[i][c]);
    if (colours) {
      for (int c = 0; c < 3; ++c)
        out += ' ', append_number(out, std::uint64_t(to_u8(m.colors[i][c])));
      out += colour_suffix;
    }
    out += '\n';
  }
  for (const Triangle& f : m.faces) {
    out += '3';
    for (int c = 0; c < 3; ++c) out += ' ', append_number(out, std::uint64_t(f[c]));
    out += '\n';
  }
}

/// The warnings every polygon reader gives: faces too small to keep, polygons split into triangles.
inline void polygon_warnings(ReadResult& r, std::size_t too_small, std::size_t triangulated) {
  if (too_small)
    r.warnings.push_back(std::to_string(too_small) + " faces with fewer than 3 vertices skipped");
  if (triangulated) r.warnings.push_back(std::to_string(triangulated) + " polygons triangulated");
}

}  // namespace fusion::mesh::detail
