// tests/bench/enhance: the enhancement stages on the CPU (where they run) on coloured tori of
// about 100k and 1M vertices: butterfly subdivision (one level and two, against OpenMesh's
// ModifiedButterflyT in the same run: positions only, it carries no colours), and global and
// adaptive HSI equalization (count- and area-weighted), as vertices per second.
//
//   bench/bench_enhance [--sizes N,N...] [--runs R]
// Prints JSON lines: median milliseconds, vertices/s and OpenMesh's over fusiond's ratio.

#include <cmath>
#include <cstdint>
#include <functional>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/bench/bench_util.hpp"

#include "mesh/equalize.hpp"
#include "mesh/model.hpp"
#include "mesh/subdivide.hpp"

// After OpenMesh's core (through mesh/model.hpp): the subdivider's headers use an unqualified
// size_t they do not declare.
#include <OpenMesh/Tools/Subdivider/Uniform/ModifiedButterFlyT.hh>

using namespace fusion;
using bench::Clock;
using bench::median;

namespace {

// A wavy coloured torus of n x n vertices. With `random_diagonals` each quad is split along a
// pseudo-random diagonal, so that most vertices are extraordinary (valences 3..9); otherwise all
// have valence 6.
mesh::Arrays torus(std::uint32_t n, bool random_diagonals) {
  const double kPi = 3.14159265358979323846;
  mesh::Arrays m;
  for (std::uint32_t j = 0; j < n; ++j)
    for (std::uint32_t i = 0; i < n; ++i) {
      double u = 2 * kPi * i / n, v = 2 * kPi * j / n;
      double r = 0.3 + 0.01 * std::sin(13 * u) * std::cos(7 * v);
      m.positions.push_back({static_cast<float>((1 + r * std::cos(v)) * std::cos(u)),
                             static_cast<float>((1 + r * std::cos(v)) * std::sin(u)),
                             static_cast<float>(r * std::sin(v))});
      m.colors.push_back({static_cast<float>(0.5 + 0.5 * std::sin(u)),
                          static_cast<float>(0.5 + 0.5 * std::cos(v)), 0.5f});
    }
  auto id = [n](std::uint32_t i, std::uint32_t j) { return (j % n) * n + i % n; };
  for (std::uint32_t j = 0; j < n; ++j)
    for (std::uint32_t i = 0; i < n; ++i) {
      std::uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
      std::uint32_t h = i * 0x9E3779B1u + j * 0x85EBCA77u;
      h ^= h >> 15;
      h *= 0x2C1B3C6Du;
      h ^= h >> 12;
      if (random_diagonals && (h & 1)) {
        m.faces.push_back({a, b, d});
        m.faces.push_back({b, c, d});
      } else {
        m.faces.push_back({a, b, c});
        m.faces.push_back({a, c, d});
      }
    }
  return m;
}

}  // namespace

// Median milliseconds of `runs` equalizations of fresh copies of `in`.
template <typename F>
double time_equalize(const mesh::Arrays& in, int runs, F&& equalize) {
  std::vector<double> ms;
  for (int r = 0; r < runs; ++r) {
    mesh::Arrays m = in;
    auto t = Clock::now();
    equalize(m);
    ms.push_back(bench::ms_since(t));
  }
  return median(ms);
}

void bench_equalize(std::size_t vertices, int runs) {
  const auto n = static_cast<std::uint32_t>(std::lround(std::sqrt(double(vertices))));
  mesh::Arrays in = torus(n, true);
  // Dim and lit from one side, as scans are.
  for (std::size_t i = 0; i < in.vertex_count(); ++i) {
    const float light = 0.2f + 0.3f * (in.positions[i][0] + 1.3f) / 2.6f;
    for (float& c : in.colors[i]) c *= light;
  }
  struct Case {
    const char* name;
    const char* weight;
    std::function<void(mesh::Arrays&)> run;
  };
  const std::vector<Case> cases = {
      {"equalize_global", "count", [](mesh::Arrays& m) { mesh::equalize_global(m); }},
      {"equalize_global", "area",
       [](mesh::Arrays& m) { mesh::equalize_global(m, {mesh::HistogramWeight::Area}); }},
      {"equalize_adaptive", "count", [](mesh::Arrays& m) { mesh::equalize_adaptive(m); }},
      {"equalize_adaptive", "area",
       [](mesh::Arrays& m) {
         mesh::AdaptiveEqualizeOptions o;
         o.weight = mesh::HistogramWeight::Area;
         mesh::equalize_adaptive(m, o);
       }},
  };
  for (const Case& c : cases) {
    const double ms = time_equalize(in, runs, c.run);
    nlohmann::json j = {{"name", c.name},
                        {"weight", c.weight},
                        {"vertices", in.vertex_count()},
                        {"median_ms", ms},
                        {"vertices_per_s", double(in.vertex_count()) / (ms / 1000)},
                        {"device", "cpu"},
                        {"threads", 1}};
    if (std::string(c.name) == "equalize_adaptive") j["regions"] = 32;
    std::cout << j.dump() << std::endl;
  }
}

