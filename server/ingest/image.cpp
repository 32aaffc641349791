// Decoding PNG (libpng) and JPEG (libjpeg-turbo) with their headers checked first; the
// encoders are in image_encode.cpp.

#include "server/ingest/image.hpp"

// jpeglib.h needs size_t and FILE declared before it, and jerror.h comes after it.
#include <cstddef>
#include <cstdio>

#include <jpeglib.h>

#include <jerror.h>
#include <png.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cerrno>
#include <csetjmp>
#include <cstring>
#include <fstream>
#include <optional>
#include <semaphore>
#include <system_error>
#include <thread>

#include "server/ingest/image_detail.hpp"

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;
using namespace detail;  // the helpers shared with image_encode.cpp

constexpr unsigned char kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
constexpr unsigned char kJpegSignature[3] = {0xff, 0xd8, 0xff};
// Progressive JPEGs with absurd scan counts take unbounded time; libjpeg-turbo's own limit.
constexpr int kMaxJpegScans = 500;
// Cap on libjpeg's internal buffers (progressive coefficient arrays).
constexpr long kMaxJpegMemory = 1L << 30;

enum class Kind { kPng, kJpeg };

bool starts_with(std::string_view bytes, const unsigned char* sig, std::size_t n) {
  return bytes.size() >= n && std::memcmp(bytes.data(), sig, n) == 0;
}

// A prefix of `sig` shorter than it: a file cut off inside its signature.
bool is_signature_prefix(std::string_view bytes, const unsigned char* sig, std::size_t n) {
  return !bytes.empty() && bytes.size() < n && std::memcmp(bytes.data(), sig, bytes.size()) == 0;
}

Kind sniff(std::string_view bytes, const std::string& name) {
  if (bytes.empty()) throw ImageError(name + ": empty file, not an image");
  if (starts_with(bytes, kPngSignature, sizeof kPngSignature)) return Kind::kPng;
  if (starts_with(bytes, kJpegSignature, sizeof kJpegSignature)) return Kind::kJpeg;
  if (is_signature_prefix(bytes, kPngSignature, sizeof kPngSignature))
    throw ImageError(name + ": truncated PNG (" + std::to_string(bytes.size()) + " bytes)");
  if (is_signature_prefix(bytes, kJpegSignature, sizeof kJpegSignature))
    throw ImageError(name + ": truncated JPEG (" + std::to_string(bytes.size()) + " bytes)");
  throw ImageError(name + ": not a PNG or JPEG image");
}

std::string read_file(const fs::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (!fs::exists(status)) {
    if (status.type() == fs::file_type::not_found || !ec) throw ImageError(name + ": no such file");
    throw ImageError(name + ": " + ec.message());
  }
  if (fs::is_directory(status)) throw ImageError(name + ": is a directory, not an image");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ImageError(name + ": cannot open: " + std::strerror(errno));
  std::string data;
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0, std::ios::beg);
  if (size > 0) {
    data.resize(static_cast<std::size_t>(size));
    in.read(data.data(), size);
  }
  if (!in) throw ImageError(name + ": read error");
  return data;
}

// The checks every decode makes on the header's size before it decodes anything.
void check_declared_size(const std::string& name, ImageSize size,
                         const std::optional<ImageSize>& expected) {
  if (!dimensions_ok(size.width, size.height))
    throw ImageError(bad_size_message(name, size.width, size.height));
  if (expected && size != *expected)
    throw ImageSizeError(name + ": image is " + size_text(size.width, size.height) + ", expected " +
                         size_text(expected->width, expected->height));
}

// The size in a PNG's IHDR, which the format puts first: signature, then the chunk's length
// (13), type, width and height, big-endian. libpng checks the chunk's CRC when it decodes.
ImageSize png_header_size(std::string_view bytes, const std::string& name) {
  constexpr std::size_t kIhdrEnd = 8 + 8 + 13 + 4;
  if (bytes.size() < kIhdrEnd)
    throw ImageError(name + ": truncated PNG (" + std::to_string(bytes.size()) + " bytes)");
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  auto be32 = [&](std::size_t at) {
    return std::uint32_t{b[at]} << 24 | std::uint32_t{b[at + 1]} << 16 |
           std::uint32_t{b[at + 2]} << 8 | std::uint32_t{b[at + 3]};
  };
  if (be32(8) != 13 || std::memcmp(b + 12, "IHDR", 4) != 0)
    throw ImageError(name + ": corrupt PNG: the first chunk is not a 13-byte IHDR");
  return {be32(16), be32(20)};
}

