// tests/bench/preprocess: KinectFusion depth preprocessing of 640x480 frames on the Vulkan device
// (GPU timestamps per stage, and wall time of a whole run including upload and wait) against the
// same stages as plain single-threaded C++ loops (tests/reference) in the same process.
//
//   bench/bench_preprocess [--iterations N]
// Prints one JSON object per line: per stage the median GPU ms, the median CPU ms and their ratio.

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/bench/bench_util.hpp"

#include "gpu/fusion/preprocess.hpp"
#include "tests/reference/preprocess_ref.hpp"
#include "tests/support/scenes.hpp"

using namespace fusion;
using bench::Clock;
using bench::median;

namespace {

double time_ms(const std::function<void()>& f) {
  auto t0 = Clock::now();
  f();
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// A sphere in front of a tilted wall, with Kinect-like depth noise: edges, holes at the border of
// the wall, and a realistic spread of depths.
class Scene : public test::Surface {
 public:
  Scene() : sphere_({0.1, 0.0, 1.2}, 0.35), wall_({0.2, -0.1, -1.0}, 2.0) {}
  std::optional<double> depth_along(const test::Vec3& r) const override {
    auto s = sphere_.depth_along(r);
    return s ? s : wall_.depth_along(r);
  }
  double distance(const test::Vec3& p) const override {
    return std::min(sphere_.distance(p), wall_.distance(p));
  }
  test::Vec3 normal(const test::Vec3& p) const override { return sphere_.normal(p); }

 private:
  test::Sphere sphere_;
  test::Plane wall_;
};

}  // namespace

int main(int argc, char** argv) {
  int iterations = 20;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--iterations" && i + 1 < argc)
      iterations = std::max(1, std::atoi(argv[++i]));
    else {
      std::cerr << "usage: bench_preprocess [--iterations N]\n";
      return 2;
    }
  }
  try {
    const proto::Intrinsics k{640, 480, 525.0f, 525.0f, 319.5f, 239.5f};
    const float scale = 5000.0f;
    auto raw = test::render(Scene(), k, scale, 0.002);
    gpu::PreprocessOptions o;

    auto ctx = gpu::Context::create();
    gpu::DepthPreprocessor pre(ctx, k, o);
    pre.run(raw, scale);  // warm-up: pipeline caches, first-touch allocations

    const char* stages[] = {"upload",  "depth_to_meters", "bilateral",
                            "pyramid", "vertex_map",      "normal_map"};
    std::map<std::string, std::vector<double>> gpu_ms, cpu_ms;
    std::vector<double> wall;
    for (int it = 0; it < iterations; ++it) {
      wall.push_back(time_ms([&] { pre.run(raw, scale); }));
      for (const auto& t : pre.stage_timings()) gpu_ms[t.label].push_back(t.ms);
    }

    for (int it = 0; it < iterations; ++it) {
      std::vector<float> metric, filtered;
      std::vector<std::vector<float>> depth(o.levels);
      std::vector<std::vector<gpu::Vec4>> verts(o.levels);
      std::vector<proto::Intrinsics> ks;
      for (int l = 0; l < o.levels; ++l) ks.push_back(gpu::level_intrinsics(k, l));
      cpu_ms["upload"].push_back(0);
      cpu_ms["depth_to_meters"].push_back(time_ms(
          [&] { metric = reference::depth_to_meters(raw, scale, o.min_depth_m, o.max_depth_m); }));
      cpu_ms["bilateral"].push_back(time_ms([&] {
        depth[0] = reference::bilateral(metric, k.width, k.height, o.bilateral_radius,
                                        o.sigma_space_px, o.sigma_depth_m);
      }));
      cpu_ms["pyramid"].push_back(time_ms([&] {
        for (int l = 1; l < o.levels; ++l)
          depth[l] = reference::pyramid_down(depth[l - 1], ks[l - 1].width, ks[l - 1].height,
                                             o.pyramid_max_diff_m);
      }));
      cpu_ms["vertex_map"].push_back(time_ms([&] {
        for (int l = 0; l < o.levels; ++l) verts[l] = reference::vertex_map(depth[l], ks[l]);
      }));
      cpu_ms["normal_map"].push_back(time_ms([&] {
        for (int l = 0; l < o.levels; ++l)
          reference::normal_map(verts[l], ks[l].width, ks[l].height);
      }));
    }

    const std::string device = ctx->info().name;
    double gpu_total = 0, cpu_total = 0;
    for (const char* s : stages) {
      double g = median(gpu_ms[s]), c = median(cpu_ms[s]);
      gpu_total += g;
      cpu_total += c;
      nlohmann::json j = {{"bench", "preprocess"},    {"stage", s},
                          {"size", "640x480"},        {"device", device},
                          {"iterations", iterations}, {"gpu_median_ms", g},
                          {"cpu_loop_median_ms", c}};
      if (g > 0 && c > 0) j["cpu_over_gpu"] = c / g;
      std::cout << j.dump() << "\n";
    }
    double w = median(wall);
    std::cout << nlohmann::json{{"bench", "preprocess"},
                                {"stage", "total"},
                                {"size", "640x480"},
                                {"device", device},
                                {"iterations", iterations},
                                {"gpu_median_ms", gpu_total},
                                {"wall_median_ms", w},
                                {"cpu_loop_median_ms", cpu_total},
                                {"cpu_over_gpu_wall", cpu_total / w}}
                     .dump()
              << "\n";
  } catch (const std::exception& e) {
    std::cerr << "bench_preprocess: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
