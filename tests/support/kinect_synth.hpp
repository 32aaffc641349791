#pragma once
// Synthetic Kinect v1 captures for tests and benchmarks: frames cut into isochronous packets
// exactly as the device sends them (12-byte headers, 1748 / 1908-byte payloads, running
// sequence numbers), depth in mm turned back into 11-bit disparities through the calibration's
// table, colour into a GRBG mosaic, and the packets written as a .kcap file.

#include <cstdint>
#include <filesystem>
#include <span>
#include <vector>

#include "proto/frame.hpp"
#include "server/ingest/kinect/calibration.hpp"
#include "server/ingest/kinect/metadata.hpp"
#include "server/ingest/kinect/stream.hpp"

namespace fusion::test {

/// One stream's packets: `frame` (format.frame_bytes) cut into packets with SOF / MOF / EOF
/// flags, sequence numbers from `seq` on (advanced past the last) and `timestamp` in each.
std::vector<std::vector<std::uint8_t>> packetize(const ingest::kinect::StreamFormat& format,
                                                 std::span<const std::uint8_t> frame,
                                                 std::uint8_t& seq, std::uint32_t timestamp);

/// The raw disparity whose table value is nearest each depth (mm); 0 mm -> 2047. Depths the
/// table cannot reach (nearer than raw 0 or beyond its last valid entry) become 2047 too.
std::vector<std::uint16_t> mm_to_raw(std::span<const std::uint16_t> depth_mm,
                                     const ingest::kinect::Calibration& calibration);

/// Writes a capture of 640x480 frames: depth (frame.depth at frame.depth_scale units per
/// metre) as 11-bit disparity packets and, when `video` and the frame has colour, a Bayer
/// frame sent just before each depth frame. Frame i's packets get host times around
/// t0 + i/30 s. Returns the number of records written.
std::size_t write_capture(const std::filesystem::path& path,
                          const std::vector<proto::Frame>& frames,
                          const ingest::kinect::CaptureInfo& info, bool video);

/// The intrinsics a default-calibrated capture decodes with (f = 570.3, centre (320, 240)).
proto::Intrinsics kinect_intrinsics();

}  // namespace fusion::test
