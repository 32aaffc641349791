// The Kinect v1 driver above the USB transport, through synthesized packets and captures:
// 11-bit unpacking, frame assembly and its failure cases, demosaicing, disparity -> mm,
// registration, the .kcap format and its errors, the capture FrameSource, the camera protocol
// over replay, and the libusb transport without a device.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "server/ingest/kinect/camera.hpp"
#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/kcap.hpp"
#include "server/ingest/kinect/kcap_source.hpp"
#include "server/ingest/kinect/libusb_transport.hpp"
#include "server/ingest/kinect/replay_transport.hpp"
#include "server/ingest/kinect/stream.hpp"
#include "server/ingest/open_dataset.hpp"
#include "tests/support/kinect_synth.hpp"

namespace fusion::ingest::kinect {
namespace {

namespace fs = std::filesystem;
using Bytes = std::vector<std::uint8_t>;

fs::path temp_path(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("kinect_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

Bytes random_bytes(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  Bytes b(n);
  for (auto& x : b) x = static_cast<std::uint8_t>(rng());
  return b;
}

// ---------------------------------------------------------------- unpacking

TEST(KinectUnpack, DocumentedVectorPacksAndUnpacksExactly) {
  const std::vector<std::uint16_t> values{0, 1, 2, 1023, 1024, 2047, 1500, 7};
  const Bytes expected{0x00, 0x00, 0x04, 0x01, 0x3F, 0xF8, 0x01, 0xFF, 0xEE, 0xE0, 0x07};
  EXPECT_EQ(pack_11bit(values), expected);
  std::vector<std::uint16_t> back(8);
  unpack_11bit(expected, back);
  EXPECT_EQ(back, values);
}

TEST(KinectUnpack, RoundTripsAWholeFrameAndRefusesBadSizes) {
  std::mt19937 rng(3);
  std::vector<std::uint16_t> values(kWidth * kHeight);
  for (auto& v : values) v = static_cast<std::uint16_t>(rng() % 2048);
  const Bytes packed = pack_11bit(values);
  ASSERT_EQ(packed.size(), kDepth11.frame_bytes);
  std::vector<std::uint16_t> back(values.size());
  unpack_11bit(packed, back);
  EXPECT_EQ(back, values);
  std::vector<std::uint16_t> seven(7);
  EXPECT_THROW(unpack_11bit(std::span(packed).first(11), seven), std::invalid_argument);
  EXPECT_THROW(pack_11bit(std::vector<std::uint16_t>(8, 2048)), std::invalid_argument);
}

// ---------------------------------------------------------------- stream parsing

TEST(KinectStream, PacketCountsMatchTheBrief) {
  EXPECT_EQ(kDepth11.frame_bytes, 422400u);
  EXPECT_EQ(kDepth11.packets(), 242u);
  EXPECT_EQ(kDepth11.last_payload(), 1132u);
  EXPECT_EQ(kBayer.packets(), 162u);
  EXPECT_EQ(kBayer.last_payload(), 12u);
}

// `frames` random depth frames as consecutive packets (sequence numbers wrap at 256).
struct Sequence {
  std::vector<Bytes> frames;
  std::vector<Bytes> packets;
};
Sequence depth_sequence(int frames, std::uint8_t seq = 250) {
  Sequence s;
  for (int f = 0; f < frames; ++f) {
    s.frames.push_back(random_bytes(kDepth11.frame_bytes, 10 + f));
    for (auto& p : test::packetize(kDepth11, s.frames.back(), seq, 1000 + f))
      s.packets.push_back(std::move(p));
  }
  return s;
}

// Feeds packets; returns the frames delivered.
std::vector<RawFrame> feed(StreamParser& parser, const std::vector<Bytes>& packets) {
  std::vector<RawFrame> out;
  for (std::size_t i = 0; i < packets.size(); ++i)
    if (parser.push(packets[i], 0, i)) out.push_back(parser.frame());
  return out;
}

TEST(KinectStream, AssemblesAFrameFrom242PacketsAcrossSequenceWrap) {
  Sequence s = depth_sequence(2, 200);  // frame 0 covers seq 200..185 (wrapping)
  ASSERT_EQ(s.packets.size(), 484u);
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[0]);
  EXPECT_EQ(frames[1].data, s.frames[1]);
  EXPECT_EQ(frames[0].device_timestamp, 1000u);
  EXPECT_EQ(frames[1].device_timestamp, 1001u);
  EXPECT_EQ(frames[0].first_tag, 0u);
  EXPECT_EQ(frames[0].last_tag, 241u);
  EXPECT_EQ(parser.stats().frames, 2u);
  EXPECT_EQ(parser.stats().dropped_frames, 0u);
  EXPECT_EQ(parser.stats().lost, 0u);
}

TEST(KinectStream, WaitsForAStartOfFrame) {
  Sequence s = depth_sequence(2);
  s.packets.erase(s.packets.begin(), s.packets.begin() + 100);  // join mid-frame
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].data, s.frames[1]);
  EXPECT_EQ(parser.stats().unsynced, 142u);
  EXPECT_EQ(parser.stats().dropped_frames, 0u);
}

// Found by fuzzing (tests/fuzz/kinect_packets_fuzz.cpp): with one packet per frame a start of
// frame is never an end, and the middle packets after it were written past the frame's buffer.
// Such a format is refused; a two-packet one assembles and resyncs within its buffer.
TEST(KinectStream, FormatsOfOnePacketPerFrameAreRefusedAndSmallOnesStayInBounds) {
  EXPECT_THROW(StreamParser(StreamFormat{0x70, 11, 11}), std::invalid_argument);
  EXPECT_THROW(StreamParser(StreamFormat{0x70, 32, 11}), std::invalid_argument);
  EXPECT_THROW(StreamParser(StreamFormat{0x70, 0, 11}), std::invalid_argument);
  const StreamFormat two{0x70, 6, 11};  // 6 + 5 bytes
  StreamParser parser(two);
  auto packet = [](std::uint8_t flag, std::uint8_t seq, std::size_t payload) {
    std::vector<std::uint8_t> p(kPacketHeaderBytes + payload, 0x5A);
    write_packet_header(p.data(), flag, seq, 7);
    return p;
  };
  // SOF then middle packets (the crashing input's pattern): resyncs, nothing delivered.
  EXPECT_FALSE(parser.push(packet(two.sof(), 0, 6)));
  EXPECT_FALSE(parser.push(packet(two.mof(), 1, 6)));
  EXPECT_FALSE(parser.push(packet(two.mof(), 2, 6)));
  EXPECT_EQ(parser.stats().frames, 0u);
  EXPECT_GE(parser.stats().resyncs, 1u);
  // A whole frame after that.
  EXPECT_FALSE(parser.push(packet(two.sof(), 3, 6)));
  EXPECT_TRUE(parser.push(packet(two.eof(), 4, 5)));
  EXPECT_EQ(parser.frame().data, std::vector<std::uint8_t>(11, 0x5A));
}

TEST(KinectStream, AFrameThatLostAPacketIsSkippedNotDeliveredHalfFilled) {
  Sequence s = depth_sequence(3);
  s.packets.erase(s.packets.begin() + 242 + 100);  // frame 1 loses its packet 100
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[0]);
  EXPECT_EQ(frames[1].data, s.frames[2]);  // frame 2 intact, nothing of frame 1 left in it
  EXPECT_EQ(parser.stats().lost, 1u);
  EXPECT_EQ(parser.stats().dropped_frames, 1u);
  EXPECT_EQ(parser.stats().resyncs, 0u);
}

