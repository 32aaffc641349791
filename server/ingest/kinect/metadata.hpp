#pragma once
// The JSON metadata of a .kcap capture (proto/kcap.md): the device, the raw calibration
// replies as hex and the stream modes. Every field is optional; missing calibration means the
// decoders' defaults.

#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "server/ingest/kinect/calibration.hpp"
#include "server/ingest/kinect/transport.hpp"

namespace fusion::ingest::kinect {

struct CaptureInfo {
  std::optional<DeviceInfo> device;
  CalibrationReplies calibration;
  std::string software;  // who wrote the file, e.g. "fusiond 0.1 capture"
};

/// The metadata object for `info`, with the modes fusiond captures (11-bit depth and Bayer
/// video, 640x480 at 30 Hz).
nlohmann::json to_metadata(const CaptureInfo& info);

/// Reads metadata written by to_metadata or by hand. Throws KcapError naming `file` and the
/// field when a field has the wrong type, bad hex, or names a mode fusiond cannot decode.
CaptureInfo from_metadata(const nlohmann::json& metadata, const std::string& file);

/// Lower-case hex of bytes, and back (std::invalid_argument for odd length or non-hex).
std::string to_hex(std::span<const std::uint8_t> bytes);
std::vector<std::uint8_t> from_hex(std::string_view hex);

}  // namespace fusion::ingest::kinect
