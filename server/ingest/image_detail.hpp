#pragma once
// Helpers shared by the image decoders (image.cpp) and encoders (image_encode.cpp); internal to
// server/ingest.

#include <png.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "server/ingest/image.hpp"

namespace fusion::ingest::detail {

inline std::string size_text(std::uint64_t w, std::uint64_t h) {
  return std::to_string(w) + "x" + std::to_string(h);
}

/// Within kMaxImageDimension each way and kMaxImagePixels in all, and not empty.
inline bool dimensions_ok(std::uint64_t w, std::uint64_t h) {
  return w > 0 && h > 0 && w <= kMaxImageDimension && h <= kMaxImageDimension &&
         w * h <= kMaxImagePixels;
}

inline std::string bad_size_message(const std::string& name, std::uint64_t w, std::uint64_t h) {
  return name + ": image is " + size_text(w, h) + "; width and height must be 1.." +
         std::to_string(kMaxImageDimension) + " and the image at most " +
         std::to_string(kMaxImagePixels) + " pixels";
}

// libpng reports errors through these: the message is kept, then libpng longjmps back to the
// setjmp of the *_protected function running, whose locals are all trivially destructible.
struct PngMessage {
  char text[256] = {};
};

inline void on_png_error(png_structp png, png_const_charp message) {
  auto* m = static_cast<PngMessage*>(png_get_error_ptr(png));
  std::snprintf(m->text, sizeof m->text, "%s", message ? message : "unknown error");
  png_longjmp(png, 1);
}

inline void on_png_warning(png_structp, png_const_charp) {}

}  // namespace fusion::ingest::detail
