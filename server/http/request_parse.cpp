#include "server/http/request_parse.hpp"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>

namespace fusion::http::detail {

using nlohmann::json;

[[noreturn]] void bad_request(const std::string& code, const std::string& message) {
  throw ApiError(400, code, message);
}

long long parse_int(const std::string& field, const std::string& text, long long lo, long long hi) {
  long long v = 0;
  auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || p != text.data() + text.size() || text.empty())
    bad_request("invalid_parameter", field + ": '" + text + "' is not an integer");
  if (v < lo || v > hi)
    bad_request("invalid_parameter", field + ": " + text + " is outside " + std::to_string(lo) +
                                         ".." + std::to_string(hi));
  return v;
}

double parse_number(const std::string& field, const std::string& text) {
  // strtod accepts a superset of JSON numbers (hex, leading blanks, "inf"): only decimal digits,
  // signs, '.' and exponents pass, then what is left over and non-finite values are refused.
  if (text.find_first_not_of("0123456789+-.eE") != std::string::npos)
    bad_request("invalid_field", field + ": '" + text + "' is not a decimal number");
  char* end = nullptr;
  double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(v))
    bad_request("invalid_field", field + ": '" + text + "' is not a finite number");
  return v;
}

// The farthest a camera may be from the world origin along an axis (10 km).
constexpr double kMaxTranslationM = 1e4;

// Sixteen numbers, row-major camera-to-world, as a JSON array or separated by commas/blanks.
proto::Pose parse_pose_text(const std::string& text) {
  std::vector<double> values;
  std::string t = text;
  if (!t.empty() && t.front() == '[') {
    json j = json::parse(t, nullptr, false);
    if (j.is_discarded() || !j.is_array())
      bad_request("invalid_field", "pose: not a JSON array of 16 numbers");
    for (const auto& v : j) {
      if (!v.is_number()) bad_request("invalid_field", "pose: not a JSON array of 16 numbers");
      values.push_back(v.get<double>());
    }
  } else {
    for (char& c : t)
      if (c == ',') c = ' ';
    std::istringstream in(t);
    std::string token;
    while (in >> token) values.push_back(parse_number("pose", token));
  }
  if (values.size() != 16)
    bad_request("invalid_field",
                "pose: " + std::to_string(values.size()) + " numbers, need 16 (row-major 4x4)");
  proto::Pose p{};
  for (int i = 0; i < 16; ++i) {
    if (!std::isfinite(values[i])) bad_request("invalid_field", "pose: not finite");
    p[i] = values[i];
  }
  if (std::abs(p[12]) > 1e-6 || std::abs(p[13]) > 1e-6 || std::abs(p[14]) > 1e-6 ||
      std::abs(p[15] - 1) > 1e-6)
    bad_request("invalid_field", "pose: the last row must be 0 0 0 1");
  for (int row = 0; row < 3; ++row)
    if (std::abs(p[row * 4 + 3]) > kMaxTranslationM)
      bad_request("invalid_field", "pose: translation " + json(p[row * 4 + 3]).dump() +
                                       " m is beyond " + json(kMaxTranslationM).dump() + " m");
  // The rotation must be orthonormal (R R^T = I within 1e-3) with determinant +1.
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double d = 0;
      for (int k = 0; k < 3; ++k) d += p[a * 4 + k] * p[b * 4 + k];
      if (std::abs(d - (a == b ? 1.0 : 0.0)) > 1e-3)
        bad_request("invalid_field", "pose: the upper-left 3x3 is not a rotation");
    }
  const double det = p[0] * (p[5] * p[10] - p[6] * p[9]) - p[1] * (p[4] * p[10] - p[6] * p[8]) +
                     p[2] * (p[4] * p[9] - p[5] * p[8]);
  if (det < 0) bad_request("invalid_field", "pose: the rotation is a reflection");
  return p;
}

FrameHeader parse_frame_header(const std::string& text, const std::string& where) {
  json h = json::parse(text, nullptr, false);
  if (h.is_discarded() || !h.is_object())
    throw ApiError(400, "bad_frame_header", where + ": the header is not a JSON object");
  FrameHeader out;
  for (const auto& [key, value] : h.items()) {
    if (key == "timestamp") {
      if (!value.is_number() || !std::isfinite(value.get<double>()))
        throw ApiError(400, "bad_frame_header", where + ": timestamp is not a finite number");
      out.timestamp = value.get<double>();
    } else if (key == "pose") {
      if (!value.is_null()) out.pose = parse_pose_text(value.dump());
    } else if (key == "depth") {
      if (!value.is_string() || (value != "raw" && value != "png"))
        throw ApiError(400, "bad_frame_header", where + ": depth must be \"raw\" or \"png\"");
      out.depth = value.get<std::string>();
    } else if (key == "color") {
      if (!value.is_string() || (value != "png" && value != "jpeg" && value != "none"))
        throw ApiError(400, "bad_frame_header",
                       where + ": color must be \"png\", \"jpeg\" or \"none\"");
      out.color = value.get<std::string>();
    } else {
      throw ApiError(
          400, "bad_frame_header",
          where + ": unknown header field '" + key + "' (known: timestamp, pose, depth, color)");
    }
  }
  if (out.depth.empty())
    throw ApiError(400, "bad_frame_header", where + ": depth (\"raw\" or \"png\") is required");
  return out;
}

}  // namespace fusion::http::detail
