#pragma once
// Opening a dataset folder: layout detection (TUM RGB-D or 7-Scenes / tsdf-fusion), and the
// lazy FrameSource both readers share, built from an index of files parsed at open.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "proto/frame.hpp"
#include "server/ingest/frame_source.hpp"

namespace fusion::ingest {

/// One frame of an index: its files and what is known without decoding them.
struct IndexEntry {
  std::filesystem::path depth;
  std::filesystem::path color;  // empty: this frame has no colour
  double timestamp = 0;         // seconds
  std::optional<proto::Pose> T_world_camera;
};

/// What a reader learns at open: everything but pixels.
struct DatasetIndex {
  std::string name;
  proto::Intrinsics intrinsics;     // fx, fy, cx, cy; width and height are set from the first depth
  bool default_intrinsics = false;  // the format's defaults, neither calibrated nor overridden
  float depth_scale = 5000.0f;      // raw units per metre
  std::optional<std::uint16_t> invalid_depth;  // a raw value meaning "no measurement", stored 0
  std::vector<IndexEntry> frames;
  bool has_poses = false;
  std::vector<std::string> warnings;
};

/// A FrameSource over a DatasetIndex: frame(i) decodes the depth PNG and colour image of entry
/// i and checks them against the first frame's size. The constructor decodes the first depth
/// image (for width and height) and nothing else.
class IndexedSource : public FrameSource {
 public:
  IndexedSource(DatasetIndex index, const DatasetOptions& options);

  std::size_t size() const override { return index_.frames.size(); }
  proto::Frame frame(std::size_t i) const override;
  const proto::Intrinsics& intrinsics() const override { return index_.intrinsics; }
  std::string name() const override { return index_.name; }
  bool has_poses() const override { return index_.has_poses; }
  std::vector<std::string> warnings() const override;

  const DatasetIndex& index() const { return index_; }

 private:
  DatasetIndex index_;
  DatasetOptions::ColorMismatch color_mismatch_;
  mutable std::mutex mutex_;  // guards the two below
  mutable bool warned_resize_ = false;
  mutable std::vector<std::string> runtime_warnings_;
};

/// Opens `dir` as TUM RGB-D (rgb.txt and depth.txt) or 7-Scenes / tsdf-fusion
/// (frame-NNNNNN.depth.png files), or a Kinect capture file (.kcap, see proto/kcap.md). Throws
/// DatasetError naming the folder and what was expected when it is neither, or naming the file
/// that is wrong.
std::unique_ptr<FrameSource> open_dataset(const std::filesystem::path& dir,
                                          const DatasetOptions& options = {});

// Text parsing shared by the readers.
namespace detail {

/// The whole file; DatasetError naming it when missing or unreadable.
std::string read_text_file(const std::filesystem::path& path);
/// Lines without their terminators ("\n" or "\r\n").
std::vector<std::string_view> split_lines(std::string_view text);
/// Blank-separated tokens (spaces, tabs).
std::vector<std::string_view> split_blanks(std::string_view line);
/// A whole token as a double ("1e-3", "+2", "inf"); nullopt if it is not exactly a number.
std::optional<double> parse_double(std::string_view token);
/// The last component of a folder path ("a/b/" and "a/b" give "b"; "." gives the cwd's name).
std::string folder_name(const std::filesystem::path& dir);

}  // namespace detail
}  // namespace fusion::ingest
