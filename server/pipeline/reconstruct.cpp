#include "server/pipeline/reconstruct.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include "mesh/check.hpp"
#include "mesh/io.hpp"
#include "mesh/repair.hpp"
#include "server/pipeline/fusion.hpp"

namespace fusion::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

}  // namespace

nlohmann::json intrinsics_json(const proto::Intrinsics& k) {
  return {{"width", k.width}, {"height", k.height}, {"fx", k.fx},
          {"fy", k.fy},       {"cx", k.cx},         {"cy", k.cy}};
}

gpu::VolumeConfig volume_config(const ReconstructOptions& o, const proto::Pose& T) {
  gpu::VolumeConfig c;
  auto n = static_cast<std::uint32_t>(std::ceil(o.volume_size_m.value_or(3.0f) / o.voxel_size_m));
  c.resolution = {n, n, n};
  c.voxel_size_m = o.voxel_size_m;
  c.truncation_m = o.truncation_m > 0 ? o.truncation_m : 4 * o.voxel_size_m;
  c.max_depth_m = o.max_depth_m;
  if (o.volume_origin_m) {
    c.origin_m = *o.volume_origin_m;
  } else {
    // Centre = camera centre + (0.4 m + half the side) along the first camera's optical axis.
    const double ahead = 0.4 + 0.5 * n * o.voxel_size_m;
    for (int a = 0; a < 3; ++a)
      c.origin_m[a] =
          static_cast<float>(T[a * 4 + 3] + T[a * 4 + 2] * ahead - 0.5 * n * o.voxel_size_m);
  }
  return c;
}

void render_previews(const gpu::ModelMaps& maps, const proto::Pose& T, ingest::Image8& shaded,
                     ingest::Image8& color) {
  const auto& k = maps.intrinsics;
  auto vertices = maps.vertices.download<std::array<float, 4>>();
  auto normals = maps.normals.download<std::array<float, 4>>();
  auto colors = maps.colors.download<std::uint32_t>();
  shaded = {k.width, k.height, 3,
            std::vector<std::uint8_t>(std::size_t(k.width) * k.height * 3, 0)};
  color = shaded;
  const double eye[3] = {T[3], T[7], T[11]};
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    if (vertices[i][3] == 0 || normals[i][3] == 0) continue;
    double l[3], len = 0;
    for (int a = 0; a < 3; ++a) l[a] = eye[a] - vertices[i][a], len += l[a] * l[a];
    len = std::sqrt(len);
    double lambert = 0;
    for (int a = 0; a < 3; ++a) lambert += normals[i][a] * l[a] / len;
    // Ambient plus diffuse, as the thesis's grey renderings.
    auto g =
        static_cast<std::uint8_t>(std::clamp(40.0 + 215.0 * std::max(0.0, lambert), 0.0, 255.0));
    for (int c = 0; c < 3; ++c) shaded.pixels[3 * i + c] = g;
    std::uint32_t rgba = colors[i];
    if (rgba >> 24) {
      for (int c = 0; c < 3; ++c) color.pixels[3 * i + c] = std::uint8_t(rgba >> (8 * c));
    } else {
      for (int c = 0; c < 3; ++c) color.pixels[3 * i + c] = g;
    }
  }
}

ReconstructResult reconstruct(const std::shared_ptr<gpu::Context>& ctx,
                              const ingest::FrameSource& source, const ReconstructOptions& options,
                              const Progress& progress) {
  validate(options);
  FusedFrames run;
  run.started = Clock::now();
  run.name = source.name();
  if (source.size() == 0) throw std::invalid_argument(source.name() + ": the dataset has no frames");
  Fusion fusion(ctx, source.intrinsics(), options);
  fuse_frames(fusion, source, run, progress);
  run.warnings = source.warnings();
  return conclude(ctx, fusion, run);
}

void fuse_frames(Fusion& fusion, const ingest::FrameSource& source, FusedFrames& run,
                 const Progress& progress) {
  const std::size_t limit = fusion.options().max_frames;
  std::size_t n = source.size();
  if (limit) n = std::min(n, limit > run.total ? limit - run.total : 0);
  for (std::size_t i = 0; i < n; ++i) {
    auto t0 = Clock::now();
    proto::Frame f = source.frame(i);
    run.decode_ms += ms_since(t0);
    if (f.T_world_camera) run.truth.push_back({f.timestamp, *f.T_world_camera});
    fusion.add_frame(f);
    ++run.total;
    if (progress) progress(i + 1, n);
  }
}

