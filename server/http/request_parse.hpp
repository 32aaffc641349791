#pragma once
// The parsers of what clients send in request fields: query integers, decimal numbers, poses and
// a frame stream's per-frame JSON header. Plain text in, values out or ApiError (400) naming the
// field; no I/O and no GPU, so tests/fuzz drives them directly. Internal to server/http.

#include <optional>
#include <string>

#include "proto/frame.hpp"
#include "server/http/api.hpp"

namespace fusion::http::detail {

[[noreturn]] void bad_request(const std::string& code, const std::string& message);
/// A decimal integer in lo..hi (400 invalid_parameter naming `field` otherwise).
long long parse_int(const std::string& field, const std::string& text, long long lo, long long hi);
/// A finite decimal number, nothing else around it (no hex, blanks or "inf").
double parse_number(const std::string& field, const std::string& text);
/// Sixteen numbers, row-major camera-to-world, as a JSON array or separated by commas/blanks;
/// the last row must be 0 0 0 1, the rotation proper, the translation within 10 km.
proto::Pose parse_pose_text(const std::string& text);

/// A frame's JSON header in a frame stream (proto/frame-stream.md).
struct FrameHeader {
  std::optional<double> timestamp;
  std::optional<proto::Pose> pose;
  std::string depth;           // "raw" or "png"
  std::string color = "none";  // "png", "jpeg" or "none"
};
/// Parses and checks a frame header; 400 bad_frame_header with `where` ("frame 3: ...") for
/// anything but a JSON object of the known fields with valid values, 400 invalid_field for a bad
/// pose.
FrameHeader parse_frame_header(const std::string& text, const std::string& where);

}  // namespace fusion::http::detail