int main(int argc, char** argv) {
  std::vector<std::size_t> sizes = {100000, 1000000};
  int runs = 5;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--sizes" && i + 1 < argc) {
      sizes.clear();
      std::string list = argv[++i];
      for (std::size_t p = 0; p < list.size();) {
        std::size_t q = list.find(',', p);
        sizes.push_back(std::stoul(list.substr(p, q - p)));
        p = q == std::string::npos ? list.size() : q + 1;
      }
    } else if (a == "--runs" && i + 1 < argc) {
      runs = std::stoi(argv[++i]);
    } else {
      std::cerr << "usage: bench_enhance [--sizes N,N...] [--runs R]\n";
      return 2;
    }
  }
  for (std::size_t size : sizes) bench_equalize(size, runs);
  // Subdivision to each size of output: a closed triangulated torus of V vertices has 3V edges,
  // so one level gives 4V vertices, two 16V.
  for (std::size_t out_vertices : sizes)
    for (int iterations : {1, 2})
      for (bool random : {false, true}) {
        const double per_level = iterations == 1 ? 4 : 16;
        const auto n = static_cast<std::uint32_t>(std::lround(std::sqrt(out_vertices / per_level)));
        const mesh::Arrays in = torus(n, random);
        mesh::SubdivisionOptions options;
        options.iterations = iterations;
        mesh::SubdivisionReport report;
        std::vector<double> ours, ours_plain, theirs;
        mesh::Arrays plain = in;
        plain.colors.clear();
        for (int r = 0; r < runs; ++r) {
          auto t = Clock::now();
          mesh::Arrays out = mesh::butterfly_subdivide(in, options, &report);
          ours.push_back(bench::ms_since(t));
          t = Clock::now();
          out = mesh::butterfly_subdivide(plain, options);
          ours_plain.push_back(bench::ms_since(t));
        }
        for (int r = 0; r < std::min(runs, 3); ++r) {
          mesh::TriMesh om = mesh::to_openmesh(plain);
          OpenMesh::Subdivider::Uniform::ModifiedButterflyT<mesh::TriMesh> butterfly;
          auto t = Clock::now();
          butterfly.attach(om);
          butterfly(static_cast<std::size_t>(iterations));
          butterfly.detach();
          theirs.push_back(bench::ms_since(t));
        }
        const std::string mesh_name = random ? "torus_random_diagonals" : "torus_regular";
        nlohmann::json base = {{"mesh", mesh_name},
                               {"iterations", iterations},
                               {"input_vertices", report.vertices_before},
                               {"input_faces", report.faces_before},
                               {"output_vertices", report.vertices_after},
                               {"output_faces", report.faces_after},
                               {"extraordinary_vertices", report.extraordinary_vertices},
                               {"device", "cpu"},
                               {"hardware_threads", std::thread::hardware_concurrency()}};
        nlohmann::json a = base, b = base, c = base;
        a["name"] = "butterfly_subdivide";
        a["colors"] = true;
        a["median_ms"] = median(ours);
        a["output_vertices_per_s"] = double(report.vertices_after) / (median(ours) / 1000);
        b["name"] = "butterfly_subdivide";
        b["colors"] = false;
        b["median_ms"] = median(ours_plain);
        b["output_vertices_per_s"] = double(report.vertices_after) / (median(ours_plain) / 1000);
        c["name"] = "openmesh_modified_butterfly";
        c["colors"] = false;
        c["median_ms"] = median(theirs);
        c["ratio_to_fusiond"] = median(theirs) / median(ours_plain);
        std::cout << a.dump() << "\n" << b.dump() << "\n" << c.dump() << std::endl;
      }
  return 0;
}
