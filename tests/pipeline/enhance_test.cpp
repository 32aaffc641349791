// The enhancement chain: stage order and reports, histogram summaries, option checks, SVG plots.

#include "server/pipeline/enhance.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "mesh/check.hpp"
#include "mesh/metrics.hpp"
#include "tests/mesh/samples.hpp"
#include "tests/mesh/shapes.hpp"

namespace fusion::pipeline {
namespace {

// The sample cube with a dim, low-contrast colour per vertex.
mesh::Arrays dim_cube() {
  mesh::Arrays m = test::cube();
  m.colors.clear();
  for (std::size_t i = 0; i < m.vertex_count(); ++i) {
    float g = 0.30f + 0.02f * float(i);
    m.colors.push_back({g, 0.9f * g, 0.8f * g});
  }
  return m;
}

TEST(HistogramSummary, MeanSpreadAndPercentiles) {
  std::array<std::uint64_t, 256> h{};
  h[0] = 50, h[255] = 50;
  auto s = histogram_summary(h);
  EXPECT_EQ(s["count"], 100);
  EXPECT_DOUBLE_EQ(s["mean"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(s["std"].get<double>(), 0.5);
  EXPECT_EQ(s["p5"], 0.0);
  EXPECT_EQ(s["median"], 0.0);  // the first bin holding half the vertices
  EXPECT_EQ(s["p95"], 1.0);
  EXPECT_EQ(s["bins_used"], 2);
  std::array<std::uint64_t, 256> one{};
  one[51] = 7;
  s = histogram_summary(one);
  EXPECT_DOUBLE_EQ(s["mean"].get<double>(), 0.2);
  EXPECT_DOUBLE_EQ(s["std"].get<double>(), 0.0);
  EXPECT_EQ(histogram_summary({})["count"], 0);
}

TEST(Enhance, SubdividesThenEqualizesAndReportsEachStage) {
  mesh::Arrays m = dim_cube();
  const std::size_t v = m.vertex_count(), f = m.face_count();
  EnhanceOptions o;
  o.subdivide = 1;
  o.equalize = EnhanceOptions::Equalize::Global;
  EnhanceResult r = enhance(m, o);
  // Closed: V + E vertices (E = 3F / 2), 4F faces, still clean.
  EXPECT_EQ(m.vertex_count(), v + 3 * f / 2);
  EXPECT_EQ(m.face_count(), 4 * f);
  EXPECT_TRUE(mesh::check(m).clean());
  ASSERT_EQ(r.stats["stages"].size(), 2u);
  EXPECT_EQ(r.stats["stages"][0]["stage"], "subdivide");
  EXPECT_EQ(r.stats["stages"][1]["stage"], "equalize");
  // Equalization ran on the subdivided mesh: its histogram counts the new vertices.
  std::uint64_t after = 0, before = 0;
  for (auto c : r.histogram_after) after += c;
  for (auto c : r.histogram_before) before += c;
  EXPECT_EQ(before, v);
  EXPECT_EQ(after, m.vertex_count());
  EXPECT_EQ(r.histogram_after, mesh::intensity_histogram(m));
  EXPECT_GT(r.stats["after"]["intensity"]["std"].get<double>(),
            3 * r.stats["before"]["intensity"]["std"].get<double>());
  EXPECT_EQ(r.log.size(), 2u);
}

TEST(Enhance, EqualizingOneColourChangesNothingAndSaysSo) {
  for (auto mode : {EnhanceOptions::Equalize::Global, EnhanceOptions::Equalize::Adaptive}) {
    mesh::Arrays m = test::cube();
    m.colors.assign(m.vertex_count(), mesh::Vec3f{192 / 255.0f, 192 / 255.0f, 192 / 255.0f});
    const auto colours = m.colors;
    EnhanceOptions o;
    o.equalize = mode;
    o.regions = 4;
    EnhanceResult r = enhance(m, o);
    EXPECT_EQ(m.colors, colours);
    ASSERT_EQ(r.stats["stages"].size(), 1u);
    const auto& stage = r.stats["stages"][0];
    EXPECT_EQ(stage["flat"], true);
    EXPECT_NE(stage["skipped_reason"].get<std::string>().find("bin 192"), std::string::npos);
    EXPECT_NEAR(stage["mean_after"].get<double>(), 192 / 255.0, 1e-6);
    EXPECT_EQ(r.histogram_after, r.histogram_before);
    ASSERT_EQ(r.log.size(), 1u);
    EXPECT_EQ(r.log[0].rfind("equalize: skipped, flat histogram", 0), 0u) << r.log[0];
  }
}

TEST(Enhance, SmoothsOnTheCpuBetweenSubdivisionAndEqualization) {
  mesh::Arrays m = test::icosphere(2, 1.0);
  test::add_noise(m, mesh::vertex_normals(m), 0.3 * test::mean_edge(m), 5);
  m.colors.assign(m.vertex_count(), {0.3f, 0.2f, 0.1f});
  auto radial = [](const mesh::Arrays& a) {
    double s = 0;
    for (const auto& p : a.positions) s += std::fabs(std::hypot(p[0], p[1], p[2]) - 1.0);
    return s / double(a.vertex_count());
  };
  const double before = radial(m);
  EnhanceOptions o = thesis_chain();
  o.subdivide = 0;
  o.fit_backend = EnhanceOptions::FitBackend::Cpu;
  EnhanceResult r = enhance(m, o);
  ASSERT_EQ(r.stats["stages"].size(), 2u);
  EXPECT_EQ(r.stats["stages"][0]["stage"], "smooth");
  EXPECT_EQ(r.stats["stages"][0]["device"], "cpu");
  EXPECT_GE(r.stats["stages"][0]["iterations"].get<int>(), 1);
  EXPECT_LT(radial(m), 0.6 * before);
  EXPECT_TRUE(any_stage(o));
  EXPECT_FALSE(any_stage({}));
  EXPECT_THROW(parse_smooth("laplacian"), std::invalid_argument);
  EXPECT_THROW(parse_fit_backend("tpu"), std::invalid_argument);
  o.smooth_iterations = 0;
  EXPECT_THROW(enhance(m, o), std::invalid_argument);
}

TEST(Enhance, NothingAskedChangesNothing) {
  mesh::Arrays m = dim_cube(), copy = m;
  EnhanceResult r = enhance(m, {});
  EXPECT_EQ(m.positions, copy.positions);
  EXPECT_EQ(m.colors, copy.colors);
  EXPECT_TRUE(r.stats["stages"].empty());
  EXPECT_EQ(r.histogram_before, r.histogram_after);
}

TEST(Enhance, RepairsOrRefusesWhatSubdivisionCannotTake) {
  mesh::Arrays bowtie = test::bowtie();
  EnhanceOptions o;
  o.subdivide = 1;
  mesh::Arrays m = bowtie;
  EnhanceResult r = enhance(m, o);
  EXPECT_TRUE(r.stats["stages"][0].contains("repair"));
  EXPECT_TRUE(mesh::check(m).manifold());
  o.strict = true;
  m = bowtie;
  EXPECT_THROW(enhance(m, o), std::invalid_argument);
}

TEST(Enhance, BadOptionsAndInputsAreRefusedBeforeAnyWork) {
  mesh::Arrays m = dim_cube(), copy = m;
  auto refuses = [&](EnhanceOptions o, const std::string& word) {
    try {
      enhance(m, o);
      ADD_FAILURE() << "accepted options expected to fail with '" << word << "'";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(word), std::string::npos) << e.what();
    }
    EXPECT_EQ(m.positions, copy.positions);
  };
  EnhanceOptions o;
  o.subdivide = -1;
  refuses(o, "subdivide");
  o = {};
  o.omega = 0.2;
  refuses(o, "omega");
  o = {};
  o.omega = std::nan("");
  refuses(o, "omega");
  o = {};
  o.equalize = EnhanceOptions::Equalize::Adaptive;
  o.regions = 0;
  refuses(o, "regions");
  o.regions = 8;
  o.clip_limit = 0.5;
  refuses(o, "clip limit");
  EXPECT_THROW(parse_equalize("local"), std::invalid_argument);
  EXPECT_EQ(parse_equalize("adaptive"), EnhanceOptions::Equalize::Adaptive);

  mesh::Arrays grey = test::cube();
  grey.colors.clear();
  o = {};
  o.equalize = EnhanceOptions::Equalize::Global;
  EXPECT_THROW(enhance(grey, o), std::invalid_argument);
  mesh::Arrays cloud = dim_cube();
  cloud.faces.clear();
  o = {};
  o.subdivide = 1;
  EXPECT_THROW(enhance(cloud, o), std::invalid_argument);
}

TEST(HistogramSvg, DrawsEveryNonEmptyBinOfBothSeriesAndEscapesText) {
  std::array<std::uint64_t, 256> a{}, b{};
  a[10] = 5, a[20] = 1;
  b[200] = 3;
  std::string svg = histogram_svg("before & <after>", a, "in", &b, "out");
  EXPECT_EQ(svg.rfind("<svg ", 0), 0u);
  EXPECT_NE(svg.find("before &amp; &lt;after&gt;"), std::string::npos);
  EXPECT_EQ(svg.find("<after>"), std::string::npos);
  // A background, three bars, two legend swatches.
  std::size_t rects = 0;
  for (std::size_t p = svg.find("<rect"); p != std::string::npos; p = svg.find("<rect", p + 1))
    ++rects;
  EXPECT_EQ(rects, 1u + 3u + 2u);
  std::size_t lines = 0;
  for (std::size_t p = svg.find("<polyline"); p != std::string::npos;
       p = svg.find("<polyline", p + 1))
    ++lines;
  EXPECT_EQ(lines, 2u);  // one cumulative line per series
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
}

}  // namespace
}  // namespace fusion::pipeline
