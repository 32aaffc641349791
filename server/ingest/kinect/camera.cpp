#include "server/ingest/kinect/camera.hpp"

#include <array>
#include <cstdio>

#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

std::string hex16(std::uint16_t v) {
  char s[8];
  std::snprintf(s, sizeof s, "0x%02x", v);
  return s;
}

std::uint16_t u16le(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | p[1] << 8);
}

// Replies are polled for; a device answers within a few polls.
constexpr int kMaxReplyPolls = 2000;

}  // namespace

Model model_of(const DeviceInfo& d) {
  if (d.vendor_id == kVendorMicrosoft && d.product_id == kProductWindows)
    return Model::KinectForWindows;
  if (d.vendor_id == kVendorMicrosoft && d.product_id == kProductXbox360)
    return d.bcd_device == kBcdModel1414 ? Model::Kinect1414 : Model::Kinect1473;
  char id[16];
  std::snprintf(id, sizeof id, "%04x:%04x", d.vendor_id, d.product_id);
  throw std::invalid_argument(std::string("USB device ") + id +
                              " is not a Kinect v1 camera (045e:02ae or 045e:02bf)");
}

const char* model_name(Model m) {
  switch (m) {
    case Model::Kinect1414:
      return "1414";
    case Model::Kinect1473:
      return "1473";
    case Model::KinectForWindows:
      return "K4W";
  }
  return "?";
}

Camera::Camera(Transport& transport) : transport_(transport), model_(model_of(transport.device())) {
  if (model_ != Model::Kinect1414)
    throw std::runtime_error(
        std::string("Kinect model ") + model_name(model_) +
        " is not supported: it needs the keep-alive that libfreenect sends through the Kinect's "
        "audio device, which fusiond does not implement; use a Kinect for Xbox 360 model 1414");
}

Camera::~Camera() {
  try {
    if (depth_) stop_depth();
  } catch (...) {
  }
  try {
    if (video_) stop_video();
  } catch (...) {
  }
}

std::vector<std::uint8_t> Camera::command(std::uint16_t cmd, std::span<const std::uint16_t> body) {
  if (8 + 2 * body.size() > 0x400)
    throw std::invalid_argument("Kinect command " + hex16(cmd) + ": body too long");
  std::vector<std::uint8_t> out(8 + 2 * body.size());
  const std::uint16_t words = static_cast<std::uint16_t>(body.size());
  const std::uint16_t tag = tag_++;
  const std::uint16_t header[3] = {words, cmd, tag};
  out[0] = 'G';
  out[1] = 'M';
  for (int i = 0; i < 3; ++i) {
    out[2 + 2 * i] = static_cast<std::uint8_t>(header[i]);
    out[3 + 2 * i] = static_cast<std::uint8_t>(header[i] >> 8);
  }
  for (std::size_t i = 0; i < body.size(); ++i) {
    out[8 + 2 * i] = static_cast<std::uint8_t>(body[i]);
    out[9 + 2 * i] = static_cast<std::uint8_t>(body[i] >> 8);
  }
  transport_.control_out(out);

  std::array<std::uint8_t, 0x200> reply;
  std::size_t n = 0;
  for (int poll = 0;; ++poll) {
    n = transport_.control_in(reply);
    if (n != 0 && n != reply.size()) break;
    if (poll == kMaxReplyPolls)
      throw ProtocolError("Kinect command " + hex16(cmd) + ": no reply after " +
                          std::to_string(kMaxReplyPolls) + " polls");
  }
  const std::string what = "Kinect command " + hex16(cmd) + " (tag " + std::to_string(tag) + ")";
  if (n < 8)
    throw ProtocolError(what + ": reply of " + std::to_string(n) +
                        " bytes is shorter than "
                        "its header");
  if (reply[0] != 'R' || reply[1] != 'B') throw ProtocolError(what + ": reply lacks the RB magic");
  const std::uint16_t len = u16le(&reply[2]), rcmd = u16le(&reply[4]), rtag = u16le(&reply[6]);
  if (rcmd != cmd) throw ProtocolError(what + ": reply is for command " + hex16(rcmd));
  if (rtag != tag) throw ProtocolError(what + ": reply has tag " + std::to_string(rtag));
  if (len != (n - 8) / 2)
    throw ProtocolError(what + ": reply announces " + std::to_string(len) + " words but has " +
                        std::to_string(n - 8) + " bytes");
  return std::vector<std::uint8_t>(reply.begin() + 8, reply.begin() + static_cast<long>(n));
}

