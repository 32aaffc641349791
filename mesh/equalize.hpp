#pragma once
// Contrast enhancement of vertex colours by histogram equalization of the HSI intensity
// I = (R + G + B) / 3, keeping hue and saturation: the thesis's "3D histogram equalization"
// (chapter 4) over the whole mesh, and an adaptive, contrast-limited variant over surface regions
// (CLAHE generalised to surfaces), the thesis's proposed future work against uneven lighting.
//
// Intensities are binned as intensity_bin() of mesh/metrics.hpp: b = clamp(round(255 I), 0, 255).
// A bin's new intensity comes from a look-up table (see equalization_lut()); a vertex is brought
// to its new intensity I' by scaling R, G and B by I' / I, which keeps the chromaticity (r, g, b) =
// (R, G, B) / (R + G + B) and so the HSI hue and saturation exactly. A black vertex (I = 0) has no
// chromaticity and becomes the grey (I', I', I'). A scaled colour whose largest channel exceeds 1
// is divided as a whole by that channel (hue and saturation kept, intensity lowered), never
// clipped per channel, which would shift the hue; the report counts these vertices.
//
// Global (equalize_global): one histogram over all vertices, f(b) = floor(255 cdf(b)), I' =
// f(b) / 255 (with area weighting, vertices no face uses weigh nothing but are mapped all the
// same). Over-exposure is inherent: the most frequent levels are spread towards white, and a
// mesh of one colour would become I' = 1 (what the thesis observed on its models). So a flat
// histogram (flat_histogram(): one level, or nearly) is not equalized: the colours stay as they
// are and the report says so (flat, skipped_reason).
//
// Adaptive (equalize_adaptive):
//  1. Regions (surface_regions()): farthest-point sampling of up to `regions` centres among the
//     vertices with Euclidean distances (first centre: the vertex farthest from the mean position;
//     ties go to the lower index), each vertex belonging to its nearest centre. The regions have
//     similar extent, so on a surface of even curvature similar area whatever the sampling
//     density; Euclidean rather than geodesic so that point clouds and disconnected meshes work
//     alike (the price: the two sides of a wall thinner than a region share their tables).
//     Sampling stops early where every vertex coincides with a centre, so a mesh with fewer
//     distinct positions than `regions` gets fewer regions.
//  2. Per region a histogram (count or area weighted), clipped at clip_limit x its mean bin height
//     (total / 256) with the excess spread evenly over all 256 bins (clip_histogram(); OpenCV's
//     rule, one pass), and its table LUT_r = equalization_lut(). A clip_limit >= 256 clips
//     nothing: plain per-region equalization. A region without weight (area weighting, no faces
//     there) or with a flat histogram (flat_histogram() of its unclipped histogram: a patch of
//     one colour, which plain equalization would turn white) keeps the identity b / 255. When
//     the whole mesh's histogram is flat nothing is changed at all, as for equalize_global.
//  3. Blending instead of CLAHE's bilinear tile interpolation: vertex v at p, in bin b, gets
//     I' = sum_r w_r LUT_r[b] / sum_r w_r, w_r = (1 - |p - c_r|^2 / R_r^2)^3 where |p - c_r| < R_r,
//     0 beyond, with R_r = 2 x region r's radius (the largest distance of its vertices from its
//     centre c_r). The weight is a smooth (C2) function of position, so a vertex's new intensity
//     varies continuously across region borders: no seams. A vertex always lies within its own
//     region's reach, so the sum is positive. With one region the table applies as it is.
//
// Cost: O(V * regions) for the sampling, O(V * neighbouring regions) for the blend; one thread,
// deterministic (bit-identical results for the same input).
//
// Both functions validate everything before changing anything; they throw std::invalid_argument
// naming the function and what is wrong: no colours, not one colour per vertex, a non-finite or
// out-of-[0, 1] colour (with the vertex index), bad options, area weighting on a mesh without
// faces or of zero total area, bad faces, and (adaptive) a vertex with a non-finite position.

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "mesh/arrays.hpp"

