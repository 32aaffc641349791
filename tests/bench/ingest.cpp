// bench_ingest: how fast fusiond accepts frames, and how quickly it answers status polls while a
// job runs. An in-process daemon (store on the temp directory, one worker on the default Vulkan
// device) behind its real HTTP server on loopback; clients are cpp-httplib.
//   1. multipart uploads of one 640x480 frame (16-bit depth PNG + colour as JPEG or PNG),
//      repeated, by 1 and by 4 concurrent clients, no job running: frames/s and latency;
//   2. frame streams (POST /v1/scans/{id}/stream) of raw and of PNG depth: frames/s;
//   3. GET /v1/scans/{id} polls while a scan job of those frames runs: p50/p99 latency.
// Prints one JSON object per line.

#include <httplib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <thread>

#include "bench_util.hpp"
#include "server/http/server.hpp"
#include "server/http/stream_writer.hpp"
#include "tests/ingest/test_jpeg.hpp"
#include "tests/server/scan_support.hpp"

namespace {

using namespace fusion;
using nlohmann::json;
namespace fs = std::filesystem;

}  // namespace

int main(int argc, char** argv) {
  int frames_per_run = 300, poll_seconds = 10, stream_batch = 32;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--frames") frames_per_run = std::stoi(argv[i + 1]);
    if (a == "--poll-seconds") poll_seconds = std::stoi(argv[i + 1]);
    if (a == "--stream-batch") stream_batch = std::stoi(argv[i + 1]);
  }
  const fs::path dir = fs::temp_directory_path() / ("bench-ingest-" + std::to_string(getpid()));
  fs::remove_all(dir);

  // One 640x480 frame of the synthetic room (f = 525, the Kinect's).
  const proto::Intrinsics k{640, 480, 525.f, 525.f, 319.5f, 239.5f};
  proto::Frame f = test::render(test::room(), k, test::room_camera());
  const std::string depth = ingest::encode_png16({k.width, k.height, f.depth});
  const std::string png = ingest::encode_png({k.width, k.height, 3, f.color});
  const std::string jpg = ingest::test::libjpeg_encode(k.width, k.height, 3, f.color, 90);

  auto ctx = gpu::Context::create();
  store::Store store(dir);
  daemon::Metrics metrics;
  // Upload speed alone: live fusion (bench_live measures it) would share these two cores.
  daemon::LiveFusionOptions no_live;
  no_live.enabled = false;
  daemon::Workers workers(store, ctx, "", metrics, 1, no_live);
  http::Api api(store, &workers, metrics, ctx, "");
  http::ServerOptions so;
  so.port = 0;
  so.stream.batch_frames = static_cast<std::size_t>(stream_batch);
  http::HttpServer server(api, so);
  server.bind();
  workers.start();
  std::thread serving([&] { server.serve(); });

  json scan_body = {
      {"intrinsics",
       {{"width", 640}, {"height", 480}, {"fx", 525}, {"fy", 525}, {"cx", 319.5}, {"cy", 239.5}}},
      {"depth_scale", 5000},
      {"options", {{"voxel_size_m", 0.01}, {"volume_size_m", 2.56}}}};
  auto new_scan = [&] {
    httplib::Client c("127.0.0.1", server.port());
    return json::parse(c.Post("/v1/scans", scan_body.dump(), "application/json")->body)["id"]
        .get<std::string>();
  };

  std::string job_scan;
  for (const auto& [color_name, color] : {std::pair{"jpeg", jpg}, std::pair{"png", png}}) {
    for (int clients : {1, 4}) {
      const std::string id = new_scan();
      if (job_scan.empty()) job_scan = id;
      std::vector<double> latencies;
      std::mutex m;
      std::atomic<int> next{0}, errors{0};
      const auto t0 = bench::Clock::now();
      std::vector<std::thread> threads;
      for (int c = 0; c < clients; ++c)
        threads.emplace_back([&] {
          httplib::Client cl("127.0.0.1", server.port());
          while (next++ < frames_per_run) {
            httplib::MultipartFormDataItems items = {
                {"depth", depth, "depth.png", "image/png"},
                {"color", color, "color",
                 color_name == std::string("png") ? "image/png" : "image/jpeg"}};
            auto t = bench::Clock::now();
            auto r = cl.Post(("/v1/scans/" + id + "/frames").c_str(), items);
            double ms = bench::ms_since(t);
            if (!r || r->status != 202) ++errors;
            std::lock_guard lock(m);
            latencies.push_back(ms);
          }
        });
      for (auto& t : threads) t.join();
      const double s = bench::ms_since(t0) / 1000;
      std::cout << json{{"name", "ingest_upload"},
                        {"size", "640x480 depth png + color " + std::string(color_name)},
                        {"bytes_per_frame", depth.size() + color.size()},
                        {"clients", clients},
                        {"frames", frames_per_run},
                        {"errors", errors.load()},
                        {"frames_per_s", frames_per_run / s},
                        {"target_frames_per_s", 100},
                        {"p50_ms", bench::percentile(latencies, 0.5)},
                        {"p99_ms", bench::percentile(latencies, 0.99)},
                        {"device", ctx->info().name}}
                       .dump()
                << std::endl;
    }
  }

  // Frame streams (proto/frame-stream.md): one chunked request of frames_per_run frames, raw or
  // PNG depth, JPEG colour, group-committed by the server (--stream-batch N frames, default 32;
  // 1 shows what the group commit saves).
  const std::string raw = http::stream_writer::raw_depth(f.depth);
  for (const auto& [depth_name, depth_bytes] : {std::pair{"raw", raw}, std::pair{"png", depth}}) {
    const std::string id = new_scan();
    const std::string one =
        http::stream_writer::frame(depth_name, depth_bytes, "jpeg", jpg, 0, std::nullopt);
    httplib::Client cl("127.0.0.1", server.port());
    cl.set_read_timeout(600, 0);
    int sent = 0;
    const auto t0 = bench::Clock::now();
    auto r = cl.Post(("/v1/scans/" + id + "/stream").c_str(),
                     [&](std::size_t offset, httplib::DataSink& sink) {
                       if (offset == 0) {
                         const std::string p = http::stream_writer::preamble();
                         sink.write(p.data(), p.size());
                       }
                       if (sent < frames_per_run) {
                         ++sent;
                         return sink.write(one.data(), one.size());
                       }
                       const std::string e = http::stream_writer::end();
                       sink.write(e.data(), e.size());
                       sink.done();
                       return true;
                     },
                     http::kStreamMediaType);
    const double s = bench::ms_since(t0) / 1000;
    const bool ok = r && r->status == 200;
    std::cout << json{{"name", "ingest_stream"},
                      {"size", "640x480 depth " + std::string(depth_name) + " + color jpeg"},
                      {"bytes_per_frame", one.size()},
                      {"batch_frames", stream_batch},
                      {"frames", frames_per_run},
                      {"stored", ok ? json::parse(r->body)["frames_received"] : json(0)},
                      {"status", r ? r->status : 0},
                      {"frames_per_s", frames_per_run / s},
                      {"mb_per_s", frames_per_run * one.size() / s / 1e6},
                      {"device", ctx->info().name}}
                     .dump()
              << std::endl;
  }

  // Status polls while the first scan (frames_per_run identical frames) is reconstructed.
  httplib::Client c("127.0.0.1", server.port());
  c.Post(("/v1/scans/" + job_scan + "/finish").c_str());
  std::vector<double> polls;
  std::string state = "queued";
  const auto t0 = bench::Clock::now();
  int polled_running = 0;
  while (bench::ms_since(t0) < poll_seconds * 1000.0) {
    auto t = bench::Clock::now();
    auto r = c.Get(("/v1/scans/" + job_scan).c_str());
    polls.push_back(bench::ms_since(t));
    state = json::parse(r->body)["state"];
    polled_running += state == "running";
    if (state == "done" || state == "failed") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  std::cout << json{{"name", "status_poll_during_job"},
                    {"polls", polls.size()},
                    {"polls_while_running", polled_running},
                    {"job_state_at_end", state},
                    {"p50_ms", bench::percentile(polls, 0.5)},
                    {"p99_ms", bench::percentile(polls, 0.99)},
                    {"device", ctx->info().name}}
                   .dump()
            << std::endl;
  server.stop();
  serving.join();
  workers.stop();
  fs::remove_all(dir);
  return 0;
}
