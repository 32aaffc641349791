// tests/bench/fit: throughput of the surface-fitting CPU oracle (mesh/fit.hpp) on noisy wavy
// height fields of about 100k and 1M vertices: build_fit_inputs(), one fit_step_cpu() Jacobi step
// (vertex updates per second), the later steps' robust kernel (normal weights and IRLS on), the
// per-iteration update_fit_inputs() rebuild (filtered normals; anisotropic: classification) and
// the vertex update along the filtered normals; and the same steps on the GPU (shaders/fit.comp through
// gpu::SurfaceFitter: whole step with the position transfers, and the kernel's own GPU time), with
// its ratio to the CPU step measured in the same run.
// Then quality against Open3D 0.16's filter_smooth_taubin / _laplacian / _simple (Debian's
// /usr/bin/python3, tests/bench/fit_open3d.py) on the same noisy inputs: the Stanford bunny of
// ../shared/data/meshes with Gaussian noise of 0.4 mean edges along the normals, and a lattice
// cube with 0.25 mean edges: distance of the vertices to the clean surface, face-normal error
// against it, and triangle angles.
//
//   bench/bench_fit [--vertices N ...] [--runs R] [--threads T] [--no-quality] [--bunny PATH]
// Prints JSON lines: median seconds per operation over R runs (default 3).

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/bench/bench_util.hpp"

#include "gpu/vk/context.hpp"
#include "mesh/fit.hpp"
#include "mesh/fit_gpu.hpp"
#include "mesh/io.hpp"
#include "mesh/metrics.hpp"
#include "mesh/repair.hpp"
#include "tests/mesh/shapes.hpp"

using namespace fusion;
using bench::Clock;
using bench::median;
using bench::ms_since;

namespace {

// About `vertices` vertices on a wavy height field with noise of 0.2 grid spacings.
mesh::Arrays noisy_grid(std::size_t vertices) {
  const auto n = static_cast<std::uint32_t>(std::sqrt(double(vertices))) + 1;
  const float s = 1.0f / float(n);
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, 0.2f * s);
  mesh::Arrays m;
  for (std::uint32_t y = 0; y < n; ++y)
    for (std::uint32_t x = 0; x < n; ++x) {
      const float u = float(x) * s, v = float(y) * s;
      m.positions.push_back({u, v, 0.05f * std::sin(20 * u) * std::cos(17 * v) + noise(rng)});
    }
  for (std::uint32_t y = 0; y + 1 < n; ++y)
    for (std::uint32_t x = 0; x + 1 < n; ++x) {
      const std::uint32_t i = y * n + x;
      m.faces.push_back({i, i + 1, i + n + 1});
      m.faces.push_back({i, i + n + 1, i + n});
    }
  return m;
}

// What a smoothed mesh looks like against the clean one it came from.
nlohmann::json quality(const mesh::Arrays& m, const mesh::Arrays& truth,
                       const mesh::TriangleIndex& truth_index, double edge) {
  mesh::DistanceStats d = mesh::distance_to_surface(m.positions, truth_index);
  mesh::NormalError n = mesh::face_normal_error(m, truth);
  mesh::AngleStats a = mesh::angle_stats(m);
  return {{"distance_mean_edges", d.mean / edge}, {"distance_rms_edges", d.rms / edge},
          {"normal_mean_deg", n.mean_deg},        {"normal_p95_deg", n.p95_deg},
          {"min_angle_deg", a.min_deg},           {"p5_min_angle_deg", a.p5_min_deg},
          {"mean_min_angle_deg", a.mean_min_deg}};
}

