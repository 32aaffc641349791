#include "tests/reference/fusion_ref.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "gpu/fusion/marching_cubes_table.hpp"

namespace fusion::reference {
namespace {

constexpr int B = FUSION_BLOCK;

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}

std::uint32_t local_index(std::int64_t x, std::int64_t y, std::int64_t z) {
  auto m = [](std::int64_t c) { return std::uint32_t(c - floor_div(c, B) * B); };
  return (m(z) * B + m(y)) * B + m(x);
}

struct Camera {
  float r[12];  // T_camera_world
  explicit Camera(const proto::Pose& T) {
    auto m = gpu::inverse_rigid(T);
    for (int i = 0; i < 12; ++i) r[i] = static_cast<float>(m[i]);
  }
  std::array<float, 3> apply(float x, float y, float z) const {
    return {r[0] * x + r[1] * y + r[2] * z + r[3], r[4] * x + r[5] * y + r[6] * z + r[7],
            r[8] * x + r[9] * y + r[10] * z + r[11]};
  }
};

// The pixel a voxel at camera-frame position c projects to and its sdf, as hash_integrate.comp;
// false where the voxel is not updated.
bool project_camera(const SparseVolume& v, const std::array<float, 3>& c,
                    std::span<const float> depth, const proto::Intrinsics& k, std::uint32_t* pixel,
                    float* sdf) {
  if (c[2] < v.near_m || c[2] > v.far_m) return false;
  const int u = static_cast<int>(std::nearbyint(k.fx * c[0] / c[2] + k.cx));
  const int w = static_cast<int>(std::nearbyint(k.fy * c[1] / c[2] + k.cy));
  if (u < 0 || w < 0 || u >= int(k.width) || w >= int(k.height)) return false;
  *pixel = std::uint32_t(w) * k.width + std::uint32_t(u);
  const float d = depth[*pixel];
  if (d <= 0) return false;
  *sdf = d - c[2];
  return *sdf >= -v.truncation_m;
}

bool project(const SparseVolume& v, const Camera& cam, std::span<const float> depth,
             const proto::Intrinsics& k, std::int64_t x, std::int64_t y, std::int64_t z,
             std::uint32_t* pixel, float* sdf) {
  const float vs = v.voxel_size_m;
  auto c = cam.apply((float(x) + 0.5f) * vs, (float(y) + 0.5f) * vs, (float(z) + 0.5f) * vs);
  return project_camera(v, c, depth, k, pixel, sdf);
}

Voxel quantized(float tsdf, std::uint32_t weight, const std::array<float, 3>& rgb,
                std::uint32_t cw) {
  Voxel q;
  q.tsdf = tsdf, q.weight = weight, q.color_weight = cw;
  for (int c = 0; c < 3; ++c)
    q.rgb[c] = static_cast<std::uint8_t>(std::clamp(std::nearbyint(rgb[c]), 0.0f, 255.0f));
  return gpu::unpack_voxel(gpu::pack_voxel(q));
}

}  // namespace

const Voxel* SparseVolume::voxel(std::int64_t x, std::int64_t y, std::int64_t z) const {
  BlockCoord b{std::int32_t(floor_div(x, B)), std::int32_t(floor_div(y, B)),
               std::int32_t(floor_div(z, B))};
  auto it = blocks.find(b);
  return it == blocks.end() ? nullptr : &it->second[local_index(x, y, z)];
}

std::set<BlockCoord> band_blocks(const SparseVolume& v, std::span<const float> depth,
                                 const proto::Intrinsics& k, const proto::Pose& T) {
  // The voxel box of the frustum up to the deepest measurement plus a truncation.
  float deepest = 0;
  for (float d : depth) deepest = std::max(deepest, d);
  const double far = deepest + v.truncation_m;
  double lo[3], hi[3];
  for (int a = 0; a < 3; ++a) lo[a] = 1e30, hi[a] = -1e30;
  for (double z : {0.05, far})
    for (double u : {-0.5, k.width - 0.5})
      for (double w : {-0.5, k.height - 0.5}) {
        double c[3] = {(u - k.cx) / k.fx * z, (w - k.cy) / k.fy * z, z};
        for (int r = 0; r < 3; ++r) {
          double p = T[r * 4] * c[0] + T[r * 4 + 1] * c[1] + T[r * 4 + 2] * c[2] + T[r * 4 + 3];
          lo[r] = std::min(lo[r], p), hi[r] = std::max(hi[r], p);
        }
      }
  Camera cam(T);
  std::set<BlockCoord> out;
  const auto x0 = std::int64_t(std::floor(lo[0] / v.voxel_size_m)) - 1,
             x1 = std::int64_t(std::ceil(hi[0] / v.voxel_size_m)) + 1;
  const auto y0 = std::int64_t(std::floor(lo[1] / v.voxel_size_m)) - 1,
             y1 = std::int64_t(std::ceil(hi[1] / v.voxel_size_m)) + 1;
  const auto z0 = std::int64_t(std::floor(lo[2] / v.voxel_size_m)) - 1,
             z1 = std::int64_t(std::ceil(hi[2] / v.voxel_size_m)) + 1;
  for (std::int64_t z = z0; z <= z1; ++z)
    for (std::int64_t y = y0; y <= y1; ++y)
      for (std::int64_t x = x0; x <= x1; ++x) {
        std::uint32_t pixel;
        float sdf;
        if (project(v, cam, depth, k, x, y, z, &pixel, &sdf) && sdf < v.truncation_m)
          out.insert({std::int32_t(floor_div(x, B)), std::int32_t(floor_div(y, B)),
                      std::int32_t(floor_div(z, B))});
      }
  return out;
}

