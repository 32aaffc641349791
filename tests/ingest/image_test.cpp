// Image codecs: bit-exact 16-bit depth PNGs, colour PNG/JPEG of every type to RGB8, and broken
// input (corrupt, truncated, empty, missing, oversized) that must throw naming the file.

#include <gtest/gtest.h>

#include <cstddef>
#include <cstdio>

#include <jpeglib.h>
#include <png.h>

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csetjmp>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <unistd.h>

#include "server/ingest/image.hpp"
#include "tests/ingest/test_jpeg.hpp"

namespace fusion::ingest {
namespace {

namespace fs = std::filesystem;

// A fresh folder per test, removed afterwards.
class ImageTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("fusion_image_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
};

void write_bytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// PNGs of types encode_png does not write (RGBA, palette, 16-bit RGB, 1-bit, interlaced, huge),
// straight through libpng. `raw` holds packed rows as PNG stores them (16-bit big-endian).
struct PngSpec {
  PngSpec(std::uint32_t w, std::uint32_t h, int depth, int type, bool adam7 = false)
      : width(w), height(h), bit_depth(depth), color_type(type), interlaced(adam7) {}
  std::uint32_t width, height;
  int bit_depth, color_type;
  bool interlaced;
  std::vector<png_color> palette;
  std::vector<png_byte> trns;
};

void append_png(png_structp png, png_bytep data, png_size_t n) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<char*>(data), n);
}

// libpng longjmps here on error, so only trivially destructible locals.
bool libpng_write_protected(png_structp png, png_infop info, const PngSpec* spec, std::string* out,
                            png_bytepp rows) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_write_fn(png, out, append_png, nullptr);
  png_set_IHDR(png, info, spec->width, spec->height, spec->bit_depth, spec->color_type,
               spec->interlaced ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  if (!spec->palette.empty())
    png_set_PLTE(png, info, spec->palette.data(), static_cast<int>(spec->palette.size()));
  if (!spec->trns.empty())
    png_set_tRNS(png, info, spec->trns.data(), static_cast<int>(spec->trns.size()), nullptr);
  png_write_info(png, info);
  png_write_image(png, rows);
  png_write_end(png, nullptr);
  return true;
}

std::string libpng_encode(const PngSpec& spec, std::vector<std::uint8_t> raw) {
  std::string out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  const std::size_t row_bytes = raw.size() / spec.height;
  std::vector<png_bytep> rows(spec.height);
  for (std::uint32_t y = 0; y < spec.height; ++y) rows[y] = raw.data() + row_bytes * y;
  const bool ok = libpng_write_protected(png, info, &spec, &out, rows.data());
  png_destroy_write_struct(&png, &info);
  EXPECT_TRUE(ok) << "libpng failed writing a test image";
  return out;
}

Image8 random_image(std::uint32_t w, std::uint32_t h, std::uint32_t channels, unsigned seed) {
  std::mt19937 rng(seed);
  Image8 image{w, h, channels, std::vector<std::uint8_t>(std::size_t{w} * h * channels)};
  for (auto& p : image.pixels) p = static_cast<std::uint8_t>(rng());
  return image;
}

// A smooth RGB gradient, which JPEG keeps close.
Image8 gradient(std::uint32_t w, std::uint32_t h) {
  Image8 image{w, h, 3, {}};
  for (std::uint32_t y = 0; y < h; ++y)
    for (std::uint32_t x = 0; x < w; ++x) {
      image.pixels.push_back(static_cast<std::uint8_t>(40 + 150 * x / w));
      image.pixels.push_back(static_cast<std::uint8_t>(60 + 120 * y / h));
      image.pixels.push_back(static_cast<std::uint8_t>(100 + 50 * (x + y) / (w + h)));
    }
  return image;
}

