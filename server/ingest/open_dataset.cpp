#include "server/ingest/open_dataset.hpp"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>

#include "server/ingest/image.hpp"
#include "server/ingest/kinect/kcap.hpp"
#include "server/ingest/kinect/kcap_source.hpp"
#include "server/ingest/seven_scenes.hpp"
#include "server/ingest/tum.hpp"

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;

std::string size_text(std::uint32_t w, std::uint32_t h) {
  return std::to_string(w) + "x" + std::to_string(h);
}

std::string_view trim(std::string_view s) {
  const auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  while (!s.empty() && blank(s.front())) s.remove_prefix(1);
  while (!s.empty() && blank(s.back())) s.remove_suffix(1);
  return s;
}

bool is_tum(const fs::path& dir) {
  std::error_code ec;
  return fs::is_regular_file(dir / "rgb.txt", ec) && fs::is_regular_file(dir / "depth.txt", ec);
}

}  // namespace

namespace detail {

std::string read_text_file(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw DatasetError(path.string() +
                       (fs::exists(path, ec) ? ": not a regular file" : ": no such file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DatasetError(path.string() + ": cannot open: " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw DatasetError(path.string() + ": read error");
  return std::move(text).str();
}

std::vector<std::string_view> split_lines(std::string_view text) {
  std::vector<std::string_view> lines;
  while (!text.empty()) {
    const std::size_t end = text.find('\n');
    std::string_view line = text.substr(0, end);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    lines.push_back(line);
    if (end == std::string_view::npos) break;
    text.remove_prefix(end + 1);
  }
  return lines;
}

std::vector<std::string_view> split_blanks(std::string_view line) {
  std::vector<std::string_view> tokens;
  const auto blank = [](char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f';
  };
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && blank(line[i])) ++i;
    const std::size_t start = i;
    while (i < line.size() && !blank(line[i])) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
  return tokens;
}

std::optional<double> parse_double(std::string_view token) {
  if (token.size() > 1 && token.front() == '+' && token[1] != '-' && token[1] != '+')
    token.remove_prefix(1);
  if (token.empty()) return std::nullopt;
  double value = 0;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || end != token.data() + token.size()) return std::nullopt;
  return value;
}

std::string folder_name(const fs::path& dir) {
  std::error_code ec;
  fs::path p = fs::absolute(dir, ec);
  if (ec) p = dir;
  p = p.lexically_normal();
  if (!p.has_filename()) p = p.parent_path();
  return p.filename().string();
}

}  // namespace detail

proto::Intrinsics parse_intrinsics(std::string_view text) {
  const auto fail = [&](const std::string& why) {
    throw std::invalid_argument("intrinsics \"" + std::string(text) + "\": " + why +
                                "; expected fx,fy,cx,cy in pixels, e.g. 525,525,319.5,239.5");
  };
  std::vector<std::string_view> parts;
  std::string_view rest = text;
  while (true) {
    const std::size_t comma = rest.find(',');
    parts.push_back(trim(rest.substr(0, comma)));
    if (comma == std::string_view::npos) break;
    rest.remove_prefix(comma + 1);
  }
  if (parts.size() != 4)
    fail("expected 4 comma-separated numbers, got " + std::to_string(parts.size()));
  float v[4];
  for (int i = 0; i < 4; ++i) {
    const std::optional<double> d = detail::parse_double(parts[i]);
    const std::string quoted = std::string(1, '"').append(parts[i]).append(1, '"');
    if (!d) fail(quoted + " is not a number");
    if (!std::isfinite(*d) || std::fabs(*d) > 1e7) fail(quoted + " is out of range");
    v[i] = static_cast<float>(*d);
  }
  if (!(v[0] > 0) || !(v[1] > 0)) fail("fx and fy must be positive");
  proto::Intrinsics k;
  k.fx = v[0];
  k.fy = v[1];
  k.cx = v[2];
  k.cy = v[3];
  return k;
}

IndexedSource::IndexedSource(DatasetIndex index, const DatasetOptions& options)
    : index_(std::move(index)), color_mismatch_(options.color_mismatch) {
  if (index_.frames.empty()) throw DatasetError(index_.name + ": the dataset has no frames");
  const proto::Intrinsics& k = index_.intrinsics;
  if (!(k.fx > 0) || !(k.fy > 0) || !std::isfinite(k.fx) || !std::isfinite(k.fy) ||
      !std::isfinite(k.cx) || !std::isfinite(k.cy))
    throw DatasetError(index_.name + ": intrinsics need finite fx, fy > 0 and finite cx, cy");
  const Image16 first = read_png16(index_.frames.front().depth);
  index_.intrinsics.width = first.width;
  index_.intrinsics.height = first.height;
  if (index_.default_intrinsics && (first.width != 640 || first.height != 480)) {
    index_.warnings.push_back("depth images are " + size_text(first.width, first.height) +
                              " but the default intrinsics are for 640x480; pass the camera's "
                              "intrinsics (fx,fy,cx,cy)");
  }
}