void integrate(SparseVolume& v, const std::set<BlockCoord>& blocks, std::span<const float> depth,
               std::span<const std::uint8_t> rgb, const proto::Intrinsics& k,
               const proto::Pose& T) {
  Camera cam(T);
  for (const BlockCoord& b : blocks) {
    auto& voxels = v.blocks[b];
    const float vs = v.voxel_size_m;
    const std::array<float, 3> dz{cam.r[2] * vs, cam.r[6] * vs, cam.r[10] * vs};
    for (int ly = 0; ly < B; ++ly)
      for (int lx = 0; lx < B; ++lx) {
        // Down the block's z column from its first voxel, one column of R per voxel.
        std::array<float, 3> c = cam.apply((float(std::int64_t(b[0]) * B + lx) + 0.5f) * vs,
                                           (float(std::int64_t(b[1]) * B + ly) + 0.5f) * vs,
                                           (float(std::int64_t(b[2]) * B) + 0.5f) * vs);
        for (int lz = 0; lz < B; ++lz, c[0] += dz[0], c[1] += dz[1], c[2] += dz[2]) {
          std::uint32_t pixel;
          float sdf;
          if (!project_camera(v, c, depth, k, &pixel, &sdf)) continue;
          Voxel& vox = voxels[(lz * B + ly) * B + lx];
          const float tsdf = std::min(1.0f, sdf / v.truncation_m);
          const bool colour = !rgb.empty() && std::abs(sdf) < v.color_band_m;
          if (!colour && vox.weight == v.max_weight && tsdf == 1.0f && vox.tsdf == 1.0f) continue;
          const float fused = (vox.tsdf * float(vox.weight) + tsdf) / float(vox.weight + 1);
          std::array<float, 3> col{float(vox.rgb[0]), float(vox.rgb[1]), float(vox.rgb[2])};
          std::uint32_t cw = vox.color_weight;
          if (colour) {
            for (int c = 0; c < 3; ++c)
              col[c] = (col[c] * float(cw) + float(rgb[3 * pixel + c])) / float(cw + 1);
            cw = std::min(cw + 1, 255u);
          }
          vox = quantized(fused, std::min(vox.weight + 1, v.max_weight), col, cw);
        }
      }
  }
}

namespace {

bool trilinear(const SparseVolume& v, const std::array<double, 3>& g, double* out) {
  const std::int64_t bx = std::int64_t(std::floor(g[0])), by = std::int64_t(std::floor(g[1])),
                     bz = std::int64_t(std::floor(g[2]));
  double s[8];
  for (int i = 0; i < 8; ++i) {
    const Voxel* q = v.voxel(bx + (i & 1), by + ((i >> 1) & 1), bz + ((i >> 2) & 1));
    if (!q || q->weight == 0) return false;
    s[i] = q->tsdf;
  }
  const double fx = g[0] - bx, fy = g[1] - by, fz = g[2] - bz;
  auto mix = [](double a, double b, double t) { return a + (b - a) * t; };
  const double x00 = mix(s[0], s[1], fx), x10 = mix(s[2], s[3], fx);
  const double x01 = mix(s[4], s[5], fx), x11 = mix(s[6], s[7], fx);
  *out = mix(mix(x00, x10, fy), mix(x01, x11, fy), fz);
  return true;
}

}  // namespace

