#pragma once
// Shared by the fusiond tests and bench_ingest: a small synthetic scan (the room scene of
// tests/support/synthetic.hpp) as the PNG bytes a client would upload, and the JSON that
// creates a scan for it.

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "proto/frame.hpp"
#include "server/ingest/image.hpp"
#include "server/pipeline/reconstruct.hpp"
#include "tests/support/synthetic.hpp"

namespace fusion::test {

struct UploadFrame {
  std::string depth_png, color_png;
  proto::Pose pose;
  double timestamp = 0;
};

/// 160x120 at f = 131.25, the pipeline test's camera.
inline proto::Intrinsics small_intrinsics() {
  return {160, 120, 131.25f, 131.25f, 79.5f, 59.5f};
}

/// n frames of the room corner seen from a short line of cameras (TUM depth scale 5000).
inline std::vector<UploadFrame> synthetic_scan(int n, const proto::Intrinsics& k) {
  auto poses = line({0.95, 0.75, 0.7}, {0.85, 0.85, 0.74}, {0.2, 0.2, 0.15}, n);
  std::vector<UploadFrame> out;
  for (const proto::Frame& f : render_sequence(room(), k, poses)) {
    UploadFrame u;
    u.depth_png = ingest::encode_png16({k.width, k.height, f.depth});
    u.color_png = ingest::encode_png({k.width, k.height, 3, f.color});
    u.pose = *f.T_world_camera;
    u.timestamp = f.timestamp;
    out.push_back(std::move(u));
  }
  return out;
}

/// The POST /v1/scans body for intrinsics k: a 64^3 volume of 2.5 cm voxels (1.6 m), which
/// holds the room corner in front of the first camera.
inline nlohmann::json scan_request(const proto::Intrinsics& k, const nlohmann::json& extra = {}) {
  nlohmann::json j = {{"name", "room"},
                      {"intrinsics", pipeline::intrinsics_json(k)},
                      {"depth_scale", 5000},
                      {"options", {{"voxel_size_m", 0.025}, {"volume_size_m", 1.6}}}};
  if (extra.is_object())
    for (const auto& [key, value] : extra.items()) j["options"][key] = value;
  return j;
}

/// "r00 r01 ... r33": the form field of a pose.
inline std::string pose_text(const proto::Pose& p) {
  std::string s;
  for (double v : p) {
    if (!s.empty()) s += ' ';
    s += std::to_string(v);
  }
  return s;
}

}  // namespace fusion::test