ReconstructResult conclude(const std::shared_ptr<gpu::Context>& ctx, Fusion& fusion,
                           const FusedFrames& run) {
  if (!fusion.has_model())
    throw std::invalid_argument(run.name +
                                ": no frame has a pose; --poses given needs them (TUM "
                                "groundtruth.txt or 7-Scenes frame-*.pose.txt)");
  const proto::Intrinsics& k = fusion.intrinsics();
  const bool icp = fusion.options().poses == ReconstructOptions::Poses::Icp;
  ReconstructResult result;
  result.trajectory = fusion.trajectory();

  auto t2 = Clock::now();
  fusion.preview(fusion.last_pose(), result.preview_normals, result.preview_color);
  const double raycast_gpu_ms = gpu::ms_of(fusion.volume()->timings(), "raycast");
  double raycast_wall_ms = ms_since(t2);

  auto t3 = Clock::now();
  result.mesh = fusion.mesh();
  double mc_wall_ms = ms_since(t3);
  nlohmann::json mc_gpu = nlohmann::json::object();
  for (const auto& t : fusion.volume()->extract_timings())
    mc_gpu[t.label] = mc_gpu.value(t.label, 0.0) + t.ms;

  // Skipped cubes (unobserved corners) can leave two sheets touching at one vertex; the mesh
  // goes through mesh/ and comes out manifold, with what was changed in the statistics.
  mesh::CheckReport raw_check = mesh::check(result.mesh);
  mesh::RepairReport repair;
  if (!result.mesh.faces.empty() && !raw_check.clean())
    result.mesh = mesh::repair(result.mesh, &repair, {.outward = false});
  mesh::CheckReport check = repair.changed() ? mesh::check(result.mesh) : raw_check;
  result.warnings = run.warnings;
  if (fusion.frames_skipped())
    result.warnings.push_back(std::to_string(fusion.frames_skipped()) +
                              " frames without a pose skipped");
  if (fusion.frames_lost())
    result.warnings.push_back(std::to_string(fusion.frames_lost()) +
                              " frames lost by tracking, not fused");
  nlohmann::json ate = nullptr;
  if (icp && run.truth.size() >= 3 && result.trajectory.size() >= 3) {
    AteResult a = absolute_trajectory_error(result.trajectory, run.truth);
    ate = {{"rmse_m", a.rmse_m},
           {"mean_m", a.mean_m},
           {"median_m", a.median_m},
           {"max_m", a.max_m},
           {"matched", a.matched}};
  }
  nlohmann::json fs = fusion.stats();
  nlohmann::json ms = fs["ms"];
  ms.update({{"decode", run.decode_ms},
             {"raycast_gpu", raycast_gpu_ms},
             {"raycast_and_previews_wall", raycast_wall_ms},
             {"marching_cubes_gpu", mc_gpu},
             {"marching_cubes_wall", mc_wall_ms},
             {"total_wall", ms_since(run.started)}});
  fs["frames"]["total"] = run.total;
  result.stats = {{"dataset", run.name},
                  {"device", ctx->info().name},
                  {"poses", icp ? "icp" : "given"},
                  {"frames", fs["frames"]},
                  {"tracking", {{"lost_frames", fs["lost_frames"]}, {"ate_vs_ground_truth", ate}}},
                  {"image", intrinsics_json(k)},
                  {"volume", fs["volume"]},
                  {"ms", ms},
                  {"mesh",
                   {{"vertices", result.mesh.vertex_count()},
                    {"faces", result.mesh.face_count()},
                    {"colors", result.mesh.has_colors()},
                    {"marching_cubes_check", mesh::to_json(raw_check)},
                    {"repair", mesh::to_json(repair)},
                    {"check", mesh::to_json(check)}}},
                  {"warnings", result.warnings}};
  return result;
}

void write_outputs(const ReconstructResult& r, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  mesh::write_mesh(r.mesh, dir / "mesh.ply");
  ingest::write_png(dir / "preview-normals.png", r.preview_normals);
  ingest::write_png(dir / "preview-color.png", r.preview_color);
  write_trajectory(dir / "trajectory.txt", r.trajectory);
  std::filesystem::path tmp = dir / "stats.json.tmp";
  {
    std::ofstream out(tmp);
    out << r.stats.dump(2) << "\n";
    if (!out) throw std::runtime_error((dir / "stats.json").string() + ": write failed");
  }
  std::filesystem::rename(tmp, dir / "stats.json");
}

}  // namespace fusion::pipeline
