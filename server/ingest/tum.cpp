#include "server/ingest/tum.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <string_view>
#include <system_error>

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;

// One "timestamp file" line of rgb.txt or depth.txt.
struct ListEntry {
  double t = 0;
  std::string file;
  std::size_t line = 0;
};

bool is_comment_or_blank(std::string_view line) {
  const auto tokens = detail::split_blanks(line);
  return tokens.empty() || tokens.front().front() == '#';
}

std::string where(const fs::path& file, std::size_t line) {
  return file.string() + ":" + std::to_string(line);
}

std::string seconds_text(double s) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.3f s", s);
  return buffer;
}

// Parses a TUM image list, sorted by time (stable: equal times keep file order).
std::vector<ListEntry> read_list(const fs::path& path) {
  const std::string text = detail::read_text_file(path);
  std::vector<ListEntry> entries;
  std::size_t number = 0;
  for (std::string_view line : detail::split_lines(text)) {
    ++number;
    if (is_comment_or_blank(line)) continue;
    const auto tokens = detail::split_blanks(line);
    const std::optional<double> t = detail::parse_double(tokens[0]);
    if (tokens.size() != 2 || !t || !std::isfinite(*t)) {
      throw DatasetError(where(path, number) + ": expected \"timestamp filename\", got \"" +
                         std::string(line) + "\"");
    }
    entries.push_back({*t, std::string(tokens[1]), number});
  }
  std::stable_sort(entries.begin(), entries.end(),
                   [](const ListEntry& a, const ListEntry& b) { return a.t < b.t; });
  return entries;
}

// Index of the entry nearest in time to t; entries sorted and non-empty.
std::size_t nearest(const std::vector<ListEntry>& entries, double t) {
  const auto it = std::lower_bound(entries.begin(), entries.end(), t,
                                   [](const ListEntry& e, double v) { return e.t < v; });
  if (it == entries.begin()) return 0;
  if (it == entries.end()) return entries.size() - 1;
  const auto before = it - 1;
  return static_cast<std::size_t>((t - before->t <= it->t - t ? before : it) - entries.begin());
}

fs::path checked_file(const fs::path& dir, const fs::path& list, const ListEntry& e) {
  // Lists name files inside the dataset: an uploaded dataset must not reach the host's others.
  const fs::path rel(e.file);
  bool escapes = rel.is_absolute() || rel.has_root_name();
  for (const auto& part : rel) escapes = escapes || part == "..";
  if (escapes)
    throw DatasetError(where(list, e.line) + ": " + rel.string() +
                       " is outside the dataset folder");
  const fs::path path = dir / e.file;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw DatasetError(path.string() + ": no such file (listed at " + where(list, e.line) + ")");
  }
  return path;
}

std::array<double, 4> slerp(std::array<double, 4> a, std::array<double, 4> b, double u) {
  double dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  if (dot < 0) {  // the shorter way round
    for (double& x : b) x = -x;
    dot = -dot;
  }
  double wa = 1 - u, wb = u;
  if (dot < 0.9995) {
    const double theta = std::acos(dot), s = std::sin(theta);
    wa = std::sin((1 - u) * theta) / s;
    wb = std::sin(u * theta) / s;
  }
  std::array<double, 4> q;
  double norm = 0;
  for (int i = 0; i < 4; ++i) {
    q[i] = wa * a[i] + wb * b[i];
    norm += q[i] * q[i];
  }
  norm = std::sqrt(norm);
  for (double& x : q) x /= norm;
  return q;
}

}  // namespace

std::vector<TumPoseSample> read_tum_trajectory(const fs::path& path) {
  const std::string text = detail::read_text_file(path);
  std::vector<TumPoseSample> samples;
  std::size_t number = 0;
  for (std::string_view line : detail::split_lines(text)) {
    ++number;
    if (is_comment_or_blank(line)) continue;
    const auto tokens = detail::split_blanks(line);
    double v[8];
    bool ok = tokens.size() == 8;
    for (std::size_t i = 0; ok && i < 8; ++i) {
      const std::optional<double> d = detail::parse_double(tokens[i]);
      ok = d && std::isfinite(*d);
      if (ok) v[i] = *d;
    }
    if (!ok) {
      throw DatasetError(where(path, number) +
                         ": expected \"timestamp tx ty tz qx qy qz qw\", got \"" +
                         std::string(line) + "\"");
    }
    const double norm = std::sqrt(v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]);
    if (norm < 1e-6) throw DatasetError(where(path, number) + ": zero quaternion");
    samples.push_back(
        {v[0], {v[1], v[2], v[3]}, {v[4] / norm, v[5] / norm, v[6] / norm, v[7] / norm}});
  }
  std::stable_sort(samples.begin(), samples.end(),
                   [](const TumPoseSample& a, const TumPoseSample& b) { return a.t < b.t; });
  return samples;
}

