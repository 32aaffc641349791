// tests/bench/reconstruct: the whole ICP reconstruction job (tracking + fusion + meshing) on a
// TUM or 7-Scenes folder (default ../shared/data/tum_fr1_xyz_37 with fr1 intrinsics): ATE
// against the ground truth, frames/s, ms per stage, peak memory; and Open3D 0.16's RGB-D odometry
// (hybrid term) + ScalableTSDFVolume on the same frames at the same voxel size, as ratios.
//
//   bench/bench_reconstruct [--dataset DIR] [--intrinsics FX,FY,CX,CY] [--voxel-size M]
//                           [--volume-size M] [--volume hashed|dense] [--poses-given] [--frames N]
//                           [--no-peer]
// (--poses-given: fusiond fuses at the ground-truth poses; Open3D still runs its odometry.
//  --no-peer: fusiond only, for profiling its stages; no ratio is printed.)
// Prints JSON lines.

#include <sys/resource.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include <nlohmann/json.hpp>

#include "server/ingest/image.hpp"
#include "server/ingest/open_dataset.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "server/pipeline/trajectory.hpp"
#include "tests/bench/bench_util.hpp"

using namespace fusion;

int main(int argc, char** argv) {
  std::filesystem::path dataset =
      std::filesystem::path(FUSION_BENCH_DIR) / "../../../shared/data/tum_fr1_xyz_37";
  std::string intrinsics = "517.3,516.5,318.6,255.3";  // TUM fr1
  pipeline::ReconstructOptions o;
  o.voxel_size_m = 0.02f;
  ingest::DatasetOptions dopt;
  bool peer_run = true;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    if (a == "--dataset")
      dataset = next();
    else if (a == "--intrinsics")
      intrinsics = next();
    else if (a == "--voxel-size")
      o.voxel_size_m = std::stof(next());
    else if (a == "--volume-size")
      o.volume_size_m = std::stof(next());
    else if (a == "--frames")
      dopt.max_frames = std::stoul(next());
    else if (a == "--volume" && next() == "dense")
      o.volume = pipeline::ReconstructOptions::VolumeKind::Dense;
    else if (a == "--poses-given")
      o.poses = pipeline::ReconstructOptions::Poses::Given;
    else if (a == "--no-peer")
      peer_run = false;
    else {
      std::cerr << "usage: bench_reconstruct [--dataset DIR] [--intrinsics FX,FY,CX,CY] "
                   "[--voxel-size M] [--volume-size M] [--volume hashed|dense] [--poses-given] "
                   "[--frames N] [--no-peer]\n";
      return 2;
    }
  }
  try {
    if (!std::filesystem::exists(dataset)) {
      std::cout << nlohmann::json{{"bench", "reconstruct"},
                                  {"skipped", "no dataset at " + dataset.string()}}
                       .dump()
                << "\n";
      return 0;
    }
    if (!intrinsics.empty()) dopt.intrinsics = ingest::parse_intrinsics(intrinsics);
    auto source = ingest::open_dataset(dataset, dopt);
    const proto::Intrinsics& k = source->intrinsics();

    // fusiond: the whole job, context creation included.
    auto t0 = bench::Clock::now();
    auto ctx = gpu::Context::create();
    pipeline::ReconstructResult r = pipeline::reconstruct(ctx, *source, o);
    const double ours_s = bench::ms_since(t0) / 1000;
    rusage ru{};
    getrusage(RUSAGE_SELF, &ru);

    // The same frames and ground truth for Open3D.
    auto tmp = std::filesystem::temp_directory_path() / "fusion-bench-reconstruct";
    std::filesystem::create_directories(tmp);
    std::vector<pipeline::StampedPose> truth;
    nlohmann::json frames = nlohmann::json::array();
    for (std::size_t i = 0; i < source->size(); ++i) {
      proto::Frame f = source->frame(i);
      if (f.T_world_camera) truth.push_back({f.timestamp, *f.T_world_camera});
      if (!peer_run) continue;
      auto d = tmp / ("depth-" + std::to_string(i) + ".png");
      auto c = tmp / ("color-" + std::to_string(i) + ".png");
      ingest::write_png16(d, {k.width, k.height, f.depth});
      if (f.color.empty()) f.color.assign(std::size_t(k.width) * k.height * 3, 128);
      ingest::write_png(c, {k.width, k.height, 3, f.color});
      frames.push_back({{"depth", d.string()}, {"color", c.string()}, {"t", f.timestamp}});
    }
    const gpu::VolumeConfig vc = pipeline::volume_config(o, r.trajectory.front().T_world_camera);
    nlohmann::json manifest = {{"intrinsics", pipeline::intrinsics_json(k)},
                               {"depth_scale", source->frame(0).depth_scale},
                               {"max_depth_m", o.max_depth_m},
                               {"voxel_size_m", vc.voxel_size_m},
                               {"truncation_m", vc.truncation_m},
                               {"frames", frames}};
    std::ofstream(tmp / "manifest.json") << manifest.dump();
    nlohmann::json peer;
    if (peer_run)
      peer = nlohmann::json::parse(
          bench::run_command("/usr/bin/python3 " + std::string(FUSION_BENCH_DIR) +
                             "/reconstruct_open3d.py " + (tmp / "manifest.json").string() + " " +
                             (tmp / "open3d-trajectory.txt").string() + " 2>/dev/null"),
          nullptr, false);

    nlohmann::json j = {{"bench", "reconstruct"},
                        {"dataset", source->name()},
                        {"device", ctx->info().name},
                        {"frames", source->size()},
                        {"voxel_size_m", o.voxel_size_m},
                        {"volume_size_m", o.volume_size_m ? nlohmann::json(*o.volume_size_m)
                                                          : nlohmann::json(nullptr)},
                        {"poses", r.stats["poses"]},
                        {"volume", r.stats["volume"]},
                        {"fusiond_total_s", ours_s},
                        {"fusiond_frames_per_s", source->size() / ours_s},
                        {"fusiond_lost", r.stats["frames"]["lost"]},
                        {"fusiond_ms", r.stats["ms"]},
                        {"peak_rss_mib", ru.ru_maxrss / 1024.0}};
    if (truth.size() >= 3)
      j["fusiond_ate_rmse_m"] = pipeline::absolute_trajectory_error(r.trajectory, truth).rmse_m;
    if (peer.is_object() && peer.contains("total_s")) {
      j["open3d_version"] = peer["version"];
      j["open3d_total_s"] = peer["total_s"];
      j["open3d_odometry_s"] = peer["odometry_s"];
      j["open3d_lost"] = peer["lost"];
      j["open3d_over_fusiond_time"] = peer["total_s"].get<double>() / ours_s;
      if (truth.size() >= 3) {
        double ate = pipeline::absolute_trajectory_error(
                         pipeline::read_trajectory(tmp / "open3d-trajectory.txt"), truth)
                         .rmse_m;
        j["open3d_ate_rmse_m"] = ate;
      }
    } else if (peer_run) {
      j["open3d"] = peer.is_object() && peer.contains("error")
                        ? peer["error"]
                        : nlohmann::json("Open3D run failed");
    }
    std::cout << j.dump() << "\n";
    if (peer.is_object() && peer.contains("total_s")) std::filesystem::remove_all(tmp);
  } catch (const std::exception& e) {
    std::cerr << "bench_reconstruct: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
