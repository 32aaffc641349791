#pragma once
// The enhancement chain of a scan (the thesis's order): butterfly subdivision -> surface fitting
// -> HSI histogram equalization of the vertex colours. Each stage is optional; the chain reports
// what each did, how long it took, and the mesh before and after, as JSON for the CLI, the
// server's job records and stats.json.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "gpu/vk/context.hpp"
#include "mesh/arrays.hpp"
#include "mesh/equalize.hpp"
#include "mesh/fit.hpp"

namespace fusion::pipeline {

struct EnhanceOptions {
  int subdivide = 0;        // butterfly iterations (each gives 4x the faces)
  double omega = 1.0 / 16;  // butterfly tension; 0 = midpoint subdivision
  enum class Smooth { None, Isotropic, Anisotropic } smooth = Smooth::None;
  int smooth_iterations = 10;  // Jacobi steps at most (fewer once the moves are below tolerance)
  bool fix_boundary = false;   // pin boundary vertices (mesh::FitOptions::fix_boundary)
  // Where the per-vertex fitting runs: the GPU (through `context`, or a context created for the
  // job), the CPU oracle, or the GPU when a Vulkan device can be opened and the CPU otherwise.
  enum class FitBackend { Auto, Gpu, Cpu } fit_backend = FitBackend::Auto;
  std::shared_ptr<gpu::Context> context;  // optional: the job's device
  enum class Equalize { None, Global, Adaptive } equalize = Equalize::None;
  mesh::HistogramWeight weight = mesh::HistogramWeight::Count;  // of the equalization histograms
  int regions = 32;                                             // adaptive only
  double clip_limit = 4.0;                                      // adaptive only
  // Stages that need a manifold (subdivision) repair a mesh that is not clean, reporting what
  // changed; with `strict` such a mesh is refused instead.
  bool strict = false;
};

/// Parses "none" | "global" | "adaptive"; std::invalid_argument naming the choices otherwise.
EnhanceOptions::Equalize parse_equalize(const std::string& name);
/// Parses "none" | "isotropic" | "anisotropic".
EnhanceOptions::Smooth parse_smooth(const std::string& name);
/// Parses "auto" | "gpu" | "cpu".
EnhanceOptions::FitBackend parse_fit_backend(const std::string& name);
/// The thesis's whole chain: one butterfly level, isotropic fitting, global equalization.
EnhanceOptions thesis_chain();
/// Whether the options ask for any stage at all.
bool any_stage(const EnhanceOptions& options);

/// Checks ranges (subdivision iterations, omega, regions, clip limit) before any work is done;
/// std::invalid_argument naming the option otherwise.
void validate(const EnhanceOptions& options);

/// Count, mean, spread and percentiles of an intensity histogram (I = (R+G+B)/3, 256 bins).
nlohmann::json histogram_summary(const std::array<std::uint64_t, 256>& histogram);

struct EnhanceResult {
  nlohmann::json stats;  // {"before": {...}, "stages": [...], "after": {...}}
  // Intensity histograms of the input and the result (empty `has_histograms` without colours).
  bool has_histograms = false;
  std::array<std::uint64_t, 256> histogram_before{}, histogram_after{};
  std::vector<std::string> log;  // one human-readable line per stage
};

/// Runs the chain on `mesh` in place. Throws std::invalid_argument on bad options, a mesh a stage
/// cannot take (equalization without colours, a strict non-manifold mesh) or bad data.
EnhanceResult enhance(mesh::Arrays& mesh, const EnhanceOptions& options);

/// An SVG bar chart of one or two intensity histograms (the second drawn over the first), with
/// the cumulative distribution of each as a line: what --plots writes.
std::string histogram_svg(const std::string& title, const std::array<std::uint64_t, 256>& first,
                          const std::string& first_label,
                          const std::array<std::uint64_t, 256>* second = nullptr,
                          const std::string& second_label = "");

}  // namespace fusion::pipeline
