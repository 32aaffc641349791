#pragma once
// A Transport that replays a .kcap capture: control commands are answered as the device did
// (the calibration replies stored in the capture; register reads and writes acknowledged),
// and the recorded packets of the started streams are delivered, in file order, on a thread
// of the transport's own once play() is called.

#include <atomic>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "server/ingest/kinect/metadata.hpp"
#include "server/ingest/kinect/transport.hpp"

namespace fusion::ingest::kinect {

class ReplayTransport : public Transport {
 public:
  /// Opens the capture and reads its metadata (KcapError when it is not a valid capture). A
  /// capture without device information replays as a model 1414.
  explicit ReplayTransport(const std::filesystem::path& capture);
  ~ReplayTransport() override;

  DeviceInfo device() const override { return device_; }
  void control_out(std::span<const std::uint8_t> data) override;
  std::size_t control_in(std::span<std::uint8_t> buffer) override;
  void start_stream(std::uint8_t endpoint, PacketHandler handler) override;
  void stop_stream(std::uint8_t endpoint) override;
  std::string error() const override;

  /// Starts delivering the records of the started streams (once).
  void play();
  /// Waits until every record has been delivered (or reading failed: see error()).
  void wait();

 private:
  void run();

  std::filesystem::path path_;
  DeviceInfo device_;
  CalibrationReplies calibration_;
  std::vector<std::uint8_t> reply_;  // the answer to the last command, "RB" header included
  mutable std::mutex mutex_;         // guards handlers_ (handlers run under it)
  // Guards error_ apart from mutex_, so error() answers while a handler runs (or waits).
  mutable std::mutex error_mutex_;
  std::map<std::uint8_t, PacketHandler> handlers_;
  std::string error_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
};

}  // namespace fusion::ingest::kinect
