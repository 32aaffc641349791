// bench_live: live fusion on a real sequence. An in-process fusiond (store in the temp
// directory, one job worker and one fusion worker on the default Vulkan device, its real HTTP
// server on loopback) receives the TUM sample frame by frame (multipart: 16-bit depth PNG +
// colour PNG, ICP tracking, 1 cm hashed volume, no enhancement), in four runs:
//   off:      live fusion off, frames as fast as they go: finish -> done is the whole job (the
//             baseline, as fusiond was before live fusion);
//   max:      live fusion on, frames as fast as they go: how far fusion lags, its rate;
//   keep-up:  frames at 0.8x the rate `max` fused at: finish -> done should be the meshing;
//   camera:   frames at 30 Hz (the Kinect's): the lag.
// While frames stream, a client polls GET preview.png every 100 ms with If-None-Match and another
// polls the scan's status every 250 ms (lag). One JSON line per run.
//   bench_live [--dataset DIR] [--max-frames N] [--rate HZ (keep-up run; default: measured)]

#include <httplib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <string>
#include <thread>

#include "bench_util.hpp"
#include "server/http/server.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/open_dataset.hpp"

namespace {

using namespace fusion;
using nlohmann::json;
namespace fs = std::filesystem;

struct Upload {
  std::string depth, color;
  double timestamp = 0;
};

json run(const std::shared_ptr<gpu::Context>& ctx, const std::string& mode, bool live,
         double rate_hz, const std::vector<Upload>& frames, const json& scan_body) {
  const fs::path dir =
      fs::temp_directory_path() / ("bench-live-" + std::to_string(getpid()) + "-" + mode);
  fs::remove_all(dir);
  json out;
  {
    store::Store store(dir);
    daemon::Metrics metrics;
    daemon::LiveFusionOptions lo;
    lo.enabled = live;
    daemon::Workers workers(store, ctx, "", metrics, 1, lo);
    http::Api api(store, &workers, metrics, ctx, "");
    http::ServerOptions so;
    so.port = 0;
    http::HttpServer server(api, so);
    server.bind();
    workers.start();
    std::thread serving([&] { server.serve(); });
    httplib::Client c("127.0.0.1", server.port());
    c.set_read_timeout(600, 0);
    const std::string id =
        json::parse(c.Post("/v1/scans", scan_body.dump(), "application/json")->body)["id"];
    const std::string scan = "/v1/scans/" + id;

    // Pollers: the preview (conditional, as a dashboard) and the status (lag).
    std::atomic<bool> streaming{true};
    std::mutex m;
    std::vector<double> preview_ms, lags;
    int previews_200 = 0, previews_304 = 0, previews_409 = 0;
    std::thread preview_poller([&] {
      httplib::Client p("127.0.0.1", server.port());
      std::string etag;
      while (streaming) {
        httplib::Headers h;
        if (!etag.empty()) h.emplace("If-None-Match", etag);
        const auto t = bench::Clock::now();
        auto r = p.Get((scan + "/preview.png").c_str(), h);
        const double ms = bench::ms_since(t);
        {
          std::lock_guard lock(m);
          if (r && r->status == 200) ++previews_200, etag = r->get_header_value("ETag");
          if (r && r->status == 304) ++previews_304;
          if (r && r->status == 409) ++previews_409;
          if (r && (r->status == 200 || r->status == 304)) preview_ms.push_back(ms);
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    });
    std::thread status_poller([&] {
      httplib::Client p("127.0.0.1", server.port());
      while (streaming) {
        if (auto r = p.Get(scan.c_str()); r && r->status == 200) {
          const json j = json::parse(r->body);
          if (j["live"].is_object()) {
            std::lock_guard lock(m);
            lags.push_back(j["live"]["lag_s"].get<double>());
          }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(250));
      }
    });

    const auto t0 = bench::Clock::now();
    int errors = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
      if (rate_hz > 0)
        std::this_thread::sleep_until(
            t0 + std::chrono::microseconds(static_cast<std::int64_t>(1e6 * double(i) / rate_hz)));
      httplib::MultipartFormDataItems items = {
          {"depth", frames[i].depth, "depth.png", "image/png"},
          {"color", frames[i].color, "color.png", "image/png"},
          {"timestamp", std::to_string(frames[i].timestamp), "", ""}};
      auto r = c.Post((scan + "/frames").c_str(), items);
      errors += !r || r->status != 202;
    }
    const double stream_s = bench::ms_since(t0) / 1000;
    json before = json::parse(c.Get(scan.c_str())->body);
    const auto t_finish = bench::Clock::now();
    c.Post((scan + "/finish").c_str());
    json done;
    for (;;) {
      done = json::parse(c.Get(scan.c_str())->body);
      if (done["state"] == "done" || done["state"] == "failed") break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const double finish_to_done_s = bench::ms_since(t_finish) / 1000;
    streaming = false;
    preview_poller.join();
    status_poller.join();
    const json& ms = done["stats"]["ms"];
    const double meshing_s = done["state"] == "done"
                                 ? (ms["marching_cubes_wall"].get<double>() +
                                    ms["raycast_and_previews_wall"].get<double>()) /
                                       1000
                                 : 0;
    const json& lb = before["live"];
    out = {{"name", "live_fusion"},
           {"mode", mode},
           {"live", live},
           {"rate_hz", rate_hz > 0 ? json(rate_hz) : json("max")},
           {"frames", frames.size()},
           {"upload_errors", errors},
           {"state", done["state"]},
           {"stream_s", stream_s},
           {"fused_at_finish", lb.is_object() ? lb["frames_fused"] : json(0)},
           {"lag_at_finish_s", lb.is_object() ? lb["lag_s"] : json(nullptr)},
           {"lag_max_s", lags.empty() ? 0 : *std::max_element(lags.begin(), lags.end())},
           {"fused_per_s", lb.is_object() && stream_s > 0
                               ? lb["frames_fused"].get<double>() / stream_s
                               : 0.0},
           {"finish_to_done_s", finish_to_done_s},
           {"meshing_s", meshing_s},
           {"finish_to_done_minus_meshing_s", finish_to_done_s - meshing_s},
           {"previews", {{"ok", previews_200}, {"not_modified", previews_304},
                         {"none_yet", previews_409}, {"p50_ms", bench::percentile(preview_ms, 0.5)},
                         {"p99_ms", bench::percentile(preview_ms, 0.99)}}},
           {"ate_rmse_m", done["stats"]["tracking"]["ate_vs_ground_truth"].is_object()
                              ? done["stats"]["tracking"]["ate_vs_ground_truth"]["rmse_m"]
                              : json(nullptr)},
           {"device", ctx->info().name}};
    if (done["state"] != "done") out["error"] = done.value("error", "");
    server.stop();
    serving.join();
    workers.stop();
  }
  fs::remove_all(dir);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::string dataset = std::string(FUSION_SOURCE_DIR) + "/../shared/data/tum_fr1_xyz_37";
  std::size_t max_frames = 0;
  double keep_up_hz = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string a = argv[i];
    if (a == "--dataset") dataset = argv[i + 1];
    if (a == "--max-frames") max_frames = std::stoul(argv[i + 1]);
    if (a == "--rate") keep_up_hz = std::stod(argv[i + 1]);
  }
  if (!fs::exists(dataset)) {
    std::cerr << "bench_live: " << dataset << " is missing (give --dataset DIR)\n";
    return 2;
  }
  ingest::DatasetOptions dopt;
  dopt.max_frames = max_frames;
  auto source = ingest::open_dataset(dataset, dopt);
  const proto::Intrinsics k = source->intrinsics();
  std::vector<Upload> frames;
  float depth_scale = 5000;
  for (std::size_t i = 0; i < source->size(); ++i) {
    proto::Frame f = source->frame(i);
    depth_scale = f.depth_scale;
    Upload u;
    u.depth = ingest::encode_png16({k.width, k.height, f.depth});
    if (!f.color.empty()) u.color = ingest::encode_png({k.width, k.height, 3, f.color});
    u.timestamp = f.timestamp;
    frames.push_back(std::move(u));
  }
  const json scan_body = {{"name", source->name()},
                          {"intrinsics", pipeline::intrinsics_json(k)},
                          {"depth_scale", depth_scale},
                          {"options", {{"voxel_size_m", 0.01}}}};
  auto ctx = gpu::Context::create();
  std::cerr << "bench_live: " << frames.size() << " frames of " << dataset << " on "
            << ctx->info().name << "\n";
  const json off = run(ctx, "off", false, 0, frames, scan_body);
  std::cout << off.dump() << std::endl;
  const json max = run(ctx, "max", true, 0, frames, scan_body);
  std::cout << max.dump() << std::endl;
  if (keep_up_hz <= 0) {
    // The rate fusion sustained while frames came as fast as they could: frames fused over the
    // time they took to fuse (the stream plus the rest after it, less meshing).
    const double fuse_s = max["stream_s"].get<double>() +
                          max["finish_to_done_minus_meshing_s"].get<double>();
    keep_up_hz = 0.8 * double(frames.size()) / std::max(fuse_s, 1e-3);
  }
  json keep = run(ctx, "keep-up", true, keep_up_hz, frames, scan_body);
  keep["baseline_finish_to_done_s"] = off["finish_to_done_s"];
  keep["speedup_finish_to_done"] =
      off["finish_to_done_s"].get<double>() / keep["finish_to_done_s"].get<double>();
  std::cout << keep.dump() << std::endl;
  std::cout << run(ctx, "camera", true, 30, frames, scan_body).dump() << std::endl;
  return 0;
}
