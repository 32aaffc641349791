#include "server/pipeline/enhance.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "gpu/vk/error.hpp"
#include "mesh/check.hpp"
#include "mesh/fit_gpu.hpp"
#include "mesh/metrics.hpp"
#include "mesh/repair.hpp"
#include "mesh/subdivide.hpp"

namespace fusion::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

nlohmann::json mesh_summary(const mesh::Arrays& m) {
  nlohmann::json j = {
      {"vertices", m.vertex_count()}, {"faces", m.face_count()}, {"colors", m.has_colors()}};
  if (!m.faces.empty()) {
    mesh::CheckReport c = mesh::check(m);
    j["manifold"] = c.manifold();
    j["closed"] = c.closed();
    j["boundary_edges"] = c.boundary_edges;
    mesh::AngleStats a = mesh::angle_stats(m);
    j["angles"] = {{"min_deg", a.min_deg}, {"mean_min_deg", a.mean_min_deg}};
  }
  if (m.has_colors()) j["intensity"] = histogram_summary(mesh::intensity_histogram(m));
  return j;
}

std::string xml_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '&')
      out += "&amp;";
    else if (c == '<')
      out += "&lt;";
    else if (c == '>')
      out += "&gt;";
    else if (c == '"')
      out += "&quot;";
    else
      out += c;
  }
  return out;
}

// Repairs a mesh a stage needs clean (keeping its orientation: a scan's faces look at the observed
// free space), or refuses it with `strict`.
void make_clean(mesh::Arrays& m, bool strict, const char* stage_name, nlohmann::json& stage,
                std::vector<std::string>& log) {
  mesh::CheckReport c = mesh::check(m);
  if (c.clean()) return;
  if (strict) {
    std::string msg = std::string(stage_name) + " needs a clean manifold mesh (strict):";
    for (const auto& p : c.problems()) msg += "\n  " + p;
    throw std::invalid_argument(msg);
  }
  mesh::RepairReport rep;
  mesh::RepairOptions ro;
  ro.outward = false;
  m = mesh::repair(m, &rep, ro);
  stage["repair"] = mesh::to_json(rep);
  for (const auto& line : rep.changes()) log.push_back("repair: " + line);
}

}  // namespace

nlohmann::json histogram_summary(const std::array<std::uint64_t, 256>& h) {
  std::uint64_t n = 0;
  double sum = 0, sum2 = 0;
  int lo = -1, hi = -1, used = 0;
  for (int b = 0; b < 256; ++b) {
    if (h[b] == 0) continue;
    n += h[b];
    sum += double(h[b]) * b;
    sum2 += double(h[b]) * b * b;
    if (lo < 0) lo = b;
    hi = b;
    ++used;
  }
  if (n == 0) return {{"count", 0}};
  const double mean = sum / double(n);
  const double var = std::max(0.0, sum2 / double(n) - mean * mean);
  auto percentile = [&](double q) {
    const double target = q * double(n);
    std::uint64_t acc = 0;
    for (int b = 0; b < 256; ++b) {
      acc += h[b];
      if (double(acc) >= target) return b / 255.0;
    }
    return 1.0;
  };
  return {{"count", n},
          {"mean", mean / 255},
          {"std", std::sqrt(var) / 255},
          {"min", lo / 255.0},
          {"p5", percentile(0.05)},
          {"median", percentile(0.5)},
          {"p95", percentile(0.95)},
          {"max", hi / 255.0},
          {"bins_used", used}};
}

