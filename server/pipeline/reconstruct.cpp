#include "server/pipeline/reconstruct.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include "mesh/check.hpp"
#include "mesh/io.hpp"
#include "mesh/repair.hpp"

namespace fusion::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

void validate(const ReconstructOptions& o) {
  auto bad = [](const std::string& m) { throw std::invalid_argument(m); };
  if (!(o.voxel_size_m >= 0.0005f && o.voxel_size_m <= 0.5f))
    bad("--voxel-size must be between 0.0005 and 0.5 m");
  if (!(o.volume_size_m > o.voxel_size_m * 4) || !std::isfinite(o.volume_size_m))
    bad("--volume-size must span at least four voxels");
  if (o.volume_size_m / o.voxel_size_m > 1024)
    bad("--volume-size / --voxel-size gives more than 1024 voxels per axis");
  if (o.truncation_m < 0 || (o.truncation_m > 0 && o.truncation_m < 2 * o.voxel_size_m))
    bad("--truncation must be at least two voxels");
  if (!(o.min_depth_m >= 0) || !(o.max_depth_m > o.min_depth_m))
    bad("need 0 <= min depth < max depth");
}

}  // namespace

nlohmann::json intrinsics_json(const proto::Intrinsics& k) {
  return {{"width", k.width}, {"height", k.height}, {"fx", k.fx},
          {"fy", k.fy},       {"cx", k.cx},         {"cy", k.cy}};
}

