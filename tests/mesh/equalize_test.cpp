// Histogram equalization of vertex colours: the global mapping against ranks computed here in
// integers, hue and saturation, the gamut rule, area against count weighting, and the adaptive
// variant on a grid lit from one side (evened-out lighting, local contrast, no seams).

#include "mesh/equalize.hpp"
#include "mesh/metrics.hpp"

#include <gtest/gtest.h>

#include "tests/mesh/colour_grids.hpp"
#include "tests/support/expect_invalid.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace fusion::mesh {
namespace {

constexpr double kPi = 3.14159265358979323846;

using test::expect_invalid;
using test::grid;
using test::intensity;
using test::lit_grid;
using test::same_colours;

// HSI hue in degrees (the arccos formula of algorithms.md 6.1); the colour must not be grey.
double hue_deg(const Vec3f& c) {
  const double r = c[0], g = c[1], b = c[2];
  const double num = 0.5 * ((r - g) + (r - b));
  const double den = std::sqrt((r - g) * (r - g) + (r - b) * (g - b));
  double h = std::acos(std::clamp(num / den, -1.0, 1.0)) * 180.0 / kPi;
  return b > g ? 360.0 - h : h;
}

// HSI saturation 1 - 3 min / (R + G + B); 0 for black.
double saturation(const Vec3f& c) {
  const double sum = static_cast<double>(c[0]) + c[1] + c[2];
  return sum > 0 ? 1 - 3 * std::min({c[0], c[1], c[2]}) / sum : 0;
}

double hue_difference_deg(double a, double b) {
  const double d = std::fabs(a - b);
  return std::min(d, 360.0 - d);
}

// Mean intensity over the vertices with x < 0.5 minus that over x >= 0.5 (absolute).
double left_right_gap(const Arrays& m) {
  double sum[2] = {0, 0};
  double count[2] = {0, 0};
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    const int side = m.positions[v][0] < 0.5f ? 0 : 1;
    sum[side] += intensity(m.colors[v]);
    count[side] += 1;
  }
  return std::fabs(sum[0] / count[0] - sum[1] / count[1]);
}

// Mean absolute intensity difference across the edges with both ends at x < x_max.
double edge_contrast(const Arrays& m, float x_max) {
  double sum = 0;
  std::size_t count = 0;
  for (const Triangle& f : m.faces)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = f[k], b = f[(k + 1) % 3];
      if (m.positions[a][0] >= x_max || m.positions[b][0] >= x_max) continue;
      sum += std::fabs(intensity(m.colors[a]) - intensity(m.colors[b]));
      ++count;
    }
  return sum / static_cast<double>(count);
}

// The largest intensity jump across edges inside regions and across region borders.
struct Jumps {
  double inside = 0, across = 0;
};
Jumps edge_jumps(const Arrays& m, const std::vector<double>& value,
                 const std::vector<std::uint32_t>& label) {
  Jumps j;
  for (const Triangle& f : m.faces)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = f[k], b = f[(k + 1) % 3];
      const double d = std::fabs(value[a] - value[b]);
      double& slot = label[a] == label[b] ? j.inside : j.across;
      slot = std::max(slot, d);
    }
  return j;
}

std::vector<double> intensities(const Arrays& m) {
  std::vector<double> out;
  for (const Vec3f& c : m.colors) out.push_back(intensity(c));
  return out;
}

