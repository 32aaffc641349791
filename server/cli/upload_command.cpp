#include "server/cli/upload_command.hpp"

#include <httplib.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "server/cli/args.hpp"
#include "server/http/stream_writer.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/open_dataset.hpp"
#include "server/pipeline/reconstruct.hpp"

namespace fusion::cli {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;
namespace sw = http::stream_writer;

const char* kUsage =
    "usage: fusion upload DATASET|FILE.kcap --server URL [options]\n"
    "Streams a TUM RGB-D or 7-Scenes folder or a .kcap capture to fusiond as a new scan\n"
    "(proto/frame-stream.md), finishes it, follows the job and downloads the mesh. While it\n"
    "streams, the progress line shows what the server has fused of it so far and the lag.\n"
    "  --server URL            fusiond's address, e.g. http://127.0.0.1:8080 (required)\n"
    "  --token T               bearer token (a write token); default $FUSIOND_TOKEN\n"
    "  -o, --output FILE       where the mesh goes (default NAME.ply; the extension picks\n"
    "                          ply, obj, off, stl or glb)\n"
    "  --name NAME             the scan's name (default the dataset's)\n"
    "  --depth png|raw         depth encoding on the wire (default png: about 3x smaller)\n"
    "  --poses icp|given       track with ICP (default) or use the dataset's poses\n"
    "  --voxel-size M, --volume-size M   the scan's volume (server defaults otherwise)\n"
    "  --intrinsics FX,FY,CX,CY   override the camera\n"
    "  --max-frames N          upload the first N frames only\n"
    "  --no-enhance            no enhanced variant (default: subdivide 1, isotropic smoothing,\n"
    "                          global equalization), download the raw mesh\n"
    "  --rate HZ               send at most HZ frames per second, as a camera would (default:\n"
    "                          as fast as the connection takes them)\n"
    "  --timeout S             give up waiting for the job after S seconds (default: no limit)\n"
    "On success it prints a JSON summary: id, frames, output, bytes, stream_s, fused_at_finish,\n"
    "finish_to_done_s and the job's live statistics.\n"
    "Exit status 0 when the mesh was written, 1 when the scan failed or the server went away,\n"
    "2 for bad arguments.\n";

[[noreturn]] void fail(const std::string& message) {
  throw std::runtime_error(message);
}

// The server's {"error": {"message"}} when it sent one, else the body.
std::string server_error(const httplib::Result& r) {
  json j = json::parse(r->body, nullptr, false);
  if (j.is_object() && j.contains("error") && j["error"].is_object())
    return j["error"].value("message", r->body) + " (HTTP " + std::to_string(r->status) + ")";
  return "HTTP " + std::to_string(r->status) + ": " + r->body;
}

// Progress on stderr: a bar redrawn in place on a terminal, else a line per 10%.
class Progress {
 public:
  explicit Progress(std::string what) : what_(std::move(what)), tty_(::isatty(2) == 1) {}
  void update(double fraction, const std::string& detail) {
    fraction = std::clamp(fraction, 0.0, 1.0);
    if (tty_) {
      const int width = 30, filled = static_cast<int>(fraction * width + 0.5);
      std::fprintf(stderr, "\r%s [%s%s] %3d%% %-28s", what_.c_str(),
                   std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(),
                   static_cast<int>(fraction * 100), detail.c_str());
      std::fflush(stderr);
      drawn_ = true;
    } else {
      const int decile = static_cast<int>(fraction * 10 + 1e-9);
      while (printed_ < decile) {
        ++printed_;
        std::fprintf(stderr, "%s: %d%% %s\n", what_.c_str(), printed_ * 10, detail.c_str());
      }
    }
  }
  void done() {
    if (tty_ && drawn_) std::fputc('\n', stderr);
  }

