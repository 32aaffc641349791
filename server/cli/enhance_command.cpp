#include "server/cli/enhance_command.hpp"

#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include "mesh/io.hpp"
#include "server/cli/args.hpp"
#include "server/pipeline/enhance.hpp"

namespace fusion::cli {
namespace {

const std::string kUsage =
    std::string(
        "usage: fusion enhance INPUT -o OUTPUT [options]\n"
        "Enhances a mesh as the thesis does, in its order: butterfly subdivision, quadric surface\n"
        "fitting (per vertex, on the GPU), HSI histogram equalization of the vertex colours.\n"
        "Formats from the extensions (PLY, OFF, OBJ, STL, GLB).\n") +
    kEnhanceOptionsHelp +
    "  --plots DIR          write the intensity histograms before and after as SVG\n"
    "  --ascii              ascii PLY or STL output\n"
    "  --json               print the statistics as JSON instead of text\n";

}  // namespace

const char* const kEnhanceOptionsHelp =
    "  --subdivide N        butterfly subdivision iterations (default 0; each gives 4x faces)\n"
    "  --omega W            butterfly tension in [0, 1/8] (default 0.0625; 0 = midpoints)\n"
    "  --smooth MODE        none (default), isotropic or anisotropic (keeps sharp edges):\n"
    "                       quadric fitting with optimum (inscribed-circle) projection\n"
    "  --iterations N       fitting steps at most (default 10)\n"
    "  --fix-boundary       keep an open mesh's boundary vertices where they are (by default\n"
    "                       they move along their normal onto their fitted surface)\n"
    "  --fit-device D       auto (default: the GPU, the CPU without a Vulkan device), gpu, cpu\n"
    "  --equalize MODE      none (default), global (the thesis), or adaptive (contrast-limited,\n"
    "                       over surface regions: for scans lit unevenly)\n"
    "  --weight count|area  histogram weight per vertex (default count, as the thesis; area\n"
    "                       for unevenly tessellated meshes)\n"
    "  --regions N          adaptive: surface regions (default 32)\n"
    "  --clip-limit C       adaptive: clip at C times the mean bin height (default 4; larger\n"
    "                       evens out strong lighting more, >= 256 does not clip)\n"
    "  --strict             refuse a mesh that is not clean instead of repairing it first\n";

bool parse_enhance_option(const std::string& a, const std::function<std::string()>& value,
                          pipeline::EnhanceOptions& o) {
  if (a == "--subdivide")
    o.subdivide = parse_int(a, value());
  else if (a == "--omega")
    o.omega = parse_double(a, value());
  else if (a == "--smooth")
    o.smooth = pipeline::parse_smooth(value());
  else if (a == "--iterations")
    o.smooth_iterations = parse_int(a, value());
  else if (a == "--fit-device")
    o.fit_backend = pipeline::parse_fit_backend(value());
  else if (a == "--equalize")
    o.equalize = pipeline::parse_equalize(value());
  else if (a == "--weight") {
    std::string w = value();
    if (w == "count")
      o.weight = mesh::HistogramWeight::Count;
    else if (w == "area")
      o.weight = mesh::HistogramWeight::Area;
    else
      throw std::invalid_argument("--weight must be count or area, not '" + w + "'");
  } else if (a == "--regions")
    o.regions = parse_int(a, value());
  else if (a == "--clip-limit")
    o.clip_limit = parse_double(a, value());
  else if (a == "--strict")
    o.strict = true;
  else if (a == "--fix-boundary")
    o.fix_boundary = true;
  else
    return false;
  return true;
}

namespace {

void print_summary(const char* when, const nlohmann::json& s) {
  std::cout << when << ": " << s["vertices"].get<std::size_t>() << " vertices, "
            << s["faces"].get<std::size_t>() << " faces";
  if (s.contains("manifold"))
    std::cout << (s["manifold"].get<bool>() ? ", manifold" : ", NOT manifold")
              << (s["closed"].get<bool>() ? ", closed" : ", open") << ", smallest angle "
              << s["angles"]["min_deg"].get<double>() << " deg";
  std::cout << "\n";
  if (s.contains("intensity") && s["intensity"].value("count", 0) > 0) {
    const auto& i = s["intensity"];
    std::printf(
        "  intensity: mean %.3f, std %.3f, p5 %.3f, median %.3f, p95 %.3f, %d of 256 "
        "bins used\n",
        i["mean"].get<double>(), i["std"].get<double>(), i["p5"].get<double>(),
        i["median"].get<double>(), i["p95"].get<double>(), i["bins_used"].get<int>());
  }
}

void write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  if (!out) throw std::runtime_error(path.string() + ": cannot write");
}

}  // namespace

int run_enhance(int argc, char** argv) {
  std::string input, output, plots;
  pipeline::EnhanceOptions o;
  bool ascii = false, json = false;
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
      output = value();
    else if (parse_enhance_option(a, value, o))
      continue;
    else if (a == "--plots")
      plots = value();
    else if (a == "--ascii")
      ascii = true;
    else if (a == "--json")
      json = true;
    else if (!a.empty() && a[0] == '-')
      throw std::invalid_argument("unknown option '" + a + "'\n" + kUsage);
    else if (input.empty())
      input = a;
    else
      throw std::invalid_argument("unexpected argument '" + a + "'\n" + kUsage);
  }
  if (input.empty() || output.empty()) {
    std::cerr << kUsage;
    return 2;
  }
  if (!mesh::format_from_extension(output))
    throw std::invalid_argument(output +
                                ": unknown output extension (use .ply, .off, .obj, .stl or .glb)");
  pipeline::validate(o);  // before reading a large file

  mesh::ReadResult r = mesh::read_mesh(input);
  for (const auto& w : r.warnings) std::cerr << "warning: " << input << ": " << w << "\n";
  mesh::Arrays m = std::move(r.mesh);
  pipeline::EnhanceResult result = pipeline::enhance(m, o);
  mesh::WriteOptions wo;
  wo.ascii = ascii;
  mesh::write_mesh(m, output, wo);

  if (!plots.empty()) {
    if (!result.has_histograms)
      throw std::invalid_argument("--plots: " + input + " has no vertex colours to plot");
    std::filesystem::create_directories(plots);
    const std::filesystem::path dir(plots);
    write_text(
        dir / "intensity-before.svg",
        pipeline::histogram_svg("Intensity before: " + input, result.histogram_before, "before"));
    write_text(
        dir / "intensity-after.svg",
        pipeline::histogram_svg("Intensity after: " + output, result.histogram_after, "after"));
    write_text(dir / "intensity.svg",
               pipeline::histogram_svg("Intensity before and after", result.histogram_before,
                                       "before", &result.histogram_after, "after"));
    result.stats["plots"] = {(dir / "intensity-before.svg").string(),
                             (dir / "intensity-after.svg").string(),
                             (dir / "intensity.svg").string()};
  }
  if (json) {
    std::cout << result.stats.dump(2) << "\n";
    return 0;
  }
  print_summary("before", result.stats["before"]);
  for (const auto& line : result.log) std::cout << line << "\n";
  if (result.log.empty()) std::cout << "no enhancement asked for: the mesh is written as read\n";
  print_summary("after", result.stats["after"]);
  std::cout << "wrote " << output << "\n";
  if (!plots.empty()) std::cout << "wrote intensity histograms to " << plots << "/\n";
  return 0;
}

}  // namespace fusion::cli
