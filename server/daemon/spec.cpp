#include "server/daemon/spec.hpp"

#include <cmath>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <set>

namespace fusion::daemon {
namespace {

using nlohmann::json;

[[noreturn]] void invalid(const std::string& field, const std::string& what) {
  throw SpecError("invalid_field", field + ": " + what);
}

void only_known(const json& object, const std::string& where, const std::set<std::string>& known) {
  if (!object.is_object()) invalid(where.empty() ? "body" : where, "must be a JSON object");
  for (const auto& [key, value] : object.items()) {
    if (!known.count(key)) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      std::string field = where.empty() ? key : where + "." + key;
      throw SpecError("unknown_field", field + ": unknown field (known: " + list + ")");
    }
  }
}

std::string field_name(const std::string& where, const char* key) {
  return where.empty() ? std::string(key) : where + "." + key;
}

double number(const json& object, const std::string& where, const char* key, double lo, double hi,
              bool lo_open = false) {
  const std::string f = field_name(where, key);
  const json& v = object.at(key);
  if (!v.is_number()) invalid(f, "must be a number");
  double d = v.get<double>();
  if (!std::isfinite(d) || d < lo || d > hi || (lo_open && d == lo)) {
    std::string range = (lo_open ? "(" : "[") + json(lo).dump() + ", " + json(hi).dump() + "]";
    invalid(f, json(d).dump() + " is outside " + range);
  }
  // Every field is stored as a 32-bit float: a positive value must not underflow to 0 there.
  if (lo_open && lo == 0 && !(static_cast<float>(d) >= std::numeric_limits<float>::min()))
    invalid(f, json(d).dump() + " is too small (it would be 0 as a 32-bit float)");
  return d;
}

long long integer(const json& object, const std::string& where, const char* key, long long lo,
                  long long hi) {
  const std::string f = field_name(where, key);
  const json& v = object.at(key);
  if (!v.is_number_integer()) invalid(f, "must be an integer");
  long long i = v.get<long long>();
  if (i < lo || i > hi)
    invalid(f, std::to_string(i) + " is outside " + std::to_string(lo) + ".." + std::to_string(hi));
  return i;
}

double number(const json& object, const std::string& where, const pipeline::OptionRange& r) {
  return number(object, where, r.field, r.min, r.max, r.min_exclusive);
}

long long integer(const json& object, const std::string& where, const pipeline::OptionRange& r) {
  return integer(object, where, r.field, static_cast<long long>(r.min),
                 static_cast<long long>(r.max));
}

std::string text(const json& object, const std::string& where, const char* key) {
  const json& v = object.at(key);
  if (!v.is_string()) invalid(field_name(where, key), "must be a string");
  return v.get<std::string>();
}

}  // namespace

pipeline::EnhanceOptions parse_enhance(const json& o, const std::string& where) {
  only_known(o, where, {"subdivide", "omega", "smooth", "iterations", "equalize"});
  pipeline::EnhanceOptions e;
  e.fit_backend = pipeline::EnhanceOptions::FitBackend::Auto;
  if (o.contains("subdivide"))
    e.subdivide = static_cast<int>(integer(o, where, pipeline::ranges::kSubdivide));
  if (o.contains("omega")) e.omega = number(o, where, pipeline::ranges::kOmega);
  // The names are checked here so that the message names the JSON field (the pipeline's own
  // parsers speak of the CLI's flags).
  auto one_of = [&](const char* key, std::initializer_list<const char*> names) {
    const std::string v = text(o, where, key);
    std::string list;
    for (const char* n : names) {
      if (v == n) return v;
      list += list.empty() ? "" : (n == *std::prev(names.end()) ? " or " : ", ");
      list += n;
    }
    invalid(field_name(where, key), "'" + v + "' is not " + list);
  };
  if (o.contains("smooth"))
    e.smooth = pipeline::parse_smooth(one_of("smooth", {"none", "isotropic", "anisotropic"}));
  if (o.contains("equalize"))
    e.equalize = pipeline::parse_equalize(one_of("equalize", {"none", "global", "adaptive"}));
  if (o.contains("iterations"))
    e.smooth_iterations = static_cast<int>(integer(o, where, pipeline::ranges::kIterations));
  return e;
}

json enhance_json(const pipeline::EnhanceOptions& e) {
  using S = pipeline::EnhanceOptions::Smooth;
  using Q = pipeline::EnhanceOptions::Equalize;
  return {{"subdivide", e.subdivide},
          {"omega", e.omega},
          {"smooth", e.smooth == S::None        ? "none"
                     : e.smooth == S::Isotropic ? "isotropic"
                                                : "anisotropic"},
          {"iterations", e.smooth_iterations},
          {"equalize", e.equalize == Q::None     ? "none"
                       : e.equalize == Q::Global ? "global"
                                                 : "adaptive"}};
}