std::vector<float> raycast_depth(const SparseVolume& v, const proto::Intrinsics& k,
                                 const proto::Pose& T, float near_m, float far_m) {
  std::vector<float> out(std::size_t(k.width) * k.height, 0.0f);
  const double step = 0.1 * v.voxel_size_m;
  for (std::uint32_t py = 0; py < k.height; ++py)
    for (std::uint32_t px = 0; px < k.width; ++px) {
      const double rc[3] = {(px - k.cx) / k.fx, (py - k.cy) / k.fy, 1.0};
      std::array<double, 3> dir{}, origin{T[3], T[7], T[11]};
      for (int r = 0; r < 3; ++r)
        dir[r] = T[r * 4] * rc[0] + T[r * 4 + 1] * rc[1] + T[r * 4 + 2] * rc[2];
      double prev_f = 0, prev_t = 0;
      bool have_prev = false;
      for (double t = near_m; t <= far_m; t += step) {
        std::array<double, 3> g;
        for (int a = 0; a < 3; ++a) g[a] = (origin[a] + t * dir[a]) / v.voxel_size_m - 0.5;
        double f;
        if (!trilinear(v, g, &f)) {
          have_prev = false;
          continue;
        }
        if (have_prev && prev_f > 0 && f <= 0) {
          const double th = prev_t + (t - prev_t) * prev_f / (prev_f - f);
          // A hit needs a normal: trilinear samples one voxel away along each axis.
          std::array<double, 3> gh;
          for (int a = 0; a < 3; ++a) gh[a] = (origin[a] + th * dir[a]) / v.voxel_size_m - 0.5;
          bool normal = true;
          for (int a = 0; a < 3 && normal; ++a)
            for (double s : {-1.0, 1.0}) {
              auto q = gh;
              q[a] += s;
              double unused;
              normal = normal && trilinear(v, q, &unused);
            }
          if (normal) out[py * k.width + px] = float(th);
          break;
        }
        if (have_prev && prev_f < 0 && f > 0) break;  // a back face
        have_prev = true, prev_f = f, prev_t = t;
      }
    }
  return out;
}

proto::MeshArrays marching_cubes(const SparseVolume& v) {
  const auto& cases = gpu::marching_cubes::cases();
  const auto& edges = gpu::marching_cubes::edges();
  std::map<std::array<std::int64_t, 4>, std::uint32_t> vertex_of;  // (lower voxel, axis)
  proto::MeshArrays mesh;
  auto value = [&](std::int64_t x, std::int64_t y, std::int64_t z) {
    const Voxel* q = v.voxel(x, y, z);
    float f = q->tsdf;
    return f == 0.0f ? 0.5f / 32767.0f : f;
  };
  for (const auto& [b, voxels] : v.blocks)
    for (int l = 0; l < FUSION_BLOCK_VOXELS; ++l) {
      const std::int64_t x = std::int64_t(b[0]) * B + (l & 7), y = std::int64_t(b[1]) * B + ((l >> 3) & 7),
                         z = std::int64_t(b[2]) * B + (l >> 6);
      std::uint32_t c = 0;
      bool ok = true;
      for (int i = 0; i < 8 && ok; ++i) {
        const Voxel* q = v.voxel(x + (i & 1), y + ((i >> 1) & 1), z + ((i >> 2) & 1));
        if (!q || q->weight == 0) ok = false;
        else if (q->tsdf < 0) c |= 1u << i;
      }
      if (!ok || c == 0 || c == 255) continue;
      for (const auto& tri : cases[c].triangles) {
        std::array<std::uint32_t, 3> face{};
        for (int j = 0; j < 3; ++j) {
          const auto& e = edges[tri[j]];
          std::array<std::int64_t, 4> key{x + (e.corner & 1), y + ((e.corner >> 1) & 1),
                                          z + ((e.corner >> 2) & 1), e.axis};
          auto [it, fresh] = vertex_of.try_emplace(key, std::uint32_t(mesh.positions.size()));
          if (fresh) {
            std::array<std::int64_t, 3> o{e.axis == 0, e.axis == 1, e.axis == 2};
            float fa = value(key[0], key[1], key[2]);
            float fb = value(key[0] + o[0], key[1] + o[1], key[2] + o[2]);
            float t = std::clamp(fa / (fa - fb), 0.0f, 1.0f);
            std::array<float, 3> p{};
            for (int a = 0; a < 3; ++a)
              p[a] = (float(key[a]) + t * float(o[a]) + 0.5f) * v.voxel_size_m;
            mesh.positions.push_back(p);
          }
          face[j] = it->second;
        }
        mesh.faces.push_back(face);
      }
    }
  return mesh;
}

SparseVolume from_blocks(const std::vector<gpu::BlockVoxels>& blocks,
                         const gpu::HashedVolumeConfig& c) {
  SparseVolume v;
  v.voxel_size_m = c.voxel_size_m;
  v.truncation_m = c.truncation_m;
  v.max_weight = c.max_weight;
  v.color_band_m = c.color_band_m > 0 ? c.color_band_m : 0.5f * c.truncation_m;
  v.far_m = c.max_depth_m + c.truncation_m;
  for (const auto& b : blocks) v.blocks[b.coord] = b.voxels;
  return v;
}

}  // namespace fusion::reference