EnhanceResult enhance(mesh::Arrays& m, const EnhanceOptions& o) {
  validate(o);
  const bool equalize = o.equalize != EnhanceOptions::Equalize::None;
  if (equalize && !m.has_colors())
    throw std::invalid_argument("equalize: the mesh has no vertex colours");
  if (o.subdivide > 0 && m.faces.empty())
    throw std::invalid_argument("subdivide: a point cloud has no faces to subdivide");
  if (o.smooth != EnhanceOptions::Smooth::None && m.faces.empty())
    throw std::invalid_argument("smooth: a point cloud has no surface to fit");

  EnhanceResult r;
  r.stats["before"] = mesh_summary(m);
  r.stats["stages"] = nlohmann::json::array();
  if (m.has_colors()) {
    r.has_histograms = true;
    r.histogram_before = mesh::intensity_histogram(m);
  }

  if (o.subdivide > 0) {
    auto t0 = Clock::now();
    nlohmann::json stage = {
        {"stage", "subdivide"}, {"iterations", o.subdivide}, {"omega", o.omega}};
    make_clean(m, o.strict, "subdivide", stage, r.log);
    mesh::SubdivisionOptions so;
    so.iterations = o.subdivide;
    so.omega = o.omega;
    mesh::SubdivisionReport rep;
    m = mesh::butterfly_subdivide(m, so, &rep);
    stage["vertices_before"] = rep.vertices_before;
    stage["faces_before"] = rep.faces_before;
    stage["vertices_after"] = rep.vertices_after;
    stage["faces_after"] = rep.faces_after;
    stage["extraordinary_vertices"] = rep.extraordinary_vertices;
    stage["boundary_edges"] = rep.boundary_edges;
    stage["ms"] = ms_since(t0);
    char line[200];
    std::snprintf(line, sizeof line,
                  "subdivide: %d butterfly iteration%s (omega %g): %zu -> %zu vertices, %zu -> "
                  "%zu faces in %.0f ms",
                  o.subdivide, o.subdivide == 1 ? "" : "s", o.omega, rep.vertices_before,
                  rep.vertices_after, rep.faces_before, rep.faces_after, stage["ms"].get<double>());
    r.log.push_back(line);
    r.stats["stages"].push_back(stage);
  }

  if (o.smooth != EnhanceOptions::Smooth::None) {
    auto t0 = Clock::now();
    const bool aniso = o.smooth == EnhanceOptions::Smooth::Anisotropic;
    nlohmann::json stage = {{"stage", "smooth"},
                            {"mode", aniso ? "anisotropic" : "isotropic"},
                            {"max_iterations", o.smooth_iterations},
                            {"fix_boundary", o.fix_boundary}};
    make_clean(m, o.strict, "smooth", stage, r.log);
    mesh::FitOptions fo;
    fo.mode = aniso ? mesh::FitMode::Anisotropic : mesh::FitMode::Isotropic;
    fo.iterations = o.smooth_iterations;
    fo.fix_boundary = o.fix_boundary;
    std::shared_ptr<gpu::Context> ctx = o.context;
    std::string device = "cpu";
    if (o.fit_backend != EnhanceOptions::FitBackend::Cpu && !ctx) {
      try {
        ctx = gpu::Context::create();
      } catch (const gpu::Error& e) {
        if (o.fit_backend == EnhanceOptions::FitBackend::Gpu) throw;
        r.log.push_back(std::string("smooth: no Vulkan device (") + e.what() +
                        "): fitting on the CPU");
      }
    }
    mesh::FitReport rep;
    if (o.fit_backend != EnhanceOptions::FitBackend::Cpu && ctx) {
      gpu::SurfaceFitter fitter(ctx);
      rep = mesh::smooth_gpu(m, fo, fitter);
      device = ctx->info().name;
    } else {
      rep = mesh::smooth_cpu(m, fo);
    }
    stage["device"] = device;
    stage["iterations"] = rep.iterations;
    stage["last_max_move_edges"] = rep.last_max_move;
    stage["noise_estimate_edges"] = rep.noise_estimate;
    const char* stop = rep.stop == mesh::FitReport::Stop::Noise       ? "noise"
                       : rep.stop == mesh::FitReport::Stop::Tolerance ? "tolerance"
                                                                      : "iterations";
    stage["stop"] = stop;
    stage["plane_fallbacks"] = rep.plane_fallbacks;
    stage["tangled"] = rep.tangled;
    stage["crease_vertices"] = rep.crease_vertices;
    stage["corner_vertices"] = rep.corner_vertices;
    stage["boundary_vertices"] = rep.boundary_vertices;
    stage["fixed_vertices"] = rep.fixed_vertices;
    stage["ms"] = ms_since(t0);
    char line[320];
    std::snprintf(line, sizeof line,
                  "smooth: %s quadric fitting on %s: %d iteration%s (stopped by %s), noise "
                  "estimate %.2g and last largest move %.2g mean edges, %zu boundary and %zu "
                  "crease vertices, in %.0f ms",
                  aniso ? "anisotropic" : "isotropic", device.c_str(), rep.iterations,
                  rep.iterations == 1 ? "" : "s", stop, rep.noise_estimate, rep.last_max_move,
                  rep.boundary_vertices,
                  rep.crease_vertices, stage["ms"].get<double>());
    r.log.push_back(line);
    r.stats["stages"].push_back(stage);
  }

  if (equalize) {
    auto t0 = Clock::now();
    const bool adaptive = o.equalize == EnhanceOptions::Equalize::Adaptive;
    mesh::EqualizeReport rep;
    if (adaptive) {
      mesh::AdaptiveEqualizeOptions ao;
      ao.regions = o.regions;
      ao.clip_limit = o.clip_limit;
      ao.weight = o.weight;
      rep = mesh::equalize_adaptive(m, ao);
    } else {
      mesh::GlobalEqualizeOptions go;
      go.weight = o.weight;
      rep = mesh::equalize_global(m, go);
    }
    const char* weight = o.weight == mesh::HistogramWeight::Area ? "area" : "count";
    nlohmann::json stage = {{"stage", "equalize"},
                            {"mode", adaptive ? "adaptive" : "global"},
                            {"weight", weight},
                            {"regions", rep.regions},
                            {"mean_before", rep.mean_before},
                            {"std_before", rep.std_before},
                            {"mean_after", rep.mean_after},
                            {"std_after", rep.std_after},
                            {"out_of_gamut", rep.out_of_gamut},
                            {"flat", rep.flat},
                            {"ms", ms_since(t0)}};
    if (adaptive) stage["clip_limit"] = o.clip_limit, stage["flat_regions"] = rep.flat_regions;
    if (rep.flat) stage["skipped_reason"] = rep.skipped_reason;
    char line[240];
    std::snprintf(line, sizeof line,
                  "equalize: %s (%s-weighted%s): intensity mean %.3f -> %.3f, std %.3f -> "
                  "%.3f, %zu vertices scaled back into gamut, in %.0f ms",
                  adaptive ? "adaptive" : "global", weight,
                  adaptive ? (", " + std::to_string(rep.regions) + " regions").c_str() : "",
                  rep.mean_before, rep.mean_after, rep.std_before, rep.std_after, rep.out_of_gamut,
                  stage["ms"].get<double>());
    r.log.push_back(rep.flat ? "equalize: skipped, " + rep.skipped_reason : std::string(line));
    r.stats["stages"].push_back(stage);
  }

  r.stats["after"] = mesh_summary(m);
  if (m.has_colors()) r.histogram_after = mesh::intensity_histogram(m);
  return r;
}

