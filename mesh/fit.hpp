#pragma once
// Quadric surface fitting with optimum (MIC) vertex projection, isotropic and anisotropic
// (feature-preserving): thesis ch. 3.2-3.3 after Wang & Yu (Graphical Models 73, 2011; JCST
// 2012). The papers' bodies were not available; the details below are this project's choices.
//
// Host side and CPU oracle. build_fit_inputs() turns a manifold mesh into the CSR arrays that a
// GPU kernel uploads (FitInputs); fit_step_cpu() runs one Jacobi step of the per-vertex kernel
// of mesh/fit_kernel.hpp (which documents the per-vertex maths) over every vertex on threads;
// smooth_cpu() is the whole loop. A GPU implementation runs the same kernel over the same arrays.
//
// Host preprocessing (once):
//  - Scale and origin: fit space = (world - origin) / scale with origin the bounding-box centre
//    and scale the mean length of the mesh's edges (1 where they all have length 0; nothing then
//    moves). Tolerances and moves are in these units ("mean edge lengths").
//  - Topology: faces with a repeated vertex index are ignored (no area, no orientation). The rest
//    must be manifold and consistently oriented (at most two faces per edge, running along it in
//    opposite directions; one fan of faces per vertex); otherwise std::invalid_argument names the
//    first offending edge or vertex: run mesh::repair() first (it is not run here, because it
//    would renumber the vertices that smooth_cpu() moves in place). Geometric degeneracy (zero
//    area, coincident or duplicated points) is accepted.
//  - Per vertex the ordered 1-ring (counter-clockwise, following the faces' winding); vertices on
//    a boundary (an open fan) are flagged and fixed, as are isolated vertices and vertices with
//    more than kMaxRing = 16 neighbours.
//  - Fit candidates: the 1-, 2-, ..., max_rings-ring by breadth-first search, in that order, at
//    most kMaxFit = 64 (the last ring is truncated in search order). The kernel takes the first
//    ring level with at least points_per_unknown x 6 points (p included; 12 by default: the
//    2-ring on a regular mesh) and adds further levels only while the normal equations are
//    ill-conditioned (adaptive rings).
//  - Each step is a Jacobi step (every vertex reads the previous positions), which is what a GPU
//    dispatch does; `relaxation` damps the tangential part so that such steps converge.
//
// Convergence (smooth(), host side, the same for every backend). Repeated quadric fitting is a
// fourth-order flow: on smooth surfaces it keeps removing noise, step after step, but it has no
// fixed point at creases and thin ridges. Next to a crease the 2-ring's quadric overshoots (a
// clean lattice cube's faces bulge +0.10 mean edges two edges from its creases after 10 steps,
// +0.27 after 50, +0.39 after 100, and the ripple travels inwards), so the distance to the truth
// grew with the iterations on the cube and the bunny (its ears) while it kept falling on spheres
// and tori. Not the cause: the MIC's tangential moves (the same with relaxation 0.01), the fit
// sets (topological, so they never grow with moved vertices), the boundary (the same with
// fix_boundary). Two rules make the result independent of the iteration count:
//  - Fidelity: after each step every vertex's offset from the input along its (area-weighted)
//    normal shrinks by `fidelity`, so the loop converges to a fixed point where the fit's pull
//    balances the pull back, instead of drifting.
//  - Noise estimate sigma (FitReport::noise_estimate, mean edges): 1.4826 x the median of the
//    first step's moves along the normals (a robust standard deviation) / kFirstStepShare, the
//    part of the noise one step removes. The loop stops once a step's mean move falls below
//    stop_fraction x sigma (besides the largest move falling below `tolerance`).
//  The defaults (fidelity 0.02, stop_fraction 0.01, at most 20 steps) were chosen on a sphere,
//  the lattice cube and the bunny (noise 0.2, 0.3, 0.5 mean edges, one seed) and checked on a
//  torus, a bumpy sphere and other seeds: the loop stops after 9-17 steps, and 150 steps allowed
//  give the same mesh; against the former 10 plain steps, RMS distance to the truth 0.96-0.98x on
//  the cube, 1.00-1.03x on the bunny and 1.04-1.07x on the smooth shapes (which alone would gain
//  from ever more steps).
//
// Robust fits (both modes; update_fit_inputs() rebuilds the filtered normals before every step,
// mesh/fit_normals.cpp). What the normal-filtering denoisers do, applied to the quadric fits:
//  - Filtered normals: the face normals after bilateral normal filtering (below); a vertex's is
//    the area-weighted mean of its faces' (boundary vertices keep none). The kernel takes it as
//    the quadric's frame normal (filtered_frames) instead of the noisy plane fit.
//  - Normal weights: from the second step on, each fit point also weighs exp(-(1 - n.n_j) /
//    (1 - cos normal_weight_deg)) by its filtered normal n_j: points across a crease or a fold
//    barely bend the quadric, so isotropic fitting no longer rounds edges.
//  - IRLS: from the second step on, one Cauchy reweighting of the quadric's samples by their
//    residuals, scale robust_scale x the noise estimate.
//  - Vertex update along the filtered normals (Sun et al. 2007, Zheng et al. 2011) after each
//    kernel step, at a weight that ramps with the noise estimate (normal_update_from/_full).
//  The first step fits plainly: its moves give the noise estimate (see "Convergence").
//  Defaults chosen on the sphere, the lattice cube and the bunny, seed 1000 of tests/bench/
//  quality, at noise 0.2, 0.3, 0.5; the torus, the CAD part and seed 1001 report: isotropic RMS
//  distance 0.85-0.99x the best Open3D filter on the choosing set, 0.83-1.05x on the rest (was
//  1.09-1.37x). The floor on the normal weights (GPU/CPU agreement) costs the creased meshes
//  most: without it the cube's worst was 0.85x and the CAD part's 0.99x.
//
// Anisotropic mode, rebuilt by update_fit_inputs() before every iteration (what depends on the
// current normals; the isotropic mode rebuilds nothing):
//  - Face normals n_f filtered by `normal_filter_passes` passes of bilateral normal filtering
//    (after Zheng et al. 2011): n'_f = normalise(sum_g A_g w_s w_r n_g) over the faces g sharing
//    a vertex with f (counted once per shared vertex, so edge neighbours weigh twice), w_s =
//    exp(-|c_f - c_g|^2 / 2) (centroids, one mean edge as sigma), w_r = exp(-|n_f - n_g|^2 /
//    (2 sigma_r^2)), sigma_r = 2 sin(normal_sigma_deg / 2) (a chord of the unit sphere).
//  - Sides of an interior vertex: its fan of faces is cut at every edge whose two faces' filtered
//    normals differ by more than crease_angle_deg; adjacent sectors whose area-weighted mean
//    normals differ by less than that are merged again. 0 or 1 cut: a regular vertex (one side);
//    2: a crease (kFlagCrease; direction t = N_0 x N_1, crease neighbours = the two cut edges'
//    far ends); 3: a corner (kFlagCorner); more: fixed (kFlagFixedFeature).
//  - Each side s has a reference triangle t_s: the face of the side whose filtered normal is
//    closest to the side's mean normal (for a regular vertex: the fan's face closest to the
//    vertex normal). A candidate q is represented, for side s, by its incident face t_q whose
//    filtered normal is closest to that of t_s, and belongs to the side when the normal-weighted
//    distance
//        D(t_s, t_q) = (|c_s - c_q| / aniso_radius)^2 + ((1 - n_s.n_q) / (1 - cos crease_angle))^2
//    is at most 1 (c: centroids, fit space). Points on a crease have faces on both sides and join
//    both; points across a crease have none like t_s and are left out. Regular vertices fit the
//    quadric to their side's points; crease and corner vertices fit one plane per side and move
//    onto the planes' intersection line (then along it) or point (fit_kernel.hpp).
//  - What is rebuilt: `fit` (same slots as the candidates, each vertex's kept points compacted
//    to the front, side masks in the top bits), each FitVertex's fit_end* / flags / feature, and
//    `features`. The GPU uploads those three again; `ring` never changes.

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "mesh/arrays.hpp"
#include "mesh/fit_kernel.hpp"

