#pragma once
// JPEG encoding for the ingest tests, through libjpeg (the code under test only decodes JPEG).

#include <cstdint>
#include <string>
#include <vector>

namespace fusion::ingest::test {

/// A JPEG of w x h 8-bit pixels with 1 (grey) or 3 (RGB) components; empty (and a test failure)
/// if libjpeg fails.
std::string libjpeg_encode(std::uint32_t w, std::uint32_t h, int components,
                           const std::vector<std::uint8_t>& pixels, int quality = 95);

}  // namespace fusion::ingest::test
