#include "mesh/equalize.hpp"

#include "mesh/metrics.hpp"
#include "mesh/vec3.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>

namespace fusion::mesh {
namespace {

using namespace vec;

// A scaled colour counts as out of gamut when its largest channel exceeds 1 by more than this
// (a colour mapped to its own intensity may come out at 1 + 1e-16 from rounding alone).
constexpr double kGamutSlack = 1e-6;
// See equalization_lut().
constexpr double kLutSlack = 1e-12;
// A region reaches this many times its radius (see the blend in equalize.hpp).
constexpr double kReach = 2.0;

std::string number(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", x);
  return buf;
}

void check_weight(HistogramWeight w, const char* fn) {
  if (w != HistogramWeight::Count && w != HistogramWeight::Area) {
    std::string msg = fn;
    msg += ": unknown HistogramWeight ";
    msg += std::to_string(static_cast<int>(w));
    throw std::invalid_argument(msg);
  }
}

// Colours present, one per vertex, finite and within [0, 1].
void check_colours(const Arrays& m, const char* fn) {
  const std::string name = fn;
  if (!m.has_colors()) throw std::invalid_argument(name + ": the mesh has no colours");
  if (m.colors.size() != m.positions.size()) {
    throw std::invalid_argument(name + ": the mesh has " + std::to_string(m.colors.size()) +
                                " colours for " + std::to_string(m.positions.size()) + " vertices");
  }
  for (std::size_t i = 0; i < m.colors.size(); ++i) {
    const Vec3f& c = m.colors[i];
    const bool finite = std::isfinite(c[0]) && std::isfinite(c[1]) && std::isfinite(c[2]);
    if (!finite) {
      throw std::invalid_argument(name + ": the colour of vertex " + std::to_string(i) +
                                  " is not finite");
    }
    for (float x : c) {
      if (!(x >= 0.0f && x <= 1.0f)) {
        std::string msg = name;
        msg += ": the colour of vertex ";
        msg += std::to_string(i);
        msg += " is (";
        msg += number(c[0]) + ", " + number(c[1]) + ", " + number(c[2]);
        msg += "), outside [0, 1]";
        throw std::invalid_argument(msg);
      }
    }
  }
}

// Per-vertex area weights for HistogramWeight::Area, with the errors named after `fn`.
std::vector<double> area_weights(const Arrays& m, const char* fn) {
  const std::string name = fn;
  if (m.faces.empty()) {
    throw std::invalid_argument(
        name +
        ": area weighting needs faces and the mesh has no faces (a point cloud); "
        "use HistogramWeight::Count");
  }
  std::vector<double> areas;
  try {
    areas = vertex_areas(m);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(name + ": " + e.what());
  }
  double total = 0;
  for (double a : areas) total += a;
  if (!(total > 0) || !std::isfinite(total)) {
    throw std::invalid_argument(name + ": area weighting needs faces of positive total area; the " +
                                std::to_string(m.faces.size()) + " faces have total area " +
                                number(total));
  }
  return areas;
}

void check_histogram(const std::array<double, 256>& h, const char* fn) {
  for (std::size_t b = 0; b < h.size(); ++b) {
    if (!std::isfinite(h[b]) || h[b] < 0) {
      std::string msg = fn;
      msg += ": histogram bin ";
      msg += std::to_string(b);
      msg += " is ";
      msg += number(h[b]);
      msg += ", not a finite non-negative weight";
      throw std::invalid_argument(msg);
    }
  }
}

double intensity(const Vec3f& c) {
  return (static_cast<double>(c[0]) + c[1] + c[2]) / 3.0;
}

// Mean and population standard deviation of the vertices' intensities.
void intensity_stats(const std::vector<Vec3f>& colours, double& mean, double& stddev) {
  mean = stddev = 0;
  if (colours.empty()) return;
  double sum = 0;
  for (const Vec3f& c : colours) sum += intensity(c);
  mean = sum / static_cast<double>(colours.size());
  double sum2 = 0;
  for (const Vec3f& c : colours) {
    const double d = intensity(c) - mean;
    sum2 += d * d;
  }
  stddev = std::sqrt(sum2 / static_cast<double>(colours.size()));
}

// Brings `c` to intensity `target` in [0, 1] keeping its chromaticity (grey for black), divided
// back into gamut by its largest channel where needed. Returns whether it was out of gamut.
bool set_intensity(Vec3f& c, double target) {
  const double i = intensity(c);
  D3 rgb;
  if (i > 0) {
    const double s = target / i;
    rgb = {c[0] * s, c[1] * s, c[2] * s};
  } else {
    rgb = {target, target, target};
  }
  const double top = std::max({rgb[0], rgb[1], rgb[2]});
  bool out = false;
  if (top > 1) {
    out = top > 1 + kGamutSlack;
    rgb = scale(rgb, 1 / top);
    // x / top <= 1 for x <= top; the largest is x / x = 1 exactly.
  }
  for (int k = 0; k < 3; ++k) c[k] = static_cast<float>(std::clamp(rgb[k], 0.0, 1.0));
  return out;
}

void start_report(const Arrays& m, EqualizeReport& r) {
  r.before = intensity_histogram(m);
  intensity_stats(m.colors, r.mean_before, r.std_before);
}

void finish_report(const Arrays& m, EqualizeReport& r) {
  r.after = intensity_histogram(m);
  intensity_stats(m.colors, r.mean_after, r.std_after);
}

std::vector<std::uint8_t> bins_of(const std::vector<Vec3f>& colours) {
  std::vector<std::uint8_t> bins(colours.size());
  for (std::size_t v = 0; v < colours.size(); ++v)
    bins[v] = static_cast<std::uint8_t>(intensity_bin(colours[v]));
  return bins;
}

// The weighted histogram of `bins` (count weighting where `areas` is empty).
std::array<double, 256> weighted_histogram(const std::vector<std::uint8_t>& bins,
                                           const std::vector<double>& areas) {
  std::array<double, 256> h{};
  for (std::size_t v = 0; v < bins.size(); ++v) h[bins[v]] += areas.empty() ? 1.0 : areas[v];
  return h;
}

// The report's words for a flat histogram `h` (flat_histogram(h) holds).
std::string flat_reason(const std::array<double, 256>& h) {
  double total = 0, peak = 0;
  int arg = 0, lo = 255, hi = 0;
  for (int b = 0; b < 256; ++b) {
    total += h[b];
    if (h[b] > peak) peak = h[b], arg = b;
    if (h[b] > 0) lo = std::min(lo, b), hi = std::max(hi, b);
  }
  char buf[200];
  std::snprintf(buf, sizeof buf,
                "flat histogram: %.1f%% of the weight in intensity bin %d (occupied bins %d..%d); "
                "equalizing would send one level to white or stretch a few over the whole range; "
                "colours left unchanged",
                100 * peak / total, arg, lo, hi);
  return buf;
}

// Fills the report of an equalization skipped for the flat histogram `h`.
EqualizeReport skipped(const Arrays& m, const std::array<double, 256>& h, std::size_t regions) {
  EqualizeReport r;
  r.regions = regions;
  start_report(m, r);
  finish_report(m, r);
  r.flat = true;
  r.skipped_reason = flat_reason(h);
  return r;
}

}  // namespace

bool flat_histogram(const std::array<double, 256>& histogram) {
  check_histogram(histogram, "flat_histogram");
  double total = 0, peak = 0;
  int lo = 256, hi = -1;
  for (int b = 0; b < 256; ++b) {
    total += histogram[b];
    peak = std::max(peak, histogram[b]);
    if (histogram[b] > 0) lo = std::min(lo, b), hi = std::max(hi, b);
  }
  if (!(total > 0)) return false;
  return peak >= kFlatPeakShare * total || hi - lo < kFlatSpanBins;
}

std::array<double, 256> equalization_lut(const std::array<double, 256>& histogram) {
  check_histogram(histogram, "equalization_lut");
  std::array<double, 256> cum{};
  double run = 0;
  for (int b = 0; b < 256; ++b) cum[b] = run += histogram[b];
  const double total = run;
  if (!(total > 0)) throw std::invalid_argument("equalization_lut: the histogram is empty");
  std::array<double, 256> lut{};
  for (int b = 0; b < 256; ++b) {
    const double level = std::floor(255.0 * (cum[b] / total) * (1 + kLutSlack));
    lut[b] = std::min(level, 255.0) / 255.0;
  }
  return lut;
}

std::array<double, 256> clip_histogram(const std::array<double, 256>& histogram,
                                       double clip_limit) {
  if (!std::isfinite(clip_limit) || !(clip_limit > 1)) {
    throw std::invalid_argument("clip_histogram: clip_limit must be a finite number above 1, not " +
                                number(clip_limit));
  }
  check_histogram(histogram, "clip_histogram");
  double total = 0;
  for (double h : histogram) total += h;
  const double clip = clip_limit * total / 256.0;
  std::array<double, 256> out{};
  double excess = 0;
  for (int b = 0; b < 256; ++b) {
    out[b] = std::min(histogram[b], clip);
    excess += histogram[b] - out[b];
  }
  const double share = excess / 256.0;
  for (double& h : out) h += share;
  return out;
}

SurfaceRegions surface_regions(const Arrays& mesh, int regions) {
  if (regions < 1 || regions > kMaxEqualizeRegions) {
    throw std::invalid_argument("surface_regions: regions must be 1 .. " +
                                std::to_string(kMaxEqualizeRegions) + ", not " +
                                std::to_string(regions));
  }
  const std::vector<Vec3f>& pos = mesh.positions;
  const std::size_t n = pos.size();
  for (std::size_t v = 0; v < n; ++v) {
    if (!(std::isfinite(pos[v][0]) && std::isfinite(pos[v][1]) && std::isfinite(pos[v][2]))) {
      throw std::invalid_argument("surface_regions: vertex " + std::to_string(v) +
                                  " has a non-finite coordinate");
    }
  }
  SurfaceRegions s;
  if (n == 0) return s;

  D3 mean{0, 0, 0};
  for (const Vec3f& p : pos) mean = add(mean, to_d(p));
  mean = scale(mean, 1.0 / static_cast<double>(n));
  std::uint32_t first = 0;
  double far = -1;
  for (std::size_t v = 0; v < n; ++v) {
    const double d = dist2(to_d(pos[v]), mean);
    if (d > far) far = d, first = static_cast<std::uint32_t>(v);
  }

  // dist[v]: squared distance to the nearest centre so far; each pass adds one centre and finds
  // the next (the vertex farthest from all centres).
  std::vector<double> dist(n, std::numeric_limits<double>::infinity());
  s.label.assign(n, 0);
  std::uint32_t next = first;
  while (true) {
    const std::uint32_t r = static_cast<std::uint32_t>(s.centres.size());
    s.centres.push_back(next);
    const D3 c = to_d(pos[next]);
    double best = -1;
    std::uint32_t arg = 0;
    for (std::size_t v = 0; v < n; ++v) {
      const Vec3f& p = pos[v];
      const double dx = p[0] - c[0], dy = p[1] - c[1], dz = p[2] - c[2];
      const double d = dx * dx + dy * dy + dz * dz;
      if (d < dist[v]) dist[v] = d, s.label[v] = r;
      if (dist[v] > best) best = dist[v], arg = static_cast<std::uint32_t>(v);
    }
    if (s.centres.size() == static_cast<std::size_t>(regions) || !(best > 0)) break;
    next = arg;
  }
  s.radius.assign(s.centres.size(), 0.0);
  for (std::size_t v = 0; v < n; ++v)
    s.radius[s.label[v]] = std::max(s.radius[s.label[v]], dist[v]);
  for (double& r : s.radius) r = std::sqrt(r);
  return s;
}

EqualizeReport equalize_global(Arrays& mesh, const GlobalEqualizeOptions& options) {
  constexpr const char* fn = "equalize_global";
  check_weight(options.weight, fn);
  check_colours(mesh, fn);
  std::vector<double> areas;
  if (options.weight == HistogramWeight::Area) areas = area_weights(mesh, fn);

  const std::vector<std::uint8_t> bins = bins_of(mesh.colors);
  const std::array<double, 256> h = weighted_histogram(bins, areas);
  if (flat_histogram(h)) return skipped(mesh, h, 1);
  EqualizeReport report;
  report.regions = 1;
  start_report(mesh, report);
  const std::array<double, 256> lut = equalization_lut(h);
  for (std::size_t v = 0; v < bins.size(); ++v)
    report.out_of_gamut += set_intensity(mesh.colors[v], lut[bins[v]]);
  finish_report(mesh, report);
  return report;
}

EqualizeReport equalize_adaptive(Arrays& mesh, const AdaptiveEqualizeOptions& options) {
  constexpr const char* fn = "equalize_adaptive";
  check_weight(options.weight, fn);
  if (options.regions < 1 || options.regions > kMaxEqualizeRegions) {
    throw std::invalid_argument(std::string(fn) + ": regions must be 1 .. " +
                                std::to_string(kMaxEqualizeRegions) + ", not " +
                                std::to_string(options.regions));
  }
  if (!std::isfinite(options.clip_limit) || !(options.clip_limit > 1)) {
    throw std::invalid_argument(std::string(fn) +
                                ": clip_limit must be a finite number above 1, not " +
                                number(options.clip_limit));
  }
  check_colours(mesh, fn);
  std::vector<double> areas;
  if (options.weight == HistogramWeight::Area) areas = area_weights(mesh, fn);
  SurfaceRegions regions;
  try {
    regions = surface_regions(mesh, options.regions);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(fn) + ": " + e.what());
  }
  const std::size_t m = regions.centres.size();
  const std::size_t n = mesh.positions.size();
  const std::vector<std::uint8_t> bins = bins_of(mesh.colors);
  const std::array<double, 256> whole = weighted_histogram(bins, areas);
  if (flat_histogram(whole)) return skipped(mesh, whole, m);

