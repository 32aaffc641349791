// The frame stream of POST /v1/scans/{id}/stream as StreamUpload reads it, without the store:
// the body cut at arbitrary points (its first byte picks the chunk sizes, as a network would),
// every frame's JSON header parsed, its depth and colour payloads checked and decoded against a
// 16x8 scan. The contract: ApiError (400/413) or ImageError, never anything else.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "server/http/frame_stream.hpp"
#include "server/http/request_parse.hpp"
#include "server/ingest/image.hpp"

using namespace fusion;

namespace {

constexpr ingest::ImageSize kScan{16, 8};

void check_frame(const http::FrameStreamParser::Frame& f, std::size_t index) {
  const std::string where = "frame " + std::to_string(index);
  const http::detail::FrameHeader h = http::detail::parse_frame_header(f.header, where);
  if (h.depth == "png") ingest::read_png16(f.depth, where + " depth", kScan);
  if (h.color != "none" && !f.color.empty()) ingest::read_color(f.color, where + " color", kScan);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::size_t chunk = 1 + data[0] % 64;  // 1..64 bytes per read
  const char* body = reinterpret_cast<const char*>(data + 1);
  std::size_t left = size - 1;
  http::FrameStreamParser parser(64 * 1024);
  std::vector<http::FrameStreamParser::Frame> frames;
  std::size_t index = 0;
  try {
    while (left > 0) {
      const std::size_t n = std::min(left, chunk + (left % 7));
      frames.clear();
      parser.feed(body, n, frames);
      body += n;
      left -= n;
      for (const auto& f : frames) {
        if (f.depth.empty() || f.depth.size() + f.color.size() > 64 * 1024) std::abort();
        try {
          check_frame(f, index++);
        } catch (const http::ApiError&) {
        } catch (const ingest::ImageError&) {
        }
      }
    }
  } catch (const http::ApiError& e) {
    if (e.status() != 400 && e.status() != 413) std::abort();
  }
  return 0;
}
