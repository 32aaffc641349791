#include "server/ingest/kinect/kcap_source.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "server/ingest/kinect/kcap.hpp"

namespace fusion::ingest::kinect {
namespace {

nlohmann::json stats_json(const StreamStats& s) {
  return {{"packets", s.packets},   {"invalid", s.invalid},
          {"unsynced", s.unsynced}, {"lost", s.lost},
          {"resyncs", s.resyncs},   {"bad_flags", s.bad_flags},
          {"oversize", s.oversize}, {"short_payload", s.short_payload},
          {"frames", s.frames},     {"dropped_frames", s.dropped_frames}};
}

}  // namespace

KcapSource::KcapSource(const std::filesystem::path& path, const DatasetOptions& options)
    : path_(path), name_(path.stem().string()) {
  KcapReader reader(path);
  const CaptureInfo info = from_metadata(reader.metadata(), path.string());
  try {
    calibration_ = parse_calibration(info.calibration);
  } catch (const std::invalid_argument& e) {
    throw KcapError(path.string() + ": " + e.what());
  }

  StreamParser depth(kDepth11), video(kBayer);
  KcapRecord r;
  std::vector<std::uint8_t> packet;
  const bool limited = options.max_frames > 0;
  while (reader.next(r, packet)) {
    const std::uint64_t end = r.offset + kKcapRecordHeaderBytes + r.length;
    if (r.endpoint == kEndpointDepth) {
      if (limited && depth_.size() >= options.max_frames) continue;
      if (depth.push(packet, r.host_ns, r.offset))
        depth_.push_back({depth.frame().first_tag, end, r.host_ns, -1});
    } else if (video.push(packet, r.host_ns, r.offset)) {
      video_.push_back({video.frame().first_tag, end, r.host_ns, -1});
    }
  }
  depth_stats_ = depth.stats();
  video_stats_ = video.stats();
  if (depth_.empty())
    throw DatasetError(path.string() + ": the capture holds no intact depth frame (" +
                       std::to_string(depth_stats_.packets) + " depth packets, " +
                       std::to_string(depth_stats_.dropped_frames) + " incomplete frames)");

  // Registration needs video to register to and the device's polynomial.
  const bool register_depth = !video_.empty() && calibration_.registration.has_value();
  decoder_ = std::make_unique<DepthDecoder>(calibration_, register_depth);
  intrinsics_ = depth_intrinsics(calibration_);
  if (options.intrinsics) {
    intrinsics_.fx = options.intrinsics->fx;
    intrinsics_.fy = options.intrinsics->fy;
    intrinsics_.cx = options.intrinsics->cx;
    intrinsics_.cy = options.intrinsics->cy;
  }

  // Pair colour by host time.
  const double max_dt = std::max(options.max_color_time_difference, 1.0 / 30);
  std::size_t unpaired = 0;
  for (Span& d : depth_) {
    const auto it = std::lower_bound(video_.begin(), video_.end(), d.host_ns,
                                     [](const Span& v, std::uint64_t t) { return v.host_ns < t; });
    std::int64_t best = -1;
    double best_dt = max_dt;
    for (auto c : {it, it == video_.begin() ? video_.end() : it - 1}) {
      if (c == video_.end()) continue;
      const double dt = std::fabs(static_cast<double>(c->host_ns) - d.host_ns) * 1e-9;
      if (dt <= best_dt) {
        best_dt = dt;
        best = c - video_.begin();
      }
    }
    d.color = best;
    if (best < 0) ++unpaired;
  }

  if (!calibration_.defaults.empty()) {
    std::string parts;
    for (const auto& p : calibration_.defaults) parts += (parts.empty() ? "" : ", ") + p;
    warnings_.push_back("the capture lacks calibration (" + parts +
                        "); using the default parameters, so depth may be off by a few percent");
  }
  if (!video_.empty() && !register_depth)
    warnings_.push_back(
        "no registration parameters in the capture: colour is paired with depth unregistered "
        "(a parallax of about 2.5 cm between the cameras)");
  if (!video_.empty() && unpaired > 0)
    warnings_.push_back(std::to_string(unpaired) + " of " + std::to_string(depth_.size()) +
                        " depth frames have no video frame within " +
                        std::to_string(static_cast<int>(max_dt * 1000)) +
                        " ms; they load "
                        "without colour");
  if (depth_stats_.dropped_frames > 0)
    warnings_.push_back(std::to_string(depth_stats_.dropped_frames) +
                        " depth frames were incomplete (lost or damaged packets) and are skipped");
  if (video_stats_.dropped_frames > 0)
    warnings_.push_back(std::to_string(video_stats_.dropped_frames) +
                        " video frames were incomplete and are skipped");
}

std::vector<std::uint8_t> KcapSource::read_frame(const Span& span, const StreamFormat& format,
                                                 std::uint8_t endpoint) const {
  const std::string file = path_.string();
  // A frame's records, interleaved with the other stream's, span a few hundred KiB; a crafted
  // file must not make one frame allocate the whole file.
  constexpr std::uint64_t kMaxFrameSpan = 64ull << 20;
  if (span.end - span.begin > kMaxFrameSpan)
    throw KcapError(file + ": the frame at byte " + std::to_string(span.begin) + " spans " +
                    std::to_string(span.end - span.begin) +
                    " bytes of records (corrupt capture: over 64 MiB)");
  std::vector<std::uint8_t> bytes(span.end - span.begin);
  std::FILE* f = std::fopen(path_.c_str(), "rb");
  if (!f) throw KcapError(file + ": cannot open: " + std::strerror(errno));
  const bool ok = fseeko(f, static_cast<off_t>(span.begin), SEEK_SET) == 0 &&
                  std::fread(bytes.data(), 1, bytes.size(), f) == bytes.size();
  std::fclose(f);
  if (!ok)
    throw KcapError(file + ": cannot read bytes " + std::to_string(span.begin) + ".." +
                    std::to_string(span.end) + " (the file changed since it was opened?)");
  StreamParser parser(format);
  std::size_t at = 0, index = 0;
  while (at + kKcapRecordHeaderBytes <= bytes.size()) {
    const KcapRecord r =
        parse_record_header(std::span(bytes).subspan(at), file, index++, span.begin + at);
    at += kKcapRecordHeaderBytes;
    if (at + r.length > bytes.size()) break;
    if (r.endpoint == endpoint && parser.push(std::span(bytes).subspan(at, r.length), r.host_ns) &&
        at + r.length == bytes.size())
      return parser.take_frame().data;
    at += r.length;
  }
  throw KcapError(file + ": the frame at byte " + std::to_string(span.begin) +
                  " no longer assembles (the file changed since it was opened?)");
}

std::vector<std::uint16_t> KcapSource::raw_depth(std::size_t i) const {
  if (i >= depth_.size())
    throw std::out_of_range(name_ + ": frame " + std::to_string(i) + " out of range (" +
                            std::to_string(depth_.size()) + " frames)");
  return decoder_->decode_raw(read_frame(depth_[i], kDepth11, kEndpointDepth));
}

proto::Frame KcapSource::frame(std::size_t i) const {
  if (i >= depth_.size())
    throw std::out_of_range(name_ + ": frame " + std::to_string(i) + " out of range (" +
                            std::to_string(depth_.size()) + " frames)");
  const Span& d = depth_[i];
  proto::Frame f;
  f.intrinsics = intrinsics_;
  f.depth_scale = 1000.0f;
  f.timestamp = d.host_ns * 1e-9;
  f.depth = decoder_->decode(read_frame(d, kDepth11, kEndpointDepth));
  if (d.color >= 0) {
    const std::vector<std::uint8_t> bayer =
        read_frame(video_[static_cast<std::size_t>(d.color)], kBayer, kEndpointVideo);
    f.color.resize(static_cast<std::size_t>(kWidth) * kHeight * 3);
    demosaic_grbg(bayer, kWidth, kHeight, f.color);
  }
  return f;
}

nlohmann::json KcapSource::stats() const {
  nlohmann::json j = {
      {"depth", stats_json(depth_stats_)}, {"video", stats_json(video_stats_)},
      {"depth_frames", depth_.size()},     {"video_frames", video_.size()},
      {"registered", registered()},        {"calibration_defaults", calibration_.defaults}};
  return j;
}

std::unique_ptr<KcapSource> open_kcap(const std::filesystem::path& path,
                                      const DatasetOptions& options) {
  return std::make_unique<KcapSource>(path, options);
}

}  // namespace fusion::ingest::kinect