// Our fitting (GPU) and Open3D's filters on `truth` + noise; one JSON line per method.
void compare_quality(const std::string& name, const mesh::Arrays& truth, double noise_edges,
                     gpu::SurfaceFitter& fitter) {
  const double edge = test::mean_edge(truth);
  mesh::Arrays noisy = truth;
  test::add_noise(noisy, mesh::vertex_normals(noisy), noise_edges * edge, 2024);
  const mesh::TriangleIndex index(truth);
  auto emit = [&](const std::string& method, const mesh::Arrays& m, double seconds,
                  const nlohmann::json& extra) {
    nlohmann::json j = {
        {"bench", "fit_quality"},     {"mesh", name},     {"vertices", m.vertex_count()},
        {"noise_edges", noise_edges}, {"method", method}, {"seconds", seconds}};
    j.update(quality(m, truth, index, edge));
    if (extra.is_object()) j.update(extra);
    std::cout << j.dump() << std::endl;
  };
  emit("noisy_input", noisy, 0, nlohmann::json::object());
  for (mesh::FitMode mode : {mesh::FitMode::Isotropic, mesh::FitMode::Anisotropic}) {
    for (int iterations : {10, 20}) {
      mesh::Arrays m = noisy;
      mesh::FitOptions o;
      o.mode = mode;
      o.iterations = iterations;
      auto t = Clock::now();
      mesh::FitReport r = mesh::smooth_gpu(m, o, fitter);
      const double s = ms_since(t) / 1e3;
      emit(std::string("fusiond_") +
               (mode == mesh::FitMode::Isotropic ? "isotropic" : "anisotropic") + "_" +
               std::to_string(iterations),
           m, s, {{"iterations_run", r.iterations}, {"device", fitter.context()->info().name}});
    }
  }
  const std::string dir = "/tmp/fusion-bench-fit-" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  mesh::write_mesh(noisy, dir + "/noisy.ply");
  const std::string script = std::string(FUSION_BENCH_DIR) + "/fit_open3d.py";
  const std::string out = bench::run_command("/usr/bin/python3 " + script + " " + dir +
                                             "/noisy.ply " + dir + " 2>/dev/null");
  nlohmann::json peer = nlohmann::json::parse(out, nullptr, false);
  if (peer.is_discarded() || peer.contains("error")) {
    std::cout << nlohmann::json{{"bench", "fit_quality"},
                                {"mesh", name},
                                {"open3d", peer.is_discarded() ? "no output" : peer["error"]}}
                     .dump()
              << std::endl;
  } else {
    for (const auto& r : peer["results"]) {
      mesh::Arrays m = mesh::read_mesh(r["path"].get<std::string>()).mesh;
      m.normals.clear();
      if (m.vertex_count() != truth.vertex_count() || m.faces != truth.faces) {
        std::cerr << "bench_fit: " << r["path"] << " changed the mesh's vertices or faces\n";
        continue;
      }
      emit(r["name"], m, r["seconds"], {{"open3d_version", peer["version"]}});
    }
  }
  std::filesystem::remove_all(dir);
}

// One CPU step and one GPU step of each mode on mesh m (medians of `runs`), one JSON line each.
void bench_speed(const std::string& name, const mesh::Arrays& m, int runs, unsigned threads,
                 gpu::SurfaceFitter& fitter) {
  std::size_t small_rings = 0;  // vertices of valence <= 6 (the cheapest GPU pass)
  {
    std::vector<std::uint32_t> valence(m.vertex_count(), 0);
    for (const mesh::Triangle& t : m.faces)
      for (std::uint32_t v : t) ++valence[v];  // faces around a vertex; = valence inside
    for (std::uint32_t k : valence) small_rings += k <= 6 ? 1 : 0;
  }
  for (mesh::FitMode mode : {mesh::FitMode::Isotropic, mesh::FitMode::Anisotropic}) {
    mesh::FitOptions o;
    o.mode = mode;
    o.threads = threads;
    std::vector<double> build_s, step_s, update_s, gpu_step_s, gpu_kernel_s, robust_s,
        gpu_robust_s, gpu_robust_kernel_s, follow_s;
    mesh::FitStepStats stats;
    for (int r = 0; r < runs; ++r) {
      auto t = Clock::now();
      mesh::FitInputs in = mesh::build_fit_inputs(m, o);
      build_s.push_back(ms_since(t) / 1e3);
      const std::vector<mesh::Vec3f> pos = mesh::to_fit_space(in, m.positions);
      std::vector<mesh::Vec3f> out;
      t = Clock::now();
      stats = mesh::fit_step_cpu(in, pos, out);
      step_s.push_back(ms_since(t) / 1e3);
      // GPU: upload the inputs once (timed apart from the step, as a loop reuses them).
      mesh::FitStep gpu_step = mesh::gpu_fit_step(fitter);
      std::vector<mesh::Vec3f> gpu_out;
      gpu_step(in, true, pos, gpu_out);
      t = Clock::now();
      gpu_step(in, false, pos, gpu_out);
      gpu_step_s.push_back(ms_since(t) / 1e3);
      gpu_kernel_s.push_back(fitter.last_ms() / 1e3);
      // The later steps' kernel (normal weights and the robust refit on, mesh::adapt_to_noise())
      // and the host's work between steps: the filtered normals (and, anisotropic, the
      // classification) and the vertex update that follows them.
      mesh::adapt_to_noise(in, 0.3);
      std::vector<mesh::Vec3f> robust_out;
      t = Clock::now();
      mesh::fit_step_cpu(in, pos, robust_out);
      robust_s.push_back(ms_since(t) / 1e3);
      gpu_step(in, false, pos, gpu_out);  // the new uniforms' first dispatch
      t = Clock::now();
      gpu_step(in, false, pos, gpu_out);
      gpu_robust_s.push_back(ms_since(t) / 1e3);
      gpu_robust_kernel_s.push_back(fitter.last_ms() / 1e3);
      t = Clock::now();
      mesh::update_fit_inputs(in, out);
      update_s.push_back(ms_since(t) / 1e3);
      t = Clock::now();
      mesh::follow_filtered_normals(in, out, o.normal_update_passes);
      follow_s.push_back(ms_since(t) / 1e3);
    }
    const double step = median(step_s);
    nlohmann::json j = {{"bench", "fit"},
                        {"mode", mode == mesh::FitMode::Isotropic ? "isotropic" : "anisotropic"},
                        {"mesh", name},
                        {"vertices", m.positions.size()},
                        {"valence_le6", double(small_rings) / double(m.vertex_count())},
                        {"threads", threads ? threads : std::thread::hardware_concurrency()},
                        {"build_s", median(build_s)},
                        {"step_s", step},
                        {"vertex_updates_per_s", double(m.positions.size()) / step},
                        {"quadric", stats.quadric},
                        {"plane", stats.plane + stats.tangent},
                        {"feature", stats.feature},
                        {"tangled", stats.tangled}};
    j["update_s"] = median(update_s);  // filtered normals (+ anisotropic classification)
    j["gpu_device"] = fitter.context()->info().name;
    j["gpu_step_s"] = median(gpu_step_s);
    j["gpu_kernel_s"] = median(gpu_kernel_s);
    j["gpu_vertex_updates_per_s"] = double(m.positions.size()) / median(gpu_step_s);
    j["gpu_over_cpu_speed"] = step / median(gpu_step_s);
    // Steps after the first (robust kernel) and the host's per-step work.
    j["robust_step_s"] = median(robust_s);
    j["robust_vertex_updates_per_s"] = double(m.positions.size()) / median(robust_s);
    j["gpu_robust_step_s"] = median(gpu_robust_s);
    j["gpu_robust_kernel_s"] = median(gpu_robust_kernel_s);
    j["gpu_robust_vertex_updates_per_s"] = double(m.positions.size()) / median(gpu_robust_s);
    j["follow_normals_s"] = median(follow_s);
    std::cout << j.dump() << std::endl;
  }
}