TEST(KinectStream, ALostEndOfFrameDropsThatFrameAndKeepsTheNext) {
  Sequence s = depth_sequence(3);
  s.packets.erase(s.packets.begin() + 241);  // frame 0's EOF
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[1]);
  EXPECT_EQ(frames[1].data, s.frames[2]);
  EXPECT_EQ(parser.stats().dropped_frames, 1u);
}

TEST(KinectStream, AGapAcrossTheFrameEndDropsBothFrames) {
  Sequence s = depth_sequence(3);
  // frame 0's last 2 and frame 1's first 2 packets: the gap of 4 crosses the end.
  s.packets.erase(s.packets.begin() + 240, s.packets.begin() + 244);
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].data, s.frames[2]);
  EXPECT_EQ(parser.stats().lost, 4u);
  EXPECT_EQ(parser.stats().dropped_frames, 2u);
  EXPECT_EQ(parser.stats().resyncs, 0u);
}

TEST(KinectStream, AGapOfSixResyncs) {
  Sequence s = depth_sequence(3);
  s.packets.erase(s.packets.begin() + 50, s.packets.begin() + 56);
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[1]);
  EXPECT_EQ(parser.stats().resyncs, 1u);
  EXPECT_EQ(parser.stats().dropped_frames, 1u);
  EXPECT_EQ(parser.stats().unsynced, 242u - 56u);  // the rest of frame 0 is waited out
}

TEST(KinectStream, AResyncOnAStartOfFrameKeepsThatFrame) {
  Sequence s = depth_sequence(2);
  s.packets.erase(s.packets.begin() + 236, s.packets.begin() + 242);  // frame 0's last 6
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].data, s.frames[1]);
  EXPECT_EQ(parser.stats().resyncs, 1u);
}

TEST(KinectStream, AWrongFlagResyncs) {
  Sequence s = depth_sequence(3);
  s.packets[242 + 30][3] = kDepth11.eof();  // an EOF in the middle of frame 1
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[0]);
  EXPECT_EQ(frames[1].data, s.frames[2]);
  EXPECT_EQ(parser.stats().bad_flags, 1u);
  EXPECT_EQ(parser.stats().dropped_frames, 1u);
}

TEST(KinectStream, OversizeAndShortPayloadsDropTheirFrame) {
  Sequence s = depth_sequence(4);
  s.packets[242 + 70].push_back(0xAB);     // frame 1: one byte too many
  s.packets[484 + 241].resize(12 + 1000);  // frame 2: a short last packet
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].data, s.frames[0]);
  EXPECT_EQ(frames[1].data, s.frames[3]);
  EXPECT_EQ(parser.stats().oversize, 1u);
  EXPECT_EQ(parser.stats().short_payload, 1u);
  EXPECT_EQ(parser.stats().dropped_frames, 2u);
}

