#pragma once
// The daemon's job machinery: worker threads that take queued records from the store and run
// them, sharing one GPU context (its queue is locked). A scan job is the pipeline (frames ->
// preprocess -> track -> integrate -> mesh -> enhance -> files) with stage and progress
// written to the store as it goes; a mesh job is the enhancement chain on an uploaded mesh.
// A job that throws is marked failed with the message; one whose record was cancelled or
// deleted meanwhile stops at the next frame. Outputs are written durably before the record says
// "done".

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "gpu/vk/context.hpp"
#include "server/daemon/live_fusion.hpp"
#include "server/daemon/metrics.hpp"
#include "server/ingest/frame_source.hpp"
#include "server/store/store.hpp"

namespace fusion::daemon {

/// A scan's acknowledged frames as a FrameSource (decoded lazily from the store's blobs).
class StoreFrameSource : public ingest::FrameSource {
 public:
  StoreFrameSource(const store::BlobStore& blobs, std::vector<store::FrameRecord> frames,
                   const proto::Intrinsics& intrinsics, float depth_scale, std::string name);
  std::size_t size() const override { return frames_.size(); }
  proto::Frame frame(std::size_t i) const override;
  const proto::Intrinsics& intrinsics() const override { return k_; }
  std::string name() const override { return name_; }
  bool has_poses() const override;

 private:
  const store::BlobStore& blobs_;
  std::vector<store::FrameRecord> frames_;
  proto::Intrinsics k_;
  float depth_scale_;
  std::string name_;
};

/// "frame N: why" for a stored frame of scan `id` that does not decode, without the store's keys.
std::string corrupt_frame_note(const std::string& id, const store::FrameRecord& frame,
                               const std::string& what);

/// Names of a finished record's outputs (Store::put_output).
inline constexpr const char* kRawMesh = "mesh-raw.ply";
inline constexpr const char* kEnhancedMesh = "mesh-enhanced.ply";
inline constexpr const char* kTrajectory = "trajectory.txt";
inline constexpr const char* kPreview = "preview.png";             // shaded normals
inline constexpr const char* kPreviewColor = "preview-color.png";  // colour
inline constexpr const char* kMeshOutput = "mesh.ply";             // a mesh job's result

class Workers {
 public:
  /// `context` may be null (no GPU: scan jobs fail saying why, `context_error`). With a context
  /// and `live.enabled`, open scans are fused as their frames arrive (live_fusion.hpp) and a
  /// scan's job takes its fusion over.
  Workers(store::Store& store, std::shared_ptr<gpu::Context> context, std::string context_error,
          Metrics& metrics, int threads, LiveFusionOptions live = {});
  ~Workers();
  Workers(const Workers&) = delete;
  Workers& operator=(const Workers&) = delete;

  void start();
  /// Stops taking jobs and interrupts running ones at their next frame; they go back to the
  /// queue for the next start.
  void stop();
  /// Wakes a worker: something was queued.
  void notify();
  /// Jobs running right now.
  int busy() const { return busy_.load(); }
  /// The live fusion of open scans; null without a GPU or when disabled.
  LiveFusion* live() const { return live_.get(); }

 private:
  void loop();
  void run(const store::Record& record);
  void run_scan(const store::Record& record);
  void run_mesh(const store::Record& record);

  store::Store& store_;
  std::shared_ptr<gpu::Context> context_;
  std::string context_error_;
  Metrics& metrics_;
  int threads_;
  std::vector<std::thread> pool_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::atomic<bool> interrupt_{false};
  std::atomic<int> busy_{0};
  std::unique_ptr<LiveFusion> live_;
};

}  // namespace fusion::daemon
