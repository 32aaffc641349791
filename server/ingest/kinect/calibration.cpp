#include "server/ingest/kinect/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

std::uint16_t u16le(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | p[1] << 8);
}
std::uint32_t u32le(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
         static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}
float f32le(const std::uint8_t* p) {
  const std::uint32_t bits = u32le(p);
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

// A shift on the 32-bit field, wrapping as libfreenect's int32 arithmetic does (C++20 defines
// signed shifts as two's complement; the order of the shifts matters for the clamping).
std::int32_t shl(std::int32_t v, int n) {
  return static_cast<std::int32_t>(static_cast<std::uint32_t>(v) << n);
}

void fail(const std::string& what, const std::string& why) {
  throw std::invalid_argument("Kinect calibration: " + what + " reply " + why);
}

}  // namespace

Calibration parse_calibration(const CalibrationReplies& r) {
  Calibration c;
  if (r.zero_plane.empty()) {
    c.defaults.push_back("zero_plane");
  } else {
    if (r.zero_plane.size() != 322 && r.zero_plane.size() != 334)
      fail("zero-plane (0x04)",
           "has " + std::to_string(r.zero_plane.size()) + " bytes, expected 322 or 334");
    const std::uint8_t* p = r.zero_plane.data() + 94;
    c.zero_plane.dcmos_emitter_dist_cm = f32le(p);
    c.zero_plane.reference_distance = f32le(p + 8);
    c.zero_plane.reference_pixel_size_mm = f32le(p + 12);
    // f32le(p + 4) is dcmos_rcmos_dist, which libfreenect replaces by 2.4 (kept at default).
    // Physical ranges (a Kinect reads about 7.5 cm, 120 mm and 0.104 mm): values outside them
    // would overflow the fixed-point tables built from them.
    struct Range {
      const char* name;
      float v, lo, hi;
    };
    for (const Range& f :
         {Range{"emitter distance (cm)", c.zero_plane.dcmos_emitter_dist_cm, 0.5f, 50.0f},
          Range{"reference distance (mm)", c.zero_plane.reference_distance, 10.0f, 1000.0f},
          Range{"reference pixel size (mm)", c.zero_plane.reference_pixel_size_mm, 0.01f, 1.0f}}) {
      if (!std::isfinite(f.v) || !(f.v >= f.lo) || !(f.v <= f.hi))
        fail("zero-plane (0x04)",
             std::string("holds an implausible ") + f.name + " " + std::to_string(f.v));
    }
  }
  if (r.const_shift.empty()) {
    c.defaults.push_back("const_shift");
  } else {
    if (r.const_shift.size() < 4)
      fail("const-shift (0x16/0x00)",
           "has " + std::to_string(r.const_shift.size()) + " bytes, expected at least 4");
    c.const_shift = u16le(r.const_shift.data() + 2);
    if (c.const_shift > 2047)
      fail("const-shift (0x16/0x00)", "holds " + std::to_string(c.const_shift) + " (over 2047)");
  }
  if (r.registration.empty()) {
    c.defaults.push_back("registration");
  } else {
    if (r.registration.size() != 118)
      fail("registration (0x16/0x40)",
           "has " + std::to_string(r.registration.size()) + " bytes, expected 118");
    std::int32_t v[29];
    for (int i = 0; i < 29; ++i)
      v[i] = static_cast<std::int32_t>(u32le(r.registration.data() + 2 + 4 * i));
    RegistrationInfo info;
    std::memcpy(&info, v, sizeof info);
    c.registration = info;
  }
  if (r.pad_info.empty()) {
    c.defaults.push_back("pad_info");
  } else {
    if (r.pad_info.size() < 8)
      fail("pad-info (0x16/0x41)",
           "has " + std::to_string(r.pad_info.size()) + " bytes, expected 8");
    c.pad.start_lines = u16le(r.pad_info.data() + 2);
    c.pad.end_lines = u16le(r.pad_info.data() + 4);
    c.pad.cropping_lines = u16le(r.pad_info.data() + 6);
    if (c.pad.start_lines >= kHeight)
      fail("pad-info (0x16/0x41)", "has " + std::to_string(c.pad.start_lines) + " start lines");
  }
  return c;
}

std::array<std::uint16_t, 2048> raw_to_mm_table(const Calibration& c) {
  std::array<std::uint16_t, 2048> table{};
  const double zpd = c.zero_plane.reference_distance, zpps = c.zero_plane.reference_pixel_size_mm;
  const double emitter = c.zero_plane.dcmos_emitter_dist_cm;
  for (int raw = 0; raw < 2047; ++raw) {
    const double x = (raw - 4.0 * c.const_shift) / 4.0 - 0.375;
    const double metric = x * zpps;
    if (!(emitter - metric > 0)) break;  // at or past the asymptote: all further raws too
    const double mm = 10.0 * (metric * zpd / (emitter - metric) + zpd);
    if (mm >= 1.0 && mm < 10000.0) table[raw] = static_cast<std::uint16_t>(mm);
  }
  return table;  // table[2047] = 0: "no data"
}

