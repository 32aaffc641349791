#include "mesh/fit_gpu.hpp"

#include <span>

namespace fusion::mesh {

FitStep gpu_fit_step(gpu::SurfaceFitter& fitter) {
  return [&fitter](const FitInputs& inputs, bool inputs_changed, const std::vector<Vec3f>& in,
                   std::vector<Vec3f>& out) {
    if (inputs_changed)
      fitter.set_inputs(inputs.params, inputs.vertices, inputs.ring, inputs.fit, inputs.features);
    else
      fitter.set_params(inputs.params);  // the loop adapts them to the noise
    if (!inputs.normals.empty()) fitter.set_normals(inputs.normals);
    out.resize(in.size());
    std::vector<std::uint32_t> status(in.size());
    // Vec3f is std::array<float, 3>: a vector of them is 3n contiguous floats.
    static_assert(sizeof(Vec3f) == 3 * sizeof(float));
    fitter.step(std::span<const float>(in.empty() ? nullptr : in[0].data(), 3 * in.size()),
                std::span<float>(out.empty() ? nullptr : out[0].data(), 3 * out.size()), status);
    return summarize_step(in, out, status);
  };
}

FitReport smooth_gpu(Arrays& mesh, const FitOptions& options, gpu::SurfaceFitter& fitter) {
  return smooth(mesh, options, gpu_fit_step(fitter));
}

}  // namespace fusion::mesh
