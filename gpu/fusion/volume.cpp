#include "gpu/fusion/volume.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace fusion::gpu {

ModelMaps::ModelMaps(std::shared_ptr<Context> ctx, const proto::Intrinsics& k)
    : intrinsics(k),
      vertices(ctx, std::uint64_t(k.width) * k.height * 16, Memory::DeviceLocal, "model vertices"),
      normals(ctx, std::uint64_t(k.width) * k.height * 16, Memory::DeviceLocal, "model normals"),
      depth_m(ctx, std::uint64_t(k.width) * k.height * 4, Memory::DeviceLocal, "model depth"),
      colors(ctx, std::uint64_t(k.width) * k.height * 4, Memory::DeviceLocal, "model colours") {}

Voxel unpack_voxel(const std::array<std::uint32_t, 2>& raw) {
  Voxel v;
  v.tsdf = float(static_cast<std::int16_t>(raw[0] & 0xFFFF)) / 32767.0f;
  v.weight = raw[0] >> 16;
  v.rgb = {std::uint8_t(raw[1]), std::uint8_t(raw[1] >> 8), std::uint8_t(raw[1] >> 16)};
  v.color_weight = raw[1] >> 24;
  return v;
}

std::array<std::uint32_t, 2> pack_voxel(const Voxel& v) {
  auto t = static_cast<std::int16_t>(std::lround(std::clamp(v.tsdf, -1.0f, 1.0f) * 32767.0f));
  return {std::uint32_t(std::uint16_t(t)) | std::min<std::uint32_t>(v.weight, 65535) << 16,
          v.rgb[0] | std::uint32_t(v.rgb[1]) << 8 | std::uint32_t(v.rgb[2]) << 16 |
              std::min<std::uint32_t>(v.color_weight, 255) << 24};
}

double ms_of(const std::vector<Timing>& timings, std::string_view label) {
  double ms = 0;
  for (const auto& t : timings)
    if (t.label == label) ms += t.ms;
  return ms;
}

std::uint64_t check_frame(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                          const proto::Intrinsics& k) {
  const std::uint64_t pixels = std::uint64_t(k.width) * k.height;
  if (!(k.fx > 0) || !(k.fy > 0) || pixels == 0)
    throw std::invalid_argument("integrate: bad intrinsics");
  if (depth_m.size() != pixels * 4)
    throw std::invalid_argument("integrate: depth buffer holds " + std::to_string(depth_m.size()) +
                                " bytes, expected " + std::to_string(pixels * 4) + " for " +
                                std::to_string(k.width) + "x" + std::to_string(k.height));
  if (!rgb.empty() && rgb.size() != pixels * 3)
    throw std::invalid_argument("integrate: colour image holds " + std::to_string(rgb.size()) +
                                " bytes, expected " + std::to_string(pixels * 3));
  return pixels;
}

void stage_colour(const std::shared_ptr<Context>& ctx, std::span<const std::uint8_t> rgb,
                  std::uint64_t pixels, std::optional<Buffer>& buffer) {
  if (!buffer || buffer->size() != pixels * 4)
    buffer.emplace(ctx, pixels * 4, Memory::HostVisible, "frame colour");
  if (rgb.empty()) return;
  auto* out = reinterpret_cast<std::uint32_t*>(buffer->mapped().data());
  for (std::uint64_t i = 0; i < pixels; ++i)
    out[i] = rgb[3 * i] | rgb[3 * i + 1] << 8 | rgb[3 * i + 2] << 16 | 0xFF000000u;
}

RaySteps ray_steps(float voxel, float truncation, float near_m, float far_m) {
  if (!(near_m >= 0) || !(far_m > near_m))
    throw std::invalid_argument("raycast: need 0 <= near < far");
  RaySteps s;
  s.fine = std::min(0.5f * voxel, 0.25f * truncation);
  // Never past the observed band in one step: a saturated voxel is a truncation from the surface.
  s.coarse = std::min(0.8f * truncation, truncation - voxel);
  // Half the distance the TSDF promises: projective TSDF values overstate the distance along
  // rays other than the integrating camera's, and a crossing is refined once when a step was long.
  s.band = 0.5f * truncation;
  return s;
}

Mat34 rigid(const proto::Pose& T) {
  return {T[0], T[1], T[2], T[3], T[4], T[5], T[6], T[7], T[8], T[9], T[10], T[11]};
}

Mat34 inverse_rigid(const proto::Pose& T) {
  // [R t]^-1 = [R^T, -R^T t]
  Mat34 m{};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m[r * 4 + c] = T[c * 4 + r];
  for (int r = 0; r < 3; ++r)
    m[r * 4 + 3] = -(m[r * 4 + 0] * T[3] + m[r * 4 + 1] * T[7] + m[r * 4 + 2] * T[11]);
  return m;
}

void check_pose(const proto::Pose& T, const std::string& what) {
  for (double v : T)
    if (!std::isfinite(v)) throw std::invalid_argument(what + " has a non-finite entry");
  if (T[12] != 0 || T[13] != 0 || T[14] != 0 || T[15] != 1)
    throw std::invalid_argument(what + "'s last row is not 0 0 0 1");
  const double det = T[0] * (T[5] * T[10] - T[6] * T[9]) - T[1] * (T[4] * T[10] - T[6] * T[8]) +
                     T[2] * (T[4] * T[9] - T[5] * T[8]);
  if (det < 0) throw std::invalid_argument(what + " is a reflection (det R < 0), not a rotation");
  // Rows of R must be orthonormal (a rigid transform).
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double d = T[a * 4] * T[b * 4] + T[a * 4 + 1] * T[b * 4 + 1] + T[a * 4 + 2] * T[b * 4 + 2];
      if (std::abs(d - (a == b ? 1.0 : 0.0)) > 1e-3)
        throw std::invalid_argument(what + " is not a rigid transform (rotation not orthonormal)");
    }
}

}  // namespace fusion::gpu
