// bench_blobs: upload throughput of 640x480 frames into the store with its blobs on the local
// directory backend and on the S3 backend (s3rver on loopback, tests/s3), in the same run and
// on the same SQLite records: each frame is a raw 16-bit depth image (614400 bytes) and an
// 80 KB colour JPEG's worth of bytes, stored through Store::add_frame (blobs durable, then the
// row) by 1 and by 4 uploader threads, as fusiond's HTTP threads do. Prints one JSON object
// per line. Target (issue 18): S3 within 2x of the directory.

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

nlohmann::json run(const std::string& backend, const fs::path& data, const std::string& blobs,
                   const store::StoreOptions& options, int threads, int frames) {
  auto st = store::open_store(data, "sqlite", blobs, options);
  const std::string depth = noise(640 * 480 * 2, 1), color = noise(80 * 1024, 2);
  std::atomic<int> next{0};
  const auto t0 = Clock::now();
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      const std::string id = st->create_scan("bench", nlohmann::json::object()).id;
      while (next.fetch_add(1) < frames)
        st->add_frame(id, depth, color, "jpg", 0, std::nullopt);
    });
  for (auto& t : pool) t.join();
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  const double mb = frames * double(depth.size() + color.size()) / (1 << 20);
  return {{"bench", "blobs"},       {"backend", backend},         {"threads", threads},
          {"frames", frames},       {"seconds", s},               {"frames_per_s", frames / s},
          {"mib_per_s", mb / s}};
}

}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 200;
  std::string why;
  test::S3Server* s3 = test::S3Server::shared(&why);
  if (!s3) {
    std::cerr << "bench_blobs: no S3 server: " << why << "\n";
    return 1;
  }
  const fs::path root = fs::temp_directory_path() / ("fusiond-bench-blobs-" + std::to_string(::getpid()));
  store::StoreOptions options;
  options.s3 = s3->config("");
  for (int threads : {1, 4}) {
    nlohmann::json dir = run("directory", root / ("dir" + std::to_string(threads)), "", options,
                             threads, frames);
    std::cout << dir.dump() << std::endl;
    nlohmann::json s = run("s3", root / ("s3-" + std::to_string(threads)),
                           "s3://" + std::string(test::S3Server::kBucket) + "/bench" +
                               std::to_string(threads),
                           options, threads, frames);
    s["ratio_to_directory"] = dir["frames_per_s"].get<double>() / s["frames_per_s"].get<double>();
    std::cout << s.dump() << std::endl;
  }
  fs::remove_all(root);
  return 0;
}
