#include "server/ingest/seven_scenes.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;

constexpr std::string_view kPrefix = "frame-";
constexpr std::string_view kDepthSuffix = ".depth.png";

// A frame-<digits>.depth.png file: its index and its "frame-<digits>" stem.
struct FrameFile {
  std::uint64_t index = 0;
  std::string stem;
};

std::optional<FrameFile> parse_depth_name(std::string_view name) {
  if (name.size() <= kPrefix.size() + kDepthSuffix.size() || !name.starts_with(kPrefix) ||
      !name.ends_with(kDepthSuffix))
    return std::nullopt;
  const std::string_view digits =
      name.substr(kPrefix.size(), name.size() - kPrefix.size() - kDepthSuffix.size());
  if (!std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::nullopt;
  FrameFile f;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), f.index);
  if (ec != std::errc() || end != digits.data() + digits.size()) return std::nullopt;
  f.stem = std::string(name.substr(0, name.size() - kDepthSuffix.size()));
  return f;
}

bool is_file(const fs::path& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

// All numbers of a small text file; DatasetError naming it at the first token that is not one.
std::vector<double> read_numbers(const fs::path& path) {
  const std::string text = detail::read_text_file(path);
  std::vector<double> values;
  for (std::string_view token : detail::split_blanks(text)) {
    const std::optional<double> v = detail::parse_double(token);
    if (!v) {
      throw DatasetError(path.string() + ": \"" + std::string(token.substr(0, 40)) +
                         "\" is not a number");
    }
    values.push_back(*v);
  }
  return values;
}

}  // namespace

bool looks_like_seven_scenes(const fs::path& dir) {
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (parse_depth_name(it->path().filename().string())) return true;
  }
  return false;
}

std::optional<proto::Pose> read_pose_file(const fs::path& path) {
  const std::vector<double> v = read_numbers(path);
  if (v.size() != 16) {
    throw DatasetError(path.string() + ": expected a 4x4 matrix (16 numbers), found " +
                       std::to_string(v.size()) + " numbers");
  }
  if (!std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); }))
    return std::nullopt;
  if (std::fabs(v[12]) > 1e-3 || std::fabs(v[13]) > 1e-3 || std::fabs(v[14]) > 1e-3 ||
      std::fabs(v[15] - 1) > 1e-3) {
    throw DatasetError(path.string() + ": not a rigid transform (last row is not 0 0 0 1)");
  }
  proto::Pose pose;
  std::copy(v.begin(), v.end(), pose.begin());
  return pose;
}

proto::Intrinsics read_camera_intrinsics(const fs::path& path) {
  const std::vector<double> v = read_numbers(path);
  if (v.size() != 9 ||
      !std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); })) {
    throw DatasetError(path.string() +
                       ": expected a 3x3 matrix K (fx 0 cx / 0 fy cy / 0 0 1), found " +
                       std::to_string(v.size()) + " numbers");
  }
  if (!(v[0] > 0) || !(v[4] > 0))
    throw DatasetError(path.string() + ": fx and fy must be positive");
  proto::Intrinsics k;
  k.fx = static_cast<float>(v[0]);
  k.cx = static_cast<float>(v[2]);
  k.fy = static_cast<float>(v[4]);
  k.cy = static_cast<float>(v[5]);
  return k;
}

DatasetIndex index_seven_scenes(const fs::path& dir, const DatasetOptions& options) {
  std::vector<FrameFile> files;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (auto f = parse_depth_name(it->path().filename().string())) files.push_back(std::move(*f));
  }
  if (ec) throw DatasetError(dir.string() + ": cannot list: " + ec.message());
  if (files.empty()) throw DatasetError(dir.string() + ": no frame-NNNNNN.depth.png files");
  std::sort(files.begin(), files.end(),
            [](const FrameFile& a, const FrameFile& b) { return a.index < b.index; });
  for (std::size_t i = 1; i < files.size(); ++i) {
    if (files[i].index == files[i - 1].index) {
      throw DatasetError(dir.string() + ": two depth images for frame " +
                         std::to_string(files[i].index) + ": " + files[i - 1].stem +
                         std::string(kDepthSuffix) + " and " + files[i].stem +
                         std::string(kDepthSuffix));
    }
  }
  if (options.max_frames > 0 && files.size() > options.max_frames) files.resize(options.max_frames);

  DatasetIndex index;
  index.name = detail::folder_name(dir);
  index.depth_scale = kSevenScenesDepthScale;
  index.invalid_depth = 65535;
  const fs::path calibration = dir / "camera-intrinsics.txt";
  if (options.intrinsics) {
    index.intrinsics = *options.intrinsics;
  } else if (is_file(calibration)) {
    index.intrinsics = read_camera_intrinsics(calibration);
  } else {
    index.intrinsics = kSevenScenesDefaultIntrinsics;
    index.default_intrinsics = true;
  }

  std::size_t with_pose_file = 0;
  for (const FrameFile& f : files) with_pose_file += is_file(dir / (f.stem + ".pose.txt"));
  const bool poses = with_pose_file > 0;

  std::size_t without_color = 0, invalid_pose = 0;
  for (const FrameFile& f : files) {
    IndexEntry e;
    e.depth = dir / (f.stem + std::string(kDepthSuffix));
    e.timestamp = static_cast<double>(f.index);
    for (const char* ext : {".color.png", ".color.jpg", ".color.jpeg"}) {
      if (is_file(dir / (f.stem + ext))) {
        e.color = dir / (f.stem + ext);
        break;
      }
    }
    if (e.color.empty()) ++without_color;
    if (poses) {
      const fs::path pose = dir / (f.stem + ".pose.txt");
      if (!is_file(pose)) {
        throw DatasetError(pose.string() + ": no such file (" + std::to_string(with_pose_file) +
                           " of " + std::to_string(files.size()) + " frames have a pose file)");
      }
      e.T_world_camera = read_pose_file(pose);
      if (!e.T_world_camera) ++invalid_pose;
    }
    index.frames.push_back(std::move(e));
  }

  const std::string n = std::to_string(index.frames.size());
  if (without_color > 0) {
    index.warnings.push_back(std::to_string(without_color) + " of " + n +
                             " frames have no frame-NNNNNN.color.png or .color.jpg; they load "
                             "without colour");
  }
  if (!poses) {
    index.warnings.push_back("no frame-NNNNNN.pose.txt files; the frames have no poses");
  } else if (invalid_pose > 0) {
    index.warnings.push_back(std::to_string(invalid_pose) + " of " + n +
                             " pose files hold non-finite values (lost tracking); those frames "
                             "have no pose");
  }
  index.has_poses = poses && invalid_pose == 0;
  return index;
}

std::unique_ptr<FrameSource> open_seven_scenes(const fs::path& dir, const DatasetOptions& options) {
  return std::make_unique<IndexedSource>(index_seven_scenes(dir, options), options);
}

}  // namespace fusion::ingest
