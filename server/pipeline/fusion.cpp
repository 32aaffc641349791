#include "server/pipeline/fusion.hpp"

#include <chrono>
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "gpu/fusion/hashed_volume.hpp"
#include "gpu/fusion/tsdf_volume.hpp"

namespace fusion::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

gpu::PreprocessOptions preprocess_options(const ReconstructOptions& o) {
  gpu::PreprocessOptions p;
  p.min_depth_m = o.min_depth_m;
  p.max_depth_m = o.max_depth_m;
  if (o.poses == ReconstructOptions::Poses::Given) {
    p.levels = 1;  // given poses: integration uses the raw metric depth only
    p.filter = false;
  }
  return p;
}

constexpr proto::Pose kIdentity = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};

}  // namespace

std::unique_ptr<gpu::Volume> make_volume(const std::shared_ptr<gpu::Context>& ctx,
                                         const ReconstructOptions& o, const proto::Pose& first) {
  if (o.volume == ReconstructOptions::VolumeKind::Dense)
    return std::make_unique<gpu::TsdfVolume>(ctx, volume_config(o, first));
  gpu::HashedVolumeConfig c;
  c.voxel_size_m = o.voxel_size_m;
  c.truncation_m = o.truncation_m > 0 ? o.truncation_m : 4 * o.voxel_size_m;
  c.max_depth_m = o.max_depth_m;
  c.max_device_bytes = o.max_gpu_memory_mb << 20;
  c.max_host_bytes = o.max_host_memory_mb << 20;
  if (o.volume_size_m || o.volume_origin_m) {
    // The same cube a dense grid would take, as bounds.
    gpu::VolumeConfig box = volume_config(o, first);
    std::array<float, 3> lo = box.origin_m, hi{};
    for (int a = 0; a < 3; ++a) hi[a] = lo[a] + box.resolution[a] * box.voxel_size_m;
    c.bounds_min_m = lo;
    c.bounds_max_m = hi;
  }
  return std::make_unique<gpu::HashedVolume>(ctx, c);
}

Fusion::Fusion(std::shared_ptr<gpu::Context> ctx, const proto::Intrinsics& k,
               const ReconstructOptions& options)
    : ctx_(std::move(ctx)),
      intrinsics_(k),
      options_((validate(options), options)),
      icp_(options.poses == ReconstructOptions::Poses::Icp),
      pre_(ctx_, k, preprocess_options(options)) {
  if (icp_) tracker_.emplace(ctx_, k, options_.tracker);
}

FrameResult Fusion::add_frame(const proto::Frame& f) {
  ++frames_;
  FrameResult r;
  if (!icp_ && !f.T_world_camera) {
    ++skipped_;
    r.status = "no pose";
    return r;
  }
  const auto t1 = Clock::now();
  pre_.run(f.depth, f.depth_scale);
  for (const auto& t : pre_.stage_timings()) preprocess_gpu_ms_ += t.ms;
  proto::Pose pose = icp_ ? kIdentity : *f.T_world_camera;
  if (icp_ && volume_) {
    const auto tt = Clock::now();
    gpu::TrackResult t = tracker_->track(pre_, *volume_, last_pose_, last_pose_);
    track_wall_ms_ += ms_since(tt);
    icp_gpu_ms_ += tracker_->icp_ms();
    track_raycast_gpu_ms_ += tracker_->raycast_ms();
    r.inliers = t.inliers;
    r.inlier_fraction = t.inlier_fraction;
    if (!t.tracked) {
      ++lost_;
      if (lost_frames_.size() < 50)
        lost_frames_.push_back(
            {{"frame", frames_ - 1}, {"status", t.status}, {"inliers", t.inliers}});
      frame_wall_ms_ += ms_since(t1);
      r.status = t.status;
      r.T_world_camera = last_pose_;
      return r;  // keep the last good pose; the next frame tries to re-acquire from it
    }
    pose = t.T_world_camera;
  }
  if (!volume_) volume_ = make_volume(ctx_, options_, pose);
  volume_->integrate(pre_.raw_depth_m(), f.color, intrinsics_, pose);
  const auto& timings = volume_->timings();
  integrate_gpu_ms_ += gpu::ms_of(timings, "integrate");
  for (const auto& t : timings)
    if (t.label != "integrate") allocate_gpu_ms_ += t.ms;
  integrated_voxels_ += volume_->last_integrated_voxels();
  frame_wall_ms_ += ms_since(t1);
  last_pose_ = pose;
  trajectory_.push_back({f.timestamp, pose});
  ++fused_;
  r.fused = true;
  r.status = "fused";
  r.T_world_camera = pose;
  return r;
}

