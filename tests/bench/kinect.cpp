// tests/bench/kinect: Kinect v1 decoding throughput on one core, 640x480 frames: packet
// assembly (242 depth / 162 video packets into a frame), 11-bit depth to mm (table lookup,
// unregistered and registered), raw disparity unpacking, and bilinear GRBG demosaicing.
//
//   bench/bench_kinect [--frames N]
// Prints one JSON object per line: median ms per frame and frames per second.

#include <cstdlib>
#include <functional>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/ingest/kinect/decode.hpp"
#include "server/ingest/kinect/stream.hpp"
#include "tests/bench/bench_util.hpp"
#include "tests/support/kinect_synth.hpp"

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

int main(int argc, char** argv) {
  int runs = 200;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--frames" && i + 1 < argc) {
      runs = std::max(1, std::atoi(argv[++i]));
    } else {
      std::cerr << "usage: bench_kinect [--frames N]\n";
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
  } catch (const std::exception& e) {
    std::cerr << "bench_kinect: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
