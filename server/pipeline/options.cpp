// The options of a reconstruction and of the enhancement chain: names parsed and ranges checked,
// kept apart from the stages themselves so that the request parsers (server/daemon/spec.cpp) and
// their fuzz targets (tests/fuzz) link without the GPU.

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include "server/pipeline/enhance.hpp"
#include "server/pipeline/option_ranges.hpp"
#include "server/pipeline/reconstruct.hpp"

namespace fusion::pipeline {

EnhanceOptions::Equalize parse_equalize(const std::string& name) {
  if (name == "none") return EnhanceOptions::Equalize::None;
  if (name == "global") return EnhanceOptions::Equalize::Global;
  if (name == "adaptive") return EnhanceOptions::Equalize::Adaptive;
  throw std::invalid_argument("--equalize must be none, global or adaptive, not '" + name + "'");
}

EnhanceOptions::Smooth parse_smooth(const std::string& name) {
  if (name == "none") return EnhanceOptions::Smooth::None;
  if (name == "isotropic") return EnhanceOptions::Smooth::Isotropic;
  if (name == "anisotropic") return EnhanceOptions::Smooth::Anisotropic;
  throw std::invalid_argument("--smooth must be none, isotropic or anisotropic, not '" + name +
                              "'");
}

EnhanceOptions::FitBackend parse_fit_backend(const std::string& name) {
  if (name == "auto") return EnhanceOptions::FitBackend::Auto;
  if (name == "gpu") return EnhanceOptions::FitBackend::Gpu;
  if (name == "cpu") return EnhanceOptions::FitBackend::Cpu;
  throw std::invalid_argument("--fit-device must be auto, gpu or cpu, not '" + name + "'");
}

EnhanceOptions thesis_chain() {
  EnhanceOptions o;
  o.subdivide = 1;
  o.smooth = EnhanceOptions::Smooth::Isotropic;
  o.equalize = EnhanceOptions::Equalize::Global;
  return o;
}

bool any_stage(const EnhanceOptions& o) {
  return o.subdivide > 0 || o.smooth != EnhanceOptions::Smooth::None ||
         o.equalize != EnhanceOptions::Equalize::None;
}

void validate(const EnhanceOptions& o) {
  if (o.subdivide < 0 || o.subdivide > 8)
    throw std::invalid_argument("subdivide: " + std::to_string(o.subdivide) +
                                " iterations (use 0..8; each multiplies the faces by 4)");
  if (!std::isfinite(o.omega) || !in_range(ranges::kOmega, o.omega))
    throw std::invalid_argument("omega: " + std::to_string(o.omega) +
                                " is outside [0, 1/8] (1/16 is the classic butterfly)");
  if (o.smooth != EnhanceOptions::Smooth::None &&
      !in_range(ranges::kIterations, o.smooth_iterations))
    throw std::invalid_argument("iterations: " + std::to_string(o.smooth_iterations) +
                                " is outside 1.." +
                                std::to_string(static_cast<int>(ranges::kIterations.max)));
  if (o.equalize == EnhanceOptions::Equalize::Adaptive) {
    if (o.regions < 1 || o.regions > mesh::kMaxEqualizeRegions)
      throw std::invalid_argument("regions: " + std::to_string(o.regions) + " is outside 1.." +
                                  std::to_string(mesh::kMaxEqualizeRegions));
    if (!std::isfinite(o.clip_limit) || o.clip_limit <= 1)
      throw std::invalid_argument("clip limit: " + std::to_string(o.clip_limit) +
                                  " must be a number above 1");
  }
}

namespace {

std::string metres(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g m", v);
  return b;
}

}  // namespace

void validate(const ReconstructOptions& o) {
  validate(o, Naming::Flags);
}

void validate(const ReconstructOptions& o, Naming naming) {
  using namespace ranges;
  auto name = [naming](const OptionRange& r) { return name_of(r, naming); };
  auto bad = [](const std::string& m) { throw std::invalid_argument(m); };
  if (!in_range(kVoxelSize, o.voxel_size_m))
    bad(name(kVoxelSize) + ": must be between 0.0005 and 0.5 m, not " + metres(o.voxel_size_m));
  const bool dense = o.volume == ReconstructOptions::VolumeKind::Dense;
  const float side = o.volume_size_m.value_or(3.0f);
  if (o.volume_size_m || dense) {
    if (!(side > o.voxel_size_m * 4) || !std::isfinite(side))
      bad(name(kVolumeSize) + ": " + metres(side) + " does not span four voxels of " +
          name(kVoxelSize) + " (" + metres(o.voxel_size_m) + ")");
    if (dense && side / o.voxel_size_m > 1024)
      bad(name(kVolumeSize) + ": " + metres(side) + " / " + name(kVoxelSize) + " " +
          metres(o.voxel_size_m) +
          " gives more than 1024 voxels per axis (the dense volume's limit; the hashed volume "
          "has none)");
  }
  if (o.volume_origin_m)
    for (float v : *o.volume_origin_m)
      if (!std::isfinite(v)) bad(name(kVolumeOrigin) + ": must be finite");
  if (o.truncation_m < 0 || (o.truncation_m > 0 && o.truncation_m < 2 * o.voxel_size_m))
    bad(name(kTruncation) + ": " + metres(o.truncation_m) +
        " must be 0 (four voxels) or at least two voxels of " + name(kVoxelSize) + " (" +
        metres(2.0 * o.voxel_size_m) + ")");
  if (!(o.min_depth_m >= 0) || !(o.max_depth_m > o.min_depth_m))
    bad(name(kMaxDepth) + ": " + metres(o.max_depth_m) + " must be above " + name(kMinDepth) +
        " (" + metres(o.min_depth_m) + "), which must be at least 0");
  if (!in_range(kMaxGpuMemory, double(o.max_gpu_memory_mb)))
    bad(name(kMaxGpuMemory) + ": must be 1..1048576 (0: half the device's memory)");
  if (!in_range(kMaxHostMemory, double(o.max_host_memory_mb)))
    bad(name(kMaxHostMemory) + ": must be at most 4194304");
  if (std::string why = budget_problem(o.max_gpu_memory_mb, o.max_host_memory_mb, naming);
      !why.empty())
    bad(why);
}

std::string budget_problem(std::uint64_t gpu_mb, std::uint64_t host_mb) {
  return budget_problem(gpu_mb, host_mb, Naming::Flags);
}

std::string budget_problem(std::uint64_t gpu_mb, std::uint64_t host_mb, Naming naming) {
  if (gpu_mb == 0) return {};  // half the device's memory: checked when the volume is made
  // 64 blocks of 4 KiB plus 64 bytes of table each, and 64 bytes of table per host block.
  const std::uint64_t need = 64 * (4096 + 64) + (host_mb << 20) / 64;
  if ((gpu_mb << 20) >= need) return {};
  const std::string gpu = name_of(ranges::kMaxGpuMemory, naming);
  const std::string host = name_of(ranges::kMaxHostMemory, naming);
  return gpu + ": " + std::to_string(gpu_mb) + " MiB cannot hold the hash table for " + host +
         " (" + std::to_string(host_mb) + " MiB of swapped blocks; it needs at least " +
         std::to_string((need + (1 << 20) - 1) >> 20) + " MiB): raise " + gpu + " or lower " +
         host;
}

}  // namespace fusion::pipeline
