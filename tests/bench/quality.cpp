// tests/bench/quality: smoothing quality on a family of meshes nobody tuned for, against Open3D.
// Family: a sphere, a torus, the lattice cube, a CAD-like part with convex and concave creases
// and corners (a polycube: a 3 x 2 block with a 1 x 2 tower), and the Stanford bunny of
// ../shared/data/meshes (skipped when absent). Each gets Gaussian noise of 0.2, 0.3 and 0.5 mean
// edges along its normals, for several seeds. Methods: fusiond's isotropic and anisotropic
// fitting at their defaults (CPU oracle, which the GPU kernel matches), and Open3D 0.16's Taubin,
// Laplacian and simple filters (tests/bench/fit_open3d.py under /usr/bin/python3) on the same
// noisy mesh in the same run. Metrics: RMS and mean distance of the vertices to the truth and of
// the truth's vertices to the result, mean and 95th-percentile face-normal error, smallest-angle
// statistics; each also as a ratio to the best Open3D filter on that input (lowest error, largest
// angle), so ratio < 1 beats every peer in distances and normals, > 1 in angles.
//
//   bench/bench_quality [--seeds N] [--bunny PATH] [--no-open3d] [--iterations N]
//                       [--fidelity F] [--stop-fraction S] [--mesh NAME ...] [--noise N]
//                       [--mode isotropic|anisotropic|both] [--set OPTION=VALUE ...]
// --iterations, --fidelity, --stop-fraction and --set override FitOptions' defaults for both
// fusiond methods (e.g. 10, 0, 0: the plain loop of before the stopping rule). Normal error at
// feature vertices (an incident edge of the truth sharper than 40 degrees) is reported apart.
// Each line says its role: the sphere, the cube and the bunny at seed 1000 chose the defaults
// ("choose"); everything else reports.
// Prints JSON lines: one per mesh, noise, seed and method, then one summary per mesh and method
// (the worst ratio over noises and seeds).

#include <unistd.h>

#include <array>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mesh/fit.hpp"
#include "mesh/io.hpp"
#include "mesh/metrics.hpp"
#include "mesh/repair.hpp"
#include "mesh/vec3.hpp"
#include "tests/bench/bench_util.hpp"
#include "tests/mesh/shapes.hpp"

using namespace fusion;

namespace {

// The surface of a union of unit voxels, each voxel face split into k x k squares (two
// triangles each), vertices shared through their lattice coordinates; outward winding. The
// voxels must meet only face to face or not at all (no edge-only contact: that is non-manifold).
mesh::Arrays polycube(const std::set<std::array<int, 3>>& voxels, int k) {
  mesh::Arrays m;
  std::map<std::array<int, 3>, std::uint32_t> index;
  auto vertex = [&](const std::array<int, 3>& l) {
    auto [it, fresh] = index.try_emplace(l, static_cast<std::uint32_t>(m.positions.size()));
    if (fresh) m.positions.push_back({float(l[0]) / k, float(l[1]) / k, float(l[2]) / k});
    return it->second;
  };
  for (const auto& c : voxels)
    for (int a = 0; a < 3; ++a)
      for (int side : {0, 1}) {
        std::array<int, 3> n = c;
        n[a] += side ? 1 : -1;
        if (voxels.count(n)) continue;
        const int u = (a + 1) % 3, v = (a + 2) % 3;  // e_u x e_v = e_a
        for (int i = 0; i < k; ++i)
          for (int j = 0; j < k; ++j) {
            std::array<std::uint32_t, 4> q{};
            const int di[4] = {0, 1, 1, 0}, dj[4] = {0, 0, 1, 1};
            for (int t = 0; t < 4; ++t) {
              std::array<int, 3> l{};
              l[a] = (c[a] + side) * k;
              l[u] = c[u] * k + i + di[t];
              l[v] = c[v] * k + j + dj[t];
              q[t] = vertex(l);
            }
            if (side) {
              m.faces.push_back({q[0], q[1], q[2]});
              m.faces.push_back({q[0], q[2], q[3]});
            } else {
              m.faces.push_back({q[0], q[2], q[1]});
              m.faces.push_back({q[0], q[3], q[2]});
            }
          }
      }
  return m;
}

// A 3 x 2 x 1 block with a 1 x 2 x 1 tower on one end: convex and concave creases and corners.
mesh::Arrays cad_part() {
  std::set<std::array<int, 3>> v;
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 2; ++y) v.insert({x, y, 0});
  v.insert({0, 0, 1});
  v.insert({0, 1, 1});
  return polycube(v, 8);
}

