#pragma once
// The frame-stream format of POST /v1/scans/{id}/stream (proto/frame-stream.md), cut into frames
// as the bytes arrive: no I/O, no store, so tests/fuzz drives it directly. What a frame holds is
// checked by StreamUpload (stream.hpp).

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "server/http/api.hpp"

namespace fusion::http {

/// The stream's 8-byte preamble: magic "FSTR", then version 1 as uint16 little-endian, then two
/// reserved zero bytes.
inline constexpr char kStreamMagic[4] = {'F', 'S', 'T', 'R'};
inline constexpr std::uint16_t kStreamVersion = 1;
/// The largest per-frame JSON header.
inline constexpr std::size_t kMaxFrameHeaderBytes = 64 * 1024;
/// The media type of a stream body (application/octet-stream is accepted too).
inline constexpr const char* kStreamMediaType = "application/vnd.fusiond.frame-stream";

/// Incremental parser of the frame-stream format: bytes in, whole frames out.
class FrameStreamParser {
 public:
  struct Frame {
    std::string header;  // the JSON text
    std::string depth, color;
  };

  explicit FrameStreamParser(std::size_t max_frame_bytes) : max_frame_bytes_(max_frame_bytes) {}

  /// Consumes `n` bytes, appending each frame completed by them to `out`. Throws ApiError:
  /// 400 bad_stream (wrong magic or version, an empty or oversized header, data after the end
  /// marker), 413 frame_too_large (payloads over max_frame_bytes, refused from their lengths,
  /// before they are read).
  void feed(const char* data, std::size_t n, std::vector<Frame>& out);
  /// Whether the end marker (a zero header length) has been read.
  bool ended() const { return state_ == State::End; }
  /// Bytes of a frame begun but not finished (0 at a frame boundary).
  std::size_t partial_bytes() const { return partial_; }

 private:
  enum class State { Magic, HeaderLength, Header, DepthLength, Depth, ColorLength, Color, End };
  State state_ = State::Magic;
  std::size_t max_frame_bytes_;
  std::string buf_;          // the bytes of the current field read so far
  std::size_t need_ = 8;     // the current field's length
  std::size_t partial_ = 0;  // bytes of the current frame
  Frame frame_;
};

}  // namespace fusion::http
