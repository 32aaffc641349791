#pragma once
// What clients ask the daemon for, checked strictly: the body of POST /v1/scans and the
// enhancement options of scans and of POST /v1/meshes. Unknown fields, wrong types and values
// out of range throw SpecError naming the field, so a typo never silently means a default.

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "proto/frame.hpp"
#include "server/pipeline/enhance.hpp"
#include "server/pipeline/option_ranges.hpp"
#include "server/pipeline/reconstruct.hpp"

namespace fusion::daemon {

/// A request field that is missing, unknown, of the wrong type or out of range; the API answers
/// 400 with code "invalid_field" (or "unknown_field") and this message.
class SpecError : public std::invalid_argument {
 public:
  SpecError(std::string code, const std::string& message)
      : std::invalid_argument(message), code_(std::move(code)) {}
  const std::string& code() const { return code_; }

 private:
  std::string code_;
};

/// Limits the service puts on what one request may ask for (tighter than the CLI's: a remote
/// client must not be able to ask for a volume or a subdivision that exhausts the machine).
inline constexpr int kMaxSubdivide = static_cast<int>(pipeline::ranges::kSubdivide.max);
inline constexpr float kMaxVoxelsPerAxis = 512;

/// A scan as POST /v1/scans describes it.
struct ScanSpec {
  std::string name;
  proto::Intrinsics intrinsics;
  float depth_scale = 0;  // raw units per metre
  pipeline::ReconstructOptions reconstruct;
  pipeline::EnhanceOptions enhance;  // any_stage() false: no enhanced variant
};

/// Parses and checks a POST /v1/scans body: {"name"?, "intrinsics": {width, height, fx, fy, cx,
/// cy}, "depth_scale", "options"?: {voxel_size_m, volume_size_m, truncation_m, min_depth_m,
/// max_depth_m, poses, enhance}}.
ScanSpec parse_scan_spec(const nlohmann::json& body);

/// Parses an "enhance" object {subdivide, omega, smooth, iterations, equalize}; `where` prefixes
/// field names in messages ("options.enhance").
pipeline::EnhanceOptions parse_enhance(const nlohmann::json& object, const std::string& where);

/// The enhancement options as JSON, the inverse of parse_enhance.
nlohmann::json enhance_json(const pipeline::EnhanceOptions& options);

}  // namespace fusion::daemon