std::uint16_t Camera::read_register(std::uint16_t reg) {
  const std::uint16_t body[1] = {reg};
  const std::vector<std::uint8_t> r = command(kCmdReadRegister, body);
  if (r.size() != 4)
    throw ProtocolError("Kinect register " + hex16(reg) + " read: reply of " +
                        std::to_string(r.size()) + " bytes, expected 4");
  return u16le(&r[2]);
}

void Camera::write_register(std::uint16_t reg, std::uint16_t value) {
  const std::uint16_t body[2] = {reg, value};
  const std::vector<std::uint8_t> r = command(kCmdWriteRegister, body);
  if (r.size() != 2)
    warnings_.push_back("register " + hex16(reg) + " write: reply of " + std::to_string(r.size()) +
                        " bytes, expected 2");
}

CalibrationReplies Camera::read_calibration() {
  CalibrationReplies c;
  const auto fetch = [&](const char* what, std::uint16_t cmd, std::uint16_t param,
                         std::vector<std::uint8_t>& into, auto size_ok) {
    const std::uint16_t body[5] = {param, 0, 0, 0, 0};
    try {
      std::vector<std::uint8_t> r = command(cmd, body);
      if (size_ok(r.size()))
        into = std::move(r);
      else
        warnings_.push_back(std::string(what) + ": reply of " + std::to_string(r.size()) +
                            " bytes is not what the device should send; using the defaults");
    } catch (const ProtocolError& e) {
      warnings_.push_back(std::string(what) + ": " + e.what() + "; using the defaults");
    }
  };
  fetch("registration info", kCmdAlgorithmParams, 0x40, c.registration,
        [](std::size_t n) { return n == 118; });
  fetch("pad info", kCmdAlgorithmParams, 0x41, c.pad_info, [](std::size_t n) { return n >= 8; });
  fetch("zero plane", kCmdFixedParams, 0, c.zero_plane,
        [](std::size_t n) { return n == 322 || n == 334; });
  fetch("const shift", kCmdAlgorithmParams, 0x00, c.const_shift,
        [](std::size_t n) { return n >= 4; });
  return c;
}

void Camera::start_depth(PacketHandler handler) {
  transport_.start_stream(kEndpointDepth, std::move(handler));
  depth_ = true;
  write_register(0x105, 0x00);  // projector auto-cycle off
  write_register(0x06, 0x00);   // depth off
  write_register(0x12, 0x03);   // 11-bit packed
  write_register(0x13, 0x01);   // 640x480
  write_register(0x14, 0x1E);   // 30 fps
  write_register(0x06, 0x02);   // depth on
  write_register(0x17, 0x00);   // no mirroring
}

void Camera::stop_depth() {
  depth_ = false;
  std::string failure;
  try {
    write_register(0x06, 0x00);
  } catch (const std::exception& e) {
    failure = e.what();
  }
  transport_.stop_stream(kEndpointDepth);
  if (!failure.empty()) throw ProtocolError("stopping depth: " + failure);
}

void Camera::start_video(PacketHandler handler) {
  transport_.start_stream(kEndpointVideo, std::move(handler));
  video_ = true;
  write_register(0x0C, 0x00);  // Bayer
  write_register(0x0D, 0x01);  // 640x480
  write_register(0x0E, 0x1E);  // 30 Hz
  write_register(0x05, 0x01);  // video on
  write_register(0x47, 0x00);  // no mirroring
}

void Camera::stop_video() {
  video_ = false;
  std::string failure;
  try {
    write_register(0x05, 0x00);
  } catch (const std::exception& e) {
    failure = e.what();
  }
  transport_.stop_stream(kEndpointVideo);
  if (!failure.empty()) throw ProtocolError("stopping video: " + failure);
}

}  // namespace fusion::ingest::kinect
