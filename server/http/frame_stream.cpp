#include "server/http/frame_stream.hpp"

#include <algorithm>
#include <cstring>

namespace fusion::http {
namespace {

std::uint32_t le32(const std::string& b) {
  const auto* p = reinterpret_cast<const unsigned char*>(b.data());
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}

[[noreturn]] void bad_stream(const std::string& message) {
  throw ApiError(400, "bad_stream", message);
}

}  // namespace

void FrameStreamParser::feed(const char* data, std::size_t n, std::vector<Frame>& out) {
  while (n > 0) {
    if (state_ == State::End) bad_stream("data after the end marker (a zero header length)");
    const std::size_t take = std::min(n, need_ - buf_.size());
    buf_.append(data, take);
    data += take;
    n -= take;
    if (state_ != State::Magic) partial_ += take;
    if (buf_.size() < need_) continue;
    // A field is complete.
    switch (state_) {
      case State::Magic: {
        if (std::memcmp(buf_.data(), kStreamMagic, 4) != 0)
          bad_stream("the body does not start with the frame-stream magic \"FSTR\"");
        const auto* p = reinterpret_cast<const unsigned char*>(buf_.data());
        const unsigned version = p[4] | (p[5] << 8);
        if (version != kStreamVersion)
          bad_stream("frame-stream version " + std::to_string(version) +
                     " is not supported (this server reads version 1)");
        state_ = State::HeaderLength;
        need_ = 4;
        break;
      }
      case State::HeaderLength: {
        const std::uint32_t len = le32(buf_);
        if (len == 0) {
          state_ = State::End;
          partial_ = 0;
          need_ = 1;
          break;
        }
        if (len > kMaxFrameHeaderBytes)
          bad_stream("frame header of " + std::to_string(len) + " bytes (at most " +
                     std::to_string(kMaxFrameHeaderBytes) + ")");
        state_ = State::Header;
        need_ = len;
        break;
      }
      case State::Header:
        frame_.header = std::move(buf_);
        state_ = State::DepthLength;
        need_ = 4;
        break;
      case State::DepthLength: {
        const std::uint32_t len = le32(buf_);
        if (len == 0) bad_stream("a frame with an empty depth payload");
        if (len > max_frame_bytes_)
          throw ApiError(413, "frame_too_large",
                         "depth payload of " + std::to_string(len) + " bytes (a frame is at most " +
                             std::to_string(max_frame_bytes_) + ")");
        state_ = State::Depth;
        need_ = len;
        break;
      }
      case State::Depth:
        frame_.depth = std::move(buf_);
        state_ = State::ColorLength;
        need_ = 4;
        break;
      case State::ColorLength: {
        const std::uint32_t len = le32(buf_);
        if (len > max_frame_bytes_ - frame_.depth.size())
          throw ApiError(
              413, "frame_too_large",
              "depth and colour payloads of " + std::to_string(frame_.depth.size() + len) +
                  " bytes (a frame is at most " + std::to_string(max_frame_bytes_) + ")");
        if (len == 0) {
          out.push_back(std::move(frame_));
          frame_ = {};
          partial_ = 0;
          state_ = State::HeaderLength;
          need_ = 4;
        } else {
          state_ = State::Color;
          need_ = len;
        }
        break;
      }
      case State::Color:
        frame_.color = std::move(buf_);
        out.push_back(std::move(frame_));
        frame_ = {};
        partial_ = 0;
        state_ = State::HeaderLength;
        need_ = 4;
        break;
      case State::End:
        break;
    }
    buf_.clear();
  }
}

}  // namespace fusion::http
