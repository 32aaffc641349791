#include "server/cli/reconstruct_command.hpp"

#include <unistd.h>

#include <charconv>
#include <cstdio>
#include <iostream>
#include <map>
#include <string>

#include "gpu/vk/context.hpp"
#include "server/cli/args.hpp"
#include "server/cli/enhance_command.hpp"
#include "server/ingest/open_dataset.hpp"
#include "server/pipeline/reconstruct.hpp"

namespace fusion::cli {
namespace {

const std::string kUsage =
    std::string(
        "usage: fusion reconstruct DATASET -o OUTDIR [options]\n"
        "Fuses a TUM RGB-D or 7-Scenes folder, or a Kinect capture (FILE.kcap), into a coloured\n"
        "mesh. Writes OUTDIR/mesh.ply,\n"
        "preview-normals.png, preview-color.png, trajectory.txt and stats.json.\n"
        "  --poses icp|given       track with ICP (default; the first camera is the origin) or "
        "fuse\n"
        "                          at the dataset's poses (groundtruth.txt, frame-*.pose.txt)\n"
        "  --voxel-size M          voxel edge in metres (default 0.01)\n"
        "  --volume hashed|dense   block-hashed volume, unbounded, memory following the\n"
        "                          surface (default), or one dense grid\n"
        "  --volume-size M         side of a cube: optional bounds of the hashed volume (voxels\n"
        "                          outside are not fused), the dense grid's size (default 3)\n"
        "  --volume-origin X,Y,Z   world position of its minimum corner (default: in front of\n"
        "                          the first camera)\n"
        "  --max-gpu-memory-mb N   device memory for the hashed volume (default: half the\n"
        "                          device's); past it, far blocks are swapped to host memory\n"
        "  --max-host-memory-mb N  host memory for swapped blocks (default 4096); the job\n"
        "                          fails, naming the budget, only when both are full\n"
        "  --truncation M          TSDF truncation in metres (default 4 voxels)\n"
        "  --min-depth M, --max-depth M   depth range used (default 0.2, 4)\n"
        "  --max-frames N          use the first N frames only\n"
        "  --intrinsics FX,FY,CX,CY   override the camera (TUM default 525,525,319.5,239.5)\n"
        "  --device NAME|INDEX     Vulkan device (as FUSION_VK_DEVICE)\n"
        "Enhancement of the mesh before it is written (as `fusion enhance`; stats.json reports "
        "it):\n"
        "  --enhance            the thesis's chain: --subdivide 1 --smooth isotropic --equalize\n"
        "                       global (the options below change single stages)\n") +
    kEnhanceOptionsHelp;

std::uint64_t parse_megabytes(const std::string& flag, const std::string& text) {
  std::uint64_t n = 0;
  auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), n);
  if (ec != std::errc() || p != text.data() + text.size() || n > (1ull << 22))
    throw std::invalid_argument(flag + ": '" + text + "' is not a whole number of MiB (0..4194304)");
  return n;
}

// A progress bar on a terminal, a line per tenth of the frames otherwise.
class ProgressReport {
 public:
  ProgressReport() : tty_(::isatty(STDERR_FILENO)) {}
  void operator()(std::size_t done, std::size_t total) {
    if (tty_) {
      const int width = 40;
      int filled = static_cast<int>(width * done / total);
      std::fprintf(stderr, "\r[%s%s] %zu/%zu frames", std::string(filled, '#').c_str(),
                   std::string(width - filled, '.').c_str(), done, total);
      if (done == total) std::fprintf(stderr, "\n");
    } else {
      std::size_t tenth = std::max<std::size_t>(1, total / 10);
      if (done % tenth == 0 || done == total)
        std::fprintf(stderr, "reconstruct: frame %zu/%zu\n", done, total);
    }
  }

 private:
  bool tty_;
};

}  // namespace

int run_ate(int argc, char** argv) {
  if (argc != 4 || std::string(argv[2]) == "--help") {
    std::cerr << "usage: fusion ate ESTIMATE GROUND_TRUTH\n"
                 "Absolute trajectory error of two TUM-format trajectories (rigid alignment,\n"
                 "timestamps matched within 20 ms), as JSON.\n";
    return argc == 3 ? 0 : 2;
  }
  auto a = pipeline::absolute_trajectory_error(pipeline::read_trajectory(argv[2]),
                                               pipeline::read_trajectory(argv[3]));
  nlohmann::json j = {{"rmse_m", a.rmse_m}, {"mean_m", a.mean_m},   {"median_m", a.median_m},
                      {"max_m", a.max_m},   {"matched", a.matched}, {"estimated", a.estimated}};
  std::cout << j.dump(2) << "\n";
  return 0;
}

