#pragma once
// Live scans from an attached Kinect v1: the camera streams depth and video, its frames are
// assembled, decoded (depth in mm, registered to colour when the device has registration
// parameters; colour demosaiced) and stored exactly like uploaded frames, and when the scan
// ends (its time or frame count is reached) it is finished and queued for the same pipeline.
// A camera that fails mid-scan (unplugged: the transport reports an error) ends the scan in
// the failed state with the transport's reason. One scan per camera at a time.
//
// The transport comes from a factory, so tests and demos substitute a replay of a .kcap.

#include <functional>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/daemon/jobs.hpp"
#include "server/ingest/kinect/transport.hpp"
#include "server/store/store.hpp"

namespace fusion::daemon {

/// No Kinect is attached (the API answers 404).
class NoDevice : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
/// The Kinect is busy with another scan, or refuses to work (the API answers 409).
class DeviceConflict : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class LiveScans {
 public:
  using Lister = std::function<std::vector<ingest::kinect::DeviceInfo>()>;
  using Opener = std::function<std::unique_ptr<ingest::kinect::Transport>()>;

  /// `list` enumerates attached cameras, `open` opens the first (throwing
  /// ingest::kinect::NoDeviceError when there is none). `workers` may be null.
  LiveScans(store::Store& store, Workers* workers, Lister list, Opener open);
  /// The cameras over libusb.
  static std::unique_ptr<LiveScans> libusb(store::Store& store, Workers* workers);
  /// A replay of `capture` (.kcap) stands in for an attached camera: listed as one, and every
  /// scan replays the capture from its start (ingest::kinect::KcapError when it is not one).
  static std::unique_ptr<LiveScans> replay(store::Store& store, Workers* workers,
                                           const std::string& capture);
  /// Stops every live scan (each ends failed: "fusiond stopped during the live scan").
  ~LiveScans();
  LiveScans(const LiveScans&) = delete;
  LiveScans& operator=(const LiveScans&) = delete;

  /// {"devices": [{"kind": "kinect", "model", "vendor_id", "product_id", "serial", "busy"}]}.
  nlohmann::json devices();
  /// Starts a scan. Body: {"name"?, "seconds"? (default 10, at most 3600), "max_frames"?,
  /// "options"? (as POST /v1/scans)}. Returns the scan's record (receiving). Throws
  /// daemon::SpecError on a bad body, NoDevice, DeviceConflict.
  store::Record start(const nlohmann::json& body);

 private:
  struct Session;
  void run(Session& s);

  store::Store* store_;
  Workers* workers_;
  Lister list_;
  Opener open_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<Session>> sessions_;
};

}  // namespace fusion::daemon
