#include "server/cli/mesh_commands.hpp"

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mesh/check.hpp"
#include "mesh/io.hpp"
#include "mesh/metrics.hpp"
#include "mesh/repair.hpp"

namespace fusion::cli {
namespace {

struct Args {
  std::vector<std::string> positional;
  std::vector<std::string> flags;
  bool help = false;
  bool has(const char* f) const { return std::find(flags.begin(), flags.end(), f) != flags.end(); }
};

Args parse(int argc, char** argv, int first, const std::vector<std::string>& known,
           const char* usage) {
  Args a;
  for (int i = first; i < argc; ++i) {
    std::string s = argv[i];
    if (s == "-h" || s == "--help") {
      std::cout << usage;
      a.help = true;
      return a;
    }
    if (s.rfind("--", 0) == 0) {
      if (std::find(known.begin(), known.end(), s) == known.end())
        throw std::invalid_argument("unknown option '" + s + "'\n" + usage);
      a.flags.push_back(s);
    } else {
      a.positional.push_back(s);
    }
  }
  return a;
}

nlohmann::json bounding_box(const mesh::Arrays& m) {
  std::array<float, 3> lo, hi;
  lo.fill(std::numeric_limits<float>::max());
  hi.fill(std::numeric_limits<float>::lowest());
  for (const auto& p : m.positions)
    for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], p[k]), hi[k] = std::max(hi[k], p[k]);
  return {{"min", lo}, {"max", hi}, {"size", {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]}}};
}

void print_warnings(const std::string& name, const std::vector<std::string>& warnings) {
  for (const auto& w : warnings) std::cerr << "warning: " << name << ": " << w << "\n";
}

const char* kMeshInfoUsage =
    "usage: fusion mesh-info IN [--json]\n"
    "Counts, bounding box, manifoldness and orientation checks, colour presence and triangle\n"
    "angle statistics of a PLY, OFF, OBJ or STL mesh.\n";

const char* kConvertUsage =
    "usage: fusion convert IN OUT [--repair] [--strict] [--ascii]\n"
    "Converts between PLY, OFF/COFF, OBJ, STL and GLB (formats from the extensions).\n"
    "  --repair  weld, drop degenerate and duplicate faces, split non-manifold edges and\n"
    "            vertices, orient consistently, then write the repaired mesh\n"
    "  --strict  refuse a mesh that is not clean instead of converting it with a warning\n"
    "  --ascii   ascii PLY or STL instead of binary\n";

}  // namespace

int run_mesh_info(int argc, char** argv) {
  Args a = parse(argc, argv, 2, {"--json"}, kMeshInfoUsage);
  if (a.help) return 0;
  if (a.positional.size() != 1) {
    std::cerr << kMeshInfoUsage;
    return 2;
  }
  mesh::ReadResult r = mesh::read_mesh(a.positional[0]);
  const mesh::Arrays& m = r.mesh;
  mesh::CheckReport report = mesh::check(m);
  nlohmann::json j = {{"file", a.positional[0]},        {"format", mesh::format_name(r.format)},
                      {"vertices", m.vertex_count()},   {"faces", m.face_count()},
                      {"point_cloud", m.faces.empty()}, {"colors", m.has_colors()},
                      {"normals", m.has_normals()},     {"bounding_box", bounding_box(m)},
                      {"check", mesh::to_json(report)}, {"warnings", r.warnings}};
  if (!m.faces.empty()) {
    mesh::AngleStats s = mesh::angle_stats(m);
    j["angles"] = {{"min_deg", s.min_deg},
                   {"max_deg", s.max_deg},
                   {"mean_min_deg", s.mean_min_deg},
                   {"p5_min_deg", s.p5_min_deg},
                   {"min_angle_histogram_5deg", s.min_angle_histogram},
                   {"degenerate", s.degenerate}};
  }
  if (a.has("--json")) {
    std::cout << j.dump(2) << "\n";
    return 0;
  }
  std::printf("%s: %s, %zu vertices, %zu faces%s%s%s\n", a.positional[0].c_str(),
              mesh::format_name(r.format), m.vertex_count(), m.face_count(),
              m.faces.empty() ? " (point cloud)" : "", m.has_colors() ? ", colours" : "",
              m.has_normals() ? ", normals" : "");
  const auto& bb = j["bounding_box"];
  std::printf("bounding box: [%g %g %g] .. [%g %g %g]\n", bb["min"][0].get<double>(),
              bb["min"][1].get<double>(), bb["min"][2].get<double>(), bb["max"][0].get<double>(),
              bb["max"][1].get<double>(), bb["max"][2].get<double>());
  if (!m.faces.empty()) {
    std::printf("topology: %zu edges, %zu boundary edges, %zu components; %s, %s, %s\n",
                report.edges, report.boundary_edges, report.components,
                report.manifold() ? "manifold" : "NOT manifold",
                report.oriented() ? "consistently oriented" : "NOT consistently oriented",
                report.closed() ? "closed" : "open");
    const auto& an = j["angles"];
    std::printf(
        "angles: min %.2f deg, max %.2f deg, mean of per-triangle minimum %.2f deg, "
        "5th percentile of minimum %.2f deg\n",
        an["min_deg"].get<double>(), an["max_deg"].get<double>(), an["mean_min_deg"].get<double>(),
        an["p5_min_deg"].get<double>());
  }
  for (const auto& p : report.problems()) std::printf("problem: %s\n", p.c_str());
  print_warnings(a.positional[0], r.warnings);
  return 0;
}

int run_convert(int argc, char** argv) {
  Args a = parse(argc, argv, 2, {"--repair", "--strict", "--ascii"}, kConvertUsage);
  if (a.help) return 0;
  if (a.positional.size() != 2) {
    std::cerr << kConvertUsage;
    return 2;
  }
  const std::string& in = a.positional[0];
  const std::string& out = a.positional[1];
  if (!mesh::format_from_extension(out))
    throw std::invalid_argument(out +
                                ": unknown output extension (use .ply, .off, .obj, .stl or .glb)");
  mesh::ReadResult r = mesh::read_mesh(in);
  print_warnings(in, r.warnings);
  mesh::Arrays m = std::move(r.mesh);
  mesh::CheckReport report = mesh::check(m);
  if (a.has("--repair")) {
    if (m.faces.empty()) throw std::invalid_argument(in + ": a point cloud has nothing to repair");
    mesh::RepairReport rep;
    const std::size_t faces_read = m.faces.size();
    m = mesh::repair(m, &rep);
    for (const auto& c : rep.changes()) std::cerr << "repair: " << c << "\n";
    if (!rep.changed()) std::cerr << "repair: nothing to change\n";
    // Every face degenerate or duplicate: an empty file would look like a successful repair.
    if (m.faces.empty())
      throw std::invalid_argument(
          in + ": --repair left no faces (all " + std::to_string(faces_read) +
          " were degenerate, duplicates or unfixable); " + out + " not written");
  } else if (!report.clean() && !m.faces.empty()) {
    if (a.has("--strict")) {
      std::string msg = in + " is not clean (--strict):";
      for (const auto& p : report.problems()) msg += "\n  " + p;
      throw std::invalid_argument(msg);
    }
    for (const auto& p : report.problems())
      std::cerr << "warning: " << in << ": " << p << " (use --repair to fix)\n";
  }
  mesh::WriteOptions o;
  o.ascii = a.has("--ascii");
  mesh::write_mesh(m, out, o);
  std::cerr << "wrote " << out << ": " << m.vertex_count() << " vertices, " << m.face_count()
            << " faces\n";
  return 0;
}

}  // namespace fusion::cli
