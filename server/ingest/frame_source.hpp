#pragma once
// Where frames come from: the interface every reader (TUM, 7-Scenes, Kinect .kcap captures)
// implements, the options a dataset is opened with, and the errors it reports.

#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "proto/frame.hpp"

namespace fusion::ingest {

/// A dataset that cannot be read: a missing or malformed index, pose or calibration file, an
/// unknown layout, or frames that disagree ("dir/frame-000003.pose.txt: no such file").
/// Undecodable images throw ImageError instead.
class DatasetError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A finite sequence of RGB-D frames with random access. Implementations parse their index at
/// construction and decode images only in frame(i), so opening is cheap; frame() is safe to
/// call from several threads at once.
class FrameSource {
 public:
  virtual ~FrameSource() = default;

  /// Number of frames.
  virtual std::size_t size() const = 0;
  /// Decodes frame i (0 <= i < size(), else std::out_of_range). Throws ImageError or
  /// DatasetError naming the file when one is missing or corrupt.
  virtual proto::Frame frame(std::size_t i) const = 0;
  /// The depth camera's intrinsics; width and height are the depth images' size.
  virtual const proto::Intrinsics& intrinsics() const = 0;
  /// A short label for logs and job names (the dataset folder's name for the readers).
  virtual std::string name() const = 0;
  /// Whether every frame carries T_world_camera (ground truth or the dataset's poses).
  virtual bool has_poses() const = 0;
  /// Things the user should know that did not stop reading (unpaired colour, frames without a
  /// pose, resized colour). Grows as frames are decoded; each kind is reported once.
  virtual std::vector<std::string> warnings() const { return {}; }
};

/// How a dataset is opened.
struct DatasetOptions {
  /// Overrides fx, fy, cx, cy (width and height are ignored: they come from the first depth
  /// image). Unset: the dataset's calibration file, else the format's defaults.
  std::optional<proto::Intrinsics> intrinsics;
  /// Read only the first max_frames frames; 0 = all.
  std::size_t max_frames = 0;
  /// Colour of another size than depth: resized to it (bilinear, with a warning) or refused.
  enum class ColorMismatch { Resize, Refuse } color_mismatch = ColorMismatch::Resize;
  /// TUM: a depth frame is paired with the colour image nearest in time if within this many
  /// seconds; further ones load without colour.
  double max_color_time_difference = 0.02;
  /// TUM: ground truth further than this from a depth timestamp gives that frame no pose.
  double max_pose_time_difference = 0.02;
};

/// Parses "fx,fy,cx,cy" (blanks allowed around the numbers), e.g. "525,525,319.5,239.5".
/// Throws std::invalid_argument naming the text unless it is four finite numbers with
/// fx, fy > 0. Width and height of the result are 0. Defined in open_dataset.cpp.
proto::Intrinsics parse_intrinsics(std::string_view text);

}  // namespace fusion::ingest