TEST(EqualizeGlobal, MapsEachBinToItsCumulativeRank) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  Arrays m;
  for (int i = 0; i < 5000; ++i) {
    m.positions.push_back({float(i), 0, 0});
    // Skewed towards dark, as an under-exposed scan.
    const float k = u(rng) * u(rng);
    m.colors.push_back({k * u(rng), k * u(rng), k * u(rng)});
  }
  for (int i = 0; i < 20; ++i) {
    m.positions.push_back({-1, float(i), 0});
    m.colors.push_back({0, 0, 0});
  }
  const Arrays input = m;
  const EqualizeReport r = equalize_global(m);

  // Ranks in integers: f(b) = floor(255 * #(bins <= b) / n).
  const std::size_t n = input.colors.size();
  std::array<std::uint64_t, 256> count{};
  for (const Vec3f& c : input.colors) ++count[intensity_bin(c)];
  std::array<std::uint64_t, 256> f{};
  std::uint64_t cum = 0;
  for (int b = 0; b < 256; ++b) f[b] = 255 * (cum += count[b]) / n;

  std::size_t out_of_gamut = 0, in_gamut = 0;
  for (std::size_t v = 0; v < n; ++v) {
    const Vec3f& before = input.colors[v];
    const Vec3f& after = m.colors[v];
    const int b = intensity_bin(before);
    const double i = intensity(before);
    const double target = static_cast<double>(f[b]) / 255.0;
    const double top = i > 0 ? std::max({before[0], before[1], before[2]}) * target / i : target;
    if (top > 1 + 1e-6) {
      ++out_of_gamut;
      EXPECT_NEAR(std::max({after[0], after[1], after[2]}), 1.0, 1e-6) << "vertex " << v;
      EXPECT_LT(intensity(after), target) << "vertex " << v;
    } else {
      ++in_gamut;
      EXPECT_LE(std::abs(intensity_bin(after) - static_cast<int>(f[b])), 1) << "vertex " << v;
    }
    if (i == 0) {  // black became grey
      EXPECT_EQ(after[0], after[1]);
      EXPECT_EQ(after[1], after[2]);
      EXPECT_NEAR(after[0], target, 1e-7);
    }
  }
  EXPECT_GT(in_gamut, 1000u);
  EXPECT_GT(out_of_gamut, 100u);  // saturated colours pushed to bright intensities
  EXPECT_EQ(r.out_of_gamut, out_of_gamut);
  EXPECT_EQ(r.regions, 1u);
  EXPECT_EQ(r.before, intensity_histogram(input));
  EXPECT_EQ(r.after, intensity_histogram(m));
  double mean = 0;
  for (const Vec3f& c : m.colors) mean += intensity(c) / static_cast<double>(n);
  EXPECT_NEAR(r.mean_after, mean, 1e-9);
  EXPECT_GT(r.mean_after, r.mean_before + 0.2);  // the dark scan brightens
}

TEST(EqualizeGlobal, SpreadsALowContrastHistogram) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> level(0.4f, 0.5f), tint(-0.02f, 0.02f);
  Arrays m;
  for (int i = 0; i < 4000; ++i) {
    m.positions.push_back({float(i % 64), float(i / 64), 0});
    const float l = level(rng), t = tint(rng);
    m.colors.push_back({l + t, l, l - t});
  }
  const EqualizeReport r = equalize_global(m);
  EXPECT_NEAR(r.mean_before, 0.45, 0.005);
  EXPECT_NEAR(r.std_before, 0.1 / std::sqrt(12.0), 0.002);  // uniform over [0.4, 0.5]
  EXPECT_GE(r.std_after, 3 * r.std_before);
  EXPECT_NEAR(r.std_after, 1 / std::sqrt(12.0), 0.02);  // close to uniform over [0, 1]
  double lo = 1, hi = 0;
  for (const Vec3f& c : m.colors) lo = std::min(lo, intensity(c)), hi = std::max(hi, intensity(c));
  EXPECT_LT(lo, 0.03);  // f of the lowest bin: its share of the samples, about 1 / 50
  EXPECT_GT(hi, 0.95);  // the slight tint costs a little at the top (gamut)
  EXPECT_NEAR(r.mean_after, 0.5, 0.02);
}

TEST(EqualizeGlobal, KeepsHueAndSaturation) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  Arrays m;
  while (m.colors.size() < 3000) {
    const Vec3f c{u(rng), u(rng) * 0.7f, u(rng) * 0.4f};
    std::array<float, 3> p = c;
    std::shuffle(p.begin(), p.end(), rng);  // every hue sector
    if (saturation(p) < 0.3 || intensity(p) < 0.02) continue;
    m.positions.push_back({float(m.colors.size()), 0, 0});
    m.colors.push_back(p);
  }
  const Arrays input = m;
  const EqualizeReport r = equalize_global(m);
  EXPECT_GT(r.out_of_gamut, 100u);
  double worst_hue = 0, worst_sat = 0;
  std::size_t black = 0;
  for (std::size_t v = 0; v < m.colors.size(); ++v) {
    if (intensity(m.colors[v]) == 0) {  // the lowest bins map to f = 0: no hue left to keep
      ++black;
      continue;
    }
    worst_hue =
        std::max(worst_hue, hue_difference_deg(hue_deg(input.colors[v]), hue_deg(m.colors[v])));
    worst_sat =
        std::max(worst_sat, std::fabs(saturation(input.colors[v]) - saturation(m.colors[v])));
  }
  EXPECT_LT(black, 30u);
  EXPECT_LT(worst_hue, 1.0);   // in practice float rounding, ~1e-4 degrees
  EXPECT_LT(worst_sat, 1e-4);  // in and out of gamut alike: both only scale
}

