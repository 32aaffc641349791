#include "server/pipeline/trajectory.hpp"

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <algorithm>
#include <cstdio>
#include <string>
#include <fstream>
#include <stdexcept>

#include "server/ingest/tum.hpp"

namespace fusion::pipeline {

std::string format_trajectory(const std::vector<StampedPose>& traj) {
  std::string out = "# timestamp tx ty tz qx qy qz qw (camera to world), written by fusiond\n";
  char line[256];
  for (const StampedPose& s : traj) {
    const auto& T = s.T_world_camera;
    Eigen::Matrix3d R;
    R << T[0], T[1], T[2], T[4], T[5], T[6], T[8], T[9], T[10];
    Eigen::Quaterniond q(R);
    q.normalize();
    std::snprintf(line, sizeof line, "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", s.t, T[3], T[7],
                  T[11], q.x(), q.y(), q.z(), q.w());
    out += line;
  }
  return out;
}

void write_trajectory(const std::filesystem::path& path, const std::vector<StampedPose>& traj) {
  std::filesystem::path tmp = path;
  tmp += ".tmp";
  {
    const std::string text = format_trajectory(traj);
    std::FILE* f = std::fopen(tmp.c_str(), "w");
    if (!f) throw std::runtime_error(path.string() + ": cannot write");
    const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
    if (std::fclose(f) != 0 || !ok) throw std::runtime_error(path.string() + ": write failed");
  }
  std::filesystem::rename(tmp, path);
}

std::vector<StampedPose> read_trajectory(const std::filesystem::path& path) {
  std::vector<StampedPose> out;
  for (const ingest::TumPoseSample& s : ingest::read_tum_trajectory(path))
    out.push_back({s.t, ingest::tum_pose_matrix(s)});
  return out;
}

AteResult absolute_trajectory_error(const std::vector<StampedPose>& est,
                                    const std::vector<StampedPose>& gt, double max_dt) {
  std::vector<StampedPose> truth = gt;
  std::sort(truth.begin(), truth.end(), [](auto& a, auto& b) { return a.t < b.t; });
  std::vector<Eigen::Vector3d> a, b;
  for (const StampedPose& e : est) {
    auto it = std::lower_bound(truth.begin(), truth.end(), e.t,
                               [](const StampedPose& s, double t) { return s.t < t; });
    const StampedPose* best = nullptr;
    if (it != truth.end()) best = &*it;
    if (it != truth.begin() && (!best || e.t - (it - 1)->t < best->t - e.t)) best = &*(it - 1);
    if (!best || std::abs(best->t - e.t) > max_dt) continue;
    a.emplace_back(e.T_world_camera[3], e.T_world_camera[7], e.T_world_camera[11]);
    b.emplace_back(best->T_world_camera[3], best->T_world_camera[7], best->T_world_camera[11]);
  }
  if (a.size() < 3)
    throw std::invalid_argument("ATE: only " + std::to_string(a.size()) +
                                " estimated poses have a ground-truth pose within " +
                                std::to_string(max_dt) + " s (need 3)");
  Eigen::Matrix3Xd A(3, a.size()), B(3, b.size());
  for (std::size_t i = 0; i < a.size(); ++i) A.col(i) = a[i], B.col(i) = b[i];
  const Eigen::Matrix4d align = Eigen::umeyama(A, B, false);
  std::vector<double> err(a.size());
  for (std::size_t i = 0; i < a.size(); ++i)
    err[i] = ((align.topLeftCorner<3, 3>() * a[i] + align.topRightCorner<3, 1>()) - b[i]).norm();
  AteResult r;
  r.matched = a.size();
  r.estimated = est.size();
  double s2 = 0, s = 0;
  for (double e : err) s2 += e * e, s += e, r.max_m = std::max(r.max_m, e);
  r.rmse_m = std::sqrt(s2 / err.size());
  r.mean_m = s / err.size();
  std::sort(err.begin(), err.end());
  r.median_m = err[err.size() / 2];
  return r;
}

}  // namespace fusion::pipeline