proto::Intrinsics depth_intrinsics(const Calibration& c) {
  proto::Intrinsics k;
  k.width = kWidth;
  k.height = kHeight;
  k.fx = k.fy = c.zero_plane.reference_distance / (2.0f * c.zero_plane.reference_pixel_size_mm);
  k.cx = 320.0f;
  k.cy = 240.0f;
  return k;
}

Registration::Registration(const Calibration& c) {
  if (!c.registration)
    throw std::invalid_argument(
        "Kinect registration needs the device's registration parameters (command 0x16/0x40), "
        "which this calibration lacks");
  const RegistrationInfo& r = *c.registration;
  const int W = static_cast<int>(kWidth), H = static_cast<int>(kHeight);

  // freenect_create_dxdy_tables: a cubic warp by nested forward differences.
  const std::int64_t AX6 = r.ax, BX6 = r.bx, CX2 = r.cx, DX2 = r.dx;
  const std::int64_t AY6 = r.ay, BY6 = r.by, CY2 = r.cy, DY2 = r.dy;
  std::int64_t dX0 = shl(r.dx_start, 13) >> 4;
  std::int64_t dY0 = shl(r.dy_start, 13) >> 4;
  std::int64_t dXdX0 = shl(r.dxdx_start, 11) >> 3;
  std::int64_t dXdY0 = shl(r.dxdy_start, 11) >> 3;
  std::int64_t dYdX0 = shl(r.dydx_start, 11) >> 3;
  std::int64_t dYdY0 = shl(r.dydy_start, 11) >> 3;
  std::int64_t dXdXdX0 = shl(shl(r.dxdxdx_start, 5), 3);
  std::int64_t dYdXdX0 = shl(shl(r.dydxdx_start, 5), 3);
  std::int64_t dYdXdY0 = shl(shl(r.dydxdy_start, 5), 3);
  std::int64_t dXdXdY0 = shl(shl(r.dxdxdy_start, 5), 3);
  std::int64_t dYdYdX0 = shl(shl(r.dydydx_start, 5), 3);
  std::int64_t dYdYdY0 = shl(shl(r.dydydy_start, 5), 3);

  table_.resize(kWidth * kHeight);
  std::size_t i = 0;
  for (int y = 0; y < H; ++y) {
    dXdXdX0 += CX2;
    dXdX0 += dYdXdX0 >> 8;
    dYdXdX0 += DX2;
    dX0 += dYdX0 >> 6;
    dYdX0 += dYdYdX0 >> 8;
    dYdYdX0 += BX6;

    dXdXdY0 += CY2;
    dXdY0 += dYdXdY0 >> 8;
    dYdXdY0 += DY2;
    dY0 += dYdY0 >> 6;
    dYdY0 += dYdYdY0 >> 8;
    dYdYdY0 += BY6;

    std::int64_t cX0 = dX0, cXdX0 = dXdX0, cXdXdX0 = dXdXdX0;
    std::int64_t cY0 = dY0, cXdY0 = dXdY0, cXdXdY0 = dXdXdY0;
    for (int x = 0; x < W; ++x, ++i) {
      const double dx = static_cast<double>(cX0) / (1 << 17);
      const double dy = static_cast<double>(cY0) / (1 << 17);
      cX0 += cXdX0 >> 6;
      cXdX0 += cXdXdX0 >> 8;
      cXdXdX0 += AX6;
      cY0 += cXdY0 >> 6;
      cXdY0 += cXdXdY0 >> 8;
      cXdXdY0 += AY6;

      // freenect_init_registration_table: offsets of one pixel, out-of-image marked by 2W.
      double nx = x + dx + 1, ny = y + dy + 1;
      if (nx < 0 || ny < 0 || nx >= W || ny >= H) nx = 2 * W;
      table_[i] = {static_cast<std::int32_t>(nx * 256), static_cast<std::int32_t>(ny)};
    }
  }

  // freenect_init_depth_to_rgb: parallax between the sensors, fixed point x256.
  const double pixel_size = 1.0 / (c.zero_plane.reference_pixel_size_mm * 2 * 10);
  const double px_between = c.zero_plane.dcmos_rcmos_dist_cm * pixel_size * 10;
  const double ref_px = c.zero_plane.reference_distance * pixel_size * 10;
  shift_.assign(10000, 0);
  for (int mm = 1; mm < 10000; ++mm) {
    const double cur = mm * pixel_size;
    const double shift = (px_between * (cur - ref_px) / cur + 0.375) * 256;
    shift_[mm] = static_cast<std::int32_t>(std::clamp(shift, -1e9, 1e9));
  }
  // libfreenect offsets the target by DEPTH_Y_RES * start_lines (sic: rows of 480, not 640);
  // kept so that registered images match libfreenect's.
  target_offset_ = static_cast<std::int64_t>(kHeight) * c.pad.start_lines;
}

void Registration::apply(std::span<const std::uint16_t> depth_mm,
                         std::span<std::uint16_t> out) const {
  const std::size_t n = static_cast<std::size_t>(kWidth) * kHeight;
  if (depth_mm.size() != n || out.size() != n)
    throw std::invalid_argument("Registration::apply: images must be 640x480");
  std::fill(out.begin(), out.end(), std::uint16_t{0});
  for (std::size_t i = 0; i < n; ++i) place(i, depth_mm[i], out.data());
}

}  // namespace fusion::ingest::kinect
