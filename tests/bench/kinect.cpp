// tests/bench/kinect: Kinect v1 decoding throughput on one core, 640x480 frames: packet
// assembly (242 depth / 162 video packets into a frame), 11-bit depth to mm (table lookup,
// unregistered and registered), raw disparity unpacking, and bilinear GRBG demosaicing; PNG
// encoding of a real TUM frame (../shared/data, when there) at both ingest::PngSpeed settings
// against zlib's defaults, which the store used before; and a live scan end to end: a replayed
// capture of --live-frames frames of the synthetic room through daemon::LiveScans into a store
// (decode, demosaic, encode on every core, group commits), frames/s against the camera's 30.
//
//   bench/bench_kinect [--frames N] [--live-frames N]
// Prints one JSON object per line: median ms per frame and frames per second.

#include <cstdlib>
#include <functional>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <png.h>
#include <unistd.h>

#include <filesystem>
#include <thread>

#include "server/daemon/live_scans.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/stream.hpp"
#include "server/store/store.hpp"
#include "tests/bench/bench_util.hpp"
#include "tests/support/kinect_synth.hpp"
#include "tests/support/synthetic.hpp"

using namespace fusion;
namespace kinect = ingest::kinect;
using bench::Clock;

namespace {

// Median ms of `runs` calls (after one warm-up).
double median_ms(int runs, const std::function<void()>& f) {
  f();
  std::vector<double> ms;
  for (int i = 0; i < runs; ++i) {
    const auto t = Clock::now();
    f();
    ms.push_back(bench::ms_since(t));
  }
  return bench::median(ms);
}

void report(const char* stage, int runs, double ms) {
  std::cout << nlohmann::json{{"bench", "kinect"},
                              {"stage", stage},
                              {"size", "640x480"},
                              {"device", "cpu, 1 thread"},
                              {"frames", runs},
                              {"median_ms", ms},
                              {"frames_per_s", ms > 0 ? 1000.0 / ms : 0.0}}
                   .dump()
            << "\n";
}

}  // namespace

// zlib's defaults (level 6, adaptive filters): the baseline of the PNG stages.
std::size_t encode_png_zlib_default(const std::vector<std::uint8_t>& pixels, std::uint32_t w,
                                    std::uint32_t h, int bit_depth, int channels) {
  std::size_t bytes = 0;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("libpng failed");
  }
  png_set_write_fn(
      png, &bytes,
      [](png_structp p, png_bytep, png_size_t n) {
        *static_cast<std::size_t*>(png_get_io_ptr(p)) += n;
      },
      nullptr);
  png_set_IHDR(png, info, w, h, bit_depth, channels == 1 ? PNG_COLOR_TYPE_GRAY : PNG_COLOR_TYPE_RGB,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  const std::size_t row = std::size_t{w} * channels * (bit_depth / 8);
  for (std::uint32_t y = 0; y < h; ++y)
    png_write_row(png, const_cast<png_bytep>(pixels.data() + row * y));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return bytes;
}

// PNG encoding of a TUM frame: ms and bytes for zlib's defaults and both PngSpeed settings.
void bench_png(const std::filesystem::path& tum, int runs) {
  std::filesystem::path rgb, depth;
  for (const auto& e : std::filesystem::directory_iterator(tum / "rgb"))
    if (rgb.empty() || e.path() < rgb) rgb = e.path();
  for (const auto& e : std::filesystem::directory_iterator(tum / "depth"))
    if (depth.empty() || e.path() < depth) depth = e.path();
  const ingest::Image8 c = ingest::read_color(rgb);
  const ingest::Image16 d = ingest::read_png16(depth);
  std::vector<std::uint8_t> d_bytes(d.pixels.size() * 2);
  for (std::size_t i = 0; i < d.pixels.size(); ++i)  // PNG is big-endian
    d_bytes[2 * i] = static_cast<std::uint8_t>(d.pixels[i] >> 8),
                d_bytes[2 * i + 1] = static_cast<std::uint8_t>(d.pixels[i]);
  for (const char* image : {"color", "depth"}) {
    const bool is_color = image == std::string("color");
    std::size_t base_bytes = 0;
    const double base = median_ms(runs, [&] {
      base_bytes = is_color ? encode_png_zlib_default(c.pixels, c.width, c.height, 8, 3)
                            : encode_png_zlib_default(d_bytes, d.width, d.height, 16, 1);
    });
    std::cout << nlohmann::json{{"bench", "kinect"},         {"stage", std::string("png_") + image},
                                {"encoder", "zlib_default"}, {"median_ms", base},
                                {"bytes", base_bytes},       {"image", "tum 640x480"}}
                     .dump()
              << std::endl;
    for (auto [name, speed] : {std::pair{"balanced", ingest::PngSpeed::Balanced},
                               std::pair{"fast", ingest::PngSpeed::Fast}}) {
      std::size_t bytes = 0;
      const double ms = median_ms(runs, [&] {
        bytes = (is_color ? ingest::encode_png(c, speed) : ingest::encode_png16(d, speed)).size();
      });
      std::cout << nlohmann::json{{"bench", "kinect"},
                                  {"stage", std::string("png_") + image},
                                  {"encoder", name},
                                  {"median_ms", ms},
                                  {"bytes", bytes},
                                  {"image", "tum 640x480"},
                                  {"speedup_vs_zlib_default", base / ms},
                                  {"size_vs_zlib_default", double(bytes) / double(base_bytes)}}
                       .dump()
                << std::endl;
    }
  }
}