TEST(EqualizeGlobal, ScalesOutOfGamutColoursAsAWhole) {
  Arrays m;
  auto add = [&](int count, Vec3f c) {
    for (int i = 0; i < count; ++i) {
      m.positions.push_back({float(m.positions.size()), 0, 0});
      m.colors.push_back(c);
    }
  };
  add(10, {0, 0, 0});              // bin 0:   rank 10 / 210 -> f = 12
  add(100, {0.1f, 0.1f, 0.1f});    // bin 26:  rank 110 / 210 -> f = 133
  add(100, {0.9f, 0.15f, 0.15f});  // bin 102: rank 1 -> f = 255, I' = 1: R' = 2.25
  const EqualizeReport r = equalize_global(m);
  EXPECT_EQ(r.out_of_gamut, 100u);
  for (int v = 0; v < 10; ++v)
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(m.colors[v][k], 12.0 / 255, 1e-7);
  for (int v = 10; v < 110; ++v)
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(m.colors[v][k], 133.0 / 255, 1e-7);
  for (int v = 110; v < 210; ++v) {
    EXPECT_EQ(m.colors[v][0], 1.0f);  // scaled back by 1 / 2.25, not clipped per channel
    EXPECT_NEAR(m.colors[v][1] / m.colors[v][0], 0.15 / 0.9, 1e-6);
    EXPECT_NEAR(m.colors[v][2] / m.colors[v][0], 0.15 / 0.9, 1e-6);
  }
  EXPECT_EQ(r.after[intensity_bin({1.0f, 1.0f / 6, 1.0f / 6})], 100u);
}

// Two grids side by side: the left half of the area dark and sampled 8x more densely each way.
Arrays uneven_strip() {
  Arrays dense = grid(41, 41, 1, 1, 0), coarse = grid(6, 6, 1, 1, 1.5);
  Arrays m = dense;
  const std::uint32_t offset = static_cast<std::uint32_t>(m.positions.size());
  m.positions.insert(m.positions.end(), coarse.positions.begin(), coarse.positions.end());
  for (Triangle f : coarse.faces) m.faces.push_back({f[0] + offset, f[1] + offset, f[2] + offset});
  m.colors.clear();
  for (const Vec3f& p : m.positions) {
    const float l = p[0] <= 1 ? 0.1f + 0.2f * p[1] : 0.6f + 0.2f * p[1];  // dark / bright
    m.colors.push_back({l, l, l});
  }
  return m;
}

TEST(EqualizeGlobal, AreaWeightingCountsSurfaceNotSamples) {
  const Arrays input = uneven_strip();
  const std::size_t dense = 41 * 41;
  Arrays by_count = input, by_area = input;
  equalize_global(by_count);
  const EqualizeReport r = equalize_global(by_area, {HistogramWeight::Area});
  EXPECT_EQ(r.regions, 1u);
  double top_count = 0, top_area = 0;
  for (std::size_t v = 0; v < dense; ++v) {
    top_count = std::max(top_count, intensity(by_count.colors[v]));
    top_area = std::max(top_area, intensity(by_area.colors[v]));
  }
  // By count the dark half holds 1681 of 1717 samples, 98% of the histogram: it is spread up to
  // nearly white. By area it is half the surface and ends near the middle.
  EXPECT_GT(top_count, 0.95);
  EXPECT_NEAR(top_area, 0.5, 0.03);
  double low_bright = 1;
  for (std::size_t v = dense; v < input.colors.size(); ++v)
    low_bright = std::min(low_bright, intensity(by_area.colors[v]));
  EXPECT_GT(low_bright, 0.5);  // the bright half keeps the upper half of the range
}