// CRC-32 (PNG's), to forge chunks the encoders refuse to write.
std::uint32_t crc32(const unsigned char* data, std::size_t n) {
  std::uint32_t c = 0xffffffffu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= data[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return c ^ 0xffffffffu;
}

// Expects `f` to throw ImageError whose message contains every one of `parts`, and prints
// nothing to stderr.
template <typename F>
void expect_image_error(F&& f, const std::vector<std::string>& parts) {
  ::testing::internal::CaptureStderr();
  try {
    f();
    ::testing::internal::GetCapturedStderr();
    ADD_FAILURE() << "no ImageError thrown (expected one mentioning " << parts.front() << ")";
    return;
  } catch (const ImageError& e) {
    const std::string printed = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(printed, "") << "a decoder printed to stderr";
    for (const auto& part : parts)
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos)
          << "message \"" << e.what() << "\" lacks \"" << part << "\"";
  }
}

TEST_F(ImageTest, Png16RoundTripIsBitExact) {
  Image16 depth{37, 23, {}};
  std::mt19937 rng(7);
  for (std::uint32_t i = 0; i < depth.width * depth.height; ++i)
    depth.pixels.push_back(static_cast<std::uint16_t>(rng()));
  depth.pixels[0] = 0;
  depth.pixels[1] = 1;
  depth.pixels[2] = 0x00ff;
  depth.pixels[3] = 0xff00;
  depth.pixels[4] = 65535;

  const Image16 from_bytes = read_png16(encode_png16(depth), "depth.png");
  EXPECT_EQ(from_bytes.width, 37u);
  EXPECT_EQ(from_bytes.height, 23u);
  EXPECT_EQ(from_bytes.pixels, depth.pixels);

  write_png16(dir_ / "d.png", depth);
  EXPECT_EQ(read_png16(dir_ / "d.png").pixels, depth.pixels);
  // No temporaries left beside the written file.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 1);
}

TEST_F(ImageTest, RgbPngRoundTripIsExact) {
  const Image8 rgb = random_image(31, 17, 3, 1);
  const Image8 back = read_color(encode_png(rgb), "rgb.png");
  EXPECT_EQ(back.width, 31u);
  EXPECT_EQ(back.height, 17u);
  EXPECT_EQ(back.channels, 3u);
  EXPECT_EQ(back.pixels, rgb.pixels);
  write_png(dir_ / "rgb.png", rgb);
  EXPECT_EQ(read_color(dir_ / "rgb.png").pixels, rgb.pixels);
}

TEST_F(ImageTest, GreyPngBecomesRgb) {
  const Image8 grey = random_image(9, 5, 1, 2);
  const Image8 rgb = read_color(encode_png(grey), "grey.png");
  ASSERT_EQ(rgb.channels, 3u);
  ASSERT_EQ(rgb.pixels.size(), grey.pixels.size() * 3);
  for (std::size_t i = 0; i < grey.pixels.size(); ++i)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(rgb.pixels[i * 3 + c], grey.pixels[i]);
}

TEST_F(ImageTest, RgbaAndGreyAlphaPngsDropAlpha) {
  const Image8 rgba = random_image(6, 4, 4, 3);
  PngSpec spec{6, 4, 8, PNG_COLOR_TYPE_RGB_ALPHA};
  const Image8 rgb = read_color(libpng_encode(spec, rgba.pixels), "rgba.png");
  ASSERT_EQ(rgb.pixels.size(), 6u * 4 * 3);
  for (std::size_t i = 0; i < 24; ++i)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(rgb.pixels[i * 3 + c], rgba.pixels[i * 4 + c]);

  const Image8 ga = random_image(6, 4, 2, 4);
  spec.color_type = PNG_COLOR_TYPE_GRAY_ALPHA;
  const Image8 from_ga = read_color(libpng_encode(spec, ga.pixels), "ga.png");
  ASSERT_EQ(from_ga.pixels.size(), 6u * 4 * 3);
  for (std::size_t i = 0; i < 24; ++i)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(from_ga.pixels[i * 3 + c], ga.pixels[i * 2]);
}