 private:
  std::string what_;
  bool tty_;
  bool drawn_ = false;
  int printed_ = 0;
};

// The server's live figures of the scan (frames fused, lag), polled on a connection of its own
// every half second while frames stream, for the progress line.
class LiveWatch {
 public:
  LiveWatch(const std::string& server, const std::string& token, const std::string& id)
      : client_(server) {
    client_.set_connection_timeout(2, 0);
    client_.set_read_timeout(5, 0);
    if (!token.empty()) client_.set_bearer_token_auth(token.c_str());
    thread_ = std::thread([this, id] {
      while (!stop_) {
        if (auto g = client_.Get(("/v1/scans/" + id).c_str()); g && g->status == 200) {
          const json j = json::parse(g->body, nullptr, false);
          if (j.is_object() && j.contains("live") && j["live"].is_object()) {
            std::lock_guard lock(mutex_);
            fused_ = j["live"].value("frames_fused", 0);
            lag_s_ = j["live"].value("lag_s", 0.0);
            live_ = true;
          }
        }
        std::unique_lock lock(mutex_);
        wake_.wait_for(lock, std::chrono::milliseconds(500), [this] { return stop_.load(); });
      }
    });
  }
  ~LiveWatch() { stop(); }
  void stop() {
    stop_ = true;
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }
  // ", F fused, lag L s" once the server reports live fusion; empty before.
  std::string figures() {
    std::lock_guard lock(mutex_);
    if (!live_) return "";
    char text[64];
    std::snprintf(text, sizeof text, ", %ld fused, lag %.1f s", fused_, lag_s_);
    return text;
  }
  long fused() {
    std::lock_guard lock(mutex_);
    return fused_;
  }

 private:
  httplib::Client client_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::condition_variable wake_;
  bool live_ = false;
  long fused_ = 0;
  double lag_s_ = 0;
};

std::string mesh_format(const fs::path& out) {
  std::string ext = out.extension().string();
  if (!ext.empty()) ext.erase(0, 1);
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* f : {"ply", "obj", "off", "stl", "glb"})
    if (ext == f) return f;
  throw std::invalid_argument("-o " + out.string() +
                              ": the extension is not .ply, .obj, .off, .stl or .glb");
}

