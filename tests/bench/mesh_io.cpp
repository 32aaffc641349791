// tests/bench/mesh_io: reading and writing a ~1M-face coloured binary PLY with fusiond's mesh io,
// against Debian's Open3D 0.16 (python3-open3d, run with /usr/bin/python3) on the same file in the
// same run.
//
//   bench/bench_mesh_io [--faces N] [--runs R]
// Prints JSON lines: median seconds per operation and Open3D's over fusiond's ratio.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/bench/bench_util.hpp"

#include "mesh/check.hpp"
#include "mesh/io.hpp"
#include "mesh/metrics.hpp"

using namespace fusion;
using bench::Clock;
using bench::median;

namespace {

// A wavy coloured height field of about `faces` triangles.
mesh::Arrays grid(std::size_t faces) {
  auto n = static_cast<std::uint32_t>(std::sqrt(faces / 2.0)) + 1;
  mesh::Arrays m;
  for (std::uint32_t y = 0; y < n; ++y)
    for (std::uint32_t x = 0; x < n; ++x) {
      float u = float(x) / float(n), v = float(y) / float(n);
      m.positions.push_back({u, v, 0.05f * std::sin(20 * u) * std::cos(17 * v)});
      m.colors.push_back({u, v, 0.5f});
    }
  for (std::uint32_t y = 0; y + 1 < n; ++y)
    for (std::uint32_t x = 0; x + 1 < n; ++x) {
      std::uint32_t a = y * n + x;
      m.faces.push_back({a, a + 1, a + n});
      m.faces.push_back({a + 1, a + n + 1, a + n});
    }
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t faces = 1000000;
  int runs = 5;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--faces" && i + 1 < argc)
      faces = std::stoul(argv[++i]);
    else if (a == "--runs" && i + 1 < argc)
      runs = std::max(1, std::atoi(argv[++i]));
    else {
      std::cerr << "usage: bench_mesh_io [--faces N] [--runs R]\n";
      return 2;
    }
  }
  try {
    auto dir = std::filesystem::temp_directory_path() / "fusion-bench-mesh-io";
    std::filesystem::create_directories(dir);
    const auto file = dir / "grid.ply", out = dir / "out.ply", o3d_out = dir / "o3d.ply";
    mesh::Arrays m = grid(faces);
    mesh::write_mesh(m, file);

    std::vector<double> reads, writes, checks;
    for (int r = 0; r < runs; ++r) {
      auto t0 = Clock::now();
      mesh::ReadResult rr = mesh::read_mesh(file);
      auto t1 = Clock::now();
      mesh::write_mesh(rr.mesh, out);
      auto t2 = Clock::now();
      mesh::CheckReport rep = mesh::check(rr.mesh);
      auto t3 = Clock::now();
      if (rep.faces != m.faces.size()) throw std::runtime_error("read back a different mesh");
      reads.push_back(std::chrono::duration<double>(t1 - t0).count());
      writes.push_back(std::chrono::duration<double>(t2 - t1).count());
      checks.push_back(std::chrono::duration<double>(t3 - t2).count());
    }
    const double read_s = median(reads), write_s = median(writes);
    nlohmann::json base = {{"bench", "mesh_io"},
                           {"format", "ply binary"},
                           {"faces", m.faces.size()},
                           {"vertices", m.positions.size()},
                           {"bytes", std::filesystem::file_size(file)},
                           {"runs", runs}};
    auto line = [&](const char* op, double s) {
      nlohmann::json j = base;
      j["op"] = op;
      j["fusiond_median_s"] = s;
      return j;
    };
    std::string peer_text = bench::run_command(
        "/usr/bin/python3 " + std::string(FUSION_BENCH_DIR) + "/mesh_io_open3d.py " +
        file.string() + " " + o3d_out.string() + " " + std::to_string(runs) + " 2>/dev/null");
    nlohmann::json peer = nlohmann::json::parse(peer_text, nullptr, false);
    nlohmann::json r = line("read", read_s), w = line("write", write_s);
    if (peer.is_object() && peer.contains("read_s")) {
      r["open3d_median_s"] = peer["read_s"];
      r["open3d_over_fusiond"] = peer["read_s"].get<double>() / read_s;
      w["open3d_median_s"] = peer["write_s"];
      w["open3d_over_fusiond"] = peer["write_s"].get<double>() / write_s;
      r["open3d_version"] = w["open3d_version"] = peer["version"];
    } else {
      r["open3d"] = w["open3d"] = peer.is_object() && peer.contains("error")
                                      ? peer["error"]
                                      : nlohmann::json("Open3D run failed");
    }
    std::cout << r.dump() << "\n"
              << w.dump() << "\n"
              << line("check", median(checks)).dump() << "\n";
    // Surface distance, 100k x 100k faces both ways: the spatial index at work.
    mesh::Arrays a = grid(100000), b = a;
    for (auto& p : b.positions) p[2] += 0.001f * std::sin(40 * p[0]);
    std::vector<double> dist;
    mesh::SurfaceDistance sd;
    for (int r = 0; r < runs; ++r) {
      auto t0 = Clock::now();
      sd = mesh::surface_distance(a, b);
      dist.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    }
    std::cout << nlohmann::json{{"bench", "mesh_metrics"},
                                {"op", "surface_distance"},
                                {"faces_a", a.faces.size()},
                                {"faces_b", b.faces.size()},
                                {"runs", runs},
                                {"fusiond_median_s", median(dist)},
                                {"rms_m", sd.a_to_b.rms}}
                     .dump()
              << "\n";
    std::filesystem::remove_all(dir);
  } catch (const std::exception& e) {
    std::cerr << "bench_mesh_io: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
