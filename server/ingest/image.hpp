#pragma once
// Image decoding and encoding for the readers and the upload routes, through libpng and
// libjpeg-turbo: 16-bit depth PNGs, colour PNG/JPEG to RGB8, and PNG encoding. Every decoder
// takes a file or the bytes of one; corrupt, truncated or oversized input throws an ImageError
// naming the file and the problem, never crashes and never prints. The size is read from the
// header (PNG's IHDR, JPEG's frame header) and checked before any pixel buffer is allocated, and
// at most max_parallel_decodes() decodes run at once, so a tiny file declaring a huge image (a
// decompression bomb) or a burst of uploads costs neither memory nor seconds of CPU.

#include <cstdint>
#include <filesystem>
#include <optional>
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
/// Largest width x height any decoder or encoder accepts: 64 Mpixel (a 192 MB RGB frame).
inline constexpr std::uint64_t kMaxImagePixels = std::uint64_t{64} << 20;

/// An image's width and height in pixels.
struct ImageSize {
  std::uint32_t width = 0, height = 0;
  bool operator==(const ImageSize&) const = default;
};

/// Thrown by the decoders given an expected size when the header declares another: the image
/// is well formed but not the one the caller needs (a frame not of its scan's size).
class ImageSizeError : public ImageError {
 public:
  using ImageError::ImageError;
};

/// The size a PNG's IHDR or a JPEG's frame header declares, read without decoding pixels.
ImageSize read_image_size(std::string_view bytes, const std::string& name);

/// Reads a 16-bit greyscale PNG (TUM and 7-Scenes depth) bit-exactly. Any other bit depth or
/// colour type is refused, naming what the file holds; so is a PNG with bytes after its end
/// (IEND), which would otherwise be stored along with the frame.
/// Given `expected`, an image whose header declares another size throws ImageSizeError before
/// anything is decoded.
Image16 read_png16(const std::filesystem::path& path,
                   std::optional<ImageSize> expected = std::nullopt);
Image16 read_png16(std::string_view bytes, const std::string& name,
                   std::optional<ImageSize> expected = std::nullopt);

/// Reads a PNG or JPEG (told apart by signature) as RGB8: grey is replicated, palettes
/// expanded, alpha dropped (not composited), 16-bit scaled to 8 bits. CMYK JPEGs are refused.
/// Given `expected`, any other size throws ImageSizeError before decoding, as for depth.
Image8 read_color(const std::filesystem::path& path,
                  std::optional<ImageSize> expected = std::nullopt);
Image8 read_color(std::string_view bytes, const std::string& name,
                  std::optional<ImageSize> expected = std::nullopt);

/// How many decodes run at once at most: max(2, hardware threads). Others wait for a slot.
unsigned max_parallel_decodes();
/// The most decodes that have run at once in this process so far.
unsigned peak_parallel_decodes();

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