TEST(KinectStream, GarbagePacketsAreIgnored) {
  Sequence s = depth_sequence(1);
  s.packets.insert(s.packets.begin() + 10, Bytes{0x52, 0x42, 0});  // too short
  s.packets.insert(s.packets.begin() + 20, Bytes(1760, 0x00));     // no magic
  StreamParser parser(kDepth11);
  const auto frames = feed(parser, s.packets);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].data, s.frames[0]);
  EXPECT_EQ(parser.stats().invalid, 2u);
}

TEST(KinectStream, VideoFramesAssembleFrom162Packets) {
  const Bytes frame = random_bytes(kBayer.frame_bytes, 5);
  std::uint8_t seq = 0;
  const auto packets = test::packetize(kBayer, frame, seq, 7);
  ASSERT_EQ(packets.size(), 162u);
  EXPECT_EQ(packets.back().size(), 12u + 12u);
  StreamParser parser(kBayer);
  const auto frames = feed(parser, packets);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].data, frame);
  StreamParser depth(kDepth11);  // video flags are not depth flags
  EXPECT_TRUE(feed(depth, packets).empty());
}

// ---------------------------------------------------------------- demosaicing

TEST(KinectDemosaic, AUniformColourComesBackEverywhere) {
  const std::uint32_t w = 8, h = 6;
  std::vector<std::uint8_t> rgb(w * h * 3);
  for (std::size_t i = 0; i < w * h; ++i) {
    rgb[3 * i] = 200;
    rgb[3 * i + 1] = 90;
    rgb[3 * i + 2] = 30;
  }
  const auto bayer = mosaic_grbg(rgb, w, h);
  EXPECT_EQ(bayer[0], 90);   // G
  EXPECT_EQ(bayer[1], 200);  // R
  EXPECT_EQ(bayer[w], 30);   // B
  std::vector<std::uint8_t> out(rgb.size());
  demosaic_grbg(bayer, w, h, out);
  EXPECT_EQ(out, rgb);
}

TEST(KinectDemosaic, KnownPatternGivesTheBilinearMeans) {
  // A 4x4 mosaic with value 10*y + x at (x, y).
  const std::uint32_t w = 4, h = 4;
  std::vector<std::uint8_t> bayer(w * h);
  for (std::uint32_t y = 0; y < h; ++y)
    for (std::uint32_t x = 0; x < w; ++x) bayer[y * w + x] = static_cast<std::uint8_t>(10 * y + x);
  std::vector<std::uint8_t> rgb(w * h * 3);
  demosaic_grbg(bayer, w, h, rgb);
  const auto px = [&](int x, int y) {
    const std::size_t i = (static_cast<std::size_t>(y) * w + x) * 3;
    return std::array<int, 3>{rgb[i], rgb[i + 1], rgb[i + 2]};
  };
  // (1,1) is a green site on a B G row: B from left/right (10, 12), R from up/down (1, 21).
  EXPECT_EQ(px(1, 1), (std::array<int, 3>{11, 11, 11}));
  // (1,2) is a red site: G = mean(20, 22, 11, 31) = 21, B = mean(10, 12, 30, 32) = 21.
  EXPECT_EQ(px(1, 2), (std::array<int, 3>{21, 21, 21}));
  // (2,1) is a blue site: G = mean(11, 13, 2, 22) = 12, R = mean(1, 3, 21, 23) = 12.
  EXPECT_EQ(px(2, 1), (std::array<int, 3>{12, 12, 12}));
  // (0,0), a corner green site, mirrors: R = mean(m[0][1], m[0][1]) = 1, B = mean(10, 10).
  EXPECT_EQ(px(0, 0), (std::array<int, 3>{1, 0, 10}));
  // (3,3), a corner green site of a B row: B = mean(32, 32), R = mean(23, 23).
  EXPECT_EQ(px(3, 3), (std::array<int, 3>{23, 33, 32}));
  // (3,0), a red site at the right edge: G = mean(2, 2, 13, 13) (mirrored), B = mean(12,12,..).
  EXPECT_EQ(px(3, 0), (std::array<int, 3>{3, 8, 12}));
}