namespace fusion::mesh {

// How much a vertex counts in a histogram.
enum class HistogramWeight {
  Count,  // one per vertex: the thesis's choice and the default; works on point clouds
  Area,   // vertex_areas(): a third of the incident faces' areas, so that densely sampled parts
          // do not dominate an unevenly tessellated mesh; needs faces
};

// What an equalization did. Histograms are intensity_histogram() of the colours (one count per
// vertex whatever the weighting); mean and std (population) of I are over the vertices.
struct EqualizeReport {
  std::array<std::uint64_t, 256> before{}, after{};
  double mean_before = 0, std_before = 0, mean_after = 0, std_after = 0;
  std::size_t out_of_gamut = 0;  // vertices scaled back into gamut (by more than float rounding)
  std::size_t regions = 0;       // 1 for global; the number of regions used for adaptive
  // The mesh's histogram (with the chosen weighting) was flat_histogram(): nothing was changed,
  // `after` equals `before`, and skipped_reason says why in words (empty otherwise).
  bool flat = false;
  std::string skipped_reason;
  std::size_t flat_regions = 0;  // adaptive: regions left at the identity for a flat histogram
};

struct GlobalEqualizeOptions {
  HistogramWeight weight = HistogramWeight::Count;
};

struct AdaptiveEqualizeOptions {
  int regions = 32;  // requested regions, 1 .. kMaxEqualizeRegions
  // Clip at this times the mean bin height; finite, > 1. It bounds how much a region's contrast
  // is stretched: 2 .. 4 as usual for CLAHE keeps noise down but evens out strong lighting
  // gradients only in part; 8 or more lets each region use the whole range (>= 256: no limit).
  double clip_limit = 4.0;
  HistogramWeight weight = HistogramWeight::Count;
};

inline constexpr int kMaxEqualizeRegions = 1024;

// The thesis's 3D histogram equalization of mesh.colors (see the file comment).
EqualizeReport equalize_global(Arrays& mesh, const GlobalEqualizeOptions& options = {});

// Contrast-limited adaptive equalization of mesh.colors over surface regions (file comment).
EqualizeReport equalize_adaptive(Arrays& mesh, const AdaptiveEqualizeOptions& options = {});

// The table of histogram equalization, as new intensities in [0, 1]:
// LUT[b] = floor(255 cdf(b)) / 255, cdf(b) = sum_{j <= b} h[j] / sum_j h[j] (the sums computed in
// order, so the last non-empty bin maps to exactly 1; a relative slack of 1e-12 keeps exact
// multiples of 1/255 from rounding down). Throws std::invalid_argument when an entry is negative
// or not finite, or all are zero.
std::array<double, 256> equalization_lut(const std::array<double, 256>& histogram);

// A histogram too flat to equalize: at least kFlatPeakShare of its weight in one bin, or all of it
// within kFlatSpanBins consecutive bins. Equalizing it would send its one level to white (the
// table maps the last occupied bin to 1) or stretch a few levels of noise over the whole range.
// An all-zero histogram is not flat (it has nothing to equalize; callers handle it apart).
// Throws std::invalid_argument on the histogram entries equalization_lut() rejects.
inline constexpr double kFlatPeakShare = 0.99;
inline constexpr int kFlatSpanBins = 3;
bool flat_histogram(const std::array<double, 256>& histogram);

// CLAHE's contrast limit: every bin cut at clip = clip_limit * (total / 256), the cut-off mass
// spread evenly over all 256 bins (the total is kept; bins may end up slightly above the clip, as
// in OpenCV). Throws std::invalid_argument when clip_limit is not finite or not above 1, or on
// the histogram entries equalization_lut() rejects (an all-zero histogram is returned as it is).
std::array<double, 256> clip_histogram(const std::array<double, 256>& histogram, double clip_limit);

// A split of the vertices into regions around farthest-point-sampled centres (step 1 of the file
// comment).
struct SurfaceRegions {
  std::vector<std::uint32_t> centres;  // vertex index of each region's centre, in sampling order
  std::vector<std::uint32_t> label;    // per vertex: its region, the nearest centre (ties: the
                                       // earlier one)
  std::vector<double> radius;          // per region: largest distance of its vertices from it
};

// Regions of `mesh`'s vertices (faces are not used); at most `regions`, fewer where the mesh has
// fewer distinct positions, none for no vertices. Throws std::invalid_argument when `regions` is
// outside 1 .. kMaxEqualizeRegions or a vertex position is not finite (naming the vertex).
SurfaceRegions surface_regions(const Arrays& mesh, int regions);

}  // namespace fusion::mesh
