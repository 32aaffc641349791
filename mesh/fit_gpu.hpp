#pragma once
// Surface fitting with the per-vertex work on the GPU (gpu/fit, shaders/fit.comp): the same loop
// and host-built inputs as smooth_cpu() (mesh/fit.hpp), whose kernel is the oracle the GPU is
// tested against. A library of its own (fusion_mesh_gpu) so that mesh/ alone needs no Vulkan.

#include "gpu/fit/surface_fitter.hpp"
#include "mesh/fit.hpp"

namespace fusion::mesh {

/// A FitStep running fit.comp: uploads the inputs when they changed, then one Jacobi step.
FitStep gpu_fit_step(gpu::SurfaceFitter& fitter);

/// smooth() with gpu_fit_step().
FitReport smooth_gpu(Arrays& mesh, const FitOptions& options, gpu::SurfaceFitter& fitter);

}  // namespace fusion::mesh