TEST(KinectDemosaic, RampsAreInterpolatedExactlyInside) {
  const std::uint32_t w = 64, h = 48;
  std::vector<std::uint8_t> rgb(w * h * 3);
  for (std::uint32_t y = 0; y < h; ++y)
    for (std::uint32_t x = 0; x < w; ++x) {
      std::uint8_t* p = &rgb[(y * w + x) * 3];
      p[0] = static_cast<std::uint8_t>(2 * x + 20);
      p[1] = static_cast<std::uint8_t>(3 * y + 10);
      p[2] = static_cast<std::uint8_t>(x + 2 * y);
    }
  std::vector<std::uint8_t> out(rgb.size());
  demosaic_grbg(mosaic_grbg(rgb, w, h), w, h, out);
  int worst = 0;
  for (std::uint32_t y = 1; y + 1 < h; ++y)
    for (std::uint32_t x = 1; x + 1 < w; ++x)
      for (int c = 0; c < 3; ++c)
        worst = std::max(worst, std::abs(out[(y * w + x) * 3 + c] - rgb[(y * w + x) * 3 + c]));
  EXPECT_LE(worst, 1);  // rounding of the means only
  std::vector<std::uint8_t> odd(5 * 4 * 3);
  EXPECT_THROW(demosaic_grbg(std::vector<std::uint8_t>(20), 5, 4, odd), std::invalid_argument);
}

// ---------------------------------------------------------------- disparity -> mm

TEST(KinectDepth, DefaultTableMatchesTheDocumentedValues) {
  const auto table = raw_to_mm_table(Calibration{});
  const std::pair<int, int> documented[] = {{0, 314},    {400, 498},  {600, 703},   {700, 885},
                                            {800, 1193}, {900, 1833}, {1000, 3948}, {1050, 9331}};
  for (auto [raw, mm] : documented) EXPECT_EQ(table[raw], mm) << "raw " << raw;
  EXPECT_EQ(table[2047], 0);
  EXPECT_EQ(table[1100], 0);  // past the asymptote near raw 1087
  EXPECT_EQ(table[1086], 0);  // beyond 10 m
  for (int raw = 1; raw <= 1050; ++raw) EXPECT_GE(table[raw], table[raw - 1]) << raw;
}

Bytes zero_plane_reply(float emitter, float zpd, float zpps) {
  Bytes r(322, 0);
  const float v[4] = {emitter, 9.9f, zpd, zpps};
  std::memcpy(r.data() + 94, v, sizeof v);  // little-endian host
  return r;
}

TEST(KinectDepth, CalibrationRepliesChangeTheTableAndBadOnesAreRefused) {
  CalibrationReplies r;
  r.zero_plane = zero_plane_reply(7.5f, 120.0f, 0.1052f);
  r.const_shift = {0, 0, 210, 0};
  const Calibration c = parse_calibration(r);
  EXPECT_EQ(c.const_shift, 210);
  EXPECT_FLOAT_EQ(c.zero_plane.dcmos_rcmos_dist_cm, 2.4f);  // replaced, as libfreenect does
  EXPECT_EQ(c.defaults, (std::vector<std::string>{"registration", "pad_info"}));
  // A larger constant shift moves the table by 4 raw steps per unit.
  EXPECT_EQ(raw_to_mm_table(c)[640], raw_to_mm_table(Calibration{})[600]);
  EXPECT_NEAR(depth_intrinsics(c).fx, 570.34f, 0.01f);

  CalibrationReplies bad;
  bad.zero_plane = Bytes(100);
  try {
    parse_calibration(bad);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("zero-plane"), std::string::npos) << e.what();
  }
  bad.zero_plane = zero_plane_reply(7.5f, -1.0f, 0.1f);
  EXPECT_THROW(parse_calibration(bad), std::invalid_argument);
  // Positive but unphysical values would overflow the registration's fixed-point tables.
  for (auto [emitter, zpd, zpps] : {std::array<float, 3>{7.5f, 120.0f, 1e-4f},
                                    std::array<float, 3>{7.5f, 1e4f, 0.01f},
                                    std::array<float, 3>{900.0f, 120.0f, 0.1f}}) {
    bad.zero_plane = zero_plane_reply(emitter, zpd, zpps);
    try {
      parse_calibration(bad);
      ADD_FAILURE() << "accepted " << emitter << ", " << zpd << ", " << zpps;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("implausible"), std::string::npos) << e.what();
    }
  }
  CalibrationReplies short_reg;
  short_reg.registration = Bytes(20);
  EXPECT_THROW(parse_calibration(short_reg), std::invalid_argument);
}

// ---------------------------------------------------------------- registration

Calibration with_registration(std::int32_t dx_start, std::int32_t dxdx_start = 0) {
  Calibration c;
  RegistrationInfo info{};
  info.dx_start = dx_start;
  info.dxdx_start = dxdx_start;
  c.registration = info;
  return c;
}

