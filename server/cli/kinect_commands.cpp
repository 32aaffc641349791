#include "server/cli/kinect_commands.hpp"

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "server/cli/args.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/kinect/camera.hpp"
#include "server/ingest/kinect/kcap.hpp"
#include "server/ingest/kinect/kcap_source.hpp"
#include "server/ingest/kinect/libusb_transport.hpp"
#include "server/ingest/kinect/metadata.hpp"
#include "server/ingest/kinect/stream.hpp"

namespace fusion::cli {
namespace {

namespace fs = std::filesystem;
namespace kinect = ingest::kinect;

const char* const kCaptureUsage =
    "usage: fusion capture -o FILE.kcap [--seconds S] [--no-video]\n"
    "Records a Kinect for Xbox 360 (model 1414, USB 045e:02ae) over libusb: its calibration\n"
    "and every isochronous packet of 11-bit depth and Bayer video (640x480, 30 Hz) into a\n"
    ".kcap capture (proto/kcap.md). Stops after S seconds (default 10) or on Ctrl-C.\n"
    "  --no-video   depth only\n";

const char* const kReplayUsage =
    "usage: fusion kinect-replay FILE.kcap -o DIR [--raw] [--max-frames N]\n"
    "Decodes a .kcap capture into a 7-Scenes-style folder: frame-NNNNNN.depth.png (16-bit mm,\n"
    "0 = none), frame-NNNNNN.color.png when the frame has colour, camera-intrinsics.txt, and\n"
    "kinect-replay.json (per-stream packet counts and frame timestamps).\n"
    "  --raw          depth PNGs hold the raw 11-bit disparities instead (2047 = none), in the\n"
    "                 depth camera's pixels (never registered)\n"
    "  --max-frames N the first N depth frames only\n";

std::atomic<bool> g_interrupted{false};
extern "C" void on_sigint(int) {
  g_interrupted = true;
}

std::size_t parse_count(const std::string& flag, const std::string& text) {
  const int n = parse_int(flag, text);
  if (n <= 0) throw std::invalid_argument(flag + ": '" + text + "' is not a positive integer");
  return static_cast<std::size_t>(n);
}

std::string frame_name(std::size_t i, const char* suffix) {
  char name[64];
  std::snprintf(name, sizeof name, "frame-%06zu.%s", i, suffix);
  return name;
}

}  // namespace

int run_capture(int argc, char** argv) {
  std::string out;
  double seconds = 10;
  bool video = true;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value\n" + kCaptureUsage);
      return argv[++i];
    };
    if (a == "-h" || a == "--help") {
      std::cout << kCaptureUsage;
      return 0;
    } else if (a == "-o" || a == "--output") {
      out = value();
    } else if (a == "--seconds") {
      seconds = parse_double(a, value());
      if (!(seconds > 0)) throw std::invalid_argument("--seconds must be positive");
    } else if (a == "--no-video") {
      video = false;
    } else {
      throw std::invalid_argument("unexpected argument '" + a + "'\n" + kCaptureUsage);
    }
  }
  if (out.empty()) {
    std::cerr << kCaptureUsage;
    return 2;
  }

  auto transport = kinect::open_libusb_transport();
  kinect::Camera camera(*transport);
  kinect::CaptureInfo info;
  info.device = transport->device();
  info.calibration = camera.read_calibration();
  info.software = "fusion capture";
  for (const auto& w : camera.warnings()) std::cerr << "warning: " << w << "\n";

  kinect::KcapWriter writer(out, kinect::to_metadata(info));
  std::mutex mutex;  // the writer and the parsers, between the event thread and this one
  kinect::StreamParser depth(kinect::kDepth11), color(kinect::kBayer);
  std::string write_error;
  const auto handler = [&](std::uint8_t ep, std::span<const std::uint8_t> packet,
                           std::uint64_t host_ns) {
    std::lock_guard lock(mutex);
    if (!write_error.empty()) return;
    try {
      writer.write(ep, host_ns, packet);
    } catch (const std::exception& e) {
      write_error = e.what();
    }
    (ep == kinect::kEndpointDepth ? depth : color).push(packet, host_ns);
  };
  // Whatever ends this function (a failed start, a protocol error while stopping, an unplug),
  // both streams stop, and so their callbacks end, before the writer, the parsers and the mutex
  // the handler uses are destroyed (declared after them, this is destroyed first).
  struct StopStreams {
    kinect::Transport& transport;
    ~StopStreams() {
      for (std::uint8_t ep : {kinect::kEndpointDepth, kinect::kEndpointVideo}) try {
          transport.stop_stream(ep);
        } catch (...) {
        }
    }
  } stop_streams{*transport};

  std::signal(SIGINT, on_sigint);
  camera.start_depth(handler);
  if (video) camera.start_video(handler);
  std::cerr << "capture: recording " << (video ? "depth and video" : "depth") << " to " << out
            << " for " << seconds << " s (Ctrl-C stops)\n";
  const auto start = std::chrono::steady_clock::now();
  std::string stop_reason = "time";
  while (true) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (g_interrupted) {
      stop_reason = "interrupted";
      break;
    }
    if (const std::string e = transport->error(); !e.empty()) {
      stop_reason = e;
      break;
    }
    {
      std::lock_guard lock(mutex);
      if (!write_error.empty()) {
        stop_reason = write_error;
        break;
      }
    }
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() >= seconds)
      break;
  }
  std::signal(SIGINT, SIG_DFL);
  const bool device_ok = transport->error().empty();
  if (device_ok) {
    // Best effort each: a failed register write must not leave the other stream running.
    try {
      if (video) camera.stop_video();
    } catch (const std::exception& e) {
      std::cerr << "warning: " << e.what() << "\n";
    }
    try {
      camera.stop_depth();
    } catch (const std::exception& e) {
      std::cerr << "warning: " << e.what() << "\n";
    }
  }
  // After an error the device's streams may still be running: stop them (their last callback
  // has returned when this does) before the file is closed and the counters are read.
  for (std::uint8_t ep : {kinect::kEndpointDepth, kinect::kEndpointVideo})
    transport->stop_stream(ep);
  writer.close();
  nlohmann::json summary = {{"file", out},
                            {"records", writer.records()},
                            {"bytes", writer.bytes()},
                            {"stopped_by", stop_reason},
                            {"depth_frames", depth.stats().frames},
                            {"depth_dropped", depth.stats().dropped_frames},
                            {"video_frames", color.stats().frames},
                            {"video_dropped", color.stats().dropped_frames}};
  std::cout << summary.dump(2) << "\n";
  if (!device_ok || !write_error.empty()) {
    std::cerr << "fusion capture: stopped early: " << stop_reason << " (" << out
              << " holds what arrived before)\n";
    return 1;
  }
  return 0;
}