// A live scan of a replayed capture of n frames into a fresh store: frames/s stored.
void bench_live(int n) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("bench-kinect-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const proto::Intrinsics k = test::kinect_intrinsics();
  const auto poses = test::line({0.9, 0.9, 0.7}, {0.84, 0.95, 0.72}, {0.2, 0.2, 0.15}, n);
  test::RenderOptions ro;
  ro.depth_scale = 1000;
  ro.max_steps = 256;
  test::write_capture(dir / "room.kcap", test::render_sequence(test::room(), k, poses, ro), {},
                      true);
  store::Store store(dir / "data");
  auto live = daemon::LiveScans::replay(store, nullptr, (dir / "room.kcap").string());
  const auto t0 = Clock::now();
  const store::Record rec = live->start({{"seconds", 600}, {"max_frames", n}});
  store::Record now = rec;
  while ((now = store.get(store::Kind::Scan, rec.id)).state == store::kReceiving)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const double s = bench::ms_since(t0) / 1e3;
  std::cout << nlohmann::json{{"bench", "kinect"},
                              {"stage", "live_scan_store"},
                              {"device", "cpu, " +
                                             std::to_string(std::thread::hardware_concurrency()) +
                                             " threads"},
                              {"frames", now.frames},
                              {"state", now.state},
                              {"seconds", s},
                              {"frames_per_s", double(now.frames) / s},
                              {"over_camera_rate", double(now.frames) / s / 30.0}}
                   .dump()
            << std::endl;
  live.reset();
  fs::remove_all(dir);
}

int main(int argc, char** argv) {
  int runs = 200, live_frames = 60;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--frames" && i + 1 < argc) {
      runs = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--live-frames" && i + 1 < argc) {
      live_frames = std::max(1, std::atoi(argv[++i]));
    } else {
      std::cerr << "usage: bench_kinect [--frames N] [--live-frames N]\n";
      return 2;
    }
  }
  try {
    // A depth frame like a scene's: a slanted surface 0.6-2.5 m away (raw 550-950) with noise
    // of a few disparity steps and a hole every 20 pixels; and a random Bayer frame.
    std::mt19937 rng(1);
    std::vector<std::uint16_t> raw(kinect::kWidth * kinect::kHeight);
    for (std::size_t i = 0; i < raw.size(); ++i) {
      const std::size_t x = i % kinect::kWidth, y = i / kinect::kWidth;
      raw[i] = i % 20 == 7 ? kinect::kRawNoValue
                           : static_cast<std::uint16_t>(550 + x / 2 + y / 5 + rng() % 4);
    }
    const std::vector<std::uint8_t> packed = kinect::pack_11bit(raw);
    std::vector<std::uint8_t> bayer(kinect::kBayer.frame_bytes);
    for (auto& b : bayer) b = static_cast<std::uint8_t>(rng());
    std::uint8_t seq = 0;
    const auto depth_packets = test::packetize(kinect::kDepth11, packed, seq, 0);
    const auto video_packets = test::packetize(kinect::kBayer, bayer, seq, 0);

    kinect::StreamParser depth_parser(kinect::kDepth11), video_parser(kinect::kBayer);
    std::size_t assembled = 0;
    report("assemble_depth", runs, median_ms(runs, [&] {
             for (const auto& p : depth_packets) assembled += depth_parser.push(p);
           }));
    report("assemble_video", runs, median_ms(runs, [&] {
             for (const auto& p : video_packets) assembled += video_parser.push(p);
           }));

    const kinect::DepthDecoder plain(kinect::Calibration{}, false);
    kinect::Calibration with_reg;
    with_reg.registration = kinect::RegistrationInfo{};
    with_reg.registration->dx_start = 512;
    const kinect::DepthDecoder registered(with_reg, true);
    std::size_t sink = 0;
    report("depth_raw_unpack", runs,
           median_ms(runs, [&] { sink += plain.decode_raw(packed)[12345]; }));
    report("depth_mm", runs, median_ms(runs, [&] { sink += plain.decode(packed)[12345]; }));
    report("depth_mm_registered", runs,
           median_ms(runs, [&] { sink += registered.decode(packed)[12345]; }));
    std::vector<std::uint8_t> rgb(kinect::kWidth * kinect::kHeight * 3);
    report("video_demosaic", runs, median_ms(runs, [&] {
             kinect::demosaic_grbg(bayer, kinect::kWidth, kinect::kHeight, rgb);
             sink += rgb[777];
           }));
    if (assembled != 2u * (runs + 1)) {
      std::cerr << "bench_kinect: assembled " << assembled << " frames, expected " << 2 * (runs + 1)
                << "\n";
      return 1;
    }
    if (sink == 0) std::cerr << "";  // keeps the results alive
    const std::filesystem::path tum =
        std::filesystem::path(FUSION_BENCH_DIR) / "../../../shared/data/tum_fr1_xyz_37";
    if (std::filesystem::exists(tum / "rgb"))
      bench_png(tum, std::min(runs, 20));
    else
      std::cout << nlohmann::json{{"bench", "kinect"}, {"stage", "png"}, {"skipped", tum.string()}}
                << std::endl;
    bench_live(live_frames);
  } catch (const std::exception& e) {
    std::cerr << "bench_kinect: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
