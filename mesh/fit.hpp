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
  // Anisotropic mode only:
  double crease_angle_deg = 45;  // dihedral angle of a crease (filtered normals), (0, 180)
  double aniso_radius = 4;       // distance scale of D(), mean edge lengths, > 0
  // Bilateral normal filtering: passes (0..20) and range sigma as an angle, (0, 180). 4 passes
  // at 25 deg measured best on both tests/bench/fit inputs together (noisy bunny mean distance
  // 0.1235 -> 0.1049 edges, cube p95 normal error 5.93 -> 5.69 deg, against 3 at 20): noise of
  // 0.4 edges left false creases at 20 deg; 30 deg blurs the cube's edges (p95 7.5 deg).
  int normal_filter_passes = 4;
  double normal_sigma_deg = 25;
  unsigned threads = 0;  // worker threads; 0 = the hardware's (at most 16)
};

void validate_fit_options(const FitOptions& options);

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

  std::array<double, 3> origin{};  // fit space = (world - origin) / scale
  double scale = 1;                // the mean edge length, world units

  // Host only.
  FitOptions options;
  std::vector<Triangle> faces;                // the faces used (repeated-index ones dropped)
  std::vector<std::uint32_t> fan_begin, fan;  // per vertex its faces in fan order (CSR)
  std::vector<std::uint32_t> candidates;      // anisotropic: unfiltered, same slots as `fit`
  std::vector<std::array<std::uint32_t, 3>> candidate_end;  // per vertex: ends of rings 1..3
  std::size_t boundary_vertices = 0;

  std::size_t vertex_count() const { return vertices.size(); }
};

// Validates `options` and `mesh` (see the header comment for what is refused) and builds the
// inputs; anisotropic mode classifies the vertices from mesh.positions too.
FitInputs build_fit_inputs(const Arrays& mesh, const FitOptions& options);

// Anisotropic mode: rebuilds what depends on the normals from fit-space positions `fit_positions`
// (one per vertex, finite). Isotropic mode: nothing to do.
void update_fit_inputs(FitInputs& inputs, const std::vector<Vec3f>& fit_positions);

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
// (the first call, and anisotropic rebuilds), so a GPU backend uploads them again.
using FitStep = std::function<FitStepStats(const FitInputs& inputs, bool inputs_changed,
                                           const std::vector<Vec3f>& in, std::vector<Vec3f>& out)>;

// The part of the noise along the normals that the first step removes (see "Convergence").
inline constexpr double kFirstStepShare = 0.64;

// The noise estimate from the first step, `before` -> `after` (fit space): 1.4826 x the median
// |move . n| over the vertices that can move, n their area-weighted normal before the step, /
// kFirstStepShare. In mean edge lengths.
double noise_from_first_step(const FitInputs& inputs, const std::vector<Vec3f>& before,
                             const std::vector<Vec3f>& after);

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
