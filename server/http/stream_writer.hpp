#pragma once
// The client side of proto/frame-stream.md: the bytes of the preamble, of one frame and of the
// end marker. Header-only and socket-free; `fusion upload`, the tests and bench_ingest use it.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "proto/frame.hpp"

namespace fusion::http::stream_writer {

inline void put_u32(std::string& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out += static_cast<char>((v >> (8 * i)) & 0xff);
}

/// "FSTR", version 1, reserved 0.
inline std::string preamble() {
  return std::string("FSTR\x01\x00\x00\x00", 8);
}

/// The end marker (a zero header length).
inline std::string end() {
  return std::string(4, '\0');
}

/// Raw uint16 little-endian depth bytes of `depth`.
inline std::string raw_depth(const std::vector<std::uint16_t>& depth) {
  std::string out(depth.size() * 2, '\0');
  for (std::size_t i = 0; i < depth.size(); ++i) {
    out[2 * i] = static_cast<char>(depth[i] & 0xff);
    out[2 * i + 1] = static_cast<char>(depth[i] >> 8);
  }
  return out;
}

/// One frame: `depth_encoding` "raw" or "png", `color_encoding` "png", "jpeg" or "none" (then
/// `color` is empty).
inline std::string frame(std::string_view depth_encoding, std::string_view depth,
                         std::string_view color_encoding, std::string_view color, double timestamp,
                         const std::optional<proto::Pose>& pose) {
  nlohmann::json h = {
      {"depth", depth_encoding}, {"color", color_encoding}, {"timestamp", timestamp}};
  if (pose) h["pose"] = *pose;
  const std::string header = h.dump();
  std::string out;
  out.reserve(12 + header.size() + depth.size() + color.size());
  put_u32(out, static_cast<std::uint32_t>(header.size()));
  out += header;
  put_u32(out, static_cast<std::uint32_t>(depth.size()));
  out += depth;
  put_u32(out, static_cast<std::uint32_t>(color.size()));
  out += color;
  return out;
}

}  // namespace fusion::http::stream_writer