TEST(KinectRegistration, APolynomialOffsetAndTheParallaxMoveDepthAsDerived) {
  const Registration reg(with_registration(512));  // dx = 512 * 2^9 / 2^17 = 2 px
  // At the zero plane (1200 mm) the parallax is 0.375 px: x -> x + 2 + 1, y -> y + 1.
  std::vector<std::uint16_t> depth(kWidth * kHeight, 1200), out(depth.size());
  depth[100 * kWidth + 50] = 1190;  // a marker
  reg.apply(depth, out);
  EXPECT_EQ(out[101 * kWidth + 53], 1190);
  EXPECT_EQ(out[101 * kWidth + 52], 1200);
  EXPECT_EQ(out[0 * kWidth + 10], 0);  // nothing lands on the first row
  EXPECT_EQ(out[50 * kWidth + 2], 0);  // nor on the first three columns
  // At 600 mm the colour camera sees it B f (1/Z0 - 1/Z) = 24 * 570.3 * (1/1200 - 1/600) px
  // further left.
  const double parallax = 24.0 * (120 / (2 * 0.1052)) * (1.0 / 1200 - 1.0 / 600) + 0.375;
  const int expected = static_cast<int>(std::floor(300 + 3 + parallax));
  std::fill(depth.begin(), depth.end(), 0);
  depth[200 * kWidth + 300] = 600;
  reg.apply(depth, out);
  EXPECT_EQ(out[201 * kWidth + expected], 600) << "expected column " << expected;
  // Where two depths land on one pixel the nearer wins.
  depth[200 * kWidth + expected - 3] = 1200;  // lands on expected too
  reg.apply(depth, out);
  EXPECT_EQ(out[201 * kWidth + expected], 600);
  EXPECT_THROW(Registration(Calibration{}), std::invalid_argument);
}

TEST(KinectRegistration, ALinearTermGivesALinearWarp) {
  // dxdx_start = 2^12 is pre-shifted to (2^12 << 11) >> 3 = 2^20, which adds 2^20 >> 6 = 2^14
  // to the x offset per column.
  const Registration reg(with_registration(0, 1 << 12));
  const auto& t = reg.table();
  // dx(col) = col * 2^14 / 2^17 = col / 8; stored (x + dx + 1) * 256.
  for (int x : {0, 8, 80, 200}) {
    const double nx = x + x / 8.0 + 1;
    if (nx >= kWidth) continue;
    EXPECT_EQ(t[5 * kWidth + x][0], static_cast<std::int32_t>(nx * 256)) << x;
  }
  EXPECT_EQ(t[5 * kWidth + 600][0], 1280 * 256);  // 600 + 75 + 1 is outside: marked
}

// ---------------------------------------------------------------- the .kcap format

Bytes file_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return Bytes(std::istreambuf_iterator<char>(in), {});
}
void put_bytes(const fs::path& p, const Bytes& b) {
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}

std::string kcap_error(const fs::path& p) {
  try {
    KcapReader reader(p);
    KcapRecord r;
    Bytes packet;
    while (reader.next(r, packet)) {
    }
  } catch (const KcapError& e) {
    return e.what();
  }
  return "";
}

TEST(Kcap, RecordsRoundTripExactly) {
  const fs::path p = temp_path("roundtrip.kcap");
  {
    KcapWriter w(p, {{"software", "test"}});
    w.write(kEndpointDepth, 123456789012345ull, Bytes{1, 2, 3});
    w.write(kEndpointVideo, 42, Bytes{});
    w.write(kEndpointDepth, 7, random_bytes(1760, 1));
    EXPECT_THROW(w.write(0x83, 0, Bytes{1}), std::invalid_argument);
    w.close();
  }
  const Bytes b = file_bytes(p);
  ASSERT_GE(b.size(), 12u);
  EXPECT_EQ(std::string(b.begin(), b.begin() + 4), "KCAP");
  EXPECT_EQ(b[4], 1);  // version 1, little-endian
  KcapReader r(p);
  EXPECT_EQ(r.metadata()["software"], "test");
  KcapRecord rec;
  Bytes packet;
  ASSERT_TRUE(r.next(rec, packet));
  EXPECT_EQ(rec.endpoint, kEndpointDepth);
  EXPECT_EQ(rec.host_ns, 123456789012345ull);
  EXPECT_EQ(packet, (Bytes{1, 2, 3}));
  ASSERT_TRUE(r.next(rec, packet));
  EXPECT_EQ(rec.endpoint, kEndpointVideo);
  EXPECT_TRUE(packet.empty());
  ASSERT_TRUE(r.next(rec, packet));
  EXPECT_EQ(packet, random_bytes(1760, 1));
  EXPECT_EQ(rec.index, 2u);
  EXPECT_FALSE(r.next(rec, packet));
  EXPECT_EQ(b.size(), 12 + r.metadata().dump().size() + 3 * 16 + 3 + 0 + 1760);
}

