#pragma once
// A Kinect v1's depth calibration as the device reports it (research brief section 4.5, 4.6):
// the zero-plane parameters, the constant shift, the registration polynomial and pad lines,
// parsed from the raw control replies, with documented defaults for what is unknown; and the
// tables built from it: raw disparity -> millimetres, and depth-to-colour registration.

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "proto/frame.hpp"

namespace fusion::ingest::kinect {

/// Zero-plane parameters (command 0x04, four little-endian floats at byte 94 of the reply).
/// Defaults: the OpenNI2 driver constants (not read from any device).
struct ZeroPlane {
  float dcmos_emitter_dist_cm = 7.5f;
  /// Depth-to-colour sensor distance; libfreenect replaces the device's value by 2.4, as here.
  float dcmos_rcmos_dist_cm = 2.4f;
  float reference_distance = 120.0f;        // "ZPD", the zero plane's distance (scaled as mm/10)
  float reference_pixel_size_mm = 0.1052f;  // "ZPPS", at the 1280-wide sensor resolution
};

/// The registration polynomial's coefficients (command 0x16, parameter 0x40), in the device's
/// order: 29 little-endian int32 from byte 2 of the 118-byte reply.
struct RegistrationInfo {
  std::int32_t dx_center, ax, bx, cx, dx, dx_start, ay, by, cy, dy, dy_start, dx_beta_start,
      dy_beta_start, rollout_blank, rollout_size, dx_beta_inc, dy_beta_inc, dxdx_start, dxdy_start,
      dydx_start, dydy_start, dxdxdx_start, dydxdx_start, dxdxdy_start, dydxdy_start, back_comp1,
      dydydx_start, back_comp2, dydydy_start;
};
static_assert(sizeof(RegistrationInfo) == 29 * 4);

/// Pad lines of the registered image (command 0x16, parameter 0x41: u16 at bytes 2, 4, 6).
struct PadInfo {
  std::uint16_t start_lines = 0, end_lines = 0, cropping_lines = 0;
};

/// The raw reply bodies (after the 8-byte "RB" header) of the calibration commands, as read
/// from the device and stored in a capture. Empty: not known.
struct CalibrationReplies {
  std::vector<std::uint8_t> zero_plane;    // cmd 0x04: 322 bytes (1414) or 334 (1473)
  std::vector<std::uint8_t> const_shift;   // cmd 0x16 param 0x00: u16 at byte 2
  std::vector<std::uint8_t> registration;  // cmd 0x16 param 0x40: 118 bytes
  std::vector<std::uint8_t> pad_info;      // cmd 0x16 param 0x41: 8 bytes
};

/// Everything the decoders need. Unknown parts keep the defaults and are listed in `defaults`.
struct Calibration {
  ZeroPlane zero_plane;
  std::uint16_t const_shift = 200;  // default: the OpenNI2 constant
  /// Without it, depth cannot be registered to colour (there is no default polynomial).
  std::optional<RegistrationInfo> registration;
  PadInfo pad;
  std::vector<std::string> defaults;  // which parts are defaults: "zero_plane", "const_shift", ...
};

/// Parses the replies; empty ones leave the defaults. Throws std::invalid_argument naming the
/// reply when a non-empty one has the wrong length or non-finite / non-positive values.
Calibration parse_calibration(const CalibrationReplies& replies);

/// raw disparity -> millimetres for raw 0..2047 (libfreenect's freenect_raw_to_mm):
///   x = (raw - 4 const_shift) / 4 - 0.375,  m = x * ZPPS,
///   mm = 10 (m ZPD / (dcmos_emitter - m) + ZPD).
/// 0 ("no measurement") for raw 2047, at or past the formula's asymptote (raw ~1087 with the
/// defaults), below 1 mm, and at 10 m or more (libfreenect clamps those to 10000; fusiond treats
/// them as no measurement). The result is truncated to whole millimetres.
std::array<std::uint16_t, 2048> raw_to_mm_table(const Calibration& calibration);

/// The depth camera's pinhole model at 640x480 implied by the zero plane, as libfreenect's
/// camera-to-world uses it: f = ZPD / (2 ZPPS) (570.3 px with the defaults), centre (320, 240).
proto::Intrinsics depth_intrinsics(const Calibration& calibration);

/// Depth-to-colour registration (libfreenect's FREENECT_DEPTH_REGISTERED): the per-pixel warp
/// from the registration polynomial (evaluated by forward differences exactly as
/// freenect_create_dxdy_tables does, 64-bit accumulators with its pre-shifts) plus the
/// depth-dependent horizontal parallax between the two sensors.
class Registration {
 public:
  /// Throws std::invalid_argument when the calibration has no registration info.
  explicit Registration(const Calibration& calibration);

  /// Moves a 640x480 depth image in mm (depth camera) to the colour camera's pixels; where
  /// several land on one pixel the nearest wins; pixels nothing lands on are 0. `out` has
  /// 640*480 entries.
  void apply(std::span<const std::uint16_t> depth_mm, std::span<std::uint16_t> out) const;

  /// Moves one depth pixel (index i, mm) into `out` (640*480, zeroed before the first), keeping
  /// the nearer depth where one is there already. apply() is this over every pixel.
  void place(std::size_t i, std::uint16_t mm, std::uint16_t* out) const {
    if (mm == 0 || mm >= 10000) return;
    const std::int64_t sx = static_cast<std::int64_t>(table_[i][0]) + shift_[mm];
    if (sx < 0) return;
    const std::int64_t nx = sx >> 8, ny = table_[i][1];  // sx >= 0
    if (nx >= kColumns) return;
    const std::int64_t target = ny * kColumns + nx - target_offset_;
    if (target < 0 || target >= kColumns * kRows) return;
    std::uint16_t& d = out[static_cast<std::size_t>(target)];
    if (d == 0 || d > mm) d = mm;
  }

  /// The warp of depth pixel i in 1/256 pixel (x) and whole pixels (y); x = 1280*256 marks a
  /// pixel that falls outside the image.
  const std::vector<std::array<std::int32_t, 2>>& table() const { return table_; }
  /// The horizontal parallax in 1/256 pixel at depth mm (0 < mm < 10000).
  std::int32_t shift(std::uint16_t mm) const { return shift_[mm]; }

 private:
  static constexpr std::int64_t kColumns = 640, kRows = 480;
  std::vector<std::array<std::int32_t, 2>> table_;
  std::vector<std::int32_t> shift_;  // 10000 entries
  std::int64_t target_offset_ = 0;
};

}  // namespace fusion::ingest::kinect