proto::MeshArrays Fusion::mesh() {
  return volume_ ? volume_->extract_mesh() : proto::MeshArrays{};
}

bool Fusion::preview(const proto::Pose& pose, ingest::Image8& shaded, ingest::Image8& color,
                     int downscale) {
  if (!volume_) return false;
  if (downscale < 1) throw std::invalid_argument("preview: downscale must be at least 1");
  if (!preview_maps_ || preview_downscale_ != downscale) {
    // The same camera at 1/downscale of the resolution: pixel centres map onto pixel centres.
    proto::Intrinsics k = intrinsics_;
    const auto d = static_cast<std::uint32_t>(downscale);
    k.width = std::max(1u, k.width / d);
    k.height = std::max(1u, k.height / d);
    k.fx /= float(d);
    k.fy /= float(d);
    k.cx = (k.cx + 0.5f) / float(d) - 0.5f;
    k.cy = (k.cy + 0.5f) / float(d) - 0.5f;
    preview_maps_.reset();
    preview_maps_.emplace(ctx_, k);
    preview_downscale_ = downscale;
  }
  volume_->raycast(pose, *preview_maps_, options_.min_depth_m, options_.max_depth_m + 1.0f);
  render_previews(*preview_maps_, pose, shaded, color);
  return true;
}

nlohmann::json Fusion::stats() const {
  nlohmann::json volume = nullptr;
  if (volume_) {
    gpu::VolumeStats s = volume_->stats();
    volume = {{"kind", s.kind},
              {"voxel_size_m", volume_->voxel_size_m()},
              {"truncation_m", volume_->truncation_m()},
              {"voxels", s.voxels},
              {"memory_bytes", s.device_bytes},
              {"peak_device_bytes", s.peak_device_bytes},
              {"integrated_voxels", integrated_voxels_}};
    if (s.kind == "hashed")
      volume.update({{"blocks_allocated", s.blocks_allocated},
                     {"blocks_resident", s.blocks_resident},
                     {"blocks_swapped", s.blocks_swapped},
                     {"swap_outs", s.swap_outs},
                     {"swap_ins", s.swap_ins},
                     {"host_bytes", s.host_bytes},
                     {"peak_host_bytes", s.peak_host_bytes},
                     {"hash_table_entries", s.table_entries},
                     {"hash_table_rebuilds", s.table_rebuilds}});
    if (const auto* dense = dynamic_cast<const gpu::TsdfVolume*>(volume_.get()))
      volume.update({{"resolution", dense->config().resolution},
                     {"origin_m", dense->config().origin_m}});
  }
  return {{"frames",
           {{"total", frames_}, {"integrated", fused_}, {"skipped_no_pose", skipped_},
            {"lost", lost_}}},
          {"lost_frames", lost_frames_},
          {"volume", volume},
          {"ms",
           {{"preprocess_gpu", preprocess_gpu_ms_},
            {"allocate_gpu", allocate_gpu_ms_},
            {"integrate_gpu", integrate_gpu_ms_},
            {"icp_gpu", icp_gpu_ms_},
            {"tracking_raycast_gpu", track_raycast_gpu_ms_},
            {"tracking_wall", track_wall_ms_},
            {"frames_wall", frame_wall_ms_}}}};
}

}  // namespace fusion::pipeline
