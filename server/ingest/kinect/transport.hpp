#pragma once
// The USB transport under the Kinect protocol: endpoint-0 vendor control transfers and
// isochronous streams, behind an interface with two implementations, libusb (a live device,
// libusb_transport.hpp) and replay of a capture file (replay_transport.hpp). Everything above
// it (Camera, the stream parser, the decoders) is tested through replay.

#include <cstdint>
#include <functional>
#include <span>
#include <stdexcept>
#include <string>

namespace fusion::ingest::kinect {

/// The camera's USB identity.
struct DeviceInfo {
  std::uint16_t vendor_id = 0, product_id = 0, bcd_device = 0;
  std::string serial;  // empty when unknown
};

enum class Model { Kinect1414, Kinect1473, KinectForWindows };

/// Model 1414 (bcdDevice 0x010B), 1473 (any other bcdDevice on 0x02AE) or Kinect for Windows
/// (0x02BF). std::invalid_argument for a device that is not a Kinect v1 camera.
Model model_of(const DeviceInfo& device);
/// "1414", "1473" or "K4W".
const char* model_name(Model model);

/// Opening found no Kinect camera on the bus ("no Kinect found ...").
class NoDeviceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One isochronous packet as received (12-byte header + payload), its endpoint (0x81 video,
/// 0x82 depth) and the host time it arrived (ns since the Unix epoch).
using PacketHandler = std::function<void(
    std::uint8_t endpoint, std::span<const std::uint8_t> packet, std::uint64_t host_ns)>;

/// What the protocol needs from USB. Control calls are synchronous and come from one thread;
/// packet handlers run on the transport's own event thread.
class Transport {
 public:
  virtual ~Transport() = default;
  virtual DeviceInfo device() const = 0;
  /// Vendor control OUT: bmRequestType 0x40, bRequest 0, wValue 0, wIndex 0, with `data`.
  virtual void control_out(std::span<const std::uint8_t> data) = 0;
  /// Vendor control IN (0xC0, 0, 0, 0) into `buffer`; returns the bytes received.
  virtual std::size_t control_in(std::span<std::uint8_t> buffer) = 0;
  /// Starts streaming endpoint 0x81 or 0x82 into `handler`, which sees only packets that
  /// arrived intact and non-empty.
  virtual void start_stream(std::uint8_t endpoint, PacketHandler handler) = 0;
  /// Stops the stream: every transfer is cancelled, and this returns after the last callback,
  /// so the handler is not called again.
  virtual void stop_stream(std::uint8_t endpoint) = 0;
  /// Empty while healthy, else why streaming ended ("the Kinect was unplugged").
  virtual std::string error() const = 0;
};

}  // namespace fusion::ingest::kinect