TEST(EqualizeGlobal, RejectsBadInput) {
  Arrays m = grid(3, 3, 1, 1);
  expect_invalid(
      [&] {
        Arrays e;
        equalize_global(e);
      },
      {"equalize_global", "no colours"});
  Arrays none = m;
  none.colors.clear();
  expect_invalid([&] { equalize_global(none); }, {"equalize_global", "no colours"});
  Arrays few = m;
  few.colors.pop_back();
  expect_invalid([&] { equalize_global(few); }, {"8 colours for 9 vertices"});
  Arrays nan = m;
  nan.colors[4][1] = std::numeric_limits<float>::quiet_NaN();
  expect_invalid([&] { equalize_global(nan); }, {"vertex 4", "not finite"});
  Arrays inf = m;
  inf.colors[2][0] = std::numeric_limits<float>::infinity();
  expect_invalid([&] { equalize_global(inf); }, {"vertex 2", "not finite"});
  Arrays over = m;
  over.colors[5] = {0.2f, 1.5f, 0};
  expect_invalid([&] { equalize_global(over); }, {"vertex 5", "1.5", "outside [0, 1]"});
  Arrays negative = m;
  negative.colors[7][2] = -0.01f;
  expect_invalid([&] { equalize_global(negative); }, {"vertex 7", "outside [0, 1]"});
  Arrays cloud = m;
  cloud.faces.clear();
  expect_invalid([&] { equalize_global(cloud, {HistogramWeight::Area}); },
                 {"equalize_global", "area weighting", "no faces"});
  Arrays flat = m;
  for (Vec3f& p : flat.positions) p = {0, 0, 0};
  expect_invalid([&] { equalize_global(flat, {HistogramWeight::Area}); }, {"total area 0"});
  Arrays bad_face = m;
  bad_face.faces.push_back({0, 1, 9});
  expect_invalid([&] { equalize_global(bad_face, {HistogramWeight::Area}); },
                 {"equalize_global", "face 8", "9"});
  expect_invalid([&] { equalize_global(m, {static_cast<HistogramWeight>(7)}); },
                 {"HistogramWeight 7"});
  // Nothing was changed by a failed call.
  EXPECT_EQ(over.colors[0], (Vec3f{0.5f, 0.5f, 0.5f}));
  EXPECT_EQ(cloud.colors, m.colors);
}

TEST(EqualizationLut, ClipsAndRedistributes) {
  std::array<double, 256> one{};
  one[100] = 256;  // mean bin height 1
  const std::array<double, 256> clipped = clip_histogram(one, 2);
  double total = 0;
  for (double h : clipped) total += h;
  EXPECT_NEAR(total, 256, 1e-9);
  EXPECT_NEAR(clipped[100], 2 + 254.0 / 256, 1e-12);
  EXPECT_NEAR(clipped[0], 254.0 / 256, 1e-12);
  const std::array<double, 256> lut = equalization_lut(clipped);
  // cdf(b) = (b + 1) * 254 / 256^2 (+ 2 / 256 from bin 100 on).
  for (int b : {0, 50, 99, 100, 200, 255}) {
    const double cdf = (b + 1) * 254.0 / 65536 + (b >= 100 ? 2.0 / 256 : 0.0);
    EXPECT_EQ(lut[b], std::floor(255 * cdf + 1e-9) / 255) << "bin " << b;
  }
  EXPECT_EQ(lut[255], 1.0);
  // Unclipped, one level maps to white and those below it to black.
  const std::array<double, 256> plain = equalization_lut(one);
  EXPECT_EQ(plain[99], 0.0);
  EXPECT_EQ(plain[100], 1.0);
  // A clip limit of 256 or more never cuts: a bin holds at most the total.
  EXPECT_EQ(clip_histogram(one, 256), one);
  EXPECT_EQ(clip_histogram(one, 1e9), one);

  expect_invalid([&] { clip_histogram(one, 1.0); }, {"clip_limit", "above 1"});
  expect_invalid([&] { clip_histogram(one, std::nan("")); }, {"clip_limit"});
  std::array<double, 256> bad = one;
  bad[3] = -1;
  expect_invalid([&] { equalization_lut(bad); }, {"bin 3", "-1"});
  expect_invalid([&] { equalization_lut(std::array<double, 256>{}); }, {"empty"});
}