mesh::Arrays load_bunny(const std::string& path) {
  mesh::RepairOptions ro;
  ro.outward = false;
  return mesh::repair(mesh::read_mesh(path).mesh, nullptr, ro);
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::size_t> sizes;
  int runs = 3;
  unsigned threads = 0;
  bool with_quality = true;
  std::string bunny =
      std::string(FUSION_BENCH_DIR) + "/../../../shared/data/meshes/stanford-bunny.obj";
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--vertices") && i + 1 < argc)
      sizes.push_back(std::strtoull(argv[++i], nullptr, 10));
    else if (!std::strcmp(argv[i], "--runs") && i + 1 < argc)
      runs = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc)
      threads = static_cast<unsigned>(std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--no-quality"))
      with_quality = false;
    else if (!std::strcmp(argv[i], "--bunny") && i + 1 < argc)
      bunny = argv[++i];
    else {
      std::cerr << "usage: bench_fit [--vertices N ...] [--runs R] [--threads T] [--no-quality] "
                   "[--bunny PATH]\n";
      return 2;
    }
  }
  if (sizes.empty()) sizes = {100000, 1000000};
  auto ctx = gpu::Context::create();
  gpu::SurfaceFitter fitter(ctx);
  for (std::size_t size : sizes) bench_speed("noisy_grid", noisy_grid(size), runs, threads, fitter);
  if (std::filesystem::exists(bunny)) {
    // A scanned mesh's mix of valences (most of the grid's are 6).
    mesh::Arrays b = load_bunny(bunny);
    test::add_noise(b, mesh::vertex_normals(b), 0.4 * test::mean_edge(b), 2024);
    bench_speed("stanford_bunny", b, runs, threads, fitter);
  }
  if (with_quality) {
    compare_quality("cube_24", test::cube(24).mesh, 0.25, fitter);
    if (std::filesystem::exists(bunny)) {
      compare_quality("stanford_bunny", load_bunny(bunny), 0.4, fitter);
    } else {
      std::cout
          << nlohmann::json{{"bench", "fit_quality"}, {"skipped", "no bunny at " + bunny}}.dump()
          << std::endl;
    }
  }
  return 0;
}