// A decode slot, held for the whole of one decode: at most max_parallel_decodes() frames' worth
// of pixels and library buffers are being built at any time.
class DecodeSlot {
 public:
  DecodeSlot() {
    slots().acquire();
    const unsigned now = ++active_;
    unsigned peak = peak_.load();
    while (now > peak && !peak_.compare_exchange_weak(peak, now)) {
    }
  }
  ~DecodeSlot() {
    --active_;
    slots().release();
  }
  DecodeSlot(const DecodeSlot&) = delete;
  DecodeSlot& operator=(const DecodeSlot&) = delete;

  static unsigned limit() {
    static const unsigned n = std::max(2u, std::thread::hardware_concurrency());
    return n;
  }
  static unsigned peak() { return peak_.load(); }

 private:
  static std::counting_semaphore<>& slots() {
    static std::counting_semaphore<> s(static_cast<std::ptrdiff_t>(limit()));
    return s;
  }
  static inline std::atomic<unsigned> active_{0};
  static inline std::atomic<unsigned> peak_{0};
};

// ---------------------------------------------------------------------------------------------
// libpng. Errors longjmp back to the setjmp in a *_protected function (see on_png_error); the
// C++ objects (contexts, vectors) live in the callers.

struct PngInput {
  const unsigned char* data = nullptr;
  std::size_t size = 0;
  std::size_t pos = 0;
};

void on_png_read(png_structp png, png_bytep out, png_size_t n) {
  auto* in = static_cast<PngInput*>(png_get_io_ptr(png));
  if (in->size - in->pos < n) png_error(png, "unexpected end of data (file truncated)");
  std::memcpy(out, in->data + in->pos, n);
  in->pos += n;
}

// Owns a libpng read struct for one decode.
struct PngReadContext {
  png_structp png = nullptr;
  png_infop info = nullptr;
  PngMessage message;
  PngInput input;
  png_uint_32 width = 0, height = 0;
  int bit_depth = 0, color_type = 0;

  ~PngReadContext() {
    if (png) png_destroy_read_struct(&png, &info, nullptr);
  }
};

enum class Step { kOk, kLibraryError, kBadSize, kBadType, kTrailingBytes };

// Decodes the PNG in c->input to depth16 ? 16-bit grey : RGB8 into out16 / out8.
Step decode_png_protected(PngReadContext* c, bool depth16, std::vector<std::uint8_t>* out8,
                          std::vector<std::uint16_t>* out16, std::vector<png_bytep>* rows) {
  if (setjmp(png_jmpbuf(c->png))) return Step::kLibraryError;
  png_set_read_fn(c->png, &c->input, on_png_read);
  png_set_user_limits(c->png, kMaxImageDimension, kMaxImageDimension);
  png_read_info(c->png, c->info);
  png_get_IHDR(c->png, c->info, &c->width, &c->height, &c->bit_depth, &c->color_type, nullptr,
               nullptr, nullptr);
  if (!dimensions_ok(c->width, c->height)) return Step::kBadSize;
  std::size_t row_bytes = 0;
  if (depth16) {
    if (c->bit_depth != 16 || c->color_type != PNG_COLOR_TYPE_GRAY) return Step::kBadType;
    if constexpr (std::endian::native == std::endian::little) png_set_swap(c->png);
    row_bytes = std::size_t{c->width} * 2;
  } else {
    if (c->color_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(c->png);
    if (c->color_type == PNG_COLOR_TYPE_GRAY && c->bit_depth < 8)
      png_set_expand_gray_1_2_4_to_8(c->png);
    if (c->bit_depth == 16) png_set_scale_16(c->png);
    png_set_strip_alpha(c->png);  // also drops the alpha a palette's tRNS expands to
    if (!(c->color_type & PNG_COLOR_MASK_COLOR)) png_set_gray_to_rgb(c->png);
    row_bytes = std::size_t{c->width} * 3;
  }
  png_set_interlace_handling(c->png);
  png_read_update_info(c->png, c->info);
  if (png_get_rowbytes(c->png, c->info) != row_bytes)
    png_error(c->png, "unexpected row size after conversion");
  unsigned char* base = nullptr;
  if (depth16) {
    out16->resize(std::size_t{c->width} * c->height);
    base = reinterpret_cast<unsigned char*>(out16->data());
  } else {
    out8->resize(row_bytes * c->height);
    base = out8->data();
  }
  rows->resize(c->height);
  for (png_uint_32 y = 0; y < c->height; ++y) (*rows)[y] = base + row_bytes * y;
  png_read_image(c->png, rows->data());
  png_read_end(c->png, nullptr);
  // png_read_end stops after IEND's CRC: anything further is not part of this image.
  if (c->input.pos != c->input.size) return Step::kTrailingBytes;
  return Step::kOk;
}

std::string png_type_text(int bit_depth, int color_type) {
  const char* type = "unknown colour type";
  switch (color_type) {
    case PNG_COLOR_TYPE_GRAY:
      type = "greyscale";
      break;
    case PNG_COLOR_TYPE_GRAY_ALPHA:
      type = "greyscale+alpha";
      break;
    case PNG_COLOR_TYPE_PALETTE:
      type = "palette";
      break;
    case PNG_COLOR_TYPE_RGB:
      type = "RGB";
      break;
    case PNG_COLOR_TYPE_RGB_ALPHA:
      type = "RGBA";
      break;
  }
  return std::to_string(bit_depth) + "-bit " + type;
}

void decode_png(std::string_view bytes, const std::string& name, bool depth16,
                const std::optional<ImageSize>& expected, std::vector<std::uint8_t>* out8,
                std::vector<std::uint16_t>* out16, std::uint32_t* width, std::uint32_t* height) {
  check_declared_size(name, png_header_size(bytes, name), expected);
  DecodeSlot slot;
  PngReadContext c;
  c.input.data = reinterpret_cast<const unsigned char*>(bytes.data());
  c.input.size = bytes.size();
  c.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &c.message, on_png_error, on_png_warning);
  if (c.png) c.info = png_create_info_struct(c.png);
  if (!c.png || !c.info) throw ImageError(name + ": out of memory creating a PNG decoder");
  std::vector<png_bytep> rows;
  switch (decode_png_protected(&c, depth16, out8, out16, &rows)) {
    case Step::kOk:
      break;
    case Step::kLibraryError:
      throw ImageError(name + ": corrupt or truncated PNG: " + c.message.text);
    case Step::kBadSize:
      throw ImageError(bad_size_message(name, c.width, c.height));
    case Step::kBadType:
      throw ImageError(name + ": depth must be a 16-bit greyscale PNG, but this is a " +
                       png_type_text(c.bit_depth, c.color_type) + " PNG");
    case Step::kTrailingBytes:
      throw ImageError(name + ": " + std::to_string(c.input.size - c.input.pos) +
                       " bytes after the PNG's end (IEND); not a single PNG image");
  }
  *width = c.width;
  *height = c.height;
}