TEST(SurfaceRegions, NearestCentresOfSimilarArea) {
  const Arrays m = uneven_strip();
  const SurfaceRegions s = surface_regions(m, 8);
  ASSERT_EQ(s.centres.size(), 8u);
  ASSERT_EQ(s.label.size(), m.positions.size());
  std::vector<double> radius(8, 0), area(8, 0);
  const std::vector<double> areas = vertex_areas(m);
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    // Label = the nearest centre, the earlier one on ties.
    std::uint32_t best = 0;
    double best_d = std::numeric_limits<double>::infinity();
    for (std::uint32_t r = 0; r < 8; ++r) {
      const Vec3f& c = m.positions[s.centres[r]];
      const double dx = m.positions[v][0] - c[0], dy = m.positions[v][1] - c[1];
      const double d = dx * dx + dy * dy;
      if (d < best_d) best_d = d, best = r;
    }
    ASSERT_EQ(s.label[v], best) << "vertex " << v;
    radius[best] = std::max(radius[best], std::sqrt(best_d));
    area[best] += areas[v];
  }
  for (int r = 0; r < 8; ++r) EXPECT_NEAR(s.radius[r], radius[r], 1e-12);
  // The dense half has 47 times the samples of the coarse one per area, yet regions split the
  // surface, not the samples: four regions each side, of similar area.
  int dense_regions = 0;
  for (std::uint32_t c : s.centres) dense_regions += m.positions[c][0] <= 1;
  EXPECT_EQ(dense_regions, 4);
  const auto [lo, hi] = std::minmax_element(area.begin(), area.end());
  EXPECT_LT(*hi / *lo, 2.5);

  Arrays few;
  few.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 0, 0}, {0, 0, 0}};  // 3 distinct
  EXPECT_EQ(surface_regions(few, 32).centres.size(), 3u);
  EXPECT_TRUE(surface_regions(Arrays{}, 4).centres.empty());
  expect_invalid([&] { surface_regions(few, 0); }, {"regions", "not 0"});
  few.positions[3][2] = std::numeric_limits<float>::infinity();
  expect_invalid([&] { surface_regions(few, 2); }, {"vertex 3", "non-finite"});
}

TEST(EqualizeAdaptive, EvensOutOneSidedLighting) {
  const Arrays input = lit_grid();
  Arrays global = input;
  equalize_global(global);
  const double gap_input = left_right_gap(input), gap_global = left_right_gap(global);
  EXPECT_GT(gap_input, 0.2);
  EXPECT_GT(gap_global, 1.5 * gap_input);  // global equalization widens it (over-exposed right)
  const double contrast_input = edge_contrast(input, 0.2f);
  const double contrast_global = edge_contrast(global, 0.2f);

  // The defaults (32 regions, clip 4) and ever weaker contrast limits.
  struct Case {
    AdaptiveEqualizeOptions options;
    double gap_vs_input, gap_vs_global, contrast_gain;  // bounds asserted
  };
  for (const Case& c :
       {Case{{}, 0.8, 0.45, 2.5}, Case{{16, 8, HistogramWeight::Count}, 0.6, 0.35, 3},
        Case{{16, 1e6, HistogramWeight::Count}, 0.3, 0.15, 3}}) {
    Arrays adaptive = input;
    const EqualizeReport r = equalize_adaptive(adaptive, c.options);
    EXPECT_EQ(r.regions, static_cast<std::size_t>(c.options.regions));
    const double gap = left_right_gap(adaptive);
    const double contrast = edge_contrast(adaptive, 0.2f);  // the texture on the dark left fifth
    std::printf(
        "regions %d clip %g: gap %.4f (input %.4f, global %.4f), dark edge contrast %.5f "
        "(input %.5f, global %.5f)\n",
        c.options.regions, c.options.clip_limit, gap, gap_input, gap_global, contrast,
        contrast_input, contrast_global);
    EXPECT_LT(gap, c.gap_vs_input * gap_input);
    EXPECT_LT(gap, c.gap_vs_global * gap_global);
    EXPECT_GT(contrast, c.contrast_gain * contrast_input);
    EXPECT_GT(contrast, contrast_global);
  }
}

