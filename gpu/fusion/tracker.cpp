#include "gpu/fusion/tracker.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#include "shaders/interface.h"

namespace fusion::gpu {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Samples per invocation of icp.comp in x and y (its BLOCK) and its 8x8 workgroup.
constexpr std::uint32_t kIcpBlock = 4, kIcpGroupSide = 8 * kIcpBlock;

// Workgroups of icp.comp covering a width x height grid of samples.
Groups icp_groups(std::uint32_t width, std::uint32_t height) {
  return {(width + kIcpGroupSide - 1) / kIcpGroupSide, (height + kIcpGroupSide - 1) / kIcpGroupSide,
          1};
}

Eigen::Matrix4d to_eigen(const proto::Pose& T) {
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = T[r * 4 + c];
  return m;
}

proto::Pose from_eigen(const Eigen::Matrix4d& m) {
  proto::Pose T{};
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) T[r * 4 + c] = m(r, c);
  return T;
}

Eigen::Matrix4d rigid_inverse(const Eigen::Matrix4d& m) {
  Eigen::Matrix4d inv = Eigen::Matrix4d::Identity();
  inv.topLeftCorner<3, 3>() = m.topLeftCorner<3, 3>().transpose();
  inv.topRightCorner<3, 1>() = -inv.topLeftCorner<3, 3>() * m.topRightCorner<3, 1>();
  return inv;
}

void put_3x4(float* out, const Eigen::Matrix4d& m) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) out[r * 4 + c] = static_cast<float>(m(r, c));
}

// The model raycast's intrinsics: pyramid level options.model_level of the frames'.
proto::Intrinsics model_intrinsics(const proto::Intrinsics& frames, const TrackerOptions& o) {
  if (o.model_level < 0 || o.model_level > 3)
    throw std::invalid_argument("tracker: model_level must be in 0..3");
  const proto::Intrinsics k = level_intrinsics(frames, o.model_level);
  if (k.width < 4 || k.height < 4)
    throw std::invalid_argument("tracker: frames too small for a model raycast at level " +
                                std::to_string(o.model_level));
  return k;
}

}  // namespace

IcpStep solve_icp(const std::array<double, 21>& AtA, const std::array<double, 6>& Atb) {
  Eigen::Matrix<double, 6, 6> A;
  Eigen::Matrix<double, 6, 1> b;
  for (int r = 0, k = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c, ++k) A(r, c) = A(c, r) = AtA[k];
  for (int r = 0; r < 6; ++r) b(r) = Atb[r];
  // Scale the rotation columns by one length so that radians and metres are comparable before
  // judging conditioning: L^2 = mean |v x n|^2 / mean |n|^2 from the system's own traces. One
  // scale for all three (not one per column), or a direction that carries only noise, such as a
  // plane's in-plane translation, would be normalised into looking well constrained.
  const double rot = A(0, 0) + A(1, 1) + A(2, 2), trans = A(3, 3) + A(4, 4) + A(5, 5);
  IcpStep step;
  if (!(rot > 0) || !(trans > 0)) return step;
  const double inv_l = std::sqrt(trans / rot);
  Eigen::Matrix<double, 6, 1> d;
  d << inv_l, inv_l, inv_l, 1, 1, 1;
  Eigen::Matrix<double, 6, 6> S = d.asDiagonal() * A * d.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(S);
  const double lmax = eig.eigenvalues().maxCoeff(), lmin = eig.eigenvalues().minCoeff();
  step.conditioning = lmax > 0 ? std::max(0.0, lmin) / lmax : 0.0;
  if (step.conditioning <= 0) return step;
  Eigen::Matrix<double, 6, 1> y = S.ldlt().solve(d.asDiagonal() * b);
  Eigen::Matrix<double, 6, 1> x = d.asDiagonal() * y;
  for (int i = 0; i < 6; ++i) step.x[i] = x(i);
  return step;
}

proto::Pose apply_increment(const proto::Pose& T, const std::array<double, 6>& x) {
  Eigen::Vector3d w(x[0], x[1], x[2]), v(x[3], x[4], x[5]);
  const double angle = w.norm();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (angle > 0) R = Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
  Eigen::Matrix4d inc = Eigen::Matrix4d::Identity();
  inc.topLeftCorner<3, 3>() = R;
  inc.topRightCorner<3, 1>() = v;
  Eigen::Matrix4d m = to_eigen(T) * inc;
  // Keep the rotation orthonormal over many updates.
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m.topLeftCorner<3, 3>(),
                                        Eigen::ComputeFullU | Eigen::ComputeFullV);
  m.topLeftCorner<3, 3>() = svd.matrixU() * svd.matrixV().transpose();
  return from_eigen(m);
}

