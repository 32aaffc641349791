#pragma once
// Live fusion: scans that are still receiving frames are fused while they upload. A few GPU
// threads (the fusion workers) serve the open scans in turn: each takes the next frames a scan
// has stored and acknowledged (durability first: nothing is fused before the store has it), adds
// them to the scan's pipeline::Fusion, and now and then raycasts a small preview from the latest
// pose, cached as PNG with an ETag so that polling dashboards cost no GPU work. When the scan is
// finished its job (jobs.hpp) takes the fusion object over and only has to fuse what is left,
// extract the mesh, enhance and write.
//
// The fusion state is not durable: after a restart, every scan still open (or finished and
// queued) is rebuilt from its stored frames, in order, so the mesh is the one an uninterrupted
// run gives. Scans are found by polling the store (every frame route, the stream and live
// Kinect scans all end in it), so no producer has to know about live fusion.
//
// Memory: each session reserves its scan's GPU budget (the scan's max_gpu_memory_mb, or the
// total divided by max_sessions) out of a total; a scan that does not fit waits, its frames safe
// in the store, and is fused when a session ends or, at the latest, by its job after finish.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "gpu/vk/context.hpp"
#include "server/daemon/metrics.hpp"
#include "server/pipeline/fusion.hpp"
#include "server/store/store.hpp"

namespace fusion::daemon {

struct LiveFusionOptions {
  bool enabled = true;
  int workers = 1;       // GPU threads fusing open scans (they take turns between scans)
  int max_sessions = 4;  // open scans fused at once; more wait
  // Device memory all sessions' volumes may take together, MiB (0: half the device's).
  std::uint64_t gpu_memory_mb = 0;
  double poll_s = 0.1;               // how often the store is asked for new frames when idle
  std::size_t frames_per_turn = 2;   // frames a worker fuses for one scan before the next scan
  double preview_min_interval_s = 0.3;
  // A preview is rendered at most this fraction of the time a session spends fusing (a raycast
  // costs several frames' work on a software GPU).
  double preview_time_fraction = 0.2;
  int preview_downscale = 2;  // previews at half the frames' width and height
};

/// A strong entity tag of `bytes` (a 64-bit FNV-1a hash, quoted as the ETag header carries it).
std::string entity_tag(const std::string& bytes);

/// A cached live preview: PNG bytes and their entity tag.
struct LivePreview {
  std::string png;
  std::string etag;  // quoted, as the ETag header carries it
};

class LiveFusion {
 public:
  LiveFusion(store::Store& store, std::shared_ptr<gpu::Context> context, Metrics& metrics,
             LiveFusionOptions options = {});
  ~LiveFusion();
  LiveFusion(const LiveFusion&) = delete;
  LiveFusion& operator=(const LiveFusion&) = delete;

  void start();
  /// Stops the workers; sessions are dropped (their scans are rebuilt after the next start).
  void stop();
  /// New frames may be in the store (saves waiting for the next poll).
  void notify();

  /// What a scan's job takes over at finish: the fusion object and what is known of the frames
  /// fused into it.
  struct Taken {
    std::unique_ptr<pipeline::Fusion> fusion;
    std::size_t next_frame = 0;  // index into the store's frames of the first not yet read
    pipeline::FusedFrames frames;
    std::vector<std::string> corrupt;  // "frame N: why", frames skipped as undecodable
  };
  /// Ends the scan's session and hands its state over (waiting for a turn in progress to end);
  /// nullopt when there is none, or none with a model yet.
  std::optional<Taken> take(const std::string& id);
  /// Ends the scan's session, freeing its GPU memory (cancel, delete).
  void forget(const std::string& id);

  /// The scan's live figures for GET /v1/scans/{id}, or null without a session: frames
  /// received, fused, lost, skipped, waiting, lag_s, tracking, path (decimated camera positions).
  nlohmann::json status(const std::string& id);
  /// The latest cached preview (kind "normals" or "color"), also while the scan's job runs after
  /// finish; nullopt before the first.
  std::optional<LivePreview> preview(const std::string& id, bool color);
  /// The poses fused so far, in TUM format; nullopt without a session.
  std::optional<std::string> trajectory(const std::string& id);

  /// Sessions open now and the GPU memory they reserve (for /metrics and tests).
  std::size_t sessions() const;
  std::uint64_t reserved_bytes() const;
  const LiveFusionOptions& options() const { return options_; }

 private:
  struct Session;
  void loop();
  void poll();
  void turn(Session& s);
  double preview_interval(const Session& s) const;  // between two previews of a session
  void release_locked(Session& s);                  // its GPU reservation, with mutex_ held
  void render_preview(Session& s);
  std::shared_ptr<Session> next_session();
  void drop_locked(const std::string& id);

  store::Store& store_;
  std::shared_ptr<gpu::Context> context_;
  Metrics& metrics_;
  LiveFusionOptions options_;
  std::uint64_t budget_bytes_ = 0;

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable idle_;  // a session's turn ended
  bool stopping_ = true;
  std::map<std::string, std::shared_ptr<Session>> sessions_;
  // Scans whose session take() or forget() ended, until the store no longer lists them open: a
  // poll that read the list before the scan was finished must not start it again.
  std::set<std::string> ended_;
  // The last live previews of scans whose job took their fusion over, served until the job is
  // over (its own previews then replace them).
  std::map<std::string, std::pair<std::optional<LivePreview>, std::optional<LivePreview>>>
      retained_;
  std::uint64_t reserved_ = 0;
  std::uint64_t serial_ = 0;  // turns taken, for round robin
  std::chrono::steady_clock::time_point last_poll_{};
  std::vector<std::thread> threads_;
};

}  // namespace fusion::daemon
