#pragma once
// Kinect v1 isochronous streams: the device's USB identity, the 12-byte packet header, the two
// stream formats fusiond uses (11-bit depth and Bayer video, 640x480 at 30 Hz) and the packet
// state machine that assembles frames from packets (after libfreenect's stream_process; see
// ../shared/research/algorithms.md section 4.3).

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace fusion::ingest::kinect {

inline constexpr std::uint16_t kVendorMicrosoft = 0x045E;
/// Kinect for Xbox 360 camera (models 1414 and 1473; bcdDevice tells them apart).
inline constexpr std::uint16_t kProductXbox360 = 0x02AE;
/// Kinect for Windows camera.
inline constexpr std::uint16_t kProductWindows = 0x02BF;
/// bcdDevice of the original model 1414; any other value is the newer model 1473.
inline constexpr std::uint16_t kBcdModel1414 = 0x010B;

inline constexpr std::uint8_t kEndpointVideo = 0x81;
inline constexpr std::uint8_t kEndpointDepth = 0x82;
inline constexpr std::size_t kPacketHeaderBytes = 12;
inline constexpr std::uint32_t kWidth = 640, kHeight = 480;

/// The bytes-level shape of one stream: flag base (SOF = base|1, MOF = base|2, EOF = base|5),
/// payload bytes per packet (the packet minus its 12-byte header) and bytes per frame.
struct StreamFormat {
  std::uint8_t flag_base;
  std::size_t payload_bytes;
  std::size_t frame_bytes;

  constexpr std::size_t packets() const {
    return (frame_bytes + payload_bytes - 1) / payload_bytes;
  }
  constexpr std::size_t last_payload() const {
    return frame_bytes % payload_bytes ? frame_bytes % payload_bytes : payload_bytes;
  }
  constexpr std::uint8_t sof() const { return flag_base | 0x1; }
  constexpr std::uint8_t mof() const { return flag_base | 0x2; }
  constexpr std::uint8_t eof() const { return flag_base | 0x5; }
};

/// Depth, 11-bit packed MSB first, 640x480: 242 packets of 1748 bytes, the last 1132.
inline constexpr StreamFormat kDepth11{0x70, 1748, kWidth* kHeight * 11 / 8};
/// Video, 8-bit GRBG Bayer, 640x480: 162 packets of 1908 bytes, the last 12.
inline constexpr StreamFormat kBayer{0x80, 1908, kWidth* kHeight};

/// The fields of a packet header fusiond reads (pad, unk1..3 are ignored, as libfreenect does).
struct PacketHeader {
  std::uint8_t flag = 0;
  std::uint8_t seq = 0;
  std::uint32_t timestamp = 0;  // device clock, units undefined
};

/// The header of `packet`, or nullopt when it is shorter than 12 bytes or lacks the "RB" magic.
std::optional<PacketHeader> parse_packet_header(std::span<const std::uint8_t> packet);

/// Writes a 12-byte header (magic, flag, seq, timestamp; the other bytes zero) to `out`.
void write_packet_header(std::uint8_t* out, std::uint8_t flag, std::uint8_t seq,
                         std::uint32_t timestamp);

/// What a parser saw. Every packet is counted once in `packets`; the other counters say what
/// went wrong with some of them and with frames.
struct StreamStats {
  std::uint64_t packets = 0;
  std::uint64_t invalid = 0;         // shorter than a header or without the "RB" magic
  std::uint64_t unsynced = 0;        // dropped while waiting for a start of frame
  std::uint64_t lost = 0;            // sequence numbers skipped
  std::uint64_t resyncs = 0;         // gaps over 5 packets and unexpected flags
  std::uint64_t bad_flags = 0;       // of which: a flag not the one the position needs
  std::uint64_t oversize = 0;        // payload longer than its slot: dropped
  std::uint64_t short_payload = 0;   // payload shorter than its slot: its frame is dropped
  std::uint64_t frames = 0;          // intact frames delivered
  std::uint64_t dropped_frames = 0;  // begun but incomplete (a lost, oversize or short packet,
                                     // or a resync inside the frame): never delivered
};

/// One assembled frame: format.frame_bytes of packed pixels, the EOF packet's device timestamp
/// and host time, and the caller's tags of its first (SOF) and last (EOF) packets.
struct RawFrame {
  std::vector<std::uint8_t> data;
  std::uint32_t device_timestamp = 0;
  std::uint64_t host_ns = 0;
  std::uint64_t first_tag = 0, last_tag = 0;
};

/// The packet state machine of one stream. Feed it every packet of its endpoint in order;
/// push() returns true when the packet completed an intact frame, which frame() then holds
/// until the next one. A frame is delivered only when each of its packets arrived exactly once,
/// in sequence, with the right flag and a full payload, so a delivered frame is never partly
/// stale; any other frame is counted in dropped_frames and skipped.
///
/// Rules (libfreenect's, with one change): wait for a start-of-frame; a sequence gap of up to 5
/// packets is skipped over (the frame it falls in is dropped; a gap across the end of a frame
/// drops that frame and starts the next one mid-way, dropped too); a larger gap or a flag that
/// does not fit the packet's position resyncs. Unlike libfreenect, the packet that caused a
/// resync is looked at again as the first packet after it, so a start of frame right after a
/// gap is not lost. Oversize payloads drop the packet alone (its absence then shows as a gap).
/// Not thread-safe: one parser per stream, fed from one thread.
class StreamParser {
 public:
  /// std::invalid_argument for a format whose frames are not at least two packets long.
  explicit StreamParser(const StreamFormat& format);

  /// Feeds one packet (12-byte header + payload). `tag` identifies it to the caller (a record
  /// number) and comes back in RawFrame; `host_ns` is when it arrived.
  bool push(std::span<const std::uint8_t> packet, std::uint64_t host_ns = 0, std::uint64_t tag = 0);
  /// The last intact frame (empty data before the first).
  const RawFrame& frame() const { return frame_; }
  /// Moves the last intact frame out (the parser allocates a new buffer on the next frame).
  RawFrame take_frame() { return std::move(frame_); }
  const StreamStats& stats() const { return stats_; }
  const StreamFormat& format() const { return format_; }

 private:
  void resync();
  bool started() const { return synced_ && (pkt_num_ > 0 || damaged_); }

  StreamFormat format_;
  std::vector<std::uint8_t> buffer_;
  RawFrame frame_;
  StreamStats stats_;
  bool synced_ = false;
  bool damaged_ = false;  // the frame being assembled has lost a packet or bytes
  std::uint8_t seq_ = 0;  // expected sequence number
  std::size_t pkt_num_ = 0;
  std::uint64_t first_tag_ = 0;
};

}  // namespace fusion::ingest::kinect
