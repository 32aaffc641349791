// .kcap captures (server/ingest/kinect/kcap*.cpp, metadata.cpp, calibration.cpp): each input is
// a whole file, read as `fusion reconstruct FILE.kcap` would (KcapSource: header, metadata,
// calibration, every record through the packet state machine, then the frames). The file lives
// in memory (memfd), not on disk. When the metadata's calibration parses, a depth decoder is made
// from it (with registration when the capture has it) and decodes one frame cut from the input,
// so fuzzed calibration reaches the disparity table and the registration warp. The contract:
// DatasetError (KcapError included) naming the file, never anything else.
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "server/ingest/kinect/kcap.hpp"
#include "server/ingest/kinect/kcap_source.hpp"

using namespace fusion::ingest;
using namespace fusion::ingest::kinect;

namespace {

int memory_file() {
  static const int fd = memfd_create("fuzz.kcap", 0);
  if (fd < 0) std::abort();
  return fd;
}

void decode_with(const Calibration& calibration, const std::uint8_t* data, std::size_t size) {
  const bool registered = calibration.registration.has_value();
  DepthDecoder decoder(calibration, registered);
  std::vector<std::uint8_t> packed(kDepth11.frame_bytes);
  for (std::size_t i = 0; i < packed.size(); ++i) packed[i] = data[i % size];
  const std::vector<std::uint16_t> mm = decoder.decode(packed);
  if (mm.size() != std::size_t{kWidth} * kHeight) std::abort();
  for (std::uint16_t v : mm)
    if (v >= 10000) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const int fd = memory_file();
  if (ftruncate(fd, 0) != 0 || pwrite(fd, data, size, 0) != static_cast<ssize_t>(size))
    std::abort();
  const std::string path = "/proc/self/fd/" + std::to_string(fd);
  try {
    KcapSource source(path);
    for (std::size_t i = 0; i < source.size() && i < 2; ++i) (void)source.frame(i);
    (void)source.stats();
  } catch (const DatasetError&) {
  }
  if (size == 0) return 0;
  Calibration calibration;
  try {
    KcapReader reader(path);
    calibration = parse_calibration(from_metadata(reader.metadata(), path).calibration);
  } catch (const DatasetError&) {
    return 0;
  } catch (const std::invalid_argument&) {
    return 0;  // KcapSource reports a bad calibration as a KcapError; covered above
  }
  decode_with(calibration, data, size);
  return 0;
}