TEST_F(ImageTest, PalettePngExpandsToRgb) {
  PngSpec spec{5, 3, 8, PNG_COLOR_TYPE_PALETTE};
  spec.palette = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}, {10, 20, 30}};
  spec.trns = {255, 128, 0, 255};  // transparency must not leak a fourth channel
  std::vector<std::uint8_t> indices;
  for (int i = 0; i < 15; ++i) indices.push_back(static_cast<std::uint8_t>(i % 4));
  const Image8 rgb = read_color(libpng_encode(spec, indices), "palette.png");
  ASSERT_EQ(rgb.channels, 3u);
  ASSERT_EQ(rgb.pixels.size(), 15u * 3);
  for (int i = 0; i < 15; ++i) {
    const png_color& c = spec.palette[i % 4];
    EXPECT_EQ(rgb.pixels[i * 3 + 0], c.red);
    EXPECT_EQ(rgb.pixels[i * 3 + 1], c.green);
    EXPECT_EQ(rgb.pixels[i * 3 + 2], c.blue);
  }
}

TEST_F(ImageTest, SixteenBitOneBitAndInterlacedPngsConvert) {
  // 16-bit RGB scales to 8 bits.
  PngSpec spec{3, 2, 16, PNG_COLOR_TYPE_RGB};
  const std::vector<std::uint16_t> values = {0,   257, 65535, 1000, 30000, 65280, 12345, 54321, 128,
                                             255, 256, 40000, 1,    2,     3,     4,     5,     6};
  std::vector<std::uint8_t> raw;
  for (std::uint16_t v : values) {
    raw.push_back(static_cast<std::uint8_t>(v >> 8));
    raw.push_back(static_cast<std::uint8_t>(v & 0xff));
  }
  const Image8 rgb = read_color(libpng_encode(spec, raw), "rgb16.png");
  ASSERT_EQ(rgb.pixels.size(), values.size());
  for (std::size_t i = 0; i < values.size(); ++i)
    EXPECT_NEAR(rgb.pixels[i], values[i] * 255.0 / 65535.0, 0.51) << i;

  // 1-bit grey becomes 0 / 255.
  PngSpec bits{10, 1, 1, PNG_COLOR_TYPE_GRAY};
  const Image8 bw = read_color(libpng_encode(bits, {0b10110000, 0b01000000}), "bits.png");
  const int expected[10] = {1, 0, 1, 1, 0, 0, 0, 0, 0, 1};
  ASSERT_EQ(bw.pixels.size(), 30u);
  for (int i = 0; i < 10; ++i) EXPECT_EQ(bw.pixels[i * 3 + 1], expected[i] ? 255 : 0) << i;

  // Adam7 interlacing decodes to the same pixels.
  const Image8 source = random_image(13, 11, 3, 5);
  PngSpec interlaced{13, 11, 8, PNG_COLOR_TYPE_RGB, true};
  EXPECT_EQ(read_color(libpng_encode(interlaced, source.pixels), "adam7.png").pixels,
            source.pixels);
  Image16 depth{13, 11, std::vector<std::uint16_t>(13 * 11)};
  std::vector<std::uint8_t> depth_raw;
  for (std::size_t i = 0; i < depth.pixels.size(); ++i) {
    depth.pixels[i] = static_cast<std::uint16_t>(i * 467 + 3);
    depth_raw.push_back(static_cast<std::uint8_t>(depth.pixels[i] >> 8));
    depth_raw.push_back(static_cast<std::uint8_t>(depth.pixels[i] & 0xff));
  }
  PngSpec interlaced16{13, 11, 16, PNG_COLOR_TYPE_GRAY, true};
  EXPECT_EQ(read_png16(libpng_encode(interlaced16, depth_raw), "adam7_16.png").pixels,
            depth.pixels);
}