  EqualizeReport report;
  report.regions = m;
  start_report(mesh, report);

  // Each region's table.
  std::vector<std::array<double, 256>> hist(m, std::array<double, 256>{});
  for (std::size_t v = 0; v < n; ++v)
    hist[regions.label[v]][bins[v]] += areas.empty() ? 1.0 : areas[v];
  std::vector<std::array<double, 256>> lut(m);
  for (std::size_t r = 0; r < m; ++r) {
    double total = 0;
    for (double x : hist[r]) total += x;
    const bool flat = total > 0 && flat_histogram(hist[r]);
    report.flat_regions += flat;
    if (total > 0 && !flat) {
      lut[r] = equalization_lut(clip_histogram(hist[r], options.clip_limit));
    } else {
      for (int b = 0; b < 256; ++b) lut[r][b] = b / 255.0;
    }
  }

  if (m == 1) {
    for (std::size_t v = 0; v < n; ++v)
      report.out_of_gamut += set_intensity(mesh.colors[v], lut[0][bins[v]]);
    finish_report(mesh, report);
    return report;
  }

  // Reach of each region: kReach times its radius, at least a tiny fraction of the mesh's size so
  // that a region of one point still has a positive reach.
  D3 lo = to_d(mesh.positions[0]), hi = lo;
  for (const Vec3f& p : mesh.positions)
    for (int k = 0; k < 3; ++k)
      lo[k] = std::min<double>(lo[k], p[k]), hi[k] = std::max<double>(hi[k], p[k]);
  const double floor_radius = std::max(1e-9 * norm(sub(hi, lo)), 1e-30);
  std::vector<double> reach2(m);
  std::vector<D3> centre(m);
  for (std::size_t r = 0; r < m; ++r) {
    const double reach = kReach * std::max(regions.radius[r], floor_radius);
    reach2[r] = reach * reach;
    centre[r] = to_d(mesh.positions[regions.centres[r]]);
  }
  // Regions that can reach a vertex of region i: |c_i - c_j| <= radius_i + reach_j (triangle
  // inequality), so no region with a positive weight is left out.
  std::vector<std::vector<std::uint32_t>> near(m);
  for (std::size_t i = 0; i < m; ++i)
    for (std::size_t j = 0; j < m; ++j) {
      const double limit = regions.radius[i] + std::sqrt(reach2[j]);
      if (dist2(centre[i], centre[j]) <= limit * limit * (1 + 1e-12))
        near[i].push_back(static_cast<std::uint32_t>(j));
    }

  for (std::size_t v = 0; v < n; ++v) {
    const D3 p = to_d(mesh.positions[v]);
    const int b = bins[v];
    double sum = 0, sum_w = 0;
    for (std::uint32_t j : near[regions.label[v]]) {
      const double d2 = dist2(p, centre[j]);
      if (d2 >= reach2[j]) continue;
      const double t = 1 - d2 / reach2[j];
      const double w = t * t * t;
      sum += w * lut[j][b];
      sum_w += w;
    }
    // sum_w > 0: the vertex lies within its own region's radius, half its reach (the fallback
    // only guards against the impossible).
    const double target = sum_w > 0 ? std::clamp(sum / sum_w, 0.0, 1.0) : lut[regions.label[v]][b];
    report.out_of_gamut += set_intensity(mesh.colors[v], target);
  }
  finish_report(mesh, report);
  return report;
}

}  // namespace fusion::mesh
