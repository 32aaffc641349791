#include "tests/support/kinect_synth.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/kcap.hpp"

namespace fusion::test {

namespace kinect = ingest::kinect;

std::vector<std::vector<std::uint8_t>> packetize(const kinect::StreamFormat& format,
                                                 std::span<const std::uint8_t> frame,
                                                 std::uint8_t& seq, std::uint32_t timestamp) {
  if (frame.size() != format.frame_bytes) throw std::invalid_argument("packetize: frame size");
  std::vector<std::vector<std::uint8_t>> packets;
  const std::size_t n = format.packets();
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t begin = i * format.payload_bytes;
    const std::size_t size = std::min(format.payload_bytes, frame.size() - begin);
    std::vector<std::uint8_t> p(kinect::kPacketHeaderBytes + size);
    const std::uint8_t flag = i == 0 ? format.sof() : i == n - 1 ? format.eof() : format.mof();
    kinect::write_packet_header(p.data(), flag, seq++, timestamp);
    std::copy_n(frame.data() + begin, size, p.data() + kinect::kPacketHeaderBytes);
    packets.push_back(std::move(p));
  }
  return packets;
}

std::vector<std::uint16_t> mm_to_raw(std::span<const std::uint16_t> depth_mm,
                                     const kinect::Calibration& calibration) {
  const auto table = kinect::raw_to_mm_table(calibration);
  // The non-decreasing run of valid entries.
  int first = 0;
  while (first < 2047 && table[first] == 0) ++first;
  int last = first;
  while (last + 1 < 2047 && table[last + 1] != 0 && table[last + 1] >= table[last]) ++last;
  std::vector<std::uint16_t> raw(depth_mm.size(), kinect::kRawNoValue);
  for (std::size_t i = 0; i < depth_mm.size(); ++i) {
    const std::uint16_t mm = depth_mm[i];
    if (mm == 0 || mm < table[first] || mm > table[last]) continue;
    const auto it = std::lower_bound(table.begin() + first, table.begin() + last + 1, mm);
    int r = static_cast<int>(it - table.begin());
    if (r > first && mm - table[r - 1] < table[r] - mm) --r;
    raw[i] = static_cast<std::uint16_t>(r);
  }
  return raw;
}

std::size_t write_capture(const std::filesystem::path& path,
                          const std::vector<proto::Frame>& frames, const kinect::CaptureInfo& info,
                          bool video) {
  const kinect::Calibration calibration = kinect::parse_calibration(info.calibration);
  kinect::KcapWriter writer(path, kinect::to_metadata(info));
  std::uint8_t depth_seq = 17, video_seq = 200;  // arbitrary starts; they wrap at 256
  const std::uint64_t t0 = 1'700'000'000'000'000'000ull;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const proto::Frame& f = frames[i];
    if (f.intrinsics.width != kinect::kWidth || f.intrinsics.height != kinect::kHeight)
      throw std::invalid_argument("write_capture: frames must be 640x480");
    const std::uint64_t t = t0 + static_cast<std::uint64_t>(i) * 33'333'333ull;
    const auto ts = static_cast<std::uint32_t>(i * 2'000'000);
    if (video && !f.color.empty()) {
      const auto bayer = kinect::mosaic_grbg(f.color, kinect::kWidth, kinect::kHeight);
      const auto packets = packetize(kinect::kBayer, bayer, video_seq, ts);
      for (std::size_t p = 0; p < packets.size(); ++p)
        writer.write(kinect::kEndpointVideo, t - 5'000'000 + p * 10'000, packets[p]);
    }
    std::vector<std::uint16_t> mm(f.depth.size());
    for (std::size_t p = 0; p < mm.size(); ++p)
      mm[p] = static_cast<std::uint16_t>(
          std::lround(f.depth[p] * (1000.0 / static_cast<double>(f.depth_scale))));
    const auto packed = kinect::pack_11bit(mm_to_raw(mm, calibration));
    const auto packets = packetize(kinect::kDepth11, packed, depth_seq, ts);
    for (std::size_t p = 0; p < packets.size(); ++p)
      writer.write(kinect::kEndpointDepth, t - packets.size() * 10'000 + p * 10'000, packets[p]);
  }
  writer.close();
  return writer.records();
}

proto::Intrinsics kinect_intrinsics() {
  return kinect::depth_intrinsics(kinect::Calibration{});
}

}  // namespace fusion::test