TEST(Kcap, CorruptFilesNameTheOffendingRecord) {
  const fs::path p = temp_path("good.kcap"), bad = temp_path("bad.kcap");
  {
    KcapWriter w(p, nlohmann::json::object());
    for (int i = 0; i < 4; ++i)
      w.write(kEndpointDepth, i, Bytes(100, static_cast<std::uint8_t>(i)));
  }
  const Bytes good = file_bytes(p);
  const std::size_t header = 12 + 2;  // "{}"
  const std::size_t rec2 = header + 2 * 116;
  EXPECT_EQ(kcap_error(p), "");

  Bytes b = good;
  b.resize(rec2 + 50);  // record 2's packet cut
  put_bytes(bad, b);
  std::string e = kcap_error(bad);
  EXPECT_NE(e.find("record 2 (byte " + std::to_string(rec2) + ")"), std::string::npos) << e;
  EXPECT_NE(e.find("truncated packet"), std::string::npos) << e;

  b = good;
  b.resize(rec2 + 7);  // record 2's header cut
  put_bytes(bad, b);
  e = kcap_error(bad);
  EXPECT_NE(e.find("record 2"), std::string::npos) << e;
  EXPECT_NE(e.find("truncated record header"), std::string::npos) << e;

  b = good;
  b[rec2] = 0x83;
  put_bytes(bad, b);
  e = kcap_error(bad);
  EXPECT_NE(e.find("record 2"), std::string::npos) << e;
  EXPECT_NE(e.find("unknown endpoint 0x83"), std::string::npos) << e;

  b = good;
  b[rec2 + 2] = 1;
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("reserved bytes"), std::string::npos);

  b = good;
  b[rec2 + 7] = 0x10;  // length 0x10000064
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("exceeds"), std::string::npos);

  b = good;
  b[0] = 'X';
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("does not start with \"KCAP\""), std::string::npos);
  b = good;
  b[4] = 2;
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("version 2"), std::string::npos);
  b = good;
  b[12] = '[';
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("not valid JSON"), std::string::npos) << kcap_error(bad);
  b = good;
  b[10] = 1;  // JSON length past the end
  put_bytes(bad, b);
  EXPECT_NE(kcap_error(bad).find("truncated metadata"), std::string::npos);
  put_bytes(bad, Bytes{'K', 'C', 'A', 'P', 1});
  EXPECT_NE(kcap_error(bad).find("truncated header"), std::string::npos);
  EXPECT_NE(kcap_error(temp_path("missing.kcap")).find("no such file"), std::string::npos);
}

TEST(Kcap, MetadataRoundTripsAndRefusesUnsupportedModes) {
  CaptureInfo info;
  info.device = DeviceInfo{kVendorMicrosoft, kProductXbox360, 0x010B, "A00365"};
  info.calibration.const_shift = {1, 2, 3, 4};
  info.software = "test";
  const nlohmann::json j = to_metadata(info);
  EXPECT_EQ(j["device"]["model"], "1414");
  EXPECT_EQ(j["calibration"]["const_shift"], "01020304");
  EXPECT_EQ(j["modes"]["depth"]["format"], "11bit");
  const CaptureInfo back = from_metadata(j, "x.kcap");
  EXPECT_EQ(back.device->serial, "A00365");
  EXPECT_EQ(back.calibration.const_shift, (Bytes{1, 2, 3, 4}));
  EXPECT_TRUE(back.calibration.zero_plane.empty());
  EXPECT_NO_THROW(from_metadata(nlohmann::json::object(), "x.kcap"));  // all optional

  nlohmann::json bad = j;
  bad["modes"]["depth"]["format"] = "10bit";
  try {
    from_metadata(bad, "x.kcap");
    FAIL();
  } catch (const KcapError& e) {
    EXPECT_NE(std::string(e.what()).find("modes.depth.format"), std::string::npos) << e.what();
  }
  bad = j;
  bad["calibration"]["zero_plane"] = "abc";
  EXPECT_THROW(from_metadata(bad, "x.kcap"), KcapError);
}

// ---------------------------------------------------------------- the capture FrameSource

// 640x480 frames of a fronto-parallel plane at `mm` with a colour ramp.
std::vector<proto::Frame> plane_frames(int n, std::uint16_t mm) {
  std::vector<proto::Frame> frames(n);
  for (int i = 0; i < n; ++i) {
    proto::Frame& f = frames[i];
    f.intrinsics = test::kinect_intrinsics();
    f.depth_scale = 1000;
    f.depth.assign(kWidth * kHeight, static_cast<std::uint16_t>(mm + 10 * i));
    f.depth[0] = 0;  // one hole
    f.color.assign(kWidth * kHeight * 3, 0);
    for (std::size_t p = 0; p < kWidth * kHeight; ++p) {
      f.color[3 * p] = static_cast<std::uint8_t>(p % kWidth / 4);
      f.color[3 * p + 1] = static_cast<std::uint8_t>(100 + i);
      f.color[3 * p + 2] = 50;
    }
  }
  return frames;
}