proto::Frame IndexedSource::frame(std::size_t i) const {
  if (i >= index_.frames.size()) {
    throw std::out_of_range(index_.name + ": frame " + std::to_string(i) + " out of range (" +
                            std::to_string(index_.frames.size()) + " frames)");
  }
  const IndexEntry& e = index_.frames[i];
  const std::uint32_t w = index_.intrinsics.width, h = index_.intrinsics.height;
  proto::Frame f;
  f.intrinsics = index_.intrinsics;
  f.depth_scale = index_.depth_scale;
  f.timestamp = e.timestamp;
  f.T_world_camera = e.T_world_camera;

  Image16 depth = read_png16(e.depth);
  if (depth.width != w || depth.height != h) {
    throw DatasetError(e.depth.string() + ": depth image is " +
                       size_text(depth.width, depth.height) + ", but the first frame's (" +
                       index_.frames.front().depth.filename().string() + ") is " + size_text(w, h));
  }
  if (index_.invalid_depth)
    std::replace(depth.pixels.begin(), depth.pixels.end(), *index_.invalid_depth, std::uint16_t{0});
  f.depth = std::move(depth.pixels);

  if (!e.color.empty()) {
    Image8 color = read_color(e.color);
    if (color.width != w || color.height != h) {
      if (color_mismatch_ == DatasetOptions::ColorMismatch::Refuse) {
        throw DatasetError(e.color.string() + ": colour image is " +
                           size_text(color.width, color.height) + " but its depth image is " +
                           size_text(w, h) + "; colour must be registered to depth at its size");
      }
      const std::string size = size_text(color.width, color.height);
      color = resize_bilinear(color, w, h);
      std::lock_guard lock(mutex_);
      if (!warned_resize_) {
        warned_resize_ = true;
        runtime_warnings_.push_back("colour images are resized (bilinear) to the depth size " +
                                    size_text(w, h) + "; the first, " +
                                    e.color.filename().string() + ", is " + size);
      }
    }
    f.color = std::move(color.pixels);
  }
  return f;
}

std::vector<std::string> IndexedSource::warnings() const {
  std::vector<std::string> all = index_.warnings;
  std::lock_guard lock(mutex_);
  all.insert(all.end(), runtime_warnings_.begin(), runtime_warnings_.end());
  return all;
}

std::unique_ptr<FrameSource> open_dataset(const fs::path& dir, const DatasetOptions& options) {
  std::error_code ec;
  const fs::file_status status = fs::status(dir, ec);
  if (!fs::exists(status)) throw DatasetError(dir.string() + ": no such directory");
  // A Kinect capture (.kcap) is a dataset in one file.
  if (fs::is_regular_file(status) && (dir.extension() == ".kcap" || kinect::is_kcap_file(dir)))
    return kinect::open_kcap(dir, options);
  if (!fs::is_directory(status)) throw DatasetError(dir.string() + ": not a directory");

  if (is_tum(dir)) return open_tum(dir, options);
  if (looks_like_seven_scenes(dir)) return open_seven_scenes(dir, options);

  const bool rgb = fs::exists(dir / "rgb.txt", ec), depth = fs::exists(dir / "depth.txt", ec);
  if (rgb != depth) {
    throw DatasetError(dir.string() + ": has " +
                       (rgb ? "rgb.txt but no depth.txt" : "depth.txt but no rgb.txt") +
                       "; a TUM RGB-D folder needs both");
  }
  std::string message = dir.string() +
                        ": not a recognised dataset; expected rgb.txt and depth.txt (TUM RGB-D) "
                        "or frame-NNNNNN.depth.png files (7-Scenes / tsdf-fusion)";
  // 7-Scenes scenes hold seq-NN folders: point at the datasets one level down.
  std::vector<std::string> inside;
  bool empty = true;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    empty = false;
    std::error_code sub;
    if (it->is_directory(sub) && (is_tum(it->path()) || looks_like_seven_scenes(it->path())))
      inside.push_back(it->path().filename().string());
  }
  if (empty) message += " (the folder is empty)";
  if (!inside.empty()) {
    std::sort(inside.begin(), inside.end());
    message += "; these subfolders are datasets:";
    for (std::size_t i = 0; i < inside.size() && i < 8; ++i) message += " " + inside[i];
    if (inside.size() > 8) message += " ...";
  }
  throw DatasetError(message);
}

}  // namespace fusion::ingest
