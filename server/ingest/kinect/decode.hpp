#pragma once
// Decoding of assembled Kinect v1 frames (research brief sections 4.4 - 4.7): 11-bit packed
// disparities (an MSB-first bit stream), disparity -> millimetres through the calibration's
// table, optional registration to the colour camera, and bilinear demosaicing of GRBG Bayer
// video. The encoders (pack_11bit, mosaic_grbg) exist to synthesize captures for tests and
// benchmarks.

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "server/ingest/kinect/calibration.hpp"

namespace fusion::ingest::kinect {

/// Raw disparity meaning "no measurement".
inline constexpr std::uint16_t kRawNoValue = 2047;

/// Unpacks `values.size()` 11-bit values (a multiple of 8) from `packed` (11 bytes per 8
/// values). Throws std::invalid_argument when the sizes disagree.
void unpack_11bit(std::span<const std::uint8_t> packed, std::span<std::uint16_t> values);
/// The inverse: packs values (each < 2048, count a multiple of 8) MSB first.
std::vector<std::uint8_t> pack_11bit(std::span<const std::uint16_t> values);

/// Bilinear demosaicing of an 8-bit GRBG mosaic (row 0: G R G R..., row 1: B G B G...):
/// at green sites red and blue are the means of the two neighbours of that colour, at red and
/// blue sites green is the mean of the four edge neighbours and the opposite colour the mean of
/// the four diagonal ones; means are rounded to nearest. Borders mirror the second row/column
/// (index -1 reads 1, index n reads n-2), as libfreenect does. `rgb` has width*height*3 bytes.
/// Width and height must be even and at least 2 (std::invalid_argument).
void demosaic_grbg(std::span<const std::uint8_t> bayer, std::uint32_t width, std::uint32_t height,
                   std::span<std::uint8_t> rgb);
/// The inverse sampling: keeps, per pixel, the channel its GRBG site records.
std::vector<std::uint8_t> mosaic_grbg(std::span<const std::uint8_t> rgb, std::uint32_t width,
                                      std::uint32_t height);

/// Turns packed 11-bit depth frames into millimetres (0 = no measurement), optionally
/// registered to the colour camera. Immutable after construction: decode() may run on several
/// threads at once.
class DepthDecoder {
 public:
  /// `register_to_color` needs calibration.registration (std::invalid_argument otherwise).
  DepthDecoder(const Calibration& calibration, bool register_to_color);

  /// One 640x480 frame of packed bytes (422400) -> 640*480 mm values.
  std::vector<std::uint16_t> decode(std::span<const std::uint8_t> packed) const;
  /// The raw disparities, 2047 = no measurement.
  std::vector<std::uint16_t> decode_raw(std::span<const std::uint8_t> packed) const;

  const std::array<std::uint16_t, 2048>& table() const { return table_; }
  bool registered() const { return registration_ != nullptr; }

 private:
  std::array<std::uint16_t, 2048> table_;
  std::shared_ptr<const Registration> registration_;
};

}  // namespace fusion::ingest::kinect