// ---------------------------------------------------------------------------------------------
// libjpeg. Same discipline: error_exit longjmps into decode_jpeg_protected.

struct JpegErrorManager {
  jpeg_error_mgr pub;  // first member: libjpeg hands back a pointer to it
  std::jmp_buf jump;
  char text[JMSG_LENGTH_MAX];
};

[[noreturn]] void on_jpeg_error(j_common_ptr cinfo) {
  auto* e = reinterpret_cast<JpegErrorManager*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, e->text);
  std::longjmp(e->jump, 1);
}

// Warnings that mean the image data is damaged are errors; the others (unknown markers or
// metadata) are ignored. Nothing is ever printed.
void on_jpeg_message(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace output
  switch (cinfo->err->msg_code) {
    case JWRN_ARITH_BAD_CODE:
    case JWRN_BOGUS_PROGRESSION:
    case JWRN_HIT_MARKER:
    case JWRN_HUFF_BAD_CODE:
    case JWRN_JPEG_EOF:
    case JWRN_MUST_RESYNC:
    case JWRN_NOT_SEQUENTIAL:
    case JWRN_TOO_MUCH_DATA:
      on_jpeg_error(cinfo);
    default:
      cinfo->err->num_warnings++;
  }
}

void on_jpeg_output(j_common_ptr) {}

void on_jpeg_progress(j_common_ptr cinfo) {
  if (!cinfo->is_decompressor) return;
  auto* d = reinterpret_cast<j_decompress_ptr>(cinfo);
  if (d->input_scan_number > kMaxJpegScans) {
    auto* e = reinterpret_cast<JpegErrorManager*>(cinfo->err);
    std::snprintf(e->text, sizeof e->text, "more than %d progressive scans", kMaxJpegScans);
    std::longjmp(e->jump, 1);
  }
}

// Owns a libjpeg decompressor for one decode; a zeroed struct is safe to destroy.
struct JpegReadContext {
  jpeg_decompress_struct cinfo{};
  JpegErrorManager err{};
  jpeg_progress_mgr progress{};

  ~JpegReadContext() { jpeg_destroy_decompress(&cinfo); }
};