int run_kinect_replay(int argc, char** argv) {
  std::string in, out;
  bool raw = false;
  ingest::DatasetOptions options;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value\n" + kReplayUsage);
      return argv[++i];
    };
    if (a == "-h" || a == "--help") {
      std::cout << kReplayUsage;
      return 0;
    } else if (a == "-o" || a == "--output") {
      out = value();
    } else if (a == "--raw") {
      raw = true;
    } else if (a == "--max-frames") {
      options.max_frames = parse_count(a, value());
    } else if (!a.empty() && a[0] == '-') {
      throw std::invalid_argument("unknown option '" + a + "'\n" + kReplayUsage);
    } else if (in.empty()) {
      in = a;
    } else {
      throw std::invalid_argument("unexpected argument '" + a + "'\n" + kReplayUsage);
    }
  }
  if (in.empty() || out.empty()) {
    std::cerr << kReplayUsage;
    return 2;
  }
  const auto source = kinect::open_kcap(in, options);
  fs::create_directories(out);
  const proto::Intrinsics& k = source->intrinsics();
  {
    std::ofstream f(fs::path(out) / "camera-intrinsics.txt");
    f << k.fx << " 0 " << k.cx << "\n0 " << k.fy << " " << k.cy << "\n0 0 1\n";
    if (!f) throw std::runtime_error(out + "/camera-intrinsics.txt: write error");
  }
  nlohmann::json frames = nlohmann::json::array();
  std::size_t with_color = 0;
  for (std::size_t i = 0; i < source->size(); ++i) {
    ingest::Image16 depth{k.width, k.height, {}};
    proto::Frame f;
    if (raw) {
      depth.pixels = source->raw_depth(i);
      f = source->frame(i);  // for the colour
    } else {
      f = source->frame(i);
      depth.pixels = f.depth;
    }
    ingest::write_png16(fs::path(out) / frame_name(i, "depth.png"), depth);
    if (!f.color.empty()) {
      ingest::write_png(fs::path(out) / frame_name(i, "color.png"),
                        ingest::Image8{k.width, k.height, 3, std::move(f.color)});
      ++with_color;
    }
    frames.push_back({{"frame", i}, {"timestamp", f.timestamp}});
  }
  nlohmann::json report = {{"capture", in},
                           {"frames", source->size()},
                           {"with_color", with_color},
                           {"depth", raw ? "raw 11-bit disparity (2047 = none)" : "mm (0 = none)"},
                           {"registered", !raw && source->registered()},
                           {"streams", source->stats()},
                           {"warnings", source->warnings()},
                           {"timestamps", frames}};
  std::ofstream(fs::path(out) / "kinect-replay.json") << report.dump(2) << "\n";
  for (const auto& w : source->warnings()) std::cerr << "warning: " << w << "\n";
  std::cerr << "kinect-replay: wrote " << source->size() << " frames (" << with_color
            << " with colour) to " << out << "\n";
  return 0;
}

}  // namespace fusion::cli