TEST(KcapSourceTest, DecodesASyntheticCapture) {
  const fs::path p = temp_path("plane.kcap");
  const auto frames = plane_frames(3, 1000);
  const std::size_t records = test::write_capture(p, frames, {}, true);
  EXPECT_EQ(records, 3u * (242 + 162));
  KcapSource source(p);
  ASSERT_EQ(source.size(), 3u);
  EXPECT_FALSE(source.registered());  // no registration parameters in the capture
  EXPECT_EQ(source.intrinsics().width, 640u);
  EXPECT_NEAR(source.intrinsics().fx, 570.34f, 0.01f);
  const auto table = raw_to_mm_table(Calibration{});
  for (std::size_t i = 0; i < 3; ++i) {
    const proto::Frame f = source.frame(i);
    EXPECT_EQ(f.depth_scale, 1000.0f);
    EXPECT_EQ(f.depth[0], 0);
    // The nearest table value to the plane's depth: within half a disparity step (~2.5 mm).
    EXPECT_NEAR(f.depth[1000], 1000 + 10 * i, 3) << i;
    EXPECT_EQ(f.depth[1000], f.depth[300000]);
    EXPECT_EQ(f.depth[1000], table[source.raw_depth(i)[1000]]);
    ASSERT_EQ(f.color.size(), frames[i].color.size());
    // The ramp's interior comes back within rounding.
    const std::size_t at = (240 * kWidth + 321) * 3;
    EXPECT_NEAR(f.color[at], frames[i].color[at], 1);
    EXPECT_EQ(f.color[at + 1], 100 + i);
    EXPECT_EQ(f.color[at + 2], 50);
    EXPECT_NEAR(f.timestamp, 1.7e9 + i / 30.0, 1e-3);
  }
  EXPECT_EQ(source.raw_depth(0)[0], kRawNoValue);
  EXPECT_THROW(source.frame(3), std::out_of_range);
  const auto warnings = source.warnings();
  ASSERT_FALSE(warnings.empty());
  EXPECT_NE(warnings[0].find("default parameters"), std::string::npos) << warnings[0];
  EXPECT_EQ(source.stats()["depth"]["frames"], 3);

  // open_dataset recognises the file.
  auto any = open_dataset(p);
  EXPECT_EQ(any->size(), 3u);
  DatasetOptions two;
  two.max_frames = 2;
  EXPECT_EQ(open_dataset(p, two)->size(), 2u);
}

TEST(KcapSourceTest, SkipsFramesWithLostPacketsAndReportsCorruption) {
  const fs::path p = temp_path("plane.kcap"), lossy = temp_path("lossy.kcap");
  test::write_capture(p, plane_frames(3, 1500), {}, false);
  // Rewrite without depth packet 300 (in frame 1).
  {
    KcapReader in(p);
    KcapWriter out(lossy, in.metadata());
    KcapRecord r;
    Bytes packet;
    while (in.next(r, packet))
      if (r.index != 300) out.write(r.endpoint, r.host_ns, packet);
  }
  KcapSource source(lossy);
  ASSERT_EQ(source.size(), 2u);
  EXPECT_NEAR(source.frame(1).depth[5000], 1520, 6);  // frame 2 of the capture
  EXPECT_EQ(source.stats()["depth"]["dropped_frames"], 1);
  bool warned = false;
  for (const auto& w : source.warnings()) warned |= w.find("incomplete") != std::string::npos;
  EXPECT_TRUE(warned);

  Bytes b = file_bytes(p);
  b.resize(b.size() - 100);
  put_bytes(lossy, b);
  try {
    KcapSource truncated(lossy);
    FAIL();
  } catch (const KcapError& e) {
    EXPECT_NE(std::string(e.what()).find("record 725"), std::string::npos) << e.what();
  }
  // No intact frame at all.
  {
    KcapWriter w(lossy, nlohmann::json::object());
    w.write(kEndpointDepth, 0, Bytes(1760, 0));
  }
  EXPECT_THROW(KcapSource{lossy}, DatasetError);
}

TEST(KcapSourceTest, RegistersDepthWhenTheCaptureHasRegistrationParameters) {
  const fs::path p = temp_path("registered.kcap");
  CaptureInfo info;
  info.calibration.registration.assign(118, 0);
  info.calibration.registration[2 + 5 * 4] = 0;  // dx_start = 0x200 (bytes 2 + 4*5)
  info.calibration.registration[2 + 5 * 4 + 1] = 0x02;
  test::write_capture(p, plane_frames(1, 1200), info, true);
  KcapSource source(p);
  ASSERT_TRUE(source.registered());
  const proto::Frame f = source.frame(0);
  // At the zero plane every pixel moves 3 right and 1 down (see the registration test).
  EXPECT_EQ(f.depth[0 * kWidth + 100], 0);
  EXPECT_NEAR(f.depth[1 * kWidth + 100], 1200, 3);
  EXPECT_EQ(f.depth[10 * kWidth + 2], 0);
  EXPECT_NEAR(f.depth[10 * kWidth + 3], 1200, 3);
}

// ---------------------------------------------------------------- the camera protocol

TEST(KinectCamera, ReadsCalibrationAndStreamsThroughReplay) {
  const fs::path p = temp_path("replay.kcap");
  CaptureInfo info;
  info.device = DeviceInfo{kVendorMicrosoft, kProductXbox360, kBcdModel1414, ""};
  info.calibration.zero_plane = zero_plane_reply(7.5f, 120.0f, 0.1052f);
  info.calibration.const_shift = {0, 0, 200, 0};
  test::write_capture(p, plane_frames(2, 900), info, true);

  ReplayTransport replay(p);
  Camera camera(replay);
  EXPECT_EQ(camera.model(), Model::Kinect1414);
  const CalibrationReplies replies = camera.read_calibration();
  EXPECT_EQ(replies.zero_plane, info.calibration.zero_plane);
  EXPECT_EQ(replies.const_shift, info.calibration.const_shift);
  EXPECT_TRUE(replies.registration.empty());  // not in the capture: defaults, with a warning
  EXPECT_EQ(camera.warnings().size(), 2u);
  EXPECT_EQ(camera.read_register(0x06), 0);

  StreamParser depth(kDepth11), video(kBayer);
  std::size_t depth_frames = 0, video_frames = 0;
  camera.start_depth([&](std::uint8_t ep, std::span<const std::uint8_t> packet, std::uint64_t t) {
    EXPECT_EQ(ep, kEndpointDepth);
    depth_frames += depth.push(packet, t);
  });
  camera.start_video([&](std::uint8_t, std::span<const std::uint8_t> packet, std::uint64_t t) {
    video_frames += video.push(packet, t);
  });
  replay.play();
  replay.wait();
  camera.stop_video();
  camera.stop_depth();
  EXPECT_EQ(replay.error(), "");
  EXPECT_EQ(depth_frames, 2u);
  EXPECT_EQ(video_frames, 2u);
  const DepthDecoder decoder(parse_calibration(replies), false);
  EXPECT_NEAR(decoder.decode(depth.frame().data)[1234], 910, 3);
}