TEST_F(ImageTest, JpegDecodesApproximately) {
  const Image8 source = gradient(64, 48);
  const std::string jpeg = test::libjpeg_encode(64, 48, 3, source.pixels, 95);
  write_bytes(dir_ / "c.jpg", jpeg);
  for (const Image8& rgb : {read_color(jpeg, "c.jpg"), read_color(dir_ / "c.jpg")}) {
    ASSERT_EQ(rgb.width, 64u);
    ASSERT_EQ(rgb.height, 48u);
    ASSERT_EQ(rgb.channels, 3u);
    ASSERT_EQ(rgb.pixels.size(), source.pixels.size());
    double sum = 0;
    int worst = 0;
    for (std::size_t i = 0; i < source.pixels.size(); ++i) {
      const int d = std::abs(int{rgb.pixels[i]} - int{source.pixels[i]});
      sum += d;
      worst = std::max(worst, d);
    }
    EXPECT_LT(sum / source.pixels.size(), 2.0);
    EXPECT_LE(worst, 16);
  }

  // Grey JPEG: three equal channels.
  const Image8 grey = random_image(16, 8, 1, 9);
  const Image8 from_grey = read_color(test::libjpeg_encode(16, 8, 1, grey.pixels, 90), "g.jpg");
  ASSERT_EQ(from_grey.pixels.size(), 16u * 8 * 3);
  for (std::size_t i = 0; i < 16 * 8; ++i) {
    EXPECT_EQ(from_grey.pixels[i * 3], from_grey.pixels[i * 3 + 1]);
    EXPECT_EQ(from_grey.pixels[i * 3], from_grey.pixels[i * 3 + 2]);
  }
}

TEST_F(ImageTest, Png16RefusesOtherFormats) {
  const Image8 grey = random_image(4, 4, 1, 1);
  write_png(dir_ / "grey8.png", grey);
  expect_image_error([&] { read_png16(dir_ / "grey8.png"); },
                     {"grey8.png", "16-bit greyscale", "8-bit greyscale"});

  PngSpec spec{2, 2, 16, PNG_COLOR_TYPE_RGB};
  expect_image_error(
      [&] { read_png16(libpng_encode(spec, std::vector<std::uint8_t>(24, 7)), "rgb16.png"); },
      {"rgb16.png", "16-bit RGB"});
  expect_image_error([&] { read_png16(encode_png(random_image(2, 2, 3, 1)), "rgb8.png"); },
                     {"rgb8.png", "8-bit RGB"});
  const Image8 c = gradient(8, 8);
  expect_image_error([&] { read_png16(test::libjpeg_encode(8, 8, 3, c.pixels, 90), "depth.jpg"); },
                     {"depth.jpg", "JPEG"});
}

TEST_F(ImageTest, MissingEmptyAndForeignFilesThrow) {
  expect_image_error([&] { read_color(dir_ / "nope.png"); }, {"nope.png", "no such file"});
  expect_image_error([&] { read_png16(dir_ / "nope.png"); }, {"nope.png", "no such file"});
  expect_image_error([&] { read_color(dir_); }, {dir_.string(), "directory"});
  write_bytes(dir_ / "empty.png", "");
  expect_image_error([&] { read_color(dir_ / "empty.png"); }, {"empty.png", "empty"});
  expect_image_error([&] { read_png16(dir_ / "empty.png"); }, {"empty.png", "empty"});
  write_bytes(dir_ / "text.png", "timestamp filename\n");
  expect_image_error([&] { read_color(dir_ / "text.png"); }, {"text.png", "not a PNG or JPEG"});
  expect_image_error([&] { read_png16(std::string("\x89PN", 3), "short.png"); },
                     {"short.png", "truncated"});
}

TEST_F(ImageTest, TruncatedPngThrowsAtEveryLength) {
  Image16 depth{24, 16, std::vector<std::uint16_t>(24 * 16)};
  for (std::size_t i = 0; i < depth.pixels.size(); ++i)
    depth.pixels[i] = static_cast<std::uint16_t>(i * 131);
  const std::string png16 = encode_png16(depth);
  const std::string png8 = encode_png(random_image(24, 16, 3, 3));
  for (std::size_t n = 1; n < png16.size(); ++n)
    expect_image_error([&] { read_png16(std::string_view(png16).substr(0, n), "cut16.png"); },
                       {"cut16.png"});
  for (std::size_t n = 1; n < png8.size(); ++n)
    expect_image_error([&] { read_color(std::string_view(png8).substr(0, n), "cut.png"); },
                       {"cut.png"});
  write_bytes(dir_ / "half.png", png16.substr(0, png16.size() / 2));
  expect_image_error([&] { read_png16(dir_ / "half.png"); }, {"half.png", "truncated"});
}

