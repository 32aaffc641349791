#pragma once
// A .kcap capture as a FrameSource: opening reads the file once, assembling both streams with
// the packet state machine, and remembers where each intact depth and video frame lies; frame(i)
// re-reads just that byte range and decodes it (depth in mm, registered to the colour camera
// when the capture has video and registration parameters; colour demosaiced from the video
// frame nearest in host time).

#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/ingest/frame_source.hpp"
#include "server/ingest/kinect/calibration.hpp"
#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/metadata.hpp"
#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {

class KcapSource : public FrameSource {
 public:
  /// Reads the whole capture. KcapError naming the record when it is truncated or corrupt,
  /// DatasetError when it holds no intact depth frame. options.intrinsics overrides fx, fy, cx,
  /// cy; options.max_frames limits the frames; a video frame is paired with a depth frame when
  /// within options.max_color_time_difference or 1/30 s, whichever is larger.
  explicit KcapSource(const std::filesystem::path& path, const DatasetOptions& options = {});

  std::size_t size() const override { return depth_.size(); }
  /// Depth in mm (depth_scale 1000), colour when paired, timestamp = host time of the depth
  /// frame's last packet in seconds, no pose.
  proto::Frame frame(std::size_t i) const override;
  const proto::Intrinsics& intrinsics() const override { return intrinsics_; }
  std::string name() const override { return name_; }
  bool has_poses() const override { return false; }
  std::vector<std::string> warnings() const override { return warnings_; }

  /// Frame i's raw 11-bit disparities in the depth camera's pixels (2047 = no measurement).
  std::vector<std::uint16_t> raw_depth(std::size_t i) const;
  /// Host time of depth frame i, in seconds.
  double timestamp(std::size_t i) const { return depth_.at(i).host_ns * 1e-9; }
  const Calibration& calibration() const { return calibration_; }
  bool registered() const { return decoder_->registered(); }
  /// Counts per stream, as JSON: packets, lost, resyncs, frames, dropped frames, ...
  nlohmann::json stats() const;

 private:
  struct Span {
    std::uint64_t begin = 0, end = 0;  // byte range of the frame's records
    std::uint64_t host_ns = 0;
    std::int64_t color = -1;  // video frame paired with a depth frame
  };
  std::vector<std::uint8_t> read_frame(const Span& span, const StreamFormat& format,
                                       std::uint8_t endpoint) const;

  std::filesystem::path path_;
  std::string name_;
  Calibration calibration_;
  std::unique_ptr<DepthDecoder> decoder_;
  proto::Intrinsics intrinsics_;
  std::vector<Span> depth_, video_;
  StreamStats depth_stats_, video_stats_;
  std::vector<std::string> warnings_;
};

/// Opens a capture as a FrameSource (what open_dataset does for a .kcap file).
std::unique_ptr<KcapSource> open_kcap(const std::filesystem::path& path,
                                      const DatasetOptions& options = {});

}  // namespace fusion::ingest::kinect
