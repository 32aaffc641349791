// The Kinect v1 packet state machine (server/ingest/kinect/stream.cpp) fed packets as USB, or a
// capture, would deliver them: the input is a sequence of records [u8 stream, u16le length,
// bytes]. Besides the real depth and video formats, a small format picked by the first byte (a
// few bytes per packet and per frame) lets whole frames, gaps and resyncs happen within a short
// input. Delivered depth frames go through the 11-bit unpacker. The contract: no crash, frames
// delivered whole, counters that add up.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <optional>
#include <span>
#include <stdexcept>
#include <vector>

#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/stream.hpp"

using namespace fusion::ingest::kinect;

namespace {

void check(bool ok) {
  if (!ok) std::abort();
}

void check_stats(const StreamParser& p, std::uint64_t pushed) {
  const StreamStats& s = p.stats();
  check(s.packets == pushed);
  check(s.invalid <= s.packets && s.unsynced <= s.packets && s.bad_flags <= s.resyncs);
  check(s.frames <= s.packets);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 2) return 0;
  // A small format: 1..32 payload bytes per packet, frames of 8..256 bytes (a multiple of 8 for
  // the unpacker: 11 bytes hold 8 values).
  const StreamFormat tiny{static_cast<std::uint8_t>(data[0] & 0xF0), 1 + std::size_t{data[1]} % 32,
                          11 * (1 + std::size_t{data[1]} / 32)};
  // The real formats' parsers hold a whole frame's buffer: made only when a packet is for them.
  std::optional<StreamParser> parsers[3];
  const StreamFormat* formats[3] = {&kDepth11, &kBayer, &tiny};
  std::uint64_t pushed[3] = {0, 0, 0};
  std::size_t at = 2;
  std::uint64_t tag = 0;
  while (at + 3 <= size) {
    const unsigned which = data[at] % 3;
    const std::size_t len = std::min<std::size_t>(data[at + 1] | (data[at + 2] << 8), size - at - 3);
    at += 3;
    if (!parsers[which]) {
      try {
        parsers[which].emplace(*formats[which]);
      } catch (const std::invalid_argument&) {
        return 0;  // a small format of one packet per frame: refused, as it must be
      }
    }
    StreamParser& p = *parsers[which];
    const bool done = p.push(std::span(data + at, len), tag * 1000, tag);
    ++pushed[which];
    ++tag;
    at += len;
    if (done) {
      const RawFrame& f = p.frame();
      check(f.data.size() == p.format().frame_bytes);
      check(f.first_tag <= f.last_tag && f.last_tag == tag - 1);
      if (which == 2) {
        std::vector<std::uint16_t> values(f.data.size() / 11 * 8);
        unpack_11bit(f.data, values);
        for (std::uint16_t v : values) check(v < 2048);
      }
    }
    check_stats(p, pushed[which]);
  }
  return 0;
}