int run_reconstruct(int argc, char** argv) {
  std::string dataset, outdir, poses = "icp";
  pipeline::ReconstructOptions options;
  ingest::DatasetOptions dataset_options;
  gpu::ContextOptions ctx_options;
  // Enhancement flags apply over the defaults or over --enhance's chain, in any order.
  std::vector<std::pair<std::string, std::string>> enhance_flags;
  bool enhance_chain = false;
  for (int i = 2; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    }
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value\n" + kUsage);
      return argv[++i];
    };
    if (a == "-o" || a == "--output")
      outdir = value();
    else if (a == "--poses")
      poses = value();
    else if (a == "--voxel-size")
      options.voxel_size_m = parse_float(a, value());
    else if (a == "--volume-size")
      options.volume_size_m = parse_float(a, value());
    else if (a == "--volume-origin")
      options.volume_origin_m = parse_vec3(a, value());
    else if (a == "--volume") {
      std::string v = value();
      if (v == "hashed")
        options.volume = pipeline::ReconstructOptions::VolumeKind::Hashed;
      else if (v == "dense")
        options.volume = pipeline::ReconstructOptions::VolumeKind::Dense;
      else
        throw std::invalid_argument("--volume: '" + v + "' is not hashed or dense");
    } else if (a == "--max-gpu-memory-mb")
      options.max_gpu_memory_mb = parse_megabytes(a, value());
    else if (a == "--max-host-memory-mb")
      options.max_host_memory_mb = parse_megabytes(a, value());
    else if (a == "--truncation")
      options.truncation_m = parse_float(a, value());
    else if (a == "--min-depth")
      options.min_depth_m = parse_float(a, value());
    else if (a == "--max-depth")
      options.max_depth_m = parse_float(a, value());
    else if (a == "--max-frames") {
      std::string text = value();
      std::uint64_t n = 0;
      auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), n);
      if (ec != std::errc() || p != text.data() + text.size() || n == 0)
        throw std::invalid_argument("--max-frames: '" + text + "' is not a positive integer");
      options.max_frames = dataset_options.max_frames = static_cast<std::size_t>(n);
    } else if (a == "--intrinsics")
      dataset_options.intrinsics = ingest::parse_intrinsics(value());
    else if (a == "--device")
      ctx_options.device = value();
    else if (a == "--enhance")
      enhance_chain = true;
    else if (std::string v; [&] {
               pipeline::EnhanceOptions probe;  // checks the value now; applied after the loop
               return parse_enhance_option(
                   a, [&] { return v = value(); }, probe);
             }())
      enhance_flags.emplace_back(a, v);
    else if (!a.empty() && a[0] == '-')
      throw std::invalid_argument("unknown option '" + a + "'\n" + kUsage);
    else if (dataset.empty())
      dataset = a;
    else
      throw std::invalid_argument("unexpected argument '" + a + "'\n" + kUsage);
  }
  if (dataset.empty() || outdir.empty()) {
    std::cerr << kUsage;
    return 2;
  }
  if (poses == "icp")
    options.poses = pipeline::ReconstructOptions::Poses::Icp;
  else if (poses == "given")
    options.poses = pipeline::ReconstructOptions::Poses::Given;
  else
    throw std::invalid_argument("--poses must be 'icp' or 'given', not '" + poses + "'");

  pipeline::EnhanceOptions enhance =
      enhance_chain ? pipeline::thesis_chain() : pipeline::EnhanceOptions{};
  for (const auto& [flag, text] : enhance_flags) {
    std::string v = text;
    parse_enhance_option(
        flag, [&] { return v; }, enhance);
  }
  pipeline::validate(enhance);  // before hours of fusion

  auto source = ingest::open_dataset(dataset, dataset_options);
  auto ctx = gpu::Context::create(ctx_options);
  std::cerr << "reconstruct: " << source->name() << ", " << source->size() << " frames "
            << source->intrinsics().width << "x" << source->intrinsics().height << " on "
            << ctx->info().name << "\n";
  ProgressReport progress;
  pipeline::ReconstructResult r = pipeline::reconstruct(ctx, *source, options, std::ref(progress));
  if (pipeline::any_stage(enhance)) {
    enhance.context = ctx;
    pipeline::EnhanceResult e = pipeline::enhance(r.mesh, enhance);
    for (const auto& line : e.log) std::cerr << "reconstruct: " << line << "\n";
    r.stats["enhance"] = e.stats;
  }
  pipeline::write_outputs(r, outdir);
  for (const auto& w : r.warnings) std::cerr << "warning: " << w << "\n";
  const auto& ate = r.stats["tracking"]["ate_vs_ground_truth"];
  if (!ate.is_null())
    std::cerr << "reconstruct: ATE against the dataset's ground truth "
              << ate["rmse_m"].get<double>() * 100 << " cm RMSE over " << ate["matched"]
              << " frames, " << r.stats["frames"]["lost"] << " frames lost\n";
  const auto& check = r.stats["mesh"]["check"];
  std::cerr << "reconstruct: wrote " << outdir << "/mesh.ply (" << r.mesh.vertex_count()
            << " vertices, " << r.mesh.face_count() << " faces, "
            << (check["manifold"].get<bool>() ? "manifold" : "NOT manifold") << ") in "
            << r.stats["ms"]["total_wall"].get<double>() / 1000 << " s\n";
  return 0;
}

}  // namespace fusion::cli