TEST_F(ImageTest, CorruptPngThrows) {
  const std::string png = encode_png(random_image(16, 16, 3, 4));
  // A flipped byte in every position past the signature: CRC or zlib must catch it (or, in
  // ancillary bytes, decode still succeeds) but never crash or print.
  for (std::size_t i = 8; i < png.size(); ++i) {
    std::string bad = png;
    bad[i] = static_cast<char>(bad[i] ^ 0x5a);
    ::testing::internal::CaptureStderr();
    try {
      read_color(bad, "flip.png");
    } catch (const ImageError& e) {
      EXPECT_NE(std::string(e.what()).find("flip.png"), std::string::npos);
    }
    EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  }
  // Flipping image data (inside IDAT) is always detected by its CRC.
  std::string bad = png;
  const std::size_t idat = bad.find("IDAT");
  ASSERT_NE(idat, std::string::npos);
  bad[idat + 8] = static_cast<char>(bad[idat + 8] ^ 0xff);
  expect_image_error([&] { read_color(bad, "idat.png"); }, {"idat.png", "corrupt"});
  // Garbage after a valid signature.
  expect_image_error([&] { read_color(png.substr(0, 8) + std::string(100, 'x'), "junk.png"); },
                     {"junk.png"});
}

TEST_F(ImageTest, CorruptAndTruncatedJpegThrows) {
  const Image8 source = gradient(32, 24);
  const std::string jpeg = test::libjpeg_encode(32, 24, 3, source.pixels, 90);
  for (std::size_t n = 1; n < jpeg.size(); ++n)
    expect_image_error([&] { read_color(std::string_view(jpeg).substr(0, n), "cut.jpg"); },
                       {"cut.jpg"});
  // SOI followed by garbage.
  expect_image_error([&] { read_color(jpeg.substr(0, 3) + std::string(64, '\x11'), "junk.jpg"); },
                     {"junk.jpg", "JPEG"});
  // Zero height in the frame header.
  std::string zero = jpeg;
  const std::size_t sof = zero.find("\xff\xc0");
  ASSERT_NE(sof, std::string::npos);
  zero[sof + 5] = 0;
  zero[sof + 6] = 0;
  expect_image_error([&] { read_color(zero, "zero.jpg"); }, {"zero.jpg"});
}

TEST_F(ImageTest, OversizedAndZeroSizedImagesAreRefused) {
  PngSpec wide{16385, 1, 8, PNG_COLOR_TYPE_GRAY};
  expect_image_error(
      [&] { read_color(libpng_encode(wide, std::vector<std::uint8_t>(16385)), "wide.png"); },
      {"wide.png", "16385x1", "16384"});
  PngSpec tall{1, 20000, 16, PNG_COLOR_TYPE_GRAY};
  expect_image_error(
      [&] { read_png16(libpng_encode(tall, std::vector<std::uint8_t>(40000)), "tall.png"); },
      {"tall.png", "1x20000"});
  const std::vector<std::uint8_t> row(16400 * 3, 128);
  expect_image_error([&] { read_color(test::libjpeg_encode(16400, 1, 3, row, 50), "wide.jpg"); },
                     {"wide.jpg", "16400x1"});

  // A PNG whose IHDR (with a valid CRC) says width 0.
  std::string png = encode_png(random_image(2, 2, 1, 1));
  for (int i = 16; i < 20; ++i) png[i] = 0;
  const std::uint32_t crc = crc32(reinterpret_cast<const unsigned char*>(png.data()) + 12, 17);
  for (int i = 0; i < 4; ++i) png[29 + i] = static_cast<char>(crc >> (24 - 8 * i));
  expect_image_error([&] { read_color(png, "zero.png"); }, {"zero.png"});

  EXPECT_THROW(encode_png(Image8{16385, 1, 1, std::vector<std::uint8_t>(16385)}), ImageError);
  EXPECT_THROW(encode_png(Image8{0, 0, 1, {}}), ImageError);
}

