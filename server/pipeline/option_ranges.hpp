#pragma once
// The ranges of every numeric option a client or a user can give, defined once: the request
// specs (server/daemon/spec.cpp), the pipeline's own checks (options.cpp), the CLI's messages and
// `fusion options` (which prints them) all use these, and a test checks proto/openapi.yaml
// against that print-out (tests/cli/openapi_ranges.py).

#include <array>
#include <cstdint>
#include <string>

namespace fusion::pipeline {

struct OptionRange {
  const char* field;  // the request's JSON name ("voxel_size_m")
  const char* flag;   // the CLI's flag ("--voxel-size"); "" when it has none
  double min, max;
  bool min_exclusive = false;  // (min, max] rather than [min, max]
  bool integer = false;
};

namespace ranges {
// Scan requests: the camera.
inline constexpr OptionRange kWidth{"width", "", 8, 4096, false, true};
inline constexpr OptionRange kHeight{"height", "", 8, 4096, false, true};
inline constexpr OptionRange kFx{"fx", "", 0, 1e5, true};
inline constexpr OptionRange kFy{"fy", "", 0, 1e5, true};
inline constexpr OptionRange kCx{"cx", "", -1e5, 1e5};
inline constexpr OptionRange kCy{"cy", "", -1e5, 1e5};
inline constexpr OptionRange kDepthScale{"depth_scale", "", 0, 1e6, true};
// Reconstruction.
inline constexpr OptionRange kVoxelSize{"voxel_size_m", "--voxel-size", 0.0005, 0.5};
inline constexpr OptionRange kVolumeSize{"volume_size_m", "--volume-size", 0.01, 100};
inline constexpr OptionRange kTruncation{"truncation_m", "--truncation", 0, 2};
inline constexpr OptionRange kMinDepth{"min_depth_m", "--min-depth", 0, 20};
inline constexpr OptionRange kMaxDepth{"max_depth_m", "--max-depth", 0, 20, true};
inline constexpr OptionRange kMaxGpuMemory{"max_gpu_memory_mb", "--max-gpu-memory-mb", 0,
                                           1 << 20, false, true};
inline constexpr OptionRange kMaxHostMemory{"max_host_memory_mb", "--max-host-memory-mb", 0,
                                            1 << 22, false, true};
// Each of the three coordinates (not a single number: not in kAll, nor in `fusion options`).
inline constexpr OptionRange kVolumeOrigin{"volume_origin_m", "--volume-origin", -1e4, 1e4};
// Enhancement (the service's caps; the CLI allows more subdivision of local files).
inline constexpr OptionRange kSubdivide{"subdivide", "--subdivide", 0, 3, false, true};
inline constexpr OptionRange kOmega{"omega", "--omega", 0, 0.125};
inline constexpr OptionRange kIterations{"iterations", "--iterations", 1, 1000, false, true};

inline constexpr std::array kAll = {kWidth,      kHeight,    kFx,           kFy,
                                    kCx,         kCy,        kDepthScale,   kVoxelSize,
                                    kVolumeSize, kTruncation, kMinDepth,    kMaxDepth,
                                    kMaxGpuMemory, kMaxHostMemory, kSubdivide, kOmega,
                                    kIterations};
}  // namespace ranges

/// Who a message about a reconstruction option is for: the CLI's user (its flags) or an API
/// client (the request's JSON fields, under "options").
enum class Naming { Flags, Fields };

/// The option's name for that reader: "--truncation" or "options.truncation_m".
inline std::string name_of(const OptionRange& r, Naming naming) {
  return naming == Naming::Fields ? std::string("options.") + r.field : std::string(r.flag);
}

struct ReconstructOptions;
/// The single-option and cross-option checks of a reconstruction (voxel size against volume
/// size and truncation, min against max depth, the GPU budget against the host budget):
/// std::invalid_argument whose message starts with the name of the option at fault and names
/// the others it is checked against, as `naming` spells them. validate(options) in
/// reconstruct.hpp is validate(options, Naming::Flags).
void validate(const ReconstructOptions& options, Naming naming);
/// budget_problem() of reconstruct.hpp, naming the options as `naming` spells them.
std::string budget_problem(std::uint64_t max_gpu_memory_mb, std::uint64_t max_host_memory_mb,
                           Naming naming);

/// Whether `v` lies in the range.
inline bool in_range(const OptionRange& r, double v) {
  return v <= r.max && (r.min_exclusive ? v > r.min : v >= r.min);
}

}  // namespace fusion::pipeline