int upload(int argc, char** argv) {
  std::string source_path, server, token, name, depth_encoding = "png", poses = "icp";
  fs::path output;
  std::optional<double> voxel, volume, timeout_s, rate_hz;
  ingest::DatasetOptions dopt;
  bool enhance = true;
  for (int i = 2; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
      return argv[++i];
    };
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--server") {
      server = value();
    } else if (a == "--token") {
      token = value();
    } else if (a == "-o" || a == "--output") {
      output = value();
    } else if (a == "--name") {
      name = value();
    } else if (a == "--depth") {
      depth_encoding = value();
      if (depth_encoding != "png" && depth_encoding != "raw")
        throw std::invalid_argument("--depth: '" + depth_encoding + "' is not png or raw");
    } else if (a == "--poses") {
      poses = value();
      if (poses != "icp" && poses != "given")
        throw std::invalid_argument("--poses: '" + poses + "' is not icp or given");
    } else if (a == "--voxel-size") {
      voxel = parse_double(a, value());
    } else if (a == "--volume-size") {
      volume = parse_double(a, value());
    } else if (a == "--intrinsics") {
      dopt.intrinsics = ingest::parse_intrinsics(value());
    } else if (a == "--max-frames") {
      const int n = parse_int(a, value());
      if (n < 1) throw std::invalid_argument("--max-frames: must be at least 1");
      dopt.max_frames = static_cast<std::size_t>(n);
    } else if (a == "--no-enhance") {
      enhance = false;
    } else if (a == "--rate") {
      rate_hz = parse_double(a, value());
      if (!(*rate_hz > 0 && *rate_hz <= 1000))
        throw std::invalid_argument("--rate: frames per second must be in (0, 1000]");
    } else if (a == "--timeout") {
      timeout_s = parse_double(a, value());
    } else if (!a.empty() && a[0] == '-') {
      throw std::invalid_argument("unknown option '" + a + "'\n" + kUsage);
    } else if (source_path.empty()) {
      source_path = a;
    } else {
      throw std::invalid_argument("unexpected argument '" + a + "'");
    }
  }
  if (source_path.empty()) throw std::invalid_argument(std::string("no dataset given\n") + kUsage);
  if (server.empty()) throw std::invalid_argument("--server URL is required");
  if (server.rfind("http://", 0) != 0)
    throw std::invalid_argument("--server: '" + server +
                                "' is not an http:// URL (https is not built in; put a TLS proxy "
                                "in front of fusiond)");
  if (token.empty())
    if (const char* t = std::getenv("FUSIOND_TOKEN")) token = t;

  auto source = ingest::open_dataset(source_path, dopt);
  if (source->size() == 0) fail(source_path + ": no frames");
  if (poses == "given" && !source->has_poses())
    throw std::invalid_argument("--poses given: " + source_path + " has no poses for every frame");
  if (name.empty()) name = source->name();
  if (output.empty()) output = name + ".ply";
  const std::string format = mesh_format(output);
  const proto::Frame first = source->frame(0);
  const auto& k = source->intrinsics();

  httplib::Client client(server);
  client.set_connection_timeout(5, 0);
  client.set_read_timeout(60, 0);
  client.set_write_timeout(60, 0);
  if (!token.empty()) client.set_bearer_token_auth(token.c_str());
  auto gone = [&](const httplib::Result& r, const std::string& doing) {
    fail("the server at " + server + " went away " + doing + " (" + httplib::to_string(r.error()) +
         ")");
  };

  // 1. The scan.
  json options = {{"poses", poses}};
  if (voxel) options["voxel_size_m"] = *voxel;
  if (volume) options["volume_size_m"] = *volume;
  if (enhance)
    options["enhance"] = {{"subdivide", 1}, {"smooth", "isotropic"}, {"equalize", "global"}};
  const json create = {{"name", name},
                       {"intrinsics", pipeline::intrinsics_json(k)},
                       {"depth_scale", first.depth_scale},
                       {"options", options}};
  auto r = client.Post("/v1/scans", create.dump(), "application/json");
  if (!r) gone(r, "before the scan was created");
  if (r->status != 201) fail("creating the scan: " + server_error(r));
  const std::string id = json::parse(r->body)["id"];
  std::cerr << "fusion upload: scan " << id << " (" << source->size() << " frames, " << k.width
            << "x" << k.height << ")\n";

  // 2. The frames, in one stream; resumed from the server's count when the connection breaks.
  // Each attempt names the frame it starts at (Fusiond-First-Frame), so the server refuses a
  // resume that would store a frame twice or skip one.
  const std::size_t total = source->size();
  std::size_t stored = 0;
  Progress upload("upload");
  LiveWatch watch(server, token, id);
  const auto stream_start = std::chrono::steady_clock::now();
  // After a break: the scan's frame count once the server has noticed the break and committed
  // what it received (it holds the scan's stream claim until then, which takes up to its
  // --read-timeout when the connection is half open).
  const double wait_s = timeout_s ? *timeout_s : 600;
  auto count_after_break = [&](const std::string& why, std::size_t sent) -> std::size_t {
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::milliseconds(static_cast<std::int64_t>(wait_s * 1000));
    for (int misses = 0;;) {
      auto g = client.Get(("/v1/scans/" + id).c_str());
      if (g && g->status == 200) {
        const json j = json::parse(g->body);
        if (!j.value("streaming", false)) return j["frames"].get<std::size_t>();
      } else if (g) {
        fail("streaming frames stopped (" + why + "), and then scan " + id + ": " +
             server_error(g));
      } else if (++misses >= 10) {
        gone(g, "while streaming frames (" + why + "; " + std::to_string(sent) + " of " +
                    std::to_string(total) + " sent)");
      }
      if (std::chrono::steady_clock::now() > deadline)
        fail("the stream stopped (" + why + ") and the server still reads it after " +
             std::to_string(static_cast<int>(wait_s)) + " s; scan " + id +
             " holds what it received, upload the rest later");
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
  };
  for (int attempt = 0;; ++attempt) {
    std::size_t next = stored;
    const httplib::Headers headers = {{"Fusiond-First-Frame", std::to_string(stored)}};
    auto s = client.Post(
        ("/v1/scans/" + id + "/stream").c_str(), headers,
        [&](std::size_t offset, httplib::DataSink& sink) {
          std::string bytes;
          if (offset == 0) bytes = sw::preamble();
          if (next < total) {
            if (rate_hz)  // as a camera would: frame i at i / rate after the start
              std::this_thread::sleep_until(
                  stream_start + std::chrono::microseconds(
                                     static_cast<std::int64_t>(1e6 * double(next) / *rate_hz)));
            const proto::Frame f = next == 0 ? first : source->frame(next);
            const std::string depth = depth_encoding == "raw"
                                          ? sw::raw_depth(f.depth)
                                          : ingest::encode_png16({k.width, k.height, f.depth});
            const std::string color =
                f.color.empty() ? "" : ingest::encode_png({k.width, k.height, 3, f.color});
            bytes += sw::frame(depth_encoding, depth, color.empty() ? "none" : "png", color,
                               f.timestamp, poses == "given" ? f.T_world_camera : std::nullopt);
            ++next;
            upload.update(static_cast<double>(next) / total,
                          std::to_string(next) + "/" + std::to_string(total) + " sent" +
                              watch.figures());
            return sink.write(bytes.data(), bytes.size());
          }
          bytes += sw::end();
          if (!sink.write(bytes.data(), bytes.size())) return false;
          sink.done();
          return true;
        },
        "application/vnd.fusiond.frame-stream");
    if (s && s->status == 200) {
      stored = json::parse(s->body)["frames"].get<std::size_t>();
      break;
    }
    const json err = s ? json::parse(s->body, nullptr, false) : json();
    const std::string code =
        err.is_object() && err.contains("error") ? err["error"].value("code", "") : "";
    if (s && (s->status == 503 || code == "stream_active") && attempt < 120) {
      // Too many streams, or the old request of this scan not yet over: wait for it.
      std::this_thread::sleep_for(std::chrono::seconds(1));
      if (code == "stream_active") stored = count_after_break("another stream held the scan", next);
      continue;
    }
    if (s && code == "frame_count_mismatch" && attempt < 120) {
      stored = err["frames"].get<std::size_t>();
      if (stored > total) fail("scan " + id + " holds more frames than were sent");
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
      continue;
    }
    if (s) fail("streaming frames: " + server_error(s));
    // The connection broke, or the server refused the stream before reading it all (a refusal
    // of a body longer than the server drains reaches the client as a failed write). Either
    // way the server keeps the frames it received whole: go on after them. Every try either
    // stores a frame or counts against the limit, so this ends.
    const std::size_t before = stored;
    const std::string why = "the stream broke: " + httplib::to_string(s.error());
    stored = count_after_break(why, next);
    if (stored > total) fail("the server holds more frames than were sent");
    if (stored == before) {
      if (attempt >= 120)
        gone(s, "while streaming frames: 120 tries stored no frame after frame " +
                    std::to_string(stored));
      std::cerr << "\nfusion upload: " << why << " before a frame was stored; retrying\n";
      std::this_thread::sleep_for(std::chrono::seconds(1));
      continue;
    }
    std::cerr << "\nfusion upload: " << why << "; the server holds " << stored
              << " frames, resuming\n";
  }
  upload.done();
  const long fused_at_finish = watch.fused();
  watch.stop();
  if (stored != total)
    fail("the server holds " + std::to_string(stored) + " frames, " + std::to_string(total) +
         " were sent");

  // 3. Finish and follow the job.
  r = client.Post(("/v1/scans/" + id + "/finish").c_str());
  if (!r) gone(r, "when the scan was finished");
  if (r->status != 202) fail("finishing the scan: " + server_error(r));
  Progress job("reconstruct");
  const auto t0 = std::chrono::steady_clock::now();
  const double stream_s = std::chrono::duration<double>(t0 - stream_start).count();
  json status;
  int misses = 0;
  for (;;) {
    auto g = client.Get(("/v1/scans/" + id).c_str());
    if (!g) {
      if (++misses >= 20) gone(g, "while the job ran (scan " + id + ")");
    } else if (g->status != 200) {
      fail("following scan " + id + ": " + server_error(g));
    } else {
      misses = 0;
      status = json::parse(g->body);
      const std::string state = status["state"];
      job.update(status.value("progress", 0.0), state + " " + status.value("stage", ""));
      if (state == "done") break;
      if (state == "failed") fail("scan " + id + " failed: " + status.value("error", "?"));
      if (state == "cancelled") fail("scan " + id + " was cancelled");
    }
    if (timeout_s &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > *timeout_s)
      fail("scan " + id + " not done after " + std::to_string(*timeout_s) + " s; it goes on");
    std::this_thread::sleep_for(std::chrono::milliseconds(misses ? 500 : 200));
  }
  job.update(1, "done");
  job.done();
  const double finish_to_done_s = std::chrono::duration<double>(
                                      std::chrono::steady_clock::now() - t0).count();

  // 4. The mesh.
  const std::string query = "?format=" + format + (enhance ? "&variant=enhanced" : "&variant=raw");
  auto m = client.Get(("/v1/scans/" + id + "/mesh" + query).c_str());
  if (!m) gone(m, "before the mesh was downloaded");
  if (m->status != 200) fail("downloading the mesh: " + server_error(m));
  {
    std::ofstream out(output, std::ios::binary);
    out.write(m->body.data(), static_cast<std::streamsize>(m->body.size()));
    if (!out) fail(output.string() + ": cannot be written");
  }
  json summary = {{"id", id},
                  {"frames", stored},
                  {"output", output.string()},
                  {"bytes", m->body.size()},
                  {"stream_s", stream_s},
                  {"fused_at_finish", fused_at_finish},
                  {"finish_to_done_s", finish_to_done_s},
                  {"live", status.value("stats", json::object()).value("live", json())}};
  std::cout << summary.dump() << "\n";
  return 0;
}

}  // namespace

int run_upload(int argc, char** argv) {
  try {
    return upload(argc, argv);
  } catch (const std::invalid_argument& e) {
    std::cerr << "fusion upload: " << e.what() << "\n";
    return 2;
  }
}

}  // namespace fusion::cli