proto::Pose tum_pose_matrix(const TumPoseSample& s) {
  const double x = s.rotation[0], y = s.rotation[1], z = s.rotation[2], w = s.rotation[3];
  return {1 - 2 * (y * y + z * z),
          2 * (x * y - z * w),
          2 * (x * z + y * w),
          s.translation[0],
          2 * (x * y + z * w),
          1 - 2 * (x * x + z * z),
          2 * (y * z - x * w),
          s.translation[1],
          2 * (x * z - y * w),
          2 * (y * z + x * w),
          1 - 2 * (x * x + y * y),
          s.translation[2],
          0,
          0,
          0,
          1};
}

std::optional<proto::Pose> tum_pose_at(const std::vector<TumPoseSample>& trajectory, double t,
                                       double max_dt) {
  if (trajectory.empty()) return std::nullopt;
  const auto after = std::lower_bound(trajectory.begin(), trajectory.end(), t,
                                      [](const TumPoseSample& s, double v) { return s.t < v; });
  if (after != trajectory.end() && after->t == t) return tum_pose_matrix(*after);
  if (after != trajectory.begin() && after != trajectory.end()) {
    const auto before = after - 1;
    if (t - before->t <= max_dt && after->t - t <= max_dt) {
      const double u = (t - before->t) / (after->t - before->t);
      TumPoseSample s;
      s.t = t;
      for (int i = 0; i < 3; ++i)
        s.translation[i] =
            before->translation[i] + u * (after->translation[i] - before->translation[i]);
      s.rotation = slerp(before->rotation, after->rotation, u);
      return tum_pose_matrix(s);
    }
  }
  // No bracketing pair close enough (start or end of the trajectory, or a gap in it).
  const TumPoseSample* best = nullptr;
  if (after != trajectory.end()) best = &*after;
  if (after != trajectory.begin() && (!best || t - (after - 1)->t < best->t - t))
    best = &*(after - 1);
  if (std::fabs(best->t - t) <= max_dt) return tum_pose_matrix(*best);
  return std::nullopt;
}

DatasetIndex index_tum(const fs::path& dir, const DatasetOptions& options) {
  const fs::path rgb_list = dir / "rgb.txt", depth_list = dir / "depth.txt";
  std::vector<ListEntry> depth = read_list(depth_list);
  const std::vector<ListEntry> rgb = read_list(rgb_list);
  if (depth.empty()) throw DatasetError(depth_list.string() + ": lists no depth images");
  if (options.max_frames > 0 && depth.size() > options.max_frames) depth.resize(options.max_frames);

  DatasetIndex index;
  index.name = detail::folder_name(dir);
  index.depth_scale = kTumDepthScale;
  index.intrinsics = options.intrinsics.value_or(kTumDefaultIntrinsics);
  index.default_intrinsics = !options.intrinsics.has_value();

  std::vector<TumPoseSample> trajectory;
  std::error_code ec;
  const fs::path gt = dir / "groundtruth.txt";
  const bool has_gt = fs::exists(gt, ec);
  if (has_gt) trajectory = read_tum_trajectory(gt);

  std::size_t without_color = 0, without_pose = 0;
  for (const ListEntry& d : depth) {
    IndexEntry e;
    e.depth = checked_file(dir, depth_list, d);
    e.timestamp = d.t;
    if (!rgb.empty()) {
      const ListEntry& c = rgb[nearest(rgb, d.t)];
      if (std::fabs(c.t - d.t) <= options.max_color_time_difference)
        e.color = checked_file(dir, rgb_list, c);
    }
    if (e.color.empty()) ++without_color;
    e.T_world_camera = tum_pose_at(trajectory, d.t, options.max_pose_time_difference);
    if (!e.T_world_camera) ++without_pose;
    index.frames.push_back(std::move(e));
  }
  const std::string n = std::to_string(index.frames.size());
  if (without_color > 0) {
    index.warnings.push_back(
        std::to_string(without_color) + " of " + n + " depth frames have no colour image within " +
        seconds_text(options.max_color_time_difference) + "; they load without colour");
  }
  if (has_gt && without_pose > 0) {
    index.warnings.push_back(std::to_string(without_pose) + " of " + n +
                             " depth frames have no ground-truth pose within " +
                             seconds_text(options.max_pose_time_difference) + " in " +
                             gt.filename().string() + "; the dataset counts as without poses");
  }
  index.has_poses = has_gt && without_pose == 0;
  return index;
}

std::unique_ptr<FrameSource> open_tum(const fs::path& dir, const DatasetOptions& options) {
  return std::make_unique<IndexedSource>(index_tum(dir, options), options);
}

}  // namespace fusion::ingest
