#include "server/ingest/kinect/metadata.hpp"

#include "server/ingest/kinect/kcap.hpp"

namespace fusion::ingest::kinect {
namespace {

const char* const kReplyNames[] = {"zero_plane", "const_shift", "registration", "pad_info"};

std::vector<std::uint8_t>* reply_field(CalibrationReplies& c, int i) {
  switch (i) {
    case 0:
      return &c.zero_plane;
    case 1:
      return &c.const_shift;
    case 2:
      return &c.registration;
    default:
      return &c.pad_info;
  }
}

nlohmann::json mode(const char* format) {
  return {{"format", format}, {"width", 640}, {"height", 480}, {"fps", 30}};
}

}  // namespace

std::string to_hex(std::span<const std::uint8_t> bytes) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  s.reserve(bytes.size() * 2);
  for (std::uint8_t b : bytes) {
    s.push_back(digits[b >> 4]);
    s.push_back(digits[b & 15]);
  }
  return s;
}

std::vector<std::uint8_t> from_hex(std::string_view hex) {
  if (hex.size() % 2) throw std::invalid_argument("odd number of hex digits");
  const auto digit = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    throw std::invalid_argument(std::string("'") + c + "' is not a hex digit");
  };
  std::vector<std::uint8_t> out(hex.size() / 2);
  for (std::size_t i = 0; i < out.size(); ++i)
    out[i] = static_cast<std::uint8_t>(digit(hex[2 * i]) << 4 | digit(hex[2 * i + 1]));
  return out;
}

nlohmann::json to_metadata(const CaptureInfo& info) {
  nlohmann::json j = nlohmann::json::object();
  if (info.device) {
    const DeviceInfo& d = *info.device;
    j["device"] = {
        {"vendor_id", d.vendor_id}, {"product_id", d.product_id}, {"bcd_device", d.bcd_device}};
    try {
      j["device"]["model"] = model_name(model_of(d));
    } catch (const std::invalid_argument&) {
    }
    if (!d.serial.empty()) j["device"]["serial"] = d.serial;
  }
  nlohmann::json cal = nlohmann::json::object();
  CalibrationReplies c = info.calibration;
  for (int i = 0; i < 4; ++i)
    if (!reply_field(c, i)->empty()) cal[kReplyNames[i]] = to_hex(*reply_field(c, i));
  j["calibration"] = cal;
  j["modes"] = {{"depth", mode("11bit")}, {"video", mode("bayer")}};
  if (!info.software.empty()) j["software"] = info.software;
  return j;
}

CaptureInfo from_metadata(const nlohmann::json& j, const std::string& file) {
  const auto fail = [&](const std::string& field, const std::string& why) {
    throw KcapError(file + ": metadata field \"" + field + "\" " + why);
  };
  CaptureInfo info;
  if (!j.is_object()) throw KcapError(file + ": metadata is not a JSON object");
  if (j.contains("device")) {
    const auto& d = j["device"];
    if (!d.is_object()) fail("device", "is not an object");
    DeviceInfo dev;
    const auto id = [&](const char* name, std::uint16_t& into) {
      if (!d.contains(name)) return;
      if (!d[name].is_number_unsigned() || d[name].get<std::uint64_t>() > 0xFFFF)
        fail(std::string("device.") + name, "is not a 16-bit number");
      into = d[name].get<std::uint16_t>();
    };
    id("vendor_id", dev.vendor_id);
    id("product_id", dev.product_id);
    id("bcd_device", dev.bcd_device);
    if (d.contains("serial")) {
      if (!d["serial"].is_string()) fail("device.serial", "is not a string");
      dev.serial = d["serial"].get<std::string>();
    }
    info.device = dev;
  }
  if (j.contains("calibration")) {
    const auto& c = j["calibration"];
    if (!c.is_object()) fail("calibration", "is not an object");
    for (int i = 0; i < 4; ++i) {
      const std::string field = std::string("calibration.") + kReplyNames[i];
      if (!c.contains(kReplyNames[i])) continue;
      if (!c[kReplyNames[i]].is_string()) fail(field, "is not a hex string");
      try {
        *reply_field(info.calibration, i) = from_hex(c[kReplyNames[i]].get<std::string>());
      } catch (const std::invalid_argument& e) {
        fail(field, std::string("is not hex: ") + e.what());
      }
    }
  }
  if (j.contains("modes")) {
    const auto& m = j["modes"];
    if (!m.is_object()) fail("modes", "is not an object");
    const auto check = [&](const char* stream, const char* format) {
      if (!m.contains(stream)) return;
      const auto& s = m[stream];
      const std::string field = std::string("modes.") + stream;
      if (!s.is_object()) fail(field, "is not an object");
      if (s.contains("format") && s["format"] != format)
        fail(field + ".format",
             "is " + s["format"].dump() + "; fusiond decodes only \"" + format + "\"");
      if ((s.contains("width") && s["width"] != 640) ||
          (s.contains("height") && s["height"] != 480))
        fail(field, "is not 640x480, the only resolution fusiond decodes");
    };
    check("depth", "11bit");
    check("video", "bayer");
  }
  if (j.contains("software") && j["software"].is_string())
    info.software = j["software"].get<std::string>();
  return info;
}

}  // namespace fusion::ingest::kinect