// A PNG whose IHDR (CRC fixed up) declares w x h; the pixel data stays that of the original.
std::string with_declared_size(std::string png, std::uint32_t w, std::uint32_t h) {
  for (int i = 0; i < 4; ++i) {
    png[16 + i] = static_cast<char>(w >> (24 - 8 * i));
    png[20 + i] = static_cast<char>(h >> (24 - 8 * i));
  }
  const std::uint32_t crc = crc32(reinterpret_cast<const unsigned char*>(png.data()) + 12, 17);
  for (int i = 0; i < 4; ++i) png[29 + i] = static_cast<char>(crc >> (24 - 8 * i));
  return png;
}

long max_rss_kib() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

TEST_F(ImageTest, DecompressionBombIsRefusedFromItsHeader) {
  // 1x1 pixels declaring 16384x16384: 512 MB of depth or 805 MB of RGB if decoded.
  const std::string bomb =
      with_declared_size(encode_png16(Image16{1, 1, {7}}), kMaxImageDimension, kMaxImageDimension);
  ASSERT_LT(bomb.size(), 100u);
  const long rss_before = max_rss_kib();
  const auto t0 = std::chrono::steady_clock::now();
  expect_image_error([&] { read_png16(bomb, "bomb.png"); },
                     {"bomb.png", "16384x16384", "at most 67108864 pixels"});
  expect_image_error([&] { read_color(bomb, "bomb.png"); }, {"bomb.png", "16384x16384"});
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 0.5);
  EXPECT_LT(max_rss_kib() - rss_before, 64 * 1024) << "KiB of peak memory grown";
  EXPECT_EQ(read_image_size(bomb, "bomb.png"), (ImageSize{16384, 16384}));
}

TEST_F(ImageTest, ExpectedSizeIsCheckedBeforeDecoding) {
  const Image8 rgb = random_image(64, 48, 3, 9);
  std::string png = encode_png(rgb);
  EXPECT_EQ(read_image_size(png, "a.png"), (ImageSize{64, 48}));
  EXPECT_EQ(read_color(png, "a.png", ImageSize{64, 48}).pixels, rgb.pixels);
  // The image data is broken: a decode would say so; a size check first says the size.
  const std::size_t idat = png.find("IDAT");
  ASSERT_NE(idat, std::string::npos);
  png[idat + 8] = static_cast<char>(png[idat + 8] ^ 0xff);
  expect_image_error([&] { read_color(png, "a.png"); }, {"a.png", "corrupt"});
  try {
    read_color(png, "a.png", ImageSize{32, 24});
    ADD_FAILURE() << "a 64x48 image passed for 32x24";
  } catch (const ImageSizeError& e) {
    EXPECT_STREQ(e.what(), "a.png: image is 64x48, expected 32x24");
  }
  Image16 depth{64, 48, std::vector<std::uint16_t>(64 * 48, 1000)};
  std::string cut16 = encode_png16(depth);
  cut16.resize(cut16.size() / 2);
  EXPECT_THROW(read_png16(cut16, "d.png", ImageSize{640, 480}), ImageSizeError);
  write_bytes(dir_ / "d.png", cut16);
  EXPECT_THROW(read_png16(dir_ / "d.png", ImageSize{640, 480}), ImageSizeError);
  // JPEG: the frame header gives the size; a file cut after it is still refused for its size.
  const std::string jpeg = test::libjpeg_encode(64, 48, 3, gradient(64, 48).pixels, 90);
  EXPECT_EQ(read_image_size(jpeg, "c.jpg"), (ImageSize{64, 48}));
  EXPECT_EQ(read_color(jpeg, "c.jpg", ImageSize{64, 48}).width, 64u);
  const std::string cut_jpeg = jpeg.substr(0, jpeg.find("\xff\xda") + 20);
  expect_image_error([&] { read_color(cut_jpeg, "c.jpg", ImageSize{64, 48}); }, {"c.jpg", "JPEG"});
  EXPECT_THROW(read_color(cut_jpeg, "c.jpg", ImageSize{640, 480}), ImageSizeError);
}