// The faces of `truth` that touch a feature vertex: one with an incident edge whose dihedral
// angle exceeds 40 degrees (the creases and corners of the cube and the CAD part).
std::vector<mesh::Triangle> feature_faces(const mesh::Arrays& truth) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::vector<std::size_t>> edge_faces;
  for (std::size_t f = 0; f < truth.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = truth.faces[f][k], b = truth.faces[f][(k + 1) % 3];
      edge_faces[{std::min(a, b), std::max(a, b)}].push_back(f);
    }
  const auto normal = [&](std::size_t f) {
    const auto& t = truth.faces[f];
    const mesh::vec::D3 a = mesh::vec::to_d(truth.positions[t[0]]);
    return mesh::vec::cross(mesh::vec::sub(mesh::vec::to_d(truth.positions[t[1]]), a),
                            mesh::vec::sub(mesh::vec::to_d(truth.positions[t[2]]), a));
  };
  std::vector<char> sharp(truth.vertex_count(), 0);
  for (const auto& [e, fs] : edge_faces)
    if (fs.size() == 2 && mesh::vec::angle_deg(normal(fs[0]), normal(fs[1])) > 40)
      sharp[e.first] = sharp[e.second] = 1;
  std::vector<mesh::Triangle> out;
  for (const auto& t : truth.faces)
    if (sharp[t[0]] || sharp[t[1]] || sharp[t[2]]) out.push_back(t);
  return out;
}

struct Metrics {
  double rms_to, mean_to, rms_from, mean_from, normal_mean, normal_p95, feature_mean, feature_p95,
      min_angle, p5_angle, mean_min_angle;
};

// `features`: the faces at feature vertices (feature_faces()); their normal error is reported
// apart (0 where there are none).
Metrics measure(const mesh::Arrays& m, const mesh::Arrays& truth, double edge,
                const std::vector<mesh::Triangle>& features) {
  const mesh::SurfaceDistance d = mesh::surface_distance(m, truth);
  const mesh::NormalError n = mesh::face_normal_error(m, truth);
  mesh::NormalError nf;
  if (!features.empty()) {
    mesh::Arrays at_features;
    at_features.positions = m.positions;
    at_features.faces = features;
    nf = mesh::face_normal_error(at_features, truth);
  }
  const mesh::AngleStats a = mesh::angle_stats(m);
  return {d.a_to_b.rms / edge, d.a_to_b.mean / edge, d.b_to_a.rms / edge, d.b_to_a.mean / edge,
          n.mean_deg,          n.p95_deg,            nf.mean_deg,         nf.p95_deg,
          a.min_deg,           a.p5_min_deg,         a.mean_min_deg};
}

// Metric names, and whether larger is better.
const std::vector<std::pair<const char*, bool>> kMetrics = {
    {"distance_rms_edges", false},     {"distance_mean_edges", false},
    {"truth_rms_edges", false},        {"truth_mean_edges", false},
    {"normal_mean_deg", false},        {"normal_p95_deg", false},
    {"feature_normal_mean_deg", false}, {"feature_normal_p95_deg", false},
    {"min_angle_deg", true},           {"p5_min_angle_deg", true},
    {"mean_min_angle_deg", true}};

std::vector<double> values(const Metrics& q) {
  return {q.rms_to,       q.mean_to,     q.rms_from,  q.mean_from, q.normal_mean,   q.normal_p95,
          q.feature_mean, q.feature_p95, q.min_angle, q.p5_angle,  q.mean_min_angle};
}

// Open3D's filters on `noisy`: name -> smoothed mesh (same vertices and faces), or empty with
// the reason in `why`.
std::map<std::string, mesh::Arrays> open3d(const mesh::Arrays& noisy, std::string& why) {
  std::map<std::string, mesh::Arrays> out;
  const std::string dir = "/tmp/fusion-bench-quality-" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  mesh::write_mesh(noisy, dir + "/noisy.ply");
  const std::string script = std::string(FUSION_BENCH_DIR) + "/fit_open3d.py";
  const nlohmann::json peer =
      nlohmann::json::parse(bench::run_command("/usr/bin/python3 " + script + " " + dir +
                                               "/noisy.ply " + dir + " 2>/dev/null"),
                            nullptr, false);
  if (peer.is_discarded() || peer.contains("error")) {
    why = peer.is_discarded() ? "no output from fit_open3d.py" : peer["error"].get<std::string>();
  } else {
    for (const auto& r : peer["results"]) {
      mesh::Arrays m = mesh::read_mesh(r["path"].get<std::string>()).mesh;
      m.normals.clear();
      if (m.vertex_count() == noisy.vertex_count() && m.faces == noisy.faces)
        out[r["name"].get<std::string>()] = std::move(m);
    }
  }
  std::filesystem::remove_all(dir);
  return out;
}

