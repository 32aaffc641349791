// PNG encoding (through libpng) and bilinear resampling; the decoders are in image.cpp.

#include <png.h>
#include <zlib.h>  // Z_RLE; libpng-dev depends on zlib1g-dev

#include <algorithm>
#include <atomic>
#include <bit>
#include <cerrno>
#include <cmath>
#include <csetjmp>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <system_error>
#include <vector>

#include <unistd.h>

#include "server/ingest/image.hpp"
#include "server/ingest/image_detail.hpp"

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;
using namespace detail;  // the helpers shared with image.cpp

// Owns a libpng write struct; appends the file to *out.
struct PngWriteContext {
  png_structp png = nullptr;
  png_infop info = nullptr;
  PngMessage message;
  std::string* out = nullptr;
  bool out_of_memory = false;

  ~PngWriteContext() {
    if (png) png_destroy_write_struct(&png, &info);
  }
};

void on_png_write(png_structp png, png_bytep data, png_size_t n) {
  auto* c = static_cast<PngWriteContext*>(png_get_io_ptr(png));
  try {
    c->out->append(reinterpret_cast<const char*>(data), n);
  } catch (...) {
    c->out_of_memory = true;
  }
  if (c->out_of_memory) png_error(png, "out of memory");
}

void on_png_flush(png_structp) {}

bool encode_png_protected(PngWriteContext* c, png_uint_32 width, png_uint_32 height, int bit_depth,
                          int color_type, png_bytepp rows, PngSpeed speed) {
  if (setjmp(png_jmpbuf(c->png))) return false;
  png_set_write_fn(c->png, c, on_png_write, on_png_flush);
  png_set_IHDR(c->png, c->info, width, height, bit_depth, color_type, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  // Run-length deflate: camera images (noisy colour, smooth depth) gain next to nothing from
  // zlib's string matching, which costs most of the time (see PngSpeed).
  png_set_compression_strategy(c->png, Z_RLE);
  png_set_compression_level(c->png, 1);
  png_set_filter(c->png, PNG_FILTER_TYPE_BASE,
                 speed == PngSpeed::Fast ? PNG_FILTER_SUB : PNG_ALL_FILTERS);
  png_write_info(c->png, c->info);
  if (bit_depth == 16 && std::endian::native == std::endian::little) png_set_swap(c->png);
  png_write_image(c->png, rows);
  png_write_end(c->png, nullptr);
  return true;
}

std::string encode(const unsigned char* pixels, std::uint32_t width, std::uint32_t height,
                   int bit_depth, int color_type, std::size_t row_bytes, PngSpeed speed) {
  std::string out;
  PngWriteContext c;
  c.out = &out;
  c.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &c.message, on_png_error, on_png_warning);
  if (c.png) c.info = png_create_info_struct(c.png);
  if (!c.png || !c.info) throw ImageError("encode_png: out of memory creating a PNG encoder");
  std::vector<png_bytep> rows(height);
  for (std::uint32_t y = 0; y < height; ++y)
    rows[y] = const_cast<png_bytep>(pixels + row_bytes * y);  // libpng copies rows before use
  if (!encode_png_protected(&c, width, height, bit_depth, color_type, rows.data(), speed))
    throw ImageError(std::string("encode_png: ") + c.message.text);
  return out;
}

void check_encodable(std::uint32_t width, std::uint32_t height, std::uint64_t channels,
                     std::size_t pixel_count, const char* what) {
  if (!dimensions_ok(width, height)) throw ImageError(bad_size_message(what, width, height));
  const std::uint64_t expected = std::uint64_t{width} * height * channels;
  if (pixel_count != expected)
    throw ImageError(std::string(what) + ": " + size_text(width, height) + "x" +
                     std::to_string(channels) + " image has " + std::to_string(pixel_count) +
                     " pixel values, expected " + std::to_string(expected));
}

// Writes to a unique temporary beside `path`, then renames it over `path`.
void write_file_atomically(const fs::path& path, const std::string& data) {
  static std::atomic<unsigned> counter{0};
  fs::path tmp = path;
  tmp += ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw ImageError(path.string() + ": cannot write: " + std::strerror(errno));
    out.write(data.data(), static_cast<std::streamsize>(data.size()));
    out.close();
    if (!out) {
      std::error_code ignored;
      fs::remove(tmp, ignored);
      throw ImageError(path.string() + ": write failed");
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw ImageError(path.string() + ": cannot write: " + ec.message());
  }
}

