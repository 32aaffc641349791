#include "tests/ingest/test_jpeg.hpp"

#include <gtest/gtest.h>

#include <csetjmp>
#include <cstdio>
#include <cstdlib>

#include <jpeglib.h>

namespace fusion::ingest::test {
namespace {

// A JPEG from 8-bit pixels (components 1 or 3), through libjpeg.
struct JpegTestError {
  jpeg_error_mgr pub;
  std::jmp_buf jump;
};

void jpeg_test_error_exit(j_common_ptr cinfo) {
  std::longjmp(reinterpret_cast<JpegTestError*>(cinfo->err)->jump, 1);
}

// Owns a libjpeg compressor and its output buffer.
struct JpegTestWriter {
  jpeg_compress_struct cinfo{};
  JpegTestError err{};
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  ~JpegTestWriter() {
    jpeg_destroy_compress(&cinfo);
    std::free(buffer);
  }
};

// libjpeg longjmps here on error, so only trivially destructible locals.
bool libjpeg_write_protected(JpegTestWriter* j, std::uint32_t w, std::uint32_t h, int components,
                             const std::uint8_t* pixels, int quality) {
  j->cinfo.err = jpeg_std_error(&j->err.pub);
  j->err.pub.error_exit = jpeg_test_error_exit;
  if (setjmp(j->err.jump)) return false;
  jpeg_create_compress(&j->cinfo);
  jpeg_mem_dest(&j->cinfo, &j->buffer, &j->size);
  j->cinfo.image_width = w;
  j->cinfo.image_height = h;
  j->cinfo.input_components = components;
  j->cinfo.in_color_space = components == 1 ? JCS_GRAYSCALE : JCS_RGB;
  jpeg_set_defaults(&j->cinfo);
  jpeg_set_quality(&j->cinfo, quality, TRUE);
  jpeg_start_compress(&j->cinfo, TRUE);
  while (j->cinfo.next_scanline < j->cinfo.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(pixels + std::size_t{j->cinfo.next_scanline} * w *
                                                     static_cast<std::size_t>(components));
    jpeg_write_scanlines(&j->cinfo, &row, 1);
  }
  jpeg_finish_compress(&j->cinfo);
  return true;
}

}  // namespace

std::string libjpeg_encode(std::uint32_t w, std::uint32_t h, int components,
                           const std::vector<std::uint8_t>& pixels, int quality) {
  JpegTestWriter j;
  const bool ok = libjpeg_write_protected(&j, w, h, components, pixels.data(), quality);
  EXPECT_TRUE(ok) << "libjpeg failed writing a test image";
  return ok ? std::string(reinterpret_cast<char*>(j.buffer), j.size) : std::string();
}

}  // namespace fusion::ingest::test