// --set NAME=VALUE: one of FitOptions' numeric fields (both fusiond methods). False: unknown.
bool set_option(mesh::FitOptions& o, const std::string& kv) {
  const std::size_t eq = kv.find('=');
  if (eq == std::string::npos) return false;
  const std::string k = kv.substr(0, eq);
  const double v = std::atof(kv.c_str() + eq + 1);
  const std::map<std::string, double*> reals = {
      {"robust_scale", &o.robust_scale},
      {"normal_weight_deg", &o.normal_weight_deg},
      {"normal_update_from", &o.normal_update_from},
      {"normal_update_full", &o.normal_update_full},
      {"noise_radius", &o.noise_radius},
      {"weight_sigma", &o.weight_sigma},
      {"normal_sigma_deg", &o.normal_sigma_deg},
      {"relaxation", &o.relaxation},
      {"crease_angle_deg", &o.crease_angle_deg},
      {"aniso_radius", &o.aniso_radius},
      {"max_move", &o.max_move}};
  const std::map<std::string, int*> ints = {{"normal_update_passes", &o.normal_update_passes},
                                            {"normal_filter_passes", &o.normal_filter_passes},
                                            {"points_per_unknown", &o.points_per_unknown},
                                            {"max_rings", &o.max_rings}};
  if (auto r = reals.find(k); r != reals.end()) {
    *r->second = v;
  } else if (auto i = ints.find(k); i != ints.end()) {
    *i->second = static_cast<int>(v);
  } else if (k == "filtered_frames") {
    o.filtered_frames = v != 0;
  } else {
    return false;
  }
  return true;
}

// Defaults are chosen on these members' first seed; everything else reports.
bool for_choosing(const std::string& name, std::uint32_t seed) {
  return seed == 1000 && (name == "sphere" || name == "cube_24" || name == "stanford_bunny");
}

}  // namespace

