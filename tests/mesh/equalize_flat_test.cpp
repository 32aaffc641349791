// Equalization of flat histograms: a mesh of one colour (or nearly) is left as it is and the
// report says so, globally and per region; just beyond the thresholds it is equalized.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include "mesh/equalize.hpp"
#include "tests/mesh/colour_grids.hpp"
#include "tests/support/expect_invalid.hpp"

namespace fusion::mesh {
namespace {

using test::expect_invalid;
using test::grid;
using test::intensity;
using test::lit_grid;
using test::same_colours;

// A flat histogram is left alone: a mesh of one colour (grey 192) used to come out white.
TEST(EqualizeGlobal, FlatHistogramLeavesColoursAndSaysSo) {
  for (HistogramWeight w : {HistogramWeight::Count, HistogramWeight::Area}) {
    Arrays m = grid(11, 11, 1, 1);
    m.colors.assign(m.positions.size(), Vec3f{192 / 255.0f, 192 / 255.0f, 192 / 255.0f});
    const Arrays input = m;
    const EqualizeReport r = equalize_global(m, {w});
    EXPECT_TRUE(same_colours(m, input));
    EXPECT_TRUE(r.flat);
    EXPECT_NE(r.skipped_reason.find("flat histogram"), std::string::npos) << r.skipped_reason;
    EXPECT_NE(r.skipped_reason.find("bin 192"), std::string::npos) << r.skipped_reason;
    EXPECT_EQ(r.before, r.after);
    EXPECT_EQ(r.before[192], 121u);
    EXPECT_NEAR(r.mean_after, 192 / 255.0, 1e-6);
    EXPECT_NEAR(r.std_after, 0, 1e-9);
    EXPECT_EQ(r.out_of_gamut, 0u);
  }
  // Nearly flat: 99.5 % in one bin plus a few dark vertices, or three neighbouring levels.
  Arrays near = grid(20, 10, 1, 1);  // 200 vertices
  near.colors.assign(200, Vec3f{0.6f, 0.5f, 0.4f});
  near.colors[7] = {0.05f, 0.05f, 0.05f};
  Arrays copy = near;
  EqualizeReport r = equalize_global(near);
  EXPECT_TRUE(r.flat);
  EXPECT_TRUE(same_colours(near, copy));
  Arrays three = grid(20, 10, 1, 1);
  for (std::size_t v = 0; v < 200; ++v) {
    const float g = static_cast<float>(100 + v % 3) / 255.0f;
    three.colors[v] = {g, g, g};
  }
  copy = three;
  r = equalize_global(three);
  EXPECT_TRUE(r.flat);
  EXPECT_TRUE(same_colours(three, copy));
  // Just beyond either rule: 98 % in one bin, or levels four bins apart, are equalized.
  Arrays two = grid(10, 10, 1, 1);
  two.colors.assign(100, Vec3f{0.5f, 0.5f, 0.5f});
  two.colors[0] = two.colors[1] = {0.1f, 0.1f, 0.1f};
  r = equalize_global(two);
  EXPECT_FALSE(r.flat);
  EXPECT_TRUE(r.skipped_reason.empty());
  EXPECT_NEAR(intensity(two.colors[50]), 1.0, 1e-6);  // the common level goes to white
  Arrays span = grid(10, 10, 1, 1);
  for (std::size_t v = 0; v < 100; ++v) {
    const float g = static_cast<float>(v % 2 ? 100 : 103) / 255.0f;
    span.colors[v] = {g, g, g};
  }
  r = equalize_global(span);
  EXPECT_FALSE(r.flat);
  EXPECT_NEAR(r.std_after, 0.25, 0.01);  // 127 / 255 and 1, half each
}

TEST(FlatHistogram, PeakShareAndSpan) {
  std::array<double, 256> h{};
  EXPECT_FALSE(flat_histogram(h));  // empty: nothing to equalize, not "flat"
  h[192] = 1;
  EXPECT_TRUE(flat_histogram(h));
  h[0] = 0.0102;  // 98.99 % in one bin, the other bin far away
  EXPECT_FALSE(flat_histogram(h));
  h[0] = 0.0101;  // 99.0001 %
  EXPECT_TRUE(flat_histogram(h));
  std::array<double, 256> g{};
  g[10] = g[11] = g[12] = 5;
  EXPECT_TRUE(flat_histogram(g));
  g[13] = 1e-9;
  EXPECT_FALSE(flat_histogram(g));
  g[13] = -1;
  expect_invalid([&] { flat_histogram(g); }, {"flat_histogram", "bin 13"});
}

// A flat mesh is left alone whatever the clip limit; a flat patch in a textured mesh keeps its
// colours too (with no contrast limit plain per-region equalization would turn it white).
TEST(EqualizeAdaptive, FlatHistogramsAreLeftAlone) {
  for (double clip : {4.0, 1e6}) {
    Arrays m = grid(21, 21, 1, 1);
    m.colors.assign(m.positions.size(), Vec3f{0.8f, 0.75f, 0.7f});
    const Arrays input = m;
    const EqualizeReport r = equalize_adaptive(m, {8, clip, HistogramWeight::Count});
    EXPECT_TRUE(r.flat);
    EXPECT_EQ(r.regions, 8u);
    EXPECT_NE(r.skipped_reason.find("flat histogram"), std::string::npos);
    EXPECT_TRUE(same_colours(m, input));
  }
  // Left half textured, right half one grey: the right half's regions are flat.
  Arrays m = lit_grid(41);
  for (std::size_t v = 0; v < m.positions.size(); ++v)
    if (m.positions[v][0] > 0.5f) m.colors[v] = {0.75f, 0.75f, 0.75f};
  const Arrays input = m;
  const EqualizeReport r = equalize_adaptive(m, {16, 1e6, HistogramWeight::Count});
  EXPECT_FALSE(r.flat);
  EXPECT_GE(r.flat_regions, 4u);
  EXPECT_LT(r.flat_regions, 16u);
  // Far from the textured half (beyond every textured region's reach) the grey is kept; nearer,
  // blending with the textured regions' tables moves it (there plain equalization sends the
  // grey, most of those regions' weight, towards white).
  double far_change = 0, sum_change = 0;
  std::size_t count = 0;
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    if (m.positions[v][0] <= 0.75f) continue;
    const double d = std::fabs(intensity(m.colors[v]) - 0.75);
    if (m.positions[v][0] > 0.95f) far_change = std::max(far_change, d);
    sum_change += d, ++count;
  }
  std::printf(
      "flat half: %zu flat regions, largest change at x > 0.95 %.4f, mean at x > 0.75 %.4f\n",
      r.flat_regions, far_change, sum_change / count);
  EXPECT_LT(far_change, 0.005);
  EXPECT_LT(sum_change / count, 0.05);
}

}  // namespace
}  // namespace fusion::mesh
