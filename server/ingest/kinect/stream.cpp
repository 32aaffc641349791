#include "server/ingest/kinect/stream.hpp"

#include <cstring>
#include <stdexcept>
#include <string>

namespace fusion::ingest::kinect {

std::optional<PacketHeader> parse_packet_header(std::span<const std::uint8_t> p) {
  if (p.size() < kPacketHeaderBytes || p[0] != 'R' || p[1] != 'B') return std::nullopt;
  PacketHeader h;
  h.flag = p[3];
  h.seq = p[5];
  h.timestamp = static_cast<std::uint32_t>(p[8]) | static_cast<std::uint32_t>(p[9]) << 8 |
                static_cast<std::uint32_t>(p[10]) << 16 | static_cast<std::uint32_t>(p[11]) << 24;
  return h;
}

void write_packet_header(std::uint8_t* out, std::uint8_t flag, std::uint8_t seq,
                         std::uint32_t timestamp) {
  std::memset(out, 0, kPacketHeaderBytes);
  out[0] = 'R';
  out[1] = 'B';
  out[3] = flag;
  out[5] = seq;
  for (int i = 0; i < 4; ++i) out[8 + i] = static_cast<std::uint8_t>(timestamp >> (8 * i));
}

StreamParser::StreamParser(const StreamFormat& format) : format_(format) {
  // A frame is a start packet, middle packets and an end packet, told apart by their flags: with
  // one packet per frame its start could never be its end, and the slots would run past the
  // frame's buffer.
  if (format.payload_bytes == 0 || format.frame_bytes == 0 || format.packets() < 2)
    throw std::invalid_argument("Kinect stream format: a frame of " +
                                std::to_string(format.frame_bytes) + " bytes in packets of " +
                                std::to_string(format.payload_bytes) +
                                " needs at least two packets (start and end of frame)");
  buffer_.assign(format.frame_bytes, 0);
}

void StreamParser::resync() {
  if (started()) ++stats_.dropped_frames;
  ++stats_.resyncs;
  synced_ = false;
  damaged_ = false;
  pkt_num_ = 0;
}

bool StreamParser::push(std::span<const std::uint8_t> packet, std::uint64_t host_ns,
                        std::uint64_t tag) {
  ++stats_.packets;
  const std::optional<PacketHeader> h = parse_packet_header(packet);
  if (!h) {
    ++stats_.invalid;
    return false;
  }
  const std::span<const std::uint8_t> payload = packet.subspan(kPacketHeaderBytes);
  const std::size_t packets = format_.packets();

  if (synced_) {
    const std::uint8_t lost = static_cast<std::uint8_t>(h->seq - seq_);
    if (lost > 0) {
      stats_.lost += lost;
      if (lost > 5) {
        resync();  // this packet is looked at again below, unsynced
      } else {
        const std::size_t left = packets - pkt_num_;
        if (left <= lost) {
          // The frame being assembled ended inside the gap: it is incomplete, and the gap's
          // rest belongs to the next frame.
          if (started()) ++stats_.dropped_frames;
          pkt_num_ = lost - left;
          damaged_ = pkt_num_ > 0;
        } else {
          pkt_num_ += lost;
          damaged_ = true;
        }
        seq_ = h->seq;
      }
    }
  }
  if (synced_) {
    const std::uint8_t want = pkt_num_ == 0             ? format_.sof()
                              : pkt_num_ == packets - 1 ? format_.eof()
                                                        : format_.mof();
    if (h->flag != want) {
      ++stats_.bad_flags;
      resync();
    }
  }
  if (!synced_) {
    if (h->flag != format_.sof()) {
      ++stats_.unsynced;
      return false;
    }
    synced_ = true;
    damaged_ = false;
    seq_ = h->seq;
    pkt_num_ = 0;
  }
  if (pkt_num_ == 0) first_tag_ = tag;

  if (pkt_num_ >= packets) {  // unreachable by the flag checks above; never write past the frame
    resync();
    return false;
  }
  const std::size_t slot = pkt_num_ == packets - 1 ? format_.last_payload() : format_.payload_bytes;
  if (payload.size() > slot) {
    // Dropped without advancing: the next packet then shows a gap of one.
    ++stats_.oversize;
    return false;
  }
  if (payload.size() < slot) {
    ++stats_.short_payload;
    damaged_ = true;
  }
  std::memcpy(buffer_.data() + pkt_num_ * format_.payload_bytes, payload.data(), payload.size());
  ++pkt_num_;
  ++seq_;
  if (h->flag != format_.eof()) return false;

  // End of frame (the flag check guarantees pkt_num_ == packets now).
  const bool intact = !damaged_;
  pkt_num_ = 0;
  damaged_ = false;
  if (!intact) {
    ++stats_.dropped_frames;
    return false;
  }
  ++stats_.frames;
  frame_.data.swap(buffer_);
  if (buffer_.size() != format_.frame_bytes) buffer_.assign(format_.frame_bytes, 0);
  frame_.device_timestamp = h->timestamp;
  frame_.host_ns = host_ns;
  frame_.first_tag = first_tag_;
  frame_.last_tag = tag;
  return true;
}

}  // namespace fusion::ingest::kinect
