// The host/shader contract of surface fitting (fit.comp; the CPU oracle mesh/fit_kernel.hpp
// runs the same maths over the same structs). Only 4-byte scalars, so std430 and C++ agree on
// every offset. See mesh/fit_kernel.hpp for what each field means to the per-vertex kernel.
#ifndef FUSION_SHADERS_FIT_INTERFACE_H
#define FUSION_SHADERS_FIT_INTERFACE_H

#include "interface.h"

#ifdef __cplusplus
namespace fusion::shader {
#endif

#define FUSION_FIT_MAX_RING 16u   // 1-ring neighbours the kernel handles (more: fixed)
#define FUSION_FIT_MAX_FIT 64u    // fit points per vertex
#define FUSION_FIT_MAX_LEVELS 3u  // ring levels of the fit set
#define FUSION_FIT_SIDE_SHIFT 29u // fit entry: vertex index | side mask << shift
#define FUSION_FIT_NO_FEATURE 0xffffffffu

// Thresholds of the per-vertex maths (what each guards: mesh/fit_kernel.hpp).
#define FUSION_FIT_POWER_ITERATIONS 16
#define FUSION_FIT_MIN_PIVOT 1e-5f        // LDL^T pivot of the unit-diagonal normal matrix
#define FUSION_FIT_MIN_EDGE 1e-5f         // MIC: shorter polygon edges (local units) are ignored
#define FUSION_FIT_MIN_DET 1e-6f          // MIC: near-parallel edge triples are skipped
#define FUSION_FIT_FEASIBLE_TOL 1e-5f     // MIC: how far a candidate may violate a half-plane
#define FUSION_FIT_MIC_SLACK 0.05f        // MIC: accepted shortfall of the radius
#define FUSION_FIT_MIN_CORNER_DET 0.05f   // corner: Gram determinant of the side normals
#define FUSION_FIT_MIN_SCALE_REL 1e-6f    // h must exceed this times (1 + max |p_k|)
#define FUSION_FIT_FEATURE_DAMPING 0.05f  // feature: Tikhonov weight of the side-plane solve
#define FUSION_FIT_GUARD_HALVINGS 4       // flip guard: halve the move at most this often
#define FUSION_FIT_MIN_NORMAL_WEIGHT 0.005f // normal weights: floor (keeps the fit conditioned)

// FitVertex::flags: isolated, high-valence, unresolvable feature and pinned vertices are fixed.
// Boundary vertices (an open fan) move only along their normal, onto their quadric.
#define FUSION_FIT_FLAG_BOUNDARY 1u
#define FUSION_FIT_FLAG_ISOLATED 2u
#define FUSION_FIT_FLAG_HIGH_VALENCE 4u
#define FUSION_FIT_FLAG_FIXED_FEATURE 8u
#define FUSION_FIT_FLAG_CREASE 16u
#define FUSION_FIT_FLAG_CORNER 32u
#define FUSION_FIT_FLAG_PINNED 64u  // held in place by the options (FitOptions::fix_boundary)
// A hint, no change to the result: the vertex's first ring_count fit points are its 1-ring, in
// ring order (fit.comp then reuses the 1-ring it has fetched instead of fetching them again).
#define FUSION_FIT_FLAG_RING_LEADS 128u

// Per-vertex status bits the kernel returns.
#define FUSION_FIT_STATUS_FIXED 1u  // flagged fixed, not computed
#define FUSION_FIT_STATUS_QUADRIC 2u
#define FUSION_FIT_STATUS_PLANE 4u
#define FUSION_FIT_STATUS_TANGENT 8u
#define FUSION_FIT_STATUS_FEATURE 16u
#define FUSION_FIT_STATUS_TANGLED 32u
#define FUSION_FIT_STATUS_CLAMPED 64u
#define FUSION_FIT_STATUS_REJECTED 128u
#define FUSION_FIT_STATUS_DEGENERATE 256u
#define FUSION_FIT_STATUS_GUARDED 512u

// One vertex's slices of the shared arrays. 32 bytes.
struct FitVertex {
  uint ring_begin;  // first entry of its ordered 1-ring in `ring`
  uint ring_count;  // neighbours
  uint fit_begin;   // first entry of its fit points in `fit`
  uint fit_end0;    // one past the last 1-ring fit point (absolute index into `fit`)
  uint fit_end1;    // ... 2-ring
  uint fit_end2;    // ... 3-ring (the end of the set)
  uint flags;       // FUSION_FIT_FLAG_*
  uint feature;     // index into `features` for crease and corner vertices, else NO_FEATURE
};

// A crease or corner vertex's side planes. 64 bytes.
struct FitFeature {
  float normal[9];     // unit mean normals N_0, N_1 (, N_2) of the sides, xyz each
  float direction[3];  // crease: unit N_0 x N_1 (where the fitted planes are parallel)
  uint sides;          // 2 = crease, 3 = corner
  uint crease_slot0;   // crease: ring slots of the neighbours along the crease
  uint crease_slot1;
  uint pad;
};

// Uniforms.
struct FitParams {
  float max_move;       // in units of the vertex's h
  float relaxation;     // fraction of the tangential move taken per step
  uint vertex_count;
  uint min_fit_points;  // base level: the first ring level with this many points, p included
  // Weight of a fit sample at tangent-plane distance r (local units): exp(-r^2 * this); 0 for
  // unweighted least squares.
  float weight_falloff;
  // 1: the frame normal of step 3 is the vertex's filtered normal (the `normals` array) where
  // that is a usable direction; 0: the plane fit's (the array is then not read).
  uint frame_normals;
  // Robust refit of the quadric (IRLS, one reweighting): a sample with residual r to the first
  // fit (fit space) is weighted down by 1 / (1 + (r / robust_scale)^2); 0: plain least squares.
  float robust_scale;
  // Normal weights of the height-field samples (with frame_normals, where the vertex's filtered
  // normal n is usable): a fit point whose filtered normal n_j has length above 0.5 weighs
  // exp(-(1 - n.n_j) * this) more; 0: none.
  float normal_falloff;
};

// fit.comp's push constants: the uniforms and the buffer device addresses (lo, hi words) of its
// arrays. Addresses, not bindings: a million-vertex mesh's fit sets outgrow the 128 MiB a
// binding may span on some devices (lavapipe).
struct FitPush {
  FitParams params;
  uint vertices_lo, vertices_hi;  // FitVertex per vertex
  uint ring_lo, ring_hi;          // uint
  uint fit_lo, fit_hi;            // uint
  uint features_lo, features_hi;  // FitFeature
  uint in_lo, in_hi;              // float xyz per vertex: the positions read
  uint out_lo, out_hi;            // float xyz per vertex: the positions written
  uint status_lo, status_hi;      // uint per vertex
  // The vertices this dispatch fits, as uint vertex indices, and their count: one list per
  // pipeline (SurfaceFitter sorts the vertices by valence class and feature, see fit.comp).
  uint list_lo, list_hi;
  uint list_count;
  uint normals_lo, normals_hi;  // float xyz per vertex: filtered normals (FitParams::frame_normals)
  uint pad0;
};
FUSION_PUSH_BLOCK(FitPush)

#ifdef __cplusplus
static_assert(sizeof(FitVertex) == 32, "FitVertex must match the std430 layout");
static_assert(sizeof(FitFeature) == 64, "FitFeature must match the std430 layout");
static_assert(sizeof(FitParams) == 32, "FitParams must match the std430 layout");
static_assert(sizeof(FitPush) == 112, "FitPush must match the std430 layout");
}  // namespace fusion::shader
#endif

#endif  // FUSION_SHADERS_FIT_INTERFACE_H