namespace fusion::mesh {

enum class FitMode { Isotropic, Anisotropic };

// Parameters; validate_fit_options() throws std::invalid_argument naming a bad one.
struct FitOptions {
  FitMode mode = FitMode::Isotropic;
  int iterations = 20;      // at most this many Jacobi steps, >= 0
  double tolerance = 1e-3;  // stop once the largest move < tolerance mean edge lengths, >= 0
  // Stop once a step's mean move is below this times the noise estimate, [0, 1) (0: never).
  double stop_fraction = 0.01;
  // Per step, the part of each vertex's offset from the input along its normal taken back,
  // [0, 1) (0: none). See "Convergence" above.
  double fidelity = 0.02;
  double max_move = 0.5;  // a step moves a vertex at most this times its h (mean spoke), > 0
  int max_rings = 3;      // fit candidates up to this ring, 1..3
  // The kernel fits over the first ring level with at least points_per_unknown x 6 points (p
  // included), 1..10. 2 (the 2-ring on a regular mesh) keeps curved surfaces where they are; 4
  // (the 3-ring) smooths noise more per step but drifts more on strongly curved surfaces.
  int points_per_unknown = 2;
  // Fraction of the way to the MIC centre (crease: to the crease neighbours' midpoint) taken per
  // step, (0, 1]. Jacobi steps with the whole way (1) leave the alternating mode of the
  // tangential update undamped (neighbours swap sides step after step); 0.5 damps every mode.
  double relaxation = 0.5;
  // Fit samples weigh exp(-r^2 / (2 sigma^2)), r their tangent-plane distance in units of the
  // vertex's mean spoke h; 0 = unweighted. 0.85 measured closest to the truth on a noisy bunny
  // and cube (tests/bench/fit); larger sigmas let the far 2-ring bend the quadric.
  double weight_sigma = 0.85;
  // Boundary vertices (of an open mesh) move only along their fitted normal onto their quadric,
  // so the boundary keeps its place within the surface but loses its noise across it; true
  // keeps them exactly where they are.
  bool fix_boundary = false;
  // Robust fits (both modes; see "Robust fits" above):
  bool filtered_frames = true;  // quadric frames from the filtered vertex normals
  // Fit points weigh exp(-(1 - n.n_j) / (1 - cos this)) by their filtered normals' angle to the
  // vertex's (needs filtered_frames), (0, 180); 0: no normal weights.
  double normal_weight_deg = 15;
  // IRLS: Cauchy scale of the quadric refit in noise estimates, >= 0 (0: plain least squares).
  double robust_scale = 2;
  // Per step, passes of the vertex update that follows the filtered face normals, 0..10, at a
  // weight that ramps with the noise estimate sigma from 0 at normal_update_from to 1 at
  // normal_update_full (mean edges, 0 <= from < full): detailed shapes lose detail to it at low
  // noise, all gain from it at high noise.
  int normal_update_passes = 1;
  double normal_update_from = 0.2;
  double normal_update_full = 0.45;
  // The fit radius grows with the noise: weight_sigma x (1 + noise_radius x sigma), sigma the
  // noise estimate in mean edges, [0, 10].
  double noise_radius = 0;
  // Anisotropic mode only:
  double crease_angle_deg = 45;  // dihedral angle of a crease (filtered normals), (0, 180)
  double aniso_radius = 4;       // distance scale of D(), mean edge lengths, > 0
  // Bilateral normal filtering (both modes: the frames and the vertex update, and the
  // anisotropic classification): passes (0..20) and range sigma as an angle, (0, 180). 4 passes
  // at 25 deg measured best on both tests/bench/fit inputs together (noisy bunny mean distance
  // 0.1235 -> 0.1049 edges, cube p95 normal error 5.93 -> 5.69 deg, against 3 at 20): noise of
  // 0.4 edges left false creases at 20 deg; 30 deg blurs the cube's edges (p95 7.5 deg).
  int normal_filter_passes = 4;
  double normal_sigma_deg = 25;
  unsigned threads = 0;  // worker threads; 0 = the hardware's (at most 16)
};

void validate_fit_options(const FitOptions& options);

// Whether the options need the filtered normals (rebuilt by update_fit_inputs() every step).
inline bool needs_filtered_normals(const FitOptions& o) {
  return o.mode == FitMode::Anisotropic || o.filtered_frames || o.normal_update_passes > 0;
}

// What smooth_cpu() did. Per-vertex counts are those of the last iteration.
struct FitReport {
  enum class Stop { Iterations, Tolerance, Noise };  // why the loop ended
  int iterations = 0;                                // Jacobi steps run
  Stop stop = Stop::Iterations;
  double last_max_move = 0;         // largest move of the last step, in mean edge lengths
  double last_mean_move = 0;        // mean move of the last step, in mean edge lengths
  double noise_estimate = 0;        // sigma of the noise along the normals, mean edge lengths
  std::size_t plane_fallbacks = 0;  // quadric ill-conditioned: plane (or tangent plane) used
  std::size_t tangled = 0;          // vertices whose projected 1-ring has an empty kernel
  std::size_t crease_vertices = 0;  // anisotropic: moved along a crease
  std::size_t corner_vertices = 0;  // anisotropic: moved to a corner
  std::size_t boundary_vertices =
      0;  // on a boundary (moved only along their normal unless fix_boundary)
  std::size_t fixed_vertices = 0;  // fixed for any reason, boundary ones included
};

// Exactly what a GPU implementation uploads (the first block) plus what the host keeps for the
// anisotropic rebuilds. Fit-space positions are the per-iteration state, kept outside.
struct FitInputs {
  fitk::FitParams params{};                // uniforms
  std::vector<fitk::FitVertex> vertices;   // one per vertex
  std::vector<std::uint32_t> ring;         // ordered 1-rings, FitVertex::ring_begin/count
  std::vector<std::uint32_t> fit;          // fit points: index | side mask << kSideShift
  std::vector<fitk::FitFeature> features;  // crease and corner vertices (anisotropic)
  std::vector<float> normals;  // filtered vertex normals, xyz (filtered_frames), else empty

