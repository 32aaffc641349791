#include "server/ingest/kinect/replay_transport.hpp"

#include <cstring>

#include "server/ingest/kinect/camera.hpp"
#include "server/ingest/kinect/kcap.hpp"
#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

std::uint16_t u16le(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | p[1] << 8);
}

}  // namespace

ReplayTransport::ReplayTransport(const std::filesystem::path& capture) : path_(capture) {
  KcapReader reader(capture);
  CaptureInfo info = from_metadata(reader.metadata(), capture.string());
  device_ = info.device.value_or(DeviceInfo{kVendorMicrosoft, kProductXbox360, kBcdModel1414, ""});
  calibration_ = std::move(info.calibration);
}

ReplayTransport::~ReplayTransport() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void ReplayTransport::control_out(std::span<const std::uint8_t> data) {
  if (data.size() < 8 || data[0] != 'G' || data[1] != 'M')
    throw std::invalid_argument("replay: a command must start with a \"GM\" header");
  const std::uint16_t cmd = u16le(&data[4]), tag = u16le(&data[6]);
  const auto word = [&](std::size_t i) -> std::uint16_t {
    return 8 + 2 * i + 1 < data.size() ? u16le(&data[8 + 2 * i]) : 0;
  };
  // The recorded reply where the capture has one; acknowledgements of the sizes the device
  // sends for register access; an empty body for calibration the capture lacks.
  std::vector<std::uint8_t> body;
  if (cmd == kCmdFixedParams) {
    body = calibration_.zero_plane;
  } else if (cmd == kCmdAlgorithmParams) {
    const std::uint16_t param = word(0);
    body = param == 0x40   ? calibration_.registration
           : param == 0x41 ? calibration_.pad_info
           : param == 0x00 ? calibration_.const_shift
                           : std::vector<std::uint8_t>{};
  } else if (cmd == kCmdReadRegister) {
    body.assign(4, 0);
  } else if (cmd == kCmdWriteRegister) {
    body.assign(2, 0);
  }
  reply_.assign(8, 0);
  reply_[0] = 'R';
  reply_[1] = 'B';
  const std::uint16_t words = static_cast<std::uint16_t>(body.size() / 2);
  const std::uint16_t h[3] = {words, cmd, tag};
  for (int i = 0; i < 3; ++i) {
    reply_[2 + 2 * i] = static_cast<std::uint8_t>(h[i]);
    reply_[3 + 2 * i] = static_cast<std::uint8_t>(h[i] >> 8);
  }
  reply_.insert(reply_.end(), body.begin(), body.end());
}

std::size_t ReplayTransport::control_in(std::span<std::uint8_t> buffer) {
  const std::size_t n = std::min(buffer.size(), reply_.size());
  std::memcpy(buffer.data(), reply_.data(), n);
  reply_.clear();
  return n;
}

void ReplayTransport::start_stream(std::uint8_t endpoint, PacketHandler handler) {
  if (endpoint != kEndpointVideo && endpoint != kEndpointDepth)
    throw std::invalid_argument("replay: no stream on that endpoint");
  std::lock_guard lock(mutex_);
  handlers_[endpoint] = std::move(handler);
}

void ReplayTransport::stop_stream(std::uint8_t endpoint) {
  // Handlers are called under the mutex, so once it is taken here none is running.
  std::lock_guard lock(mutex_);
  handlers_.erase(endpoint);
}

std::string ReplayTransport::error() const {
  std::lock_guard lock(error_mutex_);
  return error_;
}

void ReplayTransport::play() {
  if (!thread_.joinable()) thread_ = std::thread([this] { run(); });
}

void ReplayTransport::wait() {
  if (thread_.joinable()) thread_.join();
}

void ReplayTransport::run() {
  try {
    KcapReader reader(path_);
    KcapRecord record;
    std::vector<std::uint8_t> packet;
    while (!stop_ && reader.next(record, packet)) {
      std::lock_guard lock(mutex_);
      const auto it = handlers_.find(record.endpoint);
      if (it != handlers_.end() && !packet.empty())
        it->second(record.endpoint, packet, record.host_ns);
    }
  } catch (const std::exception& e) {
    std::lock_guard lock(error_mutex_);
    error_ = e.what();
  }
}

}  // namespace fusion::ingest::kinect