ScanSpec parse_scan_spec(const json& body) {
  only_known(body, "", {"name", "intrinsics", "depth_scale", "options"});
  ScanSpec s;
  if (body.contains("name")) {
    s.name = text(body, "", "name");
    if (s.name.size() > 200) invalid("name", "longer than 200 characters");
  }
  if (!body.contains("intrinsics")) invalid("intrinsics", "required");
  const json& k = body["intrinsics"];
  only_known(k, "intrinsics", {"width", "height", "fx", "fy", "cx", "cy"});
  for (const char* key : {"width", "height", "fx", "fy", "cx", "cy"})
    if (!k.contains(key)) invalid(std::string("intrinsics.") + key, "required");
  s.intrinsics.width = static_cast<std::uint32_t>(integer(k, "intrinsics", pipeline::ranges::kWidth));
  s.intrinsics.height = static_cast<std::uint32_t>(integer(k, "intrinsics", pipeline::ranges::kHeight));
  s.intrinsics.fx = static_cast<float>(number(k, "intrinsics", pipeline::ranges::kFx));
  s.intrinsics.fy = static_cast<float>(number(k, "intrinsics", pipeline::ranges::kFy));
  s.intrinsics.cx = static_cast<float>(number(k, "intrinsics", pipeline::ranges::kCx));
  s.intrinsics.cy = static_cast<float>(number(k, "intrinsics", pipeline::ranges::kCy));
  if (!body.contains("depth_scale")) invalid("depth_scale", "required (raw units per metre)");
  s.depth_scale = static_cast<float>(number(body, "", pipeline::ranges::kDepthScale));

  auto& r = s.reconstruct;
  if (body.contains("options")) {
    const json& o = body["options"];
    only_known(o, "options",
               {"voxel_size_m", "volume_size_m", "volume_origin_m", "volume", "truncation_m",
                "min_depth_m", "max_depth_m", "max_gpu_memory_mb", "max_host_memory_mb", "poses",
                "enhance"});
    if (o.contains("voxel_size_m"))
      r.voxel_size_m = static_cast<float>(number(o, "options", pipeline::ranges::kVoxelSize));
    if (o.contains("volume_size_m"))
      r.volume_size_m = static_cast<float>(number(o, "options", pipeline::ranges::kVolumeSize));
    if (o.contains("volume_origin_m")) {
      const json& v = o["volume_origin_m"];
      const std::string f =
          pipeline::name_of(pipeline::ranges::kVolumeOrigin, pipeline::Naming::Fields);
      if (!v.is_array() || v.size() != 3) invalid(f, "must be an array of three numbers (metres)");
      std::array<float, 3> origin{};
      for (int a = 0; a < 3; ++a) {
        if (!v[a].is_number() || !pipeline::in_range(pipeline::ranges::kVolumeOrigin,
                                                     v[a].get<double>()))
          invalid(f, "must be three finite numbers within 10 km");
        origin[a] = v[a].get<float>();
      }
      r.volume_origin_m = origin;
    }
    if (o.contains("volume")) {
      std::string v = text(o, "options", "volume");
      if (v == "hashed")
        r.volume = pipeline::ReconstructOptions::VolumeKind::Hashed;
      else if (v == "dense")
        r.volume = pipeline::ReconstructOptions::VolumeKind::Dense;
      else
        invalid("options.volume", "'" + v + "' is not hashed or dense");
    }
    if (o.contains("max_gpu_memory_mb"))
      r.max_gpu_memory_mb =
          static_cast<std::uint64_t>(integer(o, "options", pipeline::ranges::kMaxGpuMemory));
    if (o.contains("max_host_memory_mb"))
      r.max_host_memory_mb =
          static_cast<std::uint64_t>(integer(o, "options", pipeline::ranges::kMaxHostMemory));
    if (o.contains("truncation_m"))
      r.truncation_m = static_cast<float>(number(o, "options", pipeline::ranges::kTruncation));
    if (o.contains("min_depth_m"))
      r.min_depth_m = static_cast<float>(number(o, "options", pipeline::ranges::kMinDepth));
    if (o.contains("max_depth_m"))
      r.max_depth_m = static_cast<float>(number(o, "options", pipeline::ranges::kMaxDepth));
    if (o.contains("poses")) {
      std::string p = text(o, "options", "poses");
      if (p == "icp")
        r.poses = pipeline::ReconstructOptions::Poses::Icp;
      else if (p == "given")
        r.poses = pipeline::ReconstructOptions::Poses::Given;
      else
        invalid("options.poses", "'" + p + "' is not icp or given");
    }
    if (o.contains("enhance")) s.enhance = parse_enhance(o["enhance"], "options.enhance");
  }
  // The checks across options are the pipeline's own (one implementation), naming the fields.
  try {
    pipeline::validate(r, pipeline::Naming::Fields);
  } catch (const std::invalid_argument& e) {
    throw SpecError("invalid_field", e.what());
  }
  // The service's own cap on dense volumes (the pipeline allows 1024 voxels per axis).
  const float side = r.volume_size_m.value_or(3.0f);
  if (r.volume == pipeline::ReconstructOptions::VolumeKind::Dense &&
      side / r.voxel_size_m > kMaxVoxelsPerAxis) {
    invalid(pipeline::name_of(pipeline::ranges::kVolumeSize, pipeline::Naming::Fields),
            "more than " + json(kMaxVoxelsPerAxis).dump() + " voxels of " +
                pipeline::name_of(pipeline::ranges::kVoxelSize, pipeline::Naming::Fields) +
                " per axis (the dense volume's limit here)");
  }
  try {
    pipeline::validate(s.enhance);
  } catch (const std::invalid_argument& e) {
    invalid("options.enhance", e.what());
  }
  return s;
}

}  // namespace fusion::daemon