TEST(EqualizeAdaptive, NoSeamsAtRegionBorders) {
  const Arrays input = lit_grid();
  for (double clip : {4.0, 8.0, 1e6}) {
    const AdaptiveEqualizeOptions options{16, clip, HistogramWeight::Count};
    Arrays out = input;
    equalize_adaptive(out, options);
    const SurfaceRegions s = surface_regions(input, options.regions);
    const Jumps blended = edge_jumps(out, intensities(out), s.label);

    // Control: each region's own table alone, no blending, shows seams with the same measure.
    std::vector<std::array<double, 256>> hist(s.centres.size(), std::array<double, 256>{});
    for (std::size_t v = 0; v < input.colors.size(); ++v)
      hist[s.label[v]][intensity_bin(input.colors[v])] += 1;
    for (std::size_t r = 0; r < s.centres.size(); ++r)
      hist[r] = equalization_lut(clip_histogram(hist[r], options.clip_limit));
    std::vector<double> hard(input.colors.size());
    for (std::size_t v = 0; v < input.colors.size(); ++v)
      hard[v] = hist[s.label[v]][intensity_bin(input.colors[v])];
    const Jumps seams = edge_jumps(input, hard, s.label);

    std::printf(
        "clip %g: largest jump inside / across regions: blended %.4f / %.4f, per-region "
        "tables alone %.4f / %.4f\n",
        clip, blended.inside, blended.across, seams.inside, seams.across);
    EXPECT_GT(seams.across, 2 * seams.inside);        // the measure sees seams
    EXPECT_LE(blended.across, 1.0 * blended.inside);  // and finds none after blending
  }
}

TEST(EqualizeAdaptive, HugeClipLimitIsPlainEqualization) {
  for (HistogramWeight w : {HistogramWeight::Count, HistogramWeight::Area}) {
    Arrays global = lit_grid(41), adaptive = global;
    equalize_global(global, {w});
    const EqualizeReport r = equalize_adaptive(adaptive, {1, 1e6, w});
    EXPECT_EQ(r.regions, 1u);
    EXPECT_TRUE(same_colours(global, adaptive));
  }
  // With several regions, every clip limit >= 256 is the same (nothing is cut), and a small one
  // keeps closer to the input.
  const Arrays input = lit_grid(41);
  Arrays a = input, b = input, c = input;
  equalize_adaptive(a, {9, 256, HistogramWeight::Count});
  equalize_adaptive(b, {9, 1e12, HistogramWeight::Count});
  equalize_adaptive(c, {9, 1.5, HistogramWeight::Count});
  EXPECT_TRUE(same_colours(a, b));
  double change_a = 0, change_c = 0;
  for (std::size_t v = 0; v < input.colors.size(); ++v) {
    change_a += std::fabs(intensity(a.colors[v]) - intensity(input.colors[v]));
    change_c += std::fabs(intensity(c.colors[v]) - intensity(input.colors[v]));
  }
  EXPECT_LT(change_c, 0.5 * change_a);
}

