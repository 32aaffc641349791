#include "server/ingest/kinect/decode.hpp"

#include <stdexcept>
#include <string>

#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

// Eight values from eleven bytes, MSB first.
inline void unpack8(const std::uint8_t* r, std::uint16_t* p) {
  p[0] = static_cast<std::uint16_t>((r[0] << 3) | (r[1] >> 5));
  p[1] = static_cast<std::uint16_t>(((r[1] << 6) | (r[2] >> 2)) & 0x7FF);
  p[2] = static_cast<std::uint16_t>(((r[2] << 9) | (r[3] << 1) | (r[4] >> 7)) & 0x7FF);
  p[3] = static_cast<std::uint16_t>(((r[4] << 4) | (r[5] >> 4)) & 0x7FF);
  p[4] = static_cast<std::uint16_t>(((r[5] << 7) | (r[6] >> 1)) & 0x7FF);
  p[5] = static_cast<std::uint16_t>(((r[6] << 10) | (r[7] << 2) | (r[8] >> 6)) & 0x7FF);
  p[6] = static_cast<std::uint16_t>(((r[8] << 5) | (r[9] >> 3)) & 0x7FF);
  p[7] = static_cast<std::uint16_t>(((r[9] << 8) | r[10]) & 0x7FF);
}

void check_packed(std::size_t packed, std::size_t values) {
  if (values % 8 != 0 || packed != values / 8 * 11)
    throw std::invalid_argument("11-bit unpacking: " + std::to_string(packed) +
                                " bytes do not hold " + std::to_string(values) +
                                " values (11 bytes per 8)");
}

}  // namespace

void unpack_11bit(std::span<const std::uint8_t> packed, std::span<std::uint16_t> values) {
  check_packed(packed.size(), values.size());
  const std::uint8_t* r = packed.data();
  std::uint16_t* p = values.data();
  for (std::size_t i = 0; i < values.size(); i += 8, r += 11, p += 8) unpack8(r, p);
}

std::vector<std::uint8_t> pack_11bit(std::span<const std::uint16_t> values) {
  if (values.size() % 8 != 0)
    throw std::invalid_argument("11-bit packing: " + std::to_string(values.size()) +
                                " values are not a multiple of 8");
  std::vector<std::uint8_t> out;
  out.reserve(values.size() / 8 * 11);
  std::uint32_t acc = 0;
  int bits = 0;
  for (std::uint16_t v : values) {
    if (v > 2047) throw std::invalid_argument("11-bit packing: value " + std::to_string(v));
    acc = (acc << 11) | v;
    bits += 11;
    while (bits >= 8) {
      out.push_back(static_cast<std::uint8_t>(acc >> (bits - 8)));
      bits -= 8;
    }
    acc &= (1u << bits) - 1;
  }
  return out;
}