Tracker::Tracker(std::shared_ptr<Context> ctx, const proto::Intrinsics& intrinsics,
                 TrackerOptions options)
    : ctx_(ctx),
      intrinsics_(intrinsics),
      options_(options),
      icp_(ctx, "icp", 0, {SpecConstant::u32(0, kIcpBlock)}),
      params_(ctx, sizeof(shader::IcpParams), Memory::HostVisible, "icp parameters"),
      model_normal_map_(ctx, "normal_map", sizeof(shader::NormalMapParams)),
      model_(ctx, model_intrinsics(intrinsics, options)),
      model_normals_(ctx, model_.depth_m.size() * 4, Memory::DeviceLocal,
                     "model normals (model camera)"),
      seq_(ctx) {
  for (int l = 0; l < 3; ++l) {
    proto::Intrinsics k = level_intrinsics(intrinsics, l);
    Groups g = icp_groups(k.width, k.height);
    partials_.emplace_back(ctx, std::uint64_t(g.x) * g.y * FUSION_ICP_TERMS * 4,
                           Memory::HostVisible, "icp partial sums");
  }
}

TrackResult Tracker::track(const DepthPreprocessor& current, Volume& volume,
                           const proto::Pose& previous, const proto::Pose& initial) {
  TrackResult result;
  result.T_world_camera = initial;
  icp_ms_ = 0;
  const Eigen::Matrix4d model_from_world = rigid_inverse(to_eigen(previous));
  proto::Pose T = initial;
  int finest = -1;
  for (int l = 2; l >= 0; --l)
    if (options_.iterations[l] > 0) finest = l;
  if (finest < 0) throw std::invalid_argument("tracker: no ICP iterations configured");
  if (current.levels() <= 2 && options_.iterations[2] > 0)
    throw std::invalid_argument("tracker: the preprocessor has fewer than 3 pyramid levels");
  // The partial-sum buffers are sized for this tracker's image: a larger frame would overrun them.
  const proto::Intrinsics& fk = current.level(0).intrinsics;
  if (fk.width != intrinsics_.width || fk.height != intrinsics_.height)
    throw std::invalid_argument("tracker: the frame is " + std::to_string(fk.width) + "x" +
                                std::to_string(fk.height) + ", the tracker was made for " +
                                std::to_string(intrinsics_.width) + "x" +
                                std::to_string(intrinsics_.height));

  // Inliers and valid current pixels of the last step, for the inlier fraction.
  std::size_t inliers = 0, valid = 0;
  double sse = 0;
  bool ill_conditioned = false;
  // Every level associates against one coarse model raycast: raycasting is the costly
  // part of tracking, and point-to-plane residuals use the model's points and tangent planes, not
  // its pixel grid, so a coarser current level only samples it more sparsely.
  volume.raycast(previous, model_, options_.near_m, options_.far_m,
                 RaycastOutputs{.normals = false, .colors = false});
  raycast_ms_ = ms_of(volume.timings(), "raycast");
  // The model's normals from its depth map, in the model camera's frame, exactly as the current
  // frame's (KinectFusion's predicted normal map).
  {
    const proto::Intrinsics& mk = model_.intrinsics;
    shader::NormalMapParams n{mk.width, mk.height, mk.fx, mk.fy, mk.cx, mk.cy};
    seq_.dispatch(model_normal_map_, {&model_.depth_m, &model_normals_}, n,
                  groups_for(model_normal_map_, mk.width, mk.height), "model_normals");
    seq_.submit();
    raycast_ms_ += seq_.ms("model_normals");
  }
  for (int l = 2; l >= 0; --l) {
    if (options_.iterations[l] <= 0) continue;
    const PyramidLevel& level = current.level(l);
    const proto::Intrinsics& mk = model_.intrinsics;
    for (int it = 0; it < options_.iterations[l]; ++it) {
      shader::IcpParams p{};
      const Eigen::Matrix4d world_from_current = to_eigen(T);
      const Eigen::Matrix4d model_from_current = model_from_world * world_from_current;
      put_3x4(&p.m00, model_from_current);
      put_3x4(&p.c00, rigid_inverse(model_from_current));
      p.fx = mk.fx, p.fy = mk.fy, p.cx = mk.cx, p.cy = mk.cy;
      const proto::Intrinsics& ck = level.intrinsics;
      p.cur_fx = ck.fx, p.cur_fy = ck.fy, p.cur_cx = ck.cx, p.cur_cy = ck.cy;
      p.model_width = mk.width, p.model_height = mk.height;
      p.width = level.intrinsics.width, p.height = level.intrinsics.height;
      p.stride = l == 0 ? std::max<std::uint32_t>(1, options_.finest_stride) : 1;
      p.max_distance_m = options_.max_distance_m;
      p.min_normal_cos = static_cast<float>(std::cos(options_.max_angle_deg * kPi / 180));
      std::memcpy(params_.mapped().data(), &p, sizeof p);
      const Groups groups =
          icp_groups((p.width + p.stride - 1) / p.stride, (p.height + p.stride - 1) / p.stride);
      seq_.dispatch(icp_,
                    {&params_, &level.depth_m, &level.normals, &model_.depth_m, &model_normals_,
                     &partials_[l]},
                    groups, "icp");
      seq_.submit();
      icp_ms_ += seq_.ms("icp");
      // Sum the workgroups' partials in double, in order.
      const auto* partial = reinterpret_cast<const float*>(partials_[l].mapped().data());
      // Only the workgroups dispatched wrote partials (a strided level uses fewer).
      const std::size_t dispatched = std::size_t(groups.x) * groups.y;
      std::array<double, FUSION_ICP_TERMS> sum{};
      for (std::size_t g = 0; g < dispatched; ++g)
        for (int k = 0; k < FUSION_ICP_TERMS; ++k) sum[k] += partial[g * FUSION_ICP_TERMS + k];
      std::array<double, 21> AtA{};
      std::array<double, 6> Atb{};
      for (int a = 0, k = 0, q = 0; a < 6; ++a)
        for (int b = a; b < 7; ++b, ++k) {
          if (b < 6)
            AtA[q++] = sum[k];
          else
            Atb[a] = sum[k];
        }
      sse = sum[27];
      inliers = static_cast<std::size_t>(sum[28]);
      valid = static_cast<std::size_t>(sum[29]);  // of the pixels this level's step used
      ++result.iterations;
      if (inliers < 6) {
        result.conditioning = 0;
        break;
      }
      IcpStep step = solve_icp(AtA, Atb);
      result.conditioning = step.conditioning;
      if (step.conditioning < options_.min_conditioning) {
        ill_conditioned = true;
        break;
      }
      T = apply_increment(T, step.x);
      double rot = 0, trans = 0;
      for (int i = 0; i < 3; ++i)
        rot += step.x[i] * step.x[i], trans += step.x[i + 3] * step.x[i + 3];
      if (rot < options_.converged_rad * options_.converged_rad &&
          trans < options_.converged_m * options_.converged_m)
        break;  // converged
    }
    if (ill_conditioned) break;
  }
  result.inliers = inliers;
  result.inlier_fraction = valid ? double(inliers) / double(valid) : 0;
  result.rmse_m = inliers ? std::sqrt(sse / double(inliers)) : 0;

  // Health: enough inliers, a well-posed system, a plausible motion.
  Eigen::Matrix4d delta = rigid_inverse(to_eigen(previous)) * to_eigen(T);
  const double jump = delta.topRightCorner<3, 1>().norm();
  const double cos_angle = std::clamp((delta.topLeftCorner<3, 3>().trace() - 1) / 2, -1.0, 1.0);
  const double turn = std::acos(cos_angle) * 180 / kPi;
  char buf[160];
  if (ill_conditioned) {
    std::snprintf(buf, sizeof buf,
                  "lost: ill-conditioned (conditioning %.2g): the scene does not constrain all "
                  "six degrees of freedom",
                  result.conditioning);
    result.status = buf;
  } else if (inliers < options_.min_inliers ||
             result.inlier_fraction < options_.min_inlier_fraction) {
    std::snprintf(buf, sizeof buf, "lost: too few inliers (%zu, %.0f%% of valid pixels)", inliers,
                  100 * result.inlier_fraction);
    result.status = buf;
  } else if (jump > options_.max_translation_m || turn > options_.max_rotation_deg) {
    std::snprintf(buf, sizeof buf, "lost: implausible jump (%.3f m, %.1f deg)", jump, turn);
    result.status = buf;
  } else {
    result.tracked = true;
    result.status = "tracked";
    result.T_world_camera = T;
  }
  return result;
}

}  // namespace fusion::gpu