TEST(EqualizeAdaptive, PointCloudsDisconnectedAndTinyMeshes) {
  // Count weighting does not use faces: the cloud of the grid's vertices gives the same colours.
  const Arrays mesh = lit_grid(41);
  Arrays with_faces = mesh, cloud = mesh;
  cloud.faces.clear();
  equalize_adaptive(with_faces);
  const EqualizeReport r = equalize_adaptive(cloud);
  EXPECT_EQ(r.regions, 32u);
  EXPECT_TRUE(same_colours(with_faces, cloud));
  Arrays cloud2 = mesh;
  cloud2.faces.clear();
  expect_invalid(
      [&] {
        equalize_adaptive(cloud2, {8, 3, HistogramWeight::Area});
      },
      {"equalize_adaptive", "no faces"});

  // Two pieces far apart, one dark and one bright: no region spans both, each ends mid-range.
  Arrays two = lit_grid(31);
  const Arrays bright = lit_grid(31);
  const std::uint32_t offset = static_cast<std::uint32_t>(two.positions.size());
  for (std::size_t v = 0; v < bright.positions.size(); ++v) {
    const Vec3f& p = bright.positions[v];
    two.positions.push_back({p[0] + 10, p[1], p[2]});
    const Vec3f& c = bright.colors[v];
    two.colors.push_back(
        {std::min(1.0f, c[0] * 0.2f + 0.75f), c[1] * 0.2f + 0.6f, c[2] * 0.2f + 0.45f});
  }
  for (Triangle f : bright.faces)
    two.faces.push_back({f[0] + offset, f[1] + offset, f[2] + offset});
  for (HistogramWeight w : {HistogramWeight::Count, HistogramWeight::Area}) {
    Arrays out = two;
    const EqualizeReport rt = equalize_adaptive(out, {8, 3, w});
    EXPECT_EQ(rt.regions, 8u);
    const SurfaceRegions s = surface_regions(two, 8);
    std::vector<int> side(8, -1);
    for (std::size_t v = 0; v < two.positions.size(); ++v) {
      const int piece = v < offset ? 0 : 1;
      if (side[s.label[v]] < 0) side[s.label[v]] = piece;
      EXPECT_EQ(side[s.label[v]], piece) << "vertex " << v;
    }
    double mean[2] = {0, 0};
    for (std::size_t v = 0; v < out.colors.size(); ++v) {
      const double i = intensity(out.colors[v]);
      ASSERT_TRUE(i >= 0 && i <= 1);
      mean[v < offset ? 0 : 1] += i / offset;
    }
    EXPECT_NEAR(mean[0], 0.5, 0.15);
    EXPECT_NEAR(mean[1], 0.5, 0.15);
  }

  // Fewer distinct positions than regions: fewer regions.
  Arrays tiny;
  tiny.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}, {1, 1, 0}};
  tiny.colors = {
      {0.1f, 0.1f, 0.1f}, {0.2f, 0.1f, 0.1f}, {0.3f, 0.3f, 0.3f}, {0.9f, 0.9f, 0.9f}, {0, 0, 0}};
  EXPECT_EQ(equalize_adaptive(tiny).regions, 4u);
  for (const Vec3f& c : tiny.colors)
    for (float x : c) EXPECT_TRUE(x >= 0 && x <= 1);
  Arrays one;
  one.positions = {{0, 0, 0}};
  one.colors = {{0.2f, 0.4f, 0.6f}};
  EXPECT_EQ(equalize_adaptive(one).regions, 1u);
}

TEST(EqualizeAdaptive, Deterministic) {
  const Arrays input = lit_grid(61);
  Arrays a = input, b = input;
  const EqualizeReport ra = equalize_adaptive(a, {24, 2.5, HistogramWeight::Area});
  const EqualizeReport rb = equalize_adaptive(b, {24, 2.5, HistogramWeight::Area});
  EXPECT_TRUE(same_colours(a, b));
  EXPECT_EQ(ra.after, rb.after);
  EXPECT_EQ(ra.std_after, rb.std_after);
  EXPECT_FALSE(same_colours(a, input));
}

TEST(EqualizeAdaptive, RejectsBadInput) {
  Arrays m = lit_grid(5);
  const Arrays original = m;
  expect_invalid(
      [&] {
        equalize_adaptive(m, {0, 3, HistogramWeight::Count});
      },
      {"equalize_adaptive", "regions", "not 0"});
  expect_invalid(
      [&] {
        equalize_adaptive(m, {kMaxEqualizeRegions + 1, 3, HistogramWeight::Count});
      },
      {"regions"});
  for (double clip : {1.0, 0.5, -2.0, std::nan(""), std::numeric_limits<double>::infinity()})
    expect_invalid(
        [&] {
          equalize_adaptive(m, {8, clip, HistogramWeight::Count});
        },
        {"equalize_adaptive", "clip_limit"});
  expect_invalid(
      [&] {
        equalize_adaptive(m, {8, 3, static_cast<HistogramWeight>(-1)});
      },
      {"HistogramWeight"});
  Arrays none = m;
  none.colors.clear();
  expect_invalid([&] { equalize_adaptive(none); }, {"no colours"});
  Arrays extra = m;
  extra.colors.push_back({0, 0, 0});
  expect_invalid([&] { equalize_adaptive(extra); }, {"26 colours for 25 vertices"});
  Arrays over = m;
  over.colors[12] = {1.0001f, 0, 0};
  expect_invalid([&] { equalize_adaptive(over); }, {"vertex 12", "outside [0, 1]"});
  Arrays nan_pos = m;
  nan_pos.positions[6][0] = std::numeric_limits<float>::quiet_NaN();
  expect_invalid([&] { equalize_adaptive(nan_pos); },
                 {"equalize_adaptive", "vertex 6", "non-finite"});
  EXPECT_EQ(nan_pos.colors, original.colors);
  EXPECT_EQ(m.colors, original.colors);
}

}  // namespace
}  // namespace fusion::mesh