gpu::VolumeConfig volume_config(const ReconstructOptions& o, const proto::Pose& T) {
  gpu::VolumeConfig c;
  auto n = static_cast<std::uint32_t>(std::ceil(o.volume_size_m / o.voxel_size_m));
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
  const auto t_start = Clock::now();
  const std::size_t total =
      options.max_frames ? std::min(options.max_frames, source.size()) : source.size();
  if (total == 0) throw std::invalid_argument(source.name() + ": the dataset has no frames");
  const proto::Intrinsics& k = source.intrinsics();

  const bool icp = options.poses == ReconstructOptions::Poses::Icp;
  gpu::PreprocessOptions pre_options;
  pre_options.min_depth_m = options.min_depth_m;
  pre_options.max_depth_m = options.max_depth_m;
  if (!icp) {
    pre_options.levels = 1;  // given poses: integration uses the raw metric depth only
    pre_options.filter = false;
  }
  gpu::DepthPreprocessor pre(ctx, k, pre_options);
  std::optional<gpu::Tracker> tracker;
  if (icp) tracker.emplace(ctx, k, options.tracker);

  std::optional<gpu::TsdfVolume> volume;
  ReconstructResult result;
  double decode_ms = 0, preprocess_gpu_ms = 0, integrate_gpu_ms = 0, icp_gpu_ms = 0,
         track_raycast_gpu_ms = 0, track_wall_ms = 0, frame_wall_ms = 0;
  std::uint64_t integrated_voxels = 0;
  std::size_t integrated = 0, skipped = 0, lost = 0;
  nlohmann::json lost_frames = nlohmann::json::array();
  std::vector<StampedPose> truth;
  proto::Pose last_pose{};
  const proto::Pose identity = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  for (std::size_t i = 0; i < total; ++i) {
    auto t0 = Clock::now();
    proto::Frame f = source.frame(i);
    decode_ms += ms_since(t0);
    if (f.T_world_camera) truth.push_back({f.timestamp, *f.T_world_camera});
    if (!icp && !f.T_world_camera) {
      ++skipped;
      if (progress) progress(i + 1, total);
      continue;
    }
    auto t1 = Clock::now();
    pre.run(f.depth, f.depth_scale);
    for (const auto& t : pre.stage_timings()) preprocess_gpu_ms += t.ms;
    proto::Pose pose = icp ? identity : *f.T_world_camera;
    if (icp && volume) {
      auto tt = Clock::now();
      gpu::TrackResult r = tracker->track(pre, *volume, last_pose, last_pose);
      track_wall_ms += ms_since(tt);
      icp_gpu_ms += tracker->icp_ms();
      track_raycast_gpu_ms += tracker->raycast_ms();
      if (!r.tracked) {
        ++lost;
        if (lost_frames.size() < 50)
          lost_frames.push_back({{"frame", i}, {"status", r.status}, {"inliers", r.inliers}});
        frame_wall_ms += ms_since(t1);
        if (progress) progress(i + 1, total);
        continue;  // keep the last good pose; the next frame tries to re-acquire from it
      }
      pose = r.T_world_camera;
    }
    if (!volume) volume.emplace(ctx, volume_config(options, pose));
    volume->integrate(pre.raw_depth_m(), f.color, k, pose);
    integrate_gpu_ms += volume->timings().empty() ? 0 : volume->timings()[0].ms;
    integrated_voxels += volume->last_integrated_voxels();
    frame_wall_ms += ms_since(t1);
    last_pose = pose;
    result.trajectory.push_back({f.timestamp, pose});
    ++integrated;
    if (progress) progress(i + 1, total);
  }
  if (!volume)
    throw std::invalid_argument(source.name() +
                                ": no frame has a pose; --poses given needs them (TUM "
                                "groundtruth.txt or 7-Scenes frame-*.pose.txt)");

  auto t2 = Clock::now();
  gpu::ModelMaps maps(ctx, k);
  volume->raycast(last_pose, maps, options.min_depth_m, options.max_depth_m + 1.0f);
  double raycast_gpu_ms = volume->timings().empty() ? 0 : volume->timings()[0].ms;
  render_previews(maps, last_pose, result.preview_normals, result.preview_color);
  double raycast_wall_ms = ms_since(t2);

  auto t3 = Clock::now();
  result.mesh = volume->extract_mesh();
  double mc_wall_ms = ms_since(t3);
  nlohmann::json mc_gpu = nlohmann::json::object();
  for (const auto& t : volume->extract_timings())
    mc_gpu[t.label] = mc_gpu.value(t.label, 0.0) + t.ms;

  // Skipped cubes (unobserved corners) can leave two sheets touching at one vertex; the mesh
  // goes through mesh/ and comes out manifold, with what was changed in the statistics.
  mesh::CheckReport raw_check = mesh::check(result.mesh);
  mesh::RepairReport repair;
  if (!result.mesh.faces.empty() && !raw_check.clean())
    result.mesh = mesh::repair(result.mesh, &repair, {.outward = false});
  mesh::CheckReport check = repair.changed() ? mesh::check(result.mesh) : raw_check;
  result.warnings = source.warnings();
  if (skipped)
    result.warnings.push_back(std::to_string(skipped) + " frames without a pose skipped");
  if (lost) result.warnings.push_back(std::to_string(lost) + " frames lost by tracking, not fused");
  nlohmann::json ate = nullptr;
  if (icp && truth.size() >= 3 && result.trajectory.size() >= 3) {
    AteResult a = absolute_trajectory_error(result.trajectory, truth);
    ate = {{"rmse_m", a.rmse_m},
           {"mean_m", a.mean_m},
           {"median_m", a.median_m},
           {"max_m", a.max_m},
           {"matched", a.matched}};
  }
  const gpu::VolumeConfig& vc = volume->config();
  result.stats = {{"dataset", source.name()},
                  {"device", ctx->info().name},
                  {"poses", icp ? "icp" : "given"},
                  {"frames",
                   {{"total", total},
                    {"integrated", integrated},
                    {"skipped_no_pose", skipped},
                    {"lost", lost}}},
                  {"tracking", {{"lost_frames", lost_frames}, {"ate_vs_ground_truth", ate}}},
                  {"image", intrinsics_json(k)},
                  {"volume",
                   {{"resolution", vc.resolution},
                    {"voxel_size_m", vc.voxel_size_m},
                    {"truncation_m", vc.truncation_m},
                    {"origin_m", vc.origin_m},
                    {"voxels", volume->voxel_count()},
                    {"memory_bytes", volume->memory_bytes()},
                    {"integrated_voxels", integrated_voxels}}},
                  {"ms",
                   {{"decode", decode_ms},
                    {"preprocess_gpu", preprocess_gpu_ms},
                    {"integrate_gpu", integrate_gpu_ms},
                    {"icp_gpu", icp_gpu_ms},
                    {"tracking_raycast_gpu", track_raycast_gpu_ms},
                    {"tracking_wall", track_wall_ms},
                    {"frames_wall", frame_wall_ms},
                    {"raycast_gpu", raycast_gpu_ms},
                    {"raycast_and_previews_wall", raycast_wall_ms},
                    {"marching_cubes_gpu", mc_gpu},
                    {"marching_cubes_wall", mc_wall_ms},
                    {"total_wall", ms_since(t_start)}}},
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