int main(int argc, char** argv) {
  int seeds = 2;
  bool with_open3d = true;
  mesh::FitOptions base;
  std::set<std::string> only;  // --mesh: these family members only
  bool iso = true, aniso = true;
  std::vector<double> noises = {0.2, 0.3, 0.5};  // --noise: this level only
  std::string bunny =
      std::string(FUSION_BENCH_DIR) + "/../../../shared/data/meshes/stanford-bunny.obj";
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--seeds") && i + 1 < argc)
      seeds = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--bunny") && i + 1 < argc)
      bunny = argv[++i];
    else if (!std::strcmp(argv[i], "--no-open3d"))
      with_open3d = false;
    else if (!std::strcmp(argv[i], "--iterations") && i + 1 < argc)
      base.iterations = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--fidelity") && i + 1 < argc)
      base.fidelity = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--stop-fraction") && i + 1 < argc)
      base.stop_fraction = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--mesh") && i + 1 < argc)
      only.insert(argv[++i]);
    else if (!std::strcmp(argv[i], "--noise") && i + 1 < argc)
      noises = {std::atof(argv[++i])};
    else if (!std::strcmp(argv[i], "--mode") && i + 1 < argc) {
      const std::string m = argv[++i];
      iso = m != "anisotropic";
      aniso = m != "isotropic";
    } else if (!std::strcmp(argv[i], "--set") && i + 1 < argc) {
      if (!set_option(base, argv[++i])) {
        std::cerr << "bench_quality: unknown --set " << argv[i] << "\n";
        return 2;
      }
    } else {
      std::cerr << "usage: bench_quality [--seeds N] [--bunny PATH] [--no-open3d] [--iterations N] "
                   "[--fidelity F] [--stop-fraction S] [--mesh NAME ...] [--noise N] [--mode "
                   "isotropic|anisotropic|both] [--set OPTION=VALUE ...]\n";
      return 2;
    }
  }
  mesh::validate_fit_options(base);
  std::vector<std::pair<std::string, mesh::Arrays>> family = {
      {"sphere", test::icosphere(4, 1.0)},
      {"torus", test::torus(120, 48, 1.0, 0.4)},
      {"cube_24", test::cube(24).mesh},
      {"cad_part", cad_part()}};
  if (std::filesystem::exists(bunny)) {
    mesh::RepairOptions ro;
    ro.outward = false;
    family.push_back({"stanford_bunny", mesh::repair(mesh::read_mesh(bunny).mesh, nullptr, ro)});
  } else {
    std::cout << nlohmann::json{{"bench", "quality"}, {"skipped", "no bunny at " + bunny}}.dump()
              << std::endl;
  }
  // Worst ratio per mesh, role, method and metric over noises and seeds.
  std::map<std::pair<std::string, std::string>, std::map<std::string, std::vector<double>>> worst;
  for (const auto& [name, truth] : family) {
    if (!only.empty() && !only.count(name)) continue;
    const double edge = test::mean_edge(truth);
    const std::vector<mesh::Triangle> features = feature_faces(truth);
    std::vector<std::array<float, 3>> normals = mesh::vertex_normals(truth);
    for (double noise : noises)
      for (int s = 0; s < seeds; ++s) {
        const std::uint32_t seed = 1000 + static_cast<std::uint32_t>(s);
        mesh::Arrays noisy = truth;
        test::add_noise(noisy, normals, noise * edge, seed);
        std::map<std::string, Metrics> result;
        std::map<std::string, nlohmann::json> extra;
        result["noisy_input"] = measure(noisy, truth, edge, features);
        for (mesh::FitMode mode : {mesh::FitMode::Isotropic, mesh::FitMode::Anisotropic}) {
          if (!(mode == mesh::FitMode::Isotropic ? iso : aniso)) continue;
          mesh::Arrays m = noisy;
          mesh::FitOptions o = base;
          o.mode = mode;
          const auto t = bench::Clock::now();
          const mesh::FitReport r = mesh::smooth_cpu(m, o);
          const std::string method =
              mode == mesh::FitMode::Isotropic ? "fusiond_isotropic" : "fusiond_anisotropic";
          result[method] = measure(m, truth, edge, features);
          extra[method] = {{"seconds", bench::ms_since(t) / 1e3},
                           {"iterations_run", r.iterations},
                           {"noise_estimate_edges", r.noise_estimate}};
        }
        std::string why;
        std::map<std::string, mesh::Arrays> peers;
        if (with_open3d) peers = open3d(noisy, why);
        if (!why.empty())
          std::cout << nlohmann::json{{"bench", "quality"}, {"mesh", name}, {"open3d", why}}.dump()
                    << std::endl;
        for (const auto& [method, m] : peers) result[method] = measure(m, truth, edge, features);
        // The best Open3D value of each metric.
        std::vector<double> best(kMetrics.size(), 0);
        bool have_best = false;
        for (const auto& [method, q] : result) {
          if (method.rfind("open3d_", 0) != 0) continue;
          const std::vector<double> v = values(q);
          for (std::size_t k = 0; k < v.size(); ++k)
            best[k] = !have_best           ? v[k]
                      : kMetrics[k].second ? std::max(best[k], v[k])
                                           : std::min(best[k], v[k]);
          have_best = true;
        }
        for (const auto& [method, q] : result) {
          nlohmann::json j = {
              {"bench", "quality"},   {"mesh", name}, {"vertices", truth.vertex_count()},
              {"noise_edges", noise}, {"seed", seed}, {"method", method},
              {"role", for_choosing(name, seed) ? "choose" : "report"}};
          const std::vector<double> v = values(q);
          nlohmann::json ratio;
          for (std::size_t k = 0; k < v.size(); ++k) {
            j[kMetrics[k].first] = v[k];
            if (have_best && best[k] > 0) ratio[kMetrics[k].first] = v[k] / best[k];
          }
          if (have_best) j["ratio_to_best_open3d"] = ratio;
          if (extra.count(method)) j.update(extra[method]);
          std::cout << j.dump() << std::endl;
          if (!have_best || method.rfind("fusiond_", 0) != 0) continue;
          auto& w = worst[{name, for_choosing(name, seed) ? "choose" : "report"}][method];
          const bool first = w.empty();
          w.resize(kMetrics.size(), 0);
          for (std::size_t k = 0; k < v.size(); ++k) {
            if (!(best[k] > 0)) continue;  // no feature faces
            const double r = v[k] / best[k];
            // Worst: the largest ratio for errors, the smallest for angles.
            w[k] = first ? r : kMetrics[k].second ? std::min(w[k], r) : std::max(w[k], r);
          }
        }
      }
  }
  for (const auto& [key, methods] : worst)
    for (const auto& [method, w] : methods) {
      nlohmann::json j = {{"bench", "quality_summary"},
                          {"mesh", key.first},
                          {"role", key.second},
                          {"method", method}};
      for (std::size_t k = 0; k < w.size(); ++k)
        j[std::string("worst_ratio_") + kMetrics[k].first] = w[k];
      std::cout << j.dump() << std::endl;
    }
  return 0;
}
