// bench_blobs: upload throughput of 640x480 frames into the store with its blobs on the local
// directory backend and on the S3 backend (s3rver on loopback, tests/s3), in the same run and
// on the same SQLite records: each frame is a raw 16-bit depth image (614400 bytes) and an
// 80 KB colour JPEG's worth of bytes, stored by 1 and by 4 uploader threads, as fusiond's HTTP
// threads do: one frame at a time through Store::add_frame (multipart uploads; "path":
// "frame") and in groups of 8 through Store::add_frames (frame streams' group commits;
// "batch"). Prints one JSON object per line. Target (issue 18): S3 within 2x of the directory.
// Usage: bench_blobs [FRAMES [frame|batch]]

#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <random>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/store/store.hpp"
#include "tests/server/s3_server.hpp"

namespace {

using namespace fusion;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

std::string noise(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>(rng());
  return s;
}

constexpr int kBatch = 8;

nlohmann::json run(const std::string& backend, const fs::path& data, const std::string& blobs,
                   const store::StoreOptions& options, int threads, int frames, bool batch) {
  auto st = store::open_store(data, "sqlite", blobs, options);
  const std::string depth = noise(640 * 480 * 2, 1), color = noise(80 * 1024, 2);
  std::atomic<int> next{0};
  const auto t0 = Clock::now();
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      const std::string id = st->create_scan("bench", nlohmann::json::object()).id;
      if (!batch) {
        while (next.fetch_add(1) < frames)
          st->add_frame(id, depth, color, "jpg", 0, std::nullopt);
        return;
      }
      std::vector<store::Store::FrameInput> group(kBatch);
      for (auto& f : group) {
        f.depth = depth;
        f.depth_extension = "raw";
        f.color = color;
        f.color_extension = "jpg";
      }
      while (next.fetch_add(kBatch) < frames) st->add_frames(id, group);
    });
  for (auto& t : pool) t.join();
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  const double mb = frames * double(depth.size() + color.size()) / (1 << 20);
  if (batch) frames = (frames + kBatch - 1) / kBatch * kBatch;  // whole groups were stored
  return {{"bench", "blobs"},       {"backend", backend},         {"threads", threads},
          {"path", batch ? "batch" : "frame"},
          {"frames", frames},       {"seconds", s},               {"frames_per_s", frames / s},
          {"mib_per_s", mb / s}};
}

}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 200;
  const std::string only = argc > 2 ? argv[2] : "";
  if (frames <= 0 || (only != "" && only != "frame" && only != "batch")) {
    std::cerr << "usage: bench_blobs [FRAMES [frame|batch]]\n";
    return 2;
  }
  std::string why;
  test::S3Server* s3 = test::S3Server::shared(&why);
  if (!s3) {
    std::cerr << "bench_blobs: no S3 server: " << why << "\n";
    return 1;
  }
  const fs::path root = fs::temp_directory_path() / ("fusiond-bench-blobs-" + std::to_string(::getpid()));
  store::StoreOptions options;
  options.s3 = s3->config("");
  for (const bool batch : {false, true}) {
    if (only != "" && (only == "batch") != batch) continue;
    for (int threads : {1, 4}) {
      const std::string tag = std::string(batch ? "b" : "f") + std::to_string(threads);
      nlohmann::json dir =
          run("directory", root / ("dir" + tag), "", options, threads, frames, batch);
      std::cout << dir.dump() << std::endl;
      nlohmann::json s = run("s3", root / ("s3-" + tag),
                             "s3://" + std::string(test::S3Server::kBucket) + "/bench" + tag +
                                 std::to_string(::getpid()),
                             options, threads, frames, batch);
      s["ratio_to_directory"] =
          dir["frames_per_s"].get<double>() / s["frames_per_s"].get<double>();
      std::cout << s.dump() << std::endl;
    }
  }
  fs::remove_all(root);
  return 0;
}