// A transport that answers every command with a reply of its own making.
class ScriptedTransport : public Transport {
 public:
  std::function<Bytes(const Bytes&)> answer;
  Bytes pending;
  DeviceInfo info{kVendorMicrosoft, kProductXbox360, kBcdModel1414, ""};
  DeviceInfo device() const override { return info; }
  void control_out(std::span<const std::uint8_t> d) override {
    pending = answer(Bytes(d.begin(), d.end()));
  }
  std::size_t control_in(std::span<std::uint8_t> b) override {
    const std::size_t n = std::min(b.size(), pending.size());
    std::copy_n(pending.begin(), n, b.begin());
    pending.clear();
    return n;
  }
  void start_stream(std::uint8_t, PacketHandler) override {}
  void stop_stream(std::uint8_t) override {}
  std::string error() const override { return ""; }
};

TEST(KinectCamera, ChecksRepliesAndRefusesUnsupportedModels) {
  ScriptedTransport t;
  Bytes sent;
  // A correct reply: RB, body length in words, same command and tag, 4-byte body.
  t.answer = [&](const Bytes& cmd) {
    sent = cmd;
    return Bytes{'R', 'B', 2, 0, cmd[4], cmd[5], cmd[6], cmd[7], 0, 0, 0x34, 0x12};
  };
  Camera camera(t);
  EXPECT_EQ(camera.read_register(0x1234), 0x1234);
  // The request: GM, 1 word, command 2, tag 0, the register.
  EXPECT_EQ(sent, (Bytes{'G', 'M', 1, 0, 2, 0, 0, 0, 0x34, 0x12}));
  EXPECT_EQ(camera.read_register(0x10), 0x1234);
  EXPECT_EQ(sent[6], 1);  // the tag advanced

  const auto expect_error = [&](const char* needle) {
    try {
      camera.read_register(1);
      ADD_FAILURE() << "no error for " << needle;
    } catch (const ProtocolError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  t.answer = [](const Bytes& c) { return Bytes{'R', 'B', 2, 0, c[4], c[5], 99, 0, 0, 0, 0, 0}; };
  expect_error("tag 99");
  t.answer = [](const Bytes& c) {
    return Bytes{'X', 'B', 2, 0, c[4], c[5], c[6], c[7], 0, 0, 0, 0};
  };
  expect_error("RB magic");
  t.answer = [](const Bytes& c) { return Bytes{'R', 'B', 2, 0, 3, 0, c[6], c[7], 0, 0, 0, 0}; };
  expect_error("command 0x03");
  t.answer = [](const Bytes& c) {
    return Bytes{'R', 'B', 5, 0, c[4], c[5], c[6], c[7], 0, 0, 0, 0};
  };
  expect_error("announces 5 words");
  t.answer = [](const Bytes&) { return Bytes{}; };
  expect_error("no reply");

  ScriptedTransport newer;
  newer.info.bcd_device = 0x0109;
  try {
    Camera c(newer);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("model 1473"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("audio"), std::string::npos) << e.what();
  }
  ScriptedTransport k4w;
  k4w.info.product_id = kProductWindows;
  EXPECT_THROW(Camera{k4w}, std::runtime_error);
}

// ---------------------------------------------------------------- libusb without a device

bool kinect_on_the_bus() {
  std::error_code ec;
  for (const auto& d : fs::directory_iterator("/sys/bus/usb/devices", ec)) {
    std::ifstream v(d.path() / "idVendor"), p(d.path() / "idProduct");
    std::string vendor, product;
    v >> vendor;
    p >> product;
    if (vendor == "045e" && (product == "02ae" || product == "02bf")) return true;
  }
  return false;
}

TEST(KinectLibusb, OpeningWithoutADeviceFailsCleanly) {
  if (kinect_on_the_bus()) GTEST_SKIP() << "a Kinect is connected";
  try {
    auto t = open_libusb_transport();
    FAIL() << "opened a Kinect that is not there";
  } catch (const NoDeviceError& e) {
    EXPECT_NE(std::string(e.what()).find("no Kinect found"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fusion::ingest::kinect