TEST_F(ImageTest, BytesAfterIendAreRefused) {
  const std::string png = encode_png(random_image(8, 8, 3, 2));
  EXPECT_EQ(read_color(png, "ok.png").width, 8u);
  expect_image_error([&] { read_color(png + "JUNK", "tail.png"); },
                     {"tail.png", "4 bytes after the PNG's end (IEND)"});
  const std::string png16 = encode_png16(Image16{4, 4, std::vector<std::uint16_t>(16, 9)});
  expect_image_error([&] { read_png16(png16 + png16, "twice.png"); },
                     {"twice.png", std::to_string(png16.size()) + " bytes after"});
}

TEST_F(ImageTest, ConcurrentDecodesAreBounded) {
  const std::string png = encode_png(random_image(160, 120, 3, 5));
  const unsigned limit = max_parallel_decodes();
  EXPECT_GE(limit, 2u);
  std::vector<std::thread> threads;
  std::atomic<int> decoded{0};
  for (unsigned t = 0; t < 4 * limit; ++t)
    threads.emplace_back([&] {
      for (int i = 0; i < 4; ++i) decoded += read_color(png, "p.png").width == 160;
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(decoded, static_cast<int>(16 * limit));
  EXPECT_GE(peak_parallel_decodes(), 1u);
  EXPECT_LE(peak_parallel_decodes(), limit);
}

TEST_F(ImageTest, EncodeRejectsMalformedImages) {
  expect_image_error(
      [] {
        encode_png(Image8{2, 2, 2, std::vector<std::uint8_t>(8)});
      },
      {"2 channels"});
  expect_image_error(
      [] {
        encode_png(Image8{2, 2, 3, std::vector<std::uint8_t>(11)});
      },
      {"11", "12"});
  expect_image_error([] { encode_png16(Image16{3, 3, std::vector<std::uint16_t>(8)}); }, {"9"});
  const fs::path nowhere = dir_ / "no" / "such" / "dir" / "x.png";
  expect_image_error([&] { write_png(nowhere, random_image(2, 2, 3, 1)); }, {nowhere.string()});
  expect_image_error([&] { write_png(dir_ / "bad.png", Image8{2, 2, 2, {}}); }, {"bad.png"});
}

TEST_F(ImageTest, ResizeBilinear) {
  // 2x1 -> 4x1: pixel centres aligned, edges clamped.
  const Image8 two{2, 1, 1, {0, 100}};
  EXPECT_EQ(resize_bilinear(two, 4, 1).pixels, (std::vector<std::uint8_t>{0, 25, 75, 100}));
  // Same size is the identity; a constant stays constant at any size.
  const Image8 rgb = random_image(7, 5, 3, 6);
  EXPECT_EQ(resize_bilinear(rgb, 7, 5).pixels, rgb.pixels);
  const Image8 flat{3, 2, 3, std::vector<std::uint8_t>(18, 77)};
  for (auto [w, h] : {std::pair{1u, 1u}, {640u, 480u}, {2u, 9u}}) {
    const Image8 r = resize_bilinear(flat, w, h);
    EXPECT_EQ(r.width, w);
    EXPECT_EQ(r.height, h);
    EXPECT_EQ(r.channels, 3u);
    EXPECT_EQ(r.pixels, std::vector<std::uint8_t>(std::size_t{w} * h * 3, 77));
  }
  // Halving averages 2x2 blocks.
  const Image8 block{2, 2, 1, {0, 100, 100, 200}};
  EXPECT_EQ(resize_bilinear(block, 1, 1).pixels, (std::vector<std::uint8_t>{100}));
  EXPECT_THROW(resize_bilinear(Image8{2, 2, 3, {}}, 4, 4), ImageError);
  EXPECT_THROW(resize_bilinear(flat, 0, 4), ImageError);
}

}  // namespace
}  // namespace fusion::ingest