// The bytes `encode` returns, written atomically to `path`; an encoding error names the path.
template <class Encode>
void write_encoded(const fs::path& path, Encode&& encode) {
  std::string data;
  try {
    data = encode();
  } catch (const ImageError& e) {
    throw ImageError(path.string() + ": " + e.what());
  }
  write_file_atomically(path, data);
}

}  // namespace

std::string encode_png(const Image8& image, PngSpeed speed) {
  if (image.channels != 1 && image.channels != 3)
    throw ImageError("encode_png: image has " + std::to_string(image.channels) +
                     " channels; expected 1 (grey) or 3 (RGB)");
  check_encodable(image.width, image.height, image.channels, image.pixels.size(), "encode_png");
  return encode(image.pixels.data(), image.width, image.height, 8,
                image.channels == 1 ? PNG_COLOR_TYPE_GRAY : PNG_COLOR_TYPE_RGB,
                std::size_t{image.width} * image.channels, speed);
}

std::string encode_png16(const Image16& image, PngSpeed speed) {
  check_encodable(image.width, image.height, 1, image.pixels.size(), "encode_png16");
  return encode(reinterpret_cast<const unsigned char*>(image.pixels.data()), image.width,
                image.height, 16, PNG_COLOR_TYPE_GRAY, std::size_t{image.width} * 2, speed);
}

void write_png(const std::filesystem::path& path, const Image8& image) {
  write_encoded(path, [&] { return encode_png(image); });
}

void write_png16(const std::filesystem::path& path, const Image16& image) {
  write_encoded(path, [&] { return encode_png16(image); });
}

Image8 resize_bilinear(const Image8& image, std::uint32_t width, std::uint32_t height) {
  if (image.channels == 0) throw ImageError("resize_bilinear: source image has no channels");
  check_encodable(image.width, image.height, image.channels, image.pixels.size(),
                  "resize_bilinear: source");
  if (!dimensions_ok(width, height))
    throw ImageError(bad_size_message("resize_bilinear: target", width, height));
  const std::uint32_t c = image.channels;
  Image8 out;
  out.width = width;
  out.height = height;
  out.channels = c;
  out.pixels.resize(std::size_t{width} * height * c);

  // Source coordinate of a target pixel centre, clamped to the source's pixel centres.
  auto taps = [](std::uint32_t dst, std::uint32_t src, std::vector<std::uint32_t>& i0,
                 std::vector<std::uint32_t>& i1, std::vector<float>& t) {
    i0.resize(dst);
    i1.resize(dst);
    t.resize(dst);
    const double scale = static_cast<double>(src) / dst;
    for (std::uint32_t i = 0; i < dst; ++i) {
      const double s = std::clamp((i + 0.5) * scale - 0.5, 0.0, static_cast<double>(src - 1));
      i0[i] = static_cast<std::uint32_t>(s);
      i1[i] = std::min(i0[i] + 1, src - 1);
      t[i] = static_cast<float>(s - i0[i]);
    }
  };
  std::vector<std::uint32_t> x0, x1, y0, y1;
  std::vector<float> tx, ty;
  taps(width, image.width, x0, x1, tx);
  taps(height, image.height, y0, y1, ty);

  const std::size_t src_row = std::size_t{image.width} * c;
  for (std::uint32_t y = 0; y < height; ++y) {
    const std::uint8_t* r0 = image.pixels.data() + src_row * y0[y];
    const std::uint8_t* r1 = image.pixels.data() + src_row * y1[y];
    std::uint8_t* dst = out.pixels.data() + std::size_t{width} * c * y;
    for (std::uint32_t x = 0; x < width; ++x) {
      const std::size_t a = std::size_t{x0[x]} * c, b = std::size_t{x1[x]} * c;
      for (std::uint32_t k = 0; k < c; ++k) {
        const float top = r0[a + k] + (r0[b + k] - r0[a + k]) * tx[x];
        const float bottom = r1[a + k] + (r1[b + k] - r1[a + k]) * tx[x];
        const float v = top + (bottom - top) * ty[y];
        dst[std::size_t{x} * c + k] = static_cast<std::uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
      }
    }
  }
  return out;
}

}  // namespace fusion::ingest
