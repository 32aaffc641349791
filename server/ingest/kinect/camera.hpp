#pragma once
// The Kinect v1 camera protocol over a Transport (research brief section 4.2): the "GM"/"RB"
// command exchange with tags and reply checks, register access, reading the calibration and
// starting / stopping 11-bit depth and Bayer video at 640x480, 30 Hz.

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "server/ingest/kinect/calibration.hpp"
#include "server/ingest/kinect/transport.hpp"

namespace fusion::ingest::kinect {

/// Command numbers.
inline constexpr std::uint16_t kCmdReadRegister = 0x02, kCmdWriteRegister = 0x03,
                               kCmdFixedParams = 0x04, kCmdAlgorithmParams = 0x16;

/// A device that answered wrongly (bad magic, another command or tag, a length that does not
/// match) or not at all.
class ProtocolError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Camera {
 public:
  /// Binds to the transport (which must outlive the camera). Refuses models 1473 and Kinect for
  /// Windows with a std::runtime_error: they need the keep-alive libfreenect sends through the
  /// audio device, which fusiond does not implement.
  explicit Camera(Transport& transport);
  /// Stops the streams still running.
  ~Camera();
  Camera(const Camera&) = delete;
  Camera& operator=(const Camera&) = delete;

  /// Sends command `cmd` with `body` (16-bit words) and returns the reply's body. Throws
  /// ProtocolError when the reply's magic, command, tag or length is wrong or none comes.
  std::vector<std::uint8_t> command(std::uint16_t cmd, std::span<const std::uint16_t> body);
  std::uint16_t read_register(std::uint16_t reg);
  void write_register(std::uint16_t reg, std::uint16_t value);

  /// Reads the four calibration replies. One that fails is left empty (the decoders then use
  /// its defaults) and noted in warnings().
  CalibrationReplies read_calibration();

  /// Starts depth (11-bit packed, 640x480, 30 Hz) into `handler`, then writes libfreenect's
  /// register sequence (0x105<-0, 0x06<-0, 0x12<-3, 0x13<-1, 0x14<-30, 0x06<-2, 0x17<-0).
  void start_depth(PacketHandler handler);
  void stop_depth();
  /// Starts video (Bayer, 640x480, 30 Hz): 0x0C<-0, 0x0D<-1, 0x0E<-30, 0x05<-1, 0x47<-0.
  void start_video(PacketHandler handler);
  void stop_video();

  Model model() const { return model_; }
  const std::vector<std::string>& warnings() const { return warnings_; }

 private:
  Transport& transport_;
  Model model_;
  std::uint16_t tag_ = 0;
  bool depth_ = false, video_ = false;
  std::vector<std::string> warnings_;
};

}  // namespace fusion::ingest::kinect
