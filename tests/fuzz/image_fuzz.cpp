// Frame images as uploads bring them (server/ingest/image.cpp): every input goes through the
// header reader and both decoders, with and without an expected size. The contract: an
// ImageError (ImageSizeError included) or a decoded image of the declared size, nothing else.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "server/ingest/image.hpp"

using namespace fusion::ingest;

namespace {

void check(bool ok) {
  if (!ok) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  std::optional<ImageSize> declared;
  try {
    declared = read_image_size(bytes, "fuzz");
  } catch (const ImageError&) {
  }
  try {
    Image16 d = read_png16(bytes, "fuzz depth");
    check(declared && declared->width == d.width && declared->height == d.height);
    check(d.pixels.size() == std::size_t{d.width} * d.height);
  } catch (const ImageError&) {
  }
  try {
    Image8 c = read_color(bytes, "fuzz color");
    check(declared && declared->width == c.width && declared->height == c.height);
    check(c.channels == 3 && c.pixels.size() == std::size_t{c.width} * c.height * 3);
  } catch (const ImageError&) {
  }
  // The upload routes' path: refused from the header when not the scan's size.
  try {
    read_color(bytes, "fuzz color", ImageSize{16, 8});
  } catch (const ImageError&) {
  }
  return 0;
}
