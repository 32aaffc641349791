// tests/bench/fusion: TSDF integration throughput of the hashed and the dense volume (ms/frame,
// Mvoxel/s, device bytes per m^2 of surface), raycast and marching-cubes times on
// ../shared/data/tum_fr1_xyz_37 with the ground-truth poses, and Open3D 0.16's UniformTSDFVolume
// and ScalableTSDFVolume integrating the same frames at the same poses and voxel size
// (python3-open3d, /usr/bin/python3), as ratios, all in one run.
//
//   bench/bench_fusion [--dataset DIR] [--voxel-size M] [--volume-size M] [--frames N]
// Prints JSON lines.

#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/bench/bench_util.hpp"

#include "gpu/fusion/preprocess.hpp"
#include "gpu/fusion/tsdf_volume.hpp"
#include "server/ingest/image.hpp"
#include "server/ingest/open_dataset.hpp"
#include "server/pipeline/fusion.hpp"
#include "server/pipeline/reconstruct.hpp"

using namespace fusion;
using bench::Clock;
using bench::median;
using bench::ms_since;

namespace {

// Host memory bandwidth: read + write bytes per second of a large memcpy, median of 5.
double memcpy_gbps() {
  const std::size_t n = std::size_t(256) << 20;
  std::vector<char> a(n, 1), b(n, 2);
  std::vector<double> s;
  for (int r = 0; r < 5; ++r) {
    auto t = Clock::now();
    std::memcpy(b.data(), a.data(), n);
    s.push_back(ms_since(t));
    a[r] = b[n - 1 - r];  // keep the copies observable
  }
  return 2.0 * n / (median(s) * 1e6);
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path dataset =
      std::filesystem::path(FUSION_BENCH_DIR) / "../../../shared/data/tum_fr1_xyz_37";
  pipeline::ReconstructOptions o;
  o.voxel_size_m = 0.01f;
  o.volume_size_m = 3.0f;
  std::size_t frames = 0;
  bool peer_run = true, dense_run = true;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--dataset")
      dataset = next();
    else if (a == "--voxel-size")
      o.voxel_size_m = std::stof(next());
    else if (a == "--volume-size")
      o.volume_size_m = std::stof(next());
    else if (a == "--frames")
      frames = std::stoul(next());
    else if (a == "--no-peer")
      peer_run = false;
    else if (a == "--hashed-only")
      dense_run = false;
    else {
      std::cerr << "usage: bench_fusion [--dataset DIR] [--voxel-size M] [--volume-size M] "
                   "[--frames N] [--no-peer] [--hashed-only]\n";
      return 2;
    }
  }
  try {
    if (!std::filesystem::exists(dataset)) {
      std::cout << nlohmann::json{{"bench", "fusion"},
                                  {"skipped", "no dataset at " + dataset.string()}}
                       .dump()
                << "\n";
      return 0;
    }
    ingest::DatasetOptions dopt;
    dopt.max_frames = frames;
    auto source = ingest::open_dataset(dataset, dopt);
    const proto::Intrinsics& k = source->intrinsics();
    auto ctx = gpu::Context::create();
    gpu::PreprocessOptions popt;
    popt.levels = 1;
    popt.filter = false;
    popt.max_depth_m = o.max_depth_m;
    gpu::DepthPreprocessor pre(ctx, k, popt);

    // Decode everything first so that only fusion is timed; also write the frames for Open3D.
    auto tmp = std::filesystem::temp_directory_path() / "fusion-bench-fusion";
    std::filesystem::create_directories(tmp);
    std::vector<proto::Frame> fs;
    nlohmann::json manifest_frames = nlohmann::json::array();
    for (std::size_t i = 0; i < source->size(); ++i) {
      proto::Frame f = source->frame(i);
      if (!f.T_world_camera || f.color.empty()) continue;
      auto d = tmp / ("depth-" + std::to_string(i) + ".png");
      auto c = tmp / ("color-" + std::to_string(i) + ".png");
      ingest::write_png16(d, {k.width, k.height, f.depth});
      ingest::write_png(c, {k.width, k.height, 3, f.color});
      manifest_frames.push_back(
          {{"depth", d.string()}, {"color", c.string()}, {"T_world_camera", *f.T_world_camera}});
      fs.push_back(std::move(f));
    }
    if (fs.empty()) throw std::runtime_error("no frame with colour and pose");
    gpu::VolumeConfig vc = pipeline::volume_config(o, *fs[0].T_world_camera);
    const double host_gbps = memcpy_gbps();
    nlohmann::json base = {{"bench", "fusion"},
                           {"device", ctx->info().name},
                           {"frames", fs.size()},
                           {"image", std::to_string(k.width) + "x" + std::to_string(k.height)},
                           {"voxel_size_m", vc.voxel_size_m}};
    // Both volumes over the same frames in this process: hashed (the default, unbounded) and the
    // dense grid of --volume-size.
    std::vector<nlohmann::json> lines;
    nlohmann::json integ_hashed, mc_hashed;
    for (auto kind : {pipeline::ReconstructOptions::VolumeKind::Hashed,
                      pipeline::ReconstructOptions::VolumeKind::Dense}) {
      if (kind == pipeline::ReconstructOptions::VolumeKind::Dense && !dense_run) continue;
      pipeline::ReconstructOptions ko = o;
      ko.volume = kind;
      if (kind == pipeline::ReconstructOptions::VolumeKind::Hashed) ko.volume_size_m.reset();
      auto volume = pipeline::make_volume(ctx, ko, *fs[0].T_world_camera);
      std::vector<double> gpu_ms, wall_ms;
      std::map<std::string, std::vector<double>> by_label;
      std::uint64_t voxels = 0;
      for (const auto& f : fs) {
        pre.run(f.depth, f.depth_scale);
        auto t = Clock::now();
        volume->integrate(pre.raw_depth_m(), f.color, k, *f.T_world_camera);
        wall_ms.push_back(ms_since(t));
        double g = 0;
        std::map<std::string, double> frame_labels;
        for (const auto& tm : volume->timings()) g += tm.ms, frame_labels[tm.label] += tm.ms;
        for (const auto& [label, ms] : frame_labels) by_label[label].push_back(ms);
        gpu_ms.push_back(g);  // allocation included
        voxels += volume->last_integrated_voxels();
      }
      gpu::ModelMaps maps(ctx, k);
      std::vector<double> raycast_ms;
      for (int r = 0; r < 3; ++r) {
        volume->raycast(*fs.back().T_world_camera, maps, o.min_depth_m, o.max_depth_m + 1);
        raycast_ms.push_back(gpu::ms_of(volume->timings(), "raycast"));
      }
      auto t_mc = Clock::now();
      proto::MeshArrays mesh = volume->extract_mesh();
      double mc_wall = ms_since(t_mc);
      double mc_gpu = 0;
      for (const auto& t : volume->extract_timings()) mc_gpu += t.ms;
      double area = 0;
      for (const auto& f : mesh.faces) {
        const auto &p0 = mesh.positions[f[0]], &p1 = mesh.positions[f[1]], &p2 = mesh.positions[f[2]];
        double u[3], v[3];
        for (int a = 0; a < 3; ++a) u[a] = p1[a] - p0[a], v[a] = p2[a] - p0[a];
        double c[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                       u[0] * v[1] - u[1] * v[0]};
        area += 0.5 * std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
      }
      const gpu::VolumeStats st = volume->stats();
      const double per_frame_voxels = double(voxels) / fs.size();
      const double gpu_med = median(gpu_ms);
      nlohmann::json integ = base;
      integ.update({{"op", "integrate"},
                    {"volume", st.kind},
                    {"gpu_median_ms", gpu_med},
                    {"wall_median_ms", median(wall_ms)},
                    {"voxels_per_frame", per_frame_voxels},
                    {"mvoxel_per_s", per_frame_voxels / (gpu_med * 1e3)},
                    {"gb_per_s", per_frame_voxels * 16 / (gpu_med * 1e6)},
                    {"host_memcpy_gb_per_s", host_gbps},
                    {"device_bytes", st.peak_device_bytes},
                    {"blocks", st.blocks_allocated},
                    {"mesh_area_m2", area},
                    {"device_bytes_per_m2", area > 0 ? st.peak_device_bytes / area : 0.0}});
      if (st.kind == "dense") integ["resolution"] = vc.resolution[0];
      for (auto& [label, ms] : by_label) integ["gpu_median_ms_" + label] = median(ms);
      nlohmann::json ray = base;
      ray.update({{"op", "raycast"}, {"volume", st.kind}, {"gpu_median_ms", median(raycast_ms)}});
      nlohmann::json mc = base;
      mc.update({{"op", "marching_cubes"},
                 {"volume", st.kind},
                 {"gpu_ms", mc_gpu},
                 {"wall_ms", mc_wall},
                 {"vertices", mesh.vertex_count()},
                 {"faces", mesh.face_count()}});
      lines.push_back(integ);
      lines.push_back(ray);
      lines.push_back(mc);
    }

    nlohmann::json manifest = {{"intrinsics", pipeline::intrinsics_json(k)},
                               {"depth_scale", fs[0].depth_scale},
                               {"max_depth_m", o.max_depth_m},
                               {"volume",
                                {{"size_m", vc.resolution[0] * vc.voxel_size_m},
                                 {"resolution", vc.resolution[0]},
                                 {"voxel_size_m", vc.voxel_size_m},
                                 {"truncation_m", vc.truncation_m},
                                 {"origin_m", vc.origin_m}}},
                               {"frames", manifest_frames}};
    std::ofstream(tmp / "manifest.json") << manifest.dump();
    nlohmann::json peer = !peer_run ? nlohmann::json{{"error", "--no-peer"}} : nlohmann::json::parse(
        bench::run_command("/usr/bin/python3 " + std::string(FUSION_BENCH_DIR) +
                           "/fusion_open3d.py " + (tmp / "manifest.json").string() +
                           " 2>/dev/null"),
        nullptr, false);
    // Open3D's times beside each volume's, as peer / fusiond (above 1: fusiond is faster).
    for (auto& line : lines) {
      const std::string op = line["op"];
      if (op == "raycast") continue;
      if (!(peer.is_object() && peer.contains("uniform"))) {
        line["open3d"] = peer.is_object() && peer.contains("error")
                             ? peer["error"]
                             : nlohmann::json("Open3D run failed");
        continue;
      }
      const char* ours = op == "integrate" ? "wall_median_ms" : "wall_ms";
      const char* theirs = op == "integrate" ? "integrate_median_ms" : "extract_ms";
      for (const char* kind : {"uniform", "scalable"}) {
        const auto& p = peer[kind];
        line[std::string("open3d_") + kind + "_ms"] = p[theirs];
        line[std::string("open3d_") + kind + "_over_fusiond_wall"] =
            p[theirs].get<double>() / line[ours].get<double>();
      }
      line["open3d_version"] = peer["version"];
    }
    for (const auto& line : lines) std::cout << line.dump() << "\n";
    std::filesystem::remove_all(tmp);
  } catch (const std::exception& e) {
    std::cerr << "bench_fusion: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