std::string histogram_svg(const std::string& title, const std::array<std::uint64_t, 256>& first,
                          const std::string& first_label,
                          const std::array<std::uint64_t, 256>* second,
                          const std::string& second_label) {
  const double W = 720, H = 360, left = 60, right = 20, top = 40, bottom = 50;
  const double pw = W - left - right, ph = H - top - bottom, bw = pw / 256;
  std::uint64_t peak = 1;
  for (auto v : first) peak = std::max(peak, v);
  if (second)
    for (auto v : *second) peak = std::max(peak, v);
  std::string s;
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" "
                "viewBox=\"0 0 %.0f %.0f\" font-family=\"sans-serif\" font-size=\"12\">\n",
                W, H, W, H);
  s += buf;
  s += "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  std::snprintf(buf, sizeof buf, "<text x=\"%.0f\" y=\"24\" font-size=\"15\">", left);
  s += buf;
  s += xml_escape(title) + "</text>\n";
  auto series = [&](const std::array<std::uint64_t, 256>& h, const char* fill, const char* line,
                    double opacity) {
    std::snprintf(buf, sizeof buf, "<g fill=\"%s\" fill-opacity=\"%.2f\">\n", fill, opacity);
    s += buf;
    std::uint64_t total = 0;
    for (int b = 0; b < 256; ++b) {
      total += h[b];
      if (h[b] == 0) continue;
      const double bh = ph * double(h[b]) / double(peak);
      std::snprintf(buf, sizeof buf,
                    "<rect x=\"%.2f\" y=\"%.2f\" width=\"%.2f\" height=\"%.2f\"/>\n", left + b * bw,
                    top + ph - bh, bw, bh);
      s += buf;
    }
    s += "</g>\n";
    if (total == 0) return;
    std::snprintf(buf, sizeof buf,
                  "<polyline fill=\"none\" stroke=\"%s\" stroke-width=\"1.5\" points=\"", line);
    s += buf;
    std::uint64_t acc = 0;
    for (int b = 0; b < 256; ++b) {
      acc += h[b];
      std::snprintf(buf, sizeof buf, "%.2f,%.2f ", left + (b + 0.5) * bw,
                    top + ph - ph * double(acc) / double(total));
      s += buf;
    }
    s += "\"/>\n";
  };
  series(first, "#4a78b5", "#1f3f6b", 0.8);
  if (second) series(*second, "#e8833a", "#9c4a0f", 0.6);
  // Axes, ticks and legend.
  std::snprintf(buf, sizeof buf,
                "<path d=\"M%.0f %.0f V%.0f H%.0f\" stroke=\"black\" fill=\"none\"/>\n", left, top,
                top + ph, left + pw);
  s += buf;
  for (int b : {0, 64, 128, 192, 255}) {
    const double x = left + (b + 0.5) * bw;
    std::snprintf(buf, sizeof buf,
                  "<line x1=\"%.1f\" y1=\"%.0f\" x2=\"%.1f\" y2=\"%.0f\" stroke=\"black\"/>"
                  "<text x=\"%.1f\" y=\"%.0f\" text-anchor=\"middle\">%d</text>\n",
                  x, top + ph, x, top + ph + 5, x, top + ph + 18, b);
    s += buf;
  }
  std::snprintf(buf, sizeof buf,
                "<text x=\"%.0f\" y=\"%.0f\" text-anchor=\"middle\">intensity I = (R+G+B)/3 "
                "(bins; lines: cumulative share)</text>\n",
                left + pw / 2, H - 10);
  s += buf;
  std::snprintf(buf, sizeof buf,
                "<text x=\"14\" y=\"%.0f\" transform=\"rotate(-90 14 %.0f)\" "
                "text-anchor=\"middle\">vertices (peak %llu)</text>\n",
                top + ph / 2, top + ph / 2, static_cast<unsigned long long>(peak));
  s += buf;
  auto legend = [&](int row, const char* fill, const std::string& label) {
    const double y = top + 8 + 18 * row;
    std::snprintf(buf, sizeof buf,
                  "<rect x=\"%.0f\" y=\"%.0f\" width=\"12\" height=\"12\" fill=\"%s\"/>"
                  "<text x=\"%.0f\" y=\"%.0f\">",
                  left + pw - 170, y, fill, left + pw - 152, y + 11);
    s += buf;
    s += xml_escape(label) + "</text>\n";
  };
  legend(0, "#4a78b5", first_label);
  if (second) legend(1, "#e8833a", second_label);
  s += "</svg>\n";
  return s;
}

}  // namespace fusion::pipeline