// Reads the JPEG's headers up to its first scan: the size, nothing decoded yet.
Step read_jpeg_header_protected(JpegReadContext* c, const unsigned char* data, std::size_t size) {
  c->cinfo.err = jpeg_std_error(&c->err.pub);
  c->err.pub.error_exit = on_jpeg_error;
  c->err.pub.emit_message = on_jpeg_message;
  c->err.pub.output_message = on_jpeg_output;
  if (setjmp(c->err.jump)) return Step::kLibraryError;
  jpeg_create_decompress(&c->cinfo);
  c->progress.progress_monitor = on_jpeg_progress;
  c->cinfo.progress = &c->progress;
  c->cinfo.mem->max_memory_to_use = kMaxJpegMemory;
  jpeg_mem_src(&c->cinfo, data, static_cast<unsigned long>(size));
  jpeg_read_header(&c->cinfo, TRUE);
  return Step::kOk;
}

// Decodes the JPEG whose header read_jpeg_header_protected read, as RGB8.
Step decode_jpeg_protected(JpegReadContext* c, std::vector<std::uint8_t>* out) {
  if (setjmp(c->err.jump)) return Step::kLibraryError;
  if (c->cinfo.jpeg_color_space == JCS_CMYK || c->cinfo.jpeg_color_space == JCS_YCCK)
    return Step::kBadType;
  c->cinfo.out_color_space = JCS_RGB;
  jpeg_start_decompress(&c->cinfo);
  if (c->cinfo.output_components != 3 || c->cinfo.output_width != c->cinfo.image_width ||
      c->cinfo.output_height != c->cinfo.image_height) {
    std::snprintf(c->err.text, sizeof c->err.text, "unexpected output format");
    return Step::kLibraryError;
  }
  const std::size_t row_bytes = std::size_t{c->cinfo.output_width} * 3;
  out->resize(row_bytes * c->cinfo.output_height);
  while (c->cinfo.output_scanline < c->cinfo.output_height) {
    JSAMPROW row = out->data() + row_bytes * c->cinfo.output_scanline;
    if (jpeg_read_scanlines(&c->cinfo, &row, 1) != 1) {
      std::snprintf(c->err.text, sizeof c->err.text, "decoder returned no data");
      return Step::kLibraryError;
    }
  }
  jpeg_finish_decompress(&c->cinfo);
  return Step::kOk;
}

void throw_jpeg_error(const JpegReadContext& c, const std::string& name) {
  throw ImageError(name + ": corrupt or truncated JPEG: " + c.err.text);
}

ImageSize jpeg_header_size(JpegReadContext& c, std::string_view bytes, const std::string& name) {
  if (read_jpeg_header_protected(&c, reinterpret_cast<const unsigned char*>(bytes.data()),
                                 bytes.size()) != Step::kOk)
    throw_jpeg_error(c, name);
  return {c.cinfo.image_width, c.cinfo.image_height};
}

Image8 decode_jpeg(std::string_view bytes, const std::string& name,
                   const std::optional<ImageSize>& expected) {
  JpegReadContext c;
  check_declared_size(name, jpeg_header_size(c, bytes, name), expected);
  DecodeSlot slot;
  Image8 image;
  switch (decode_jpeg_protected(&c, &image.pixels)) {
    case Step::kOk:
      break;
    case Step::kBadType:
      throw ImageError(name + ": CMYK JPEGs are not supported; convert it to RGB");
    default:
      throw_jpeg_error(c, name);
  }
  image.width = c.cinfo.output_width;
  image.height = c.cinfo.output_height;
  image.channels = 3;
  return image;
}

}  // namespace

ImageSize read_image_size(std::string_view bytes, const std::string& name) {
  if (sniff(bytes, name) == Kind::kPng) return png_header_size(bytes, name);
  JpegReadContext c;
  return jpeg_header_size(c, bytes, name);
}

Image16 read_png16(std::string_view bytes, const std::string& name,
                   std::optional<ImageSize> expected) {
  if (sniff(bytes, name) == Kind::kJpeg)
    throw ImageError(name + ": is a JPEG; depth must be a 16-bit greyscale PNG");
  Image16 image;
  decode_png(bytes, name, true, expected, nullptr, &image.pixels, &image.width, &image.height);
  return image;
}

Image16 read_png16(const std::filesystem::path& path, std::optional<ImageSize> expected) {
  return read_png16(read_file(path), path.string(), expected);
}

Image8 read_color(std::string_view bytes, const std::string& name,
                  std::optional<ImageSize> expected) {
  if (sniff(bytes, name) == Kind::kJpeg) return decode_jpeg(bytes, name, expected);
  Image8 image;
  decode_png(bytes, name, false, expected, &image.pixels, nullptr, &image.width, &image.height);
  image.channels = 3;
  return image;
}

Image8 read_color(const std::filesystem::path& path, std::optional<ImageSize> expected) {
  return read_color(read_file(path), path.string(), expected);
}

unsigned max_parallel_decodes() {
  return DecodeSlot::limit();
}

unsigned peak_parallel_decodes() {
  return DecodeSlot::peak();
}

}  // namespace fusion::ingest
