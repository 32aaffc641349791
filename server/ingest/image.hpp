#pragma once
// Image decoding and encoding for the readers and the upload routes, through libpng and
// libjpeg-turbo: 16-bit depth PNGs, colour PNG/JPEG to RGB8, and PNG encoding. Every decoder
// takes a file or the bytes of one; corrupt, truncated or oversized input throws an ImageError
// naming the file and the problem, never crashes and never prints.

#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace fusion::ingest {

/// A file or buffer that cannot be decoded or encoded: "rgb/1.png: not a PNG or JPEG image".
class ImageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// 8-bit image, row-major, channels interleaved (1 = grey, 3 = RGB).
struct Image8 {
  std::uint32_t width = 0, height = 0, channels = 0;
  std::vector<std::uint8_t> pixels;  // width * height * channels
};

/// 16-bit single-channel image (depth), row-major, native byte order.
struct Image16 {
  std::uint32_t width = 0, height = 0;
  std::vector<std::uint16_t> pixels;  // width * height
};

/// Largest width or height any decoder or encoder accepts; zero is refused too.
inline constexpr std::uint32_t kMaxImageDimension = 16384;

/// Reads a 16-bit greyscale PNG (TUM and 7-Scenes depth) bit-exactly. Any other bit depth or
/// colour type is refused, naming what the file holds.
Image16 read_png16(const std::filesystem::path& path);
Image16 read_png16(std::string_view bytes, const std::string& name);

/// Reads a PNG or JPEG (told apart by signature) as RGB8: grey is replicated, palettes
/// expanded, alpha dropped (not composited), 16-bit scaled to 8 bits. CMYK JPEGs are refused.
Image8 read_color(const std::filesystem::path& path);
Image8 read_color(std::string_view bytes, const std::string& name);

/// How PNG encoding trades size for time; both are lossless and plain PNG. Measured on a TUM
/// frame (640x480, this project's 2-core machine): zlib's defaults took 109 ms / 476 KB for the
/// colour image and 30 ms / 89 KB for the depth. Balanced (adaptive row filters, run-length
/// deflate): 25 ms / 443 KB and 9 ms / 101 KB. Fast (the Sub filter only, run-length deflate):
/// about 18 ms / 486 KB and 5 ms / 106 KB, for live capture at 30 frames/s.
enum class PngSpeed { Balanced, Fast };

/// Encodes an 8-bit grey (1 channel) or RGB (3 channels) image as PNG bytes.
std::string encode_png(const Image8& image, PngSpeed speed = PngSpeed::Balanced);
/// Encodes a 16-bit greyscale PNG, the depth format read_png16 reads.
std::string encode_png16(const Image16& image, PngSpeed speed = PngSpeed::Balanced);
/// Writes a PNG file atomically (a temporary beside it, then renamed).
void write_png(const std::filesystem::path& path, const Image8& image);
void write_png16(const std::filesystem::path& path, const Image16& image);

/// Bilinear resampling to width x height (pixel centres aligned, edges clamped), any number of
/// channels. Used to bring colour to the depth image's size.
Image8 resize_bilinear(const Image8& image, std::uint32_t width, std::uint32_t height);

}  // namespace fusion::ingest