  std::array<double, 3> origin{};  // fit space = (world - origin) / scale
  double scale = 1;                // the mean edge length, world units

  // Host only.
  FitOptions options;
  std::vector<Triangle> faces;                // the faces used (repeated-index ones dropped)
  std::vector<std::uint32_t> fan_begin, fan;  // per vertex its faces in fan order (CSR)
  std::vector<std::uint32_t> candidates;      // anisotropic: unfiltered, same slots as `fit`
  std::vector<std::array<std::uint32_t, 3>> candidate_end;  // per vertex: ends of rings 1..3
  std::size_t boundary_vertices = 0;
  // Filtered face normals of the last update_fit_inputs() (normal_update_passes > 0), fit space.
  std::vector<std::array<double, 3>> face_normals;

  std::size_t vertex_count() const { return vertices.size(); }
};

// Validates `options` and `mesh` (see the header comment for what is refused) and builds the
// inputs; anisotropic mode classifies the vertices from mesh.positions too.
FitInputs build_fit_inputs(const Arrays& mesh, const FitOptions& options);

// Rebuilds what depends on the normals from fit-space positions `fit_positions` (one per vertex,
// finite): the filtered normals (needs_filtered_normals()) and, anisotropic, the classification.
void update_fit_inputs(FitInputs& inputs, const std::vector<Vec3f>& fit_positions);

// The vertex update that follows the filtered normals (after Sun et al. 2007; Zheng et al.
// 2011): `passes` Jacobi passes of x_v += w/|F_v| sum_f n_f (n_f . (c_f - x_v)) over v's faces f,
// w = `weight` (1: the papers' step; 0 or less: nothing),
// n_f the filtered normals of the last update_fit_inputs(), c_f the centroids of `pos` (fit
// space). Fixed and boundary vertices stay. Throws std::invalid_argument on a size mismatch or
// when the inputs hold no filtered normals.
void follow_filtered_normals(const FitInputs& inputs, std::vector<Vec3f>& pos, int passes,
                             double weight = 1);

// World <-> fit space.
std::vector<Vec3f> to_fit_space(const FitInputs& inputs, const std::vector<Vec3f>& world);
std::vector<Vec3f> from_fit_space(const FitInputs& inputs, const std::vector<Vec3f>& fit_space);

// One Jacobi step's per-vertex outcome, summed.
struct FitStepStats {
  double max_move = 0;  // largest |out - in|, fit space (mean edge lengths)
  std::size_t quadric = 0, plane = 0, tangent = 0, feature = 0, tangled = 0, clamped = 0,
              rejected = 0, degenerate = 0, fixed = 0;
};

// One Jacobi step over all vertices: out[v] = fit_vertex(v) reading only `in` (fit space).
// Throws std::invalid_argument when in.size() differs from the vertex count or a position is not
// finite. `out` is resized; it must not be `in`.
FitStepStats fit_step_cpu(const FitInputs& inputs, const std::vector<Vec3f>& in,
                          std::vector<Vec3f>& out);

// Adds one vertex's fit_vertex() status bits to `stats` (not max_move).
void count_status(FitStepStats& stats, std::uint32_t status);

// The stats of a step computed elsewhere (the GPU): statuses counted, the largest move measured.
FitStepStats summarize_step(const std::vector<Vec3f>& in, const std::vector<Vec3f>& out,
                            const std::vector<std::uint32_t>& status);

// One Jacobi step by some backend: `inputs_changed` says the inputs differ from the last call's
// (the first call, and anisotropic rebuilds), so a GPU backend uploads them again; the uniforms
// (params) and the filtered normals may change every step and are taken every call.
using FitStep = std::function<FitStepStats(const FitInputs& inputs, bool inputs_changed,
                                           const std::vector<Vec3f>& in, std::vector<Vec3f>& out)>;

// The part of the noise along the normals that the first step removes (see "Convergence").
inline constexpr double kFirstStepShare = 0.63;

// The noise estimate from the first step, `before` -> `after` (fit space): 1.4826 x the median
// |move . n| over the vertices that can move, n their area-weighted normal before the step, /
// kFirstStepShare. In mean edge lengths.
double noise_from_first_step(const FitInputs& inputs, const std::vector<Vec3f>& before,
                             const std::vector<Vec3f>& after);

// After the first step (which fits plainly, so that its moves measure the noise): the robust
// scale, the normal weights and the fit radius for noise `sigma` (mean edges, the noise
// estimate) into in.params (FitOptions: robust_scale, normal_weight_deg, noise_radius).
void adapt_to_noise(FitInputs& inputs, double sigma);

// The weight of the vertex update that follows the filtered normals at noise `sigma` (FitOptions:
// normal_update_from, normal_update_full); 0 for a non-finite sigma.
double normal_update_weight(const FitOptions& options, double sigma);

// The whole loop on `mesh` in place: build, then up to options.iterations steps (rebuilding the
// anisotropic inputs before each but the first), each followed by the fidelity pull, stopping
// once a step's largest move is below options.tolerance or its mean move below
// options.stop_fraction x the noise estimate. Vertices that never moved keep their exact
// coordinates; faces and colours are untouched; normals, where the mesh has them, are recomputed
// (area-weighted). Throws as build_fit_inputs().
FitReport smooth(Arrays& mesh, const FitOptions& options, const FitStep& step);

// smooth() with fit_step_cpu(): the oracle.
FitReport smooth_cpu(Arrays& mesh, const FitOptions& options);

}  // namespace fusion::mesh