void demosaic_grbg(std::span<const std::uint8_t> bayer, std::uint32_t width, std::uint32_t height,
                   std::span<std::uint8_t> rgb) {
  if (width < 2 || height < 2 || width % 2 || height % 2)
    throw std::invalid_argument("demosaic: the mosaic must be at least 2x2 with even sides, not " +
                                std::to_string(width) + "x" + std::to_string(height));
  const std::size_t W = width, H = height;
  if (bayer.size() != W * H || rgb.size() != W * H * 3)
    throw std::invalid_argument("demosaic: buffer sizes do not match " + std::to_string(W) + "x" +
                                std::to_string(H));
  // A copy with a one-pixel mirrored border: index -1 reads 1, index n reads n-2, which keeps
  // the colour of every site, so the interior loop needs no special cases.
  const std::size_t PW = W + 2;
  std::vector<std::uint8_t> pad(PW * (H + 2));
  for (std::size_t y = 0; y < H + 2; ++y) {
    const std::size_t sy = y == 0 ? 1 : y == H + 1 ? H - 2 : y - 1;
    const std::uint8_t* src = bayer.data() + sy * W;
    std::uint8_t* dst = pad.data() + y * PW;
    dst[0] = src[1];
    std::copy(src, src + W, dst + 1);
    dst[W + 1] = src[W - 2];
  }
  const std::ptrdiff_t SW = static_cast<std::ptrdiff_t>(W);
  for (std::size_t y = 0; y < H; ++y) {
    const std::uint8_t* up = pad.data() + y * PW + 1;
    const std::uint8_t* mid = up + PW;
    const std::uint8_t* down = mid + PW;
    std::uint8_t* out = rgb.data() + y * W * 3;
    const auto two = [](int a, int b) { return static_cast<std::uint8_t>((a + b + 1) >> 1); };
    const auto four = [](int a, int b, int c, int d) {
      return static_cast<std::uint8_t>((a + b + c + d + 2) >> 2);
    };
    if (y % 2 == 0) {  // G R G R
      for (std::ptrdiff_t x = 0; x < SW; x += 2, out += 6) {
        // G site: red left/right, blue above/below.
        out[0] = two(mid[x - 1], mid[x + 1]);
        out[1] = mid[x];
        out[2] = two(up[x], down[x]);
        // R site.
        const std::ptrdiff_t r = x + 1;
        out[3] = mid[r];
        out[4] = four(mid[r - 1], mid[r + 1], up[r], down[r]);
        out[5] = four(up[r - 1], up[r + 1], down[r - 1], down[r + 1]);
      }
    } else {  // B G B G
      for (std::ptrdiff_t x = 0; x < SW; x += 2, out += 6) {
        // B site.
        out[0] = four(up[x - 1], up[x + 1], down[x - 1], down[x + 1]);
        out[1] = four(mid[x - 1], mid[x + 1], up[x], down[x]);
        out[2] = mid[x];
        // G site: blue left/right, red above/below.
        const std::ptrdiff_t g = x + 1;
        out[3] = two(up[g], down[g]);
        out[4] = mid[g];
        out[5] = two(mid[g - 1], mid[g + 1]);
      }
    }
  }
}

std::vector<std::uint8_t> mosaic_grbg(std::span<const std::uint8_t> rgb, std::uint32_t width,
                                      std::uint32_t height) {
  const std::size_t W = width, H = height;
  if (rgb.size() != W * H * 3) throw std::invalid_argument("mosaic: buffer size mismatch");
  std::vector<std::uint8_t> out(W * H);
  for (std::size_t y = 0; y < H; ++y)
    for (std::size_t x = 0; x < W; ++x) {
      const int channel = y % 2 == 0 ? (x % 2 == 0 ? 1 : 0) : (x % 2 == 0 ? 2 : 1);
      out[y * W + x] = rgb[(y * W + x) * 3 + channel];
    }
  return out;
}

DepthDecoder::DepthDecoder(const Calibration& calibration, bool register_to_color)
    : table_(raw_to_mm_table(calibration)) {
  if (register_to_color) registration_ = std::make_shared<const Registration>(calibration);
}

std::vector<std::uint16_t> DepthDecoder::decode_raw(std::span<const std::uint8_t> packed) const {
  std::vector<std::uint16_t> raw(static_cast<std::size_t>(kWidth) * kHeight);
  unpack_11bit(packed, raw);
  return raw;
}

std::vector<std::uint16_t> DepthDecoder::decode(std::span<const std::uint8_t> packed) const {
  const std::size_t n = static_cast<std::size_t>(kWidth) * kHeight;
  check_packed(packed.size(), n);
  std::vector<std::uint16_t> mm(n);  // zero-initialised, as Registration::place needs
  const std::uint8_t* r = packed.data();
  std::uint16_t p[8];
  if (!registration_) {
    std::uint16_t* out = mm.data();
    for (std::size_t i = 0; i < n; i += 8, r += 11, out += 8) {
      unpack8(r, p);
      for (int k = 0; k < 8; ++k) out[k] = table_[p[k]];
    }
  } else {
    const Registration& reg = *registration_;
    for (std::size_t i = 0; i < n; i += 8, r += 11) {
      unpack8(r, p);
      for (int k = 0; k < 8; ++k) reg.place(i + k, table_[p[k]], mm.data());
    }
  }
  return mm;
}

}  // namespace fusion::ingest::kinect
