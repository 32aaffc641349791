#include "gpu/fusion/tsdf_volume.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "gpu/fusion/marching_cubes_table.hpp"
#include "shaders/interface.h"

namespace fusion::gpu {
namespace {

static_assert(FUSION_MC_WORDS_PER_CASE == marching_cubes::kWordsPerCase);

shader::VolumeParams volume_params(const Buffer& voxels, const VolumeConfig& c) {
  std::uint64_t a = voxels.device_address();
  return {static_cast<std::uint32_t>(a),
          static_cast<std::uint32_t>(a >> 32),
          c.resolution[0],
          c.resolution[1],
          c.resolution[2],
          c.voxel_size_m,
          c.truncation_m,
          c.origin_m[0],
          c.origin_m[1],
          c.origin_m[2]};
}

std::uint64_t voxels_of(const VolumeConfig& c) {
  return std::uint64_t(c.resolution[0]) * c.resolution[1] * c.resolution[2];
}

// Occupancy bricks of a volume: FUSION_BRICK voxels per side, rounded up.
std::array<std::uint32_t, 3> brick_grid(const VolumeConfig& c) {
  std::array<std::uint32_t, 3> n{};
  for (int a = 0; a < 3; ++a) n[a] = (c.resolution[a] + FUSION_BRICK - 1) / FUSION_BRICK;
  return n;
}

std::uint64_t bricks_of(const VolumeConfig& c) {
  auto n = brick_grid(c);
  return std::uint64_t(n[0]) * n[1] * n[2];
}

const VolumeConfig& validated(const VolumeConfig& c) {
  auto bad = [](const std::string& m) { throw std::invalid_argument("volume: " + m); };
  for (auto r : c.resolution)
    if (r < 2 || r > 2048) bad("resolution must be 2..2048 voxels per axis");
  // Marching cubes names edges 3 * voxel + axis in 32 bits.
  if (voxels_of(c) * 3 >= (1ull << 32)) bad("more than 1.4 billion voxels");
  if (!(c.voxel_size_m > 0) || !std::isfinite(c.voxel_size_m)) bad("voxel size must be positive");
  // Raycast normals difference trilinear samples a voxel apart, behind the surface too.
  if (!(c.truncation_m >= 2 * c.voxel_size_m))
    bad("truncation must be at least two voxels (" + std::to_string(2 * c.voxel_size_m) + " m)");
  for (float o : c.origin_m)
    if (!std::isfinite(o)) bad("origin must be finite");
  if (c.max_weight < 1 || c.max_weight > 65535) bad("max_weight must be 1..65535");
  if (!(c.max_depth_m > 0)) bad("max_depth_m must be positive");
  return c;
}

}  // namespace

TsdfVolume::TsdfVolume(std::shared_ptr<Context> ctx, const VolumeConfig& config)
    : ctx_(ctx),
      config_(validated(config)),
      voxels_(ctx, voxels_of(config) * 8, Memory::DeviceLocal, "TSDF volume",
              Buffer::Use::Addressed),
      bricks_(ctx, bricks_of(config_) * 4, Memory::DeviceLocal, "TSDF occupancy bricks"),
      integrate_(ctx, "integrate"),
      raycast_(ctx, "raycast"),
      classify_(ctx, "mc_classify"),
      triangles_(ctx, "mc_triangles"),
      vertices_(ctx, "mc_vertices"),
      params_(ctx, 256, Memory::HostVisible, "volume parameters"),
      table_(Buffer::from<std::uint32_t>(ctx, marching_cubes::gpu_table(), "marching cubes table")),
      seq_(ctx) {
  if (config_.color_band_m <= 0) config_.color_band_m = config_.truncation_m * 0.5f;
  static_assert(sizeof(shader::IntegrateParams) <= 256 && sizeof(shader::RaycastParams) <= 256);
  reset();
}

void TsdfVolume::reset() {
  seq_.fill(voxels_, 0);  // weight 0 everywhere: nothing observed
  seq_.fill(bricks_, 0);  // and no brick holds a surface
  seq_.submit();
}

VolumeStats TsdfVolume::stats() const {
  VolumeStats s;
  s.kind = "dense";
  s.voxels = voxel_count();
  s.device_bytes = s.peak_device_bytes = voxels_.size() + bricks_.size();
  return s;
}

std::uint64_t TsdfVolume::voxel_count() const {
  return voxels_of(config_);
}

TsdfVolume::Box TsdfVolume::frustum_box(const proto::Intrinsics& k, const proto::Pose& T,
                                        float near_m, float far_m) const {
  double lo[3], hi[3];
  for (int a = 0; a < 3; ++a) lo[a] = std::numeric_limits<double>::max(), hi[a] = -lo[a];
  for (double z : {double(near_m), double(far_m)})
    for (double u : {-0.5, double(k.width) - 0.5})
      for (double v : {-0.5, double(k.height) - 0.5}) {
        double c[3] = {(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z};
        for (int r = 0; r < 3; ++r) {
          double w = T[r * 4] * c[0] + T[r * 4 + 1] * c[1] + T[r * 4 + 2] * c[2] + T[r * 4 + 3];
          lo[r] = std::min(lo[r], w), hi[r] = std::max(hi[r], w);
        }
      }
  Box b;
  for (int a = 0; a < 3; ++a) {
    double g0 = std::floor((lo[a] - config_.origin_m[a]) / config_.voxel_size_m);
    double g1 = std::floor((hi[a] - config_.origin_m[a]) / config_.voxel_size_m);
    double res = config_.resolution[a];
    g0 = std::clamp(g0, 0.0, res);
    g1 = std::clamp(g1 + 1, 0.0, res);
    b.min[a] = static_cast<std::uint32_t>(g0);
    b.size[a] = g1 > g0 ? static_cast<std::uint32_t>(g1 - g0) : 0;
  }
  return b;
}

void TsdfVolume::integrate(const Buffer& depth_m, std::span<const std::uint8_t> rgb,
                           const proto::Intrinsics& k, const proto::Pose& T_world_camera) {
  const std::uint64_t pixels = check_frame(depth_m, rgb, k);
  check_pose(T_world_camera);

  stage_colour(ctx_, rgb, pixels, color_);

  const float near_m = 0.05f, far_m = config_.max_depth_m + config_.truncation_m;
  Box box = frustum_box(k, T_world_camera, near_m, far_m);
  last_box_voxels_ = std::uint64_t(box.size[0]) * box.size[1] * box.size[2];
  if (last_box_voxels_ == 0) return;  // the camera sees none of the volume

  Mat34 m = inverse_rigid(T_world_camera);
  shader::IntegrateParams p{};
  p.volume = volume_params(voxels_, config_);
  p.box_min_x = box.min[0], p.box_min_y = box.min[1], p.box_min_z = box.min[2];
  p.box_size_x = box.size[0], p.box_size_y = box.size[1], p.box_size_z = box.size[2];
  float* r = &p.r00;
  for (int i = 0; i < 12; ++i) r[i] = static_cast<float>(m[i]);
  p.fx = k.fx, p.fy = k.fy, p.cx = k.cx, p.cy = k.cy;
  p.width = k.width, p.height = k.height;
  p.has_color = rgb.empty() ? 0 : 1;
  p.max_weight = config_.max_weight;
  p.color_band = config_.color_band_m;
  p.near_m = near_m;
  p.far_m = far_m;
  write_params(params_, p);
  seq_.dispatch(integrate_, {&params_, &depth_m, &*color_, &bricks_},
                groups_for(integrate_, box.size[0], box.size[1]), "integrate");
  seq_.submit();
}

void TsdfVolume::raycast(const proto::Pose& T_world_camera, ModelMaps& maps, float near_m,
                         float far_m, RaycastOutputs outputs) {
  check_pose(T_world_camera);
  const proto::Intrinsics& k = maps.intrinsics;
  Mat34 m = rigid(T_world_camera);
  shader::RaycastParams p{};
  p.volume = volume_params(voxels_, config_);
  float* r = &p.r00;
  for (int i = 0; i < 12; ++i) r[i] = static_cast<float>(m[i]);
  p.fx = k.fx, p.fy = k.fy, p.cx = k.cx, p.cy = k.cy;
  p.width = k.width, p.height = k.height;
  p.near_m = near_m, p.far_m = far_m;
  const RaySteps steps = ray_steps(config_.voxel_size_m, config_.truncation_m, near_m, far_m);
  p.fine_step = steps.fine, p.coarse_step = steps.coarse, p.band_step = steps.band;
  p.with_colors = outputs.colors ? 1u : 0u;
  p.with_normals = outputs.normals ? 1u : 0u;
  write_params(params_, p);
  seq_.dispatch(raycast_,
                {&params_, &maps.vertices, &maps.normals, &maps.depth_m, &maps.colors, &bricks_},
                groups_for(raycast_, k.width, k.height), "raycast");
  seq_.submit();
}

proto::MeshArrays TsdfVolume::extract_mesh() {
  const auto& res = config_.resolution;
  shader::MarchingParams p{};
  p.volume = volume_params(voxels_, config_);

  // Pass 1: active cubes. The list is sized for a few surfaces through the volume and grown
  // (then the pass rerun) when the count read back says it overflowed.
  std::uint64_t cap = std::max<std::uint64_t>(
      65536, 2 * (std::uint64_t(res[0]) * res[1] + std::uint64_t(res[1]) * res[2] +
                  std::uint64_t(res[0]) * res[2]));
  const std::uint64_t max_cap = ctx_->limits().max_storage_buffer_range / 8;
  cap = std::min(cap, max_cap);
  Buffer counter(ctx_, 4, Memory::HostVisible, "active cube count");
  std::uint32_t count = 0;
  std::vector<Timing> stage_ms;
  for (;;) {
    Buffer list(ctx_, cap * 8, Memory::DeviceLocal, "active cubes");
    p.capacity = static_cast<std::uint32_t>(cap);
    p.count = 0;
    write_params(params_, p);
    seq_.fill(counter, 0);
    seq_.dispatch(classify_, {&params_, &counter, &list},
                  groups_for(classify_, res[0] - 1, res[1] - 1, res[2] - 1), "mc_classify");
    seq_.submit();
    stage_ms.insert(stage_ms.end(), seq_.timings().begin(), seq_.timings().end());
    std::memcpy(&count, counter.mapped().data(), 4);
    if (count == 0) return {};
    if (count > cap) {
      if (cap == max_cap)
        throw Error("marching cubes: " + std::to_string(count) +
                    " active cubes exceed one binding of this device (" + std::to_string(max_cap) +
                    ")");
      cap = std::min<std::uint64_t>(count, max_cap);
      continue;
    }
    // Sorted by cube, so the mesh comes out the same on every run and device.
    std::vector<std::array<std::uint32_t, 2>> cubes(count);
    list.read_bytes(cubes.data(), std::uint64_t(count) * 8);
    std::sort(cubes.begin(), cubes.end());

    // Pass 2: triangles as global edge ids.
    const auto& cases = marching_cubes::cases();
    std::vector<std::uint32_t> first(count);
    std::uint64_t triangles = 0;
    for (std::uint32_t i = 0; i < count; ++i) {
      first[i] = static_cast<std::uint32_t>(triangles);
      triangles += cases[cubes[i][1]].triangles.size();
    }
    Buffer sorted =
        Buffer::from<std::array<std::uint32_t, 2>>(ctx_, cubes, "active cubes (sorted)");
    Buffer offsets = Buffer::from<std::uint32_t>(ctx_, first, "triangle offsets");
    Buffer corners(ctx_, triangles * 12, Memory::DeviceLocal, "triangle corners");
    p.count = count;
    write_params(params_, p);
    seq_.dispatch(triangles_, {&params_, &sorted, &offsets, &table_, &corners},
                  groups_for(triangles_, count), "mc_triangles");
    seq_.submit();
    stage_ms.insert(stage_ms.end(), seq_.timings().begin(), seq_.timings().end());
    std::vector<std::uint32_t> corner_ids = corners.download<std::uint32_t>();

    // Weld: one vertex per distinct edge id.
    std::vector<std::uint32_t> ids = corner_ids;
    std::sort(ids.begin(), ids.end());
    ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    proto::MeshArrays mesh;
    mesh.faces.resize(triangles);
    for (std::uint64_t t = 0; t < triangles; ++t)
      for (int c = 0; c < 3; ++c)
        mesh.faces[t][c] = static_cast<std::uint32_t>(
            std::lower_bound(ids.begin(), ids.end(), corner_ids[3 * t + c]) - ids.begin());

    // Pass 3: vertex positions, normals and colours.
    Buffer edge_ids = Buffer::from<std::uint32_t>(ctx_, ids, "vertex edges");
    Buffer positions(ctx_, ids.size() * 16, Memory::DeviceLocal, "mesh positions");
    Buffer normals(ctx_, ids.size() * 16, Memory::DeviceLocal, "mesh normals");
    Buffer colors(ctx_, ids.size() * 4, Memory::DeviceLocal, "mesh colours");
    p.count = static_cast<std::uint32_t>(ids.size());
    write_params(params_, p);
    seq_.dispatch(vertices_, {&params_, &edge_ids, &positions, &normals, &colors},
                  groups_for(vertices_, p.count), "mc_vertices");
    seq_.submit();
    stage_ms.insert(stage_ms.end(), seq_.timings().begin(), seq_.timings().end());
    auto pos = positions.download<std::array<float, 4>>();
    auto nrm = normals.download<std::array<float, 4>>();
    auto col = colors.download<std::uint32_t>();
    bool any_color = std::any_of(col.begin(), col.end(), [](std::uint32_t c) { return c >> 24; });
    mesh.positions.resize(ids.size());
    mesh.normals.resize(ids.size());
    if (any_color) mesh.colors.resize(ids.size());
    for (std::size_t i = 0; i < ids.size(); ++i) {
      mesh.positions[i] = {pos[i][0], pos[i][1], pos[i][2]};
      mesh.normals[i] = {nrm[i][0], nrm[i][1], nrm[i][2]};
      if (any_color)
        mesh.colors[i] = {float(col[i] & 0xFF) / 255.0f, float((col[i] >> 8) & 0xFF) / 255.0f,
                          float((col[i] >> 16) & 0xFF) / 255.0f};
    }
    extract_timings_ = std::move(stage_ms);
    return mesh;
  }
}

std::vector<Voxel> TsdfVolume::download() const {
  std::vector<std::array<std::uint32_t, 2>> raw(voxel_count());
  voxels_.read_bytes(raw.data(), raw.size() * 8);
  std::vector<Voxel> out(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) out[i] = unpack_voxel(raw[i]);
  return out;
}

std::vector<std::uint32_t> TsdfVolume::download_bricks() const {
  return bricks_.download<std::uint32_t>();
}

void TsdfVolume::upload(std::span<const Voxel> voxels) {
  if (voxels.size() != voxel_count())
    throw std::invalid_argument("volume upload: " + std::to_string(voxels.size()) +
                                " voxels, expected " + std::to_string(voxel_count()));
  std::vector<std::array<std::uint32_t, 2>> raw(voxels.size());
  for (std::size_t i = 0; i < voxels.size(); ++i) raw[i] = pack_voxel(voxels[i]);
  voxels_.write_bytes(raw.data(), raw.size() * 8);
  // The occupancy the integrations would have left: bricks with an observed value below 1.
  const auto& res = config_.resolution;
  const auto nb = brick_grid(config_);
  std::vector<std::uint32_t> bricks(bricks_of(config_), 0);
  for (std::uint32_t z = 0, i = 0; z < res[2]; ++z)
    for (std::uint32_t y = 0; y < res[1]; ++y)
      for (std::uint32_t x = 0; x < res[0]; ++x, ++i)
        if (voxels[i].weight > 0 && voxels[i].tsdf < 1.0f)
          bricks[(std::size_t(z / FUSION_BRICK) * nb[1] + y / FUSION_BRICK) * nb[0] +
                 x / FUSION_BRICK] = 1;
  bricks_.upload(bricks);
}

}  // namespace fusion::gpu
