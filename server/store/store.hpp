#pragma once
// fusiond's embedded store: SQLite (WAL mode) for scans, mesh jobs and frames, and files under
// the data directory for frame images and job outputs. Needs no setup: Store(dir) creates what is
// missing. Every method is safe to call from several threads at once (a small pool of SQLite
// connections; writers take BEGIN IMMEDIATE and wait up to busy_timeout for each other).
//
// Layout of the data directory:
//   fusiond.db (+ -wal, -shm)          the database
//   scans/<id>/frames/<token>.depth.png, <token>.color.png|jpg   uploaded frames, as uploaded
//   scans/<id>/out/...                 a finished scan's outputs
//   meshes/<id>/input.<fmt>, out/...   a mesh job's input and outputs
//   quarantine/<stamp>/scans|meshes/...  files recover() found without a row, moved, never deleted
// A frame is acknowledged only when its files are durable (files.hpp) and its row committed;
// files without a row (a crash between the two, or rows lost with a damaged WAL) are moved to
// the quarantine by recover(), never deleted.

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "proto/frame.hpp"
#include "server/store/files.hpp"

struct sqlite3;

namespace fusion::store {

/// No scan or mesh with that id (the API answers 404).
class NotFound : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The request does not fit the record's state, e.g. a frame for a finished scan (409).
class Conflict : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Free bytes a full store needs again before /readyz says ready (two 640x480 frames, raw).
inline constexpr std::uint64_t kRoomAfterFull = 4u << 20;

/// What a record is: a scan (frames uploaded, then reconstructed) or a mesh-enhancement job.
enum class Kind { Scan, Mesh };
const char* kind_name(Kind kind);  // "scan", "mesh"

/// States, as the API spells them.
inline constexpr const char* kReceiving = "receiving";
inline constexpr const char* kQueued = "queued";
inline constexpr const char* kRunning = "running";
inline constexpr const char* kDone = "done";
inline constexpr const char* kFailed = "failed";
inline constexpr const char* kCancelled = "cancelled";

/// Whether `id` has the form ids are made in (32 lowercase hex digits): the check that keeps
/// ids in URLs from naming other files ("..", "/", "%2e").
bool valid_id(std::string_view id);

/// One scan or mesh job.
struct Record {
  std::string id;
  Kind kind = Kind::Scan;
  std::string name;
  std::string state;
  std::string stage;
  double progress = 0;
  std::int64_t frames = 0;
  nlohmann::json spec;              // what the client asked for (intrinsics, depth_scale, options)
  nlohmann::json stats;             // null until done
  std::string error;                // why it failed; empty otherwise
  int attempts = 0;                 // how many times a worker started it
  double created = 0, updated = 0;  // seconds since the epoch
};

/// One acknowledged frame.
struct FrameRecord {
  std::int64_t index = 0;
  double timestamp = 0;
  std::optional<proto::Pose> pose;
  std::filesystem::path depth_file, color_file;  // absolute; color empty when none
};

struct StoreOptions {
  int busy_timeout_ms = 10000;  // how long a writer waits for another's transaction
  int max_attempts = 3;         // a job that killed the process this often is marked failed
  int connections = 8;          // SQLite connections in the pool
  // A PASSIVE WAL checkpoint after every this many commits (0: SQLite's default of 1000
  // pages), so that fusiond.db alone is never far behind the acknowledged frames.
  int checkpoint_every_commits = 32;
  // recover() refuses to start (throws StoreMismatch) when more record directories or frame
  // files than these have no row: more than a crash can leave, a sign of a lost or damaged WAL.
  int max_unknown_dirs = 4;
  int max_unknown_files = 64;
  // Quarantine whatever recover() finds, however much (the operator's --quarantine-unknown).
  bool quarantine_any = false;
};

/// The database is damaged, or its rows and the files disagree beyond what a crash leaves: the
/// daemon must not start (the message says what was found and what to do).
class StoreMismatch : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// What recover() did at start-up.
struct Recovery {
  int requeued = 0;              // running jobs put back in the queue
  int failed = 0;                // running jobs out of attempts
  int removed_temporaries = 0;   // *.tmp files of unfinished durable writes (never acknowledged)
  int quarantined_dirs = 0;      // record directories without a row, moved to `quarantine`
  int quarantined_files = 0;     // frame files without a row, moved to `quarantine`
  std::string quarantine;        // relative to the data directory; empty when nothing was moved
};

class Store {
 public:
  /// Opens (creating if needed) the store in `data_dir`. Throws std::runtime_error naming the
  /// path when the directory or database cannot be created or opened, StoreMismatch when
  /// SQLite's quick_check finds the database damaged.
  explicit Store(const std::filesystem::path& data_dir, const StoreOptions& options = {});
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  const std::filesystem::path& data_dir() const { return dir_; }
  const StoreOptions& options() const { return options_; }

  /// At start-up, before any worker runs: running jobs go back to the queue (or to failed once
  /// they used max_attempts), stray temporaries are removed, and record directories and frame
  /// files no row refers to are moved to quarantine/<stamp>/ (never deleted). Throws
  /// StoreMismatch, moving nothing, when there are more of them than the options allow.
  Recovery recover();
  /// What the last recover() did (for /readyz and /metrics).
  Recovery last_recovery() const;
  /// A PASSIVE checkpoint of the WAL into fusiond.db now; the count of checkpoints so far.
  void checkpoint();
  std::uint64_t checkpoints() const;

  /// A new scan in state "receiving".
  Record create_scan(const std::string& name, const nlohmann::json& spec);
  /// A new mesh job, queued, its input stored durably first as input.<extension>.
  Record create_mesh_job(const std::string& name, const nlohmann::json& spec,
                         std::string_view input, const std::string& extension);

  /// The record (NotFound unless it exists with that kind).
  Record get(Kind kind, const std::string& id);
  /// Records of a kind in creation order, optionally of one state, after the record `after`.
  std::vector<Record> list(Kind kind, const std::optional<std::string>& state, int limit,
                           const std::optional<std::string>& after);

  /// Stores a frame of a receiving scan: its files durably, then its row in a BEGIN IMMEDIATE
  /// transaction that numbers it. Returns the scan's frame count. NotFound, or Conflict when the
  /// scan is no longer receiving (the files are removed again).
  std::int64_t add_frame(const std::string& id, std::string_view depth_png, std::string_view color,
                         const std::string& color_extension, double timestamp,
                         const std::optional<proto::Pose>& pose);
  /// One frame for add_frames: the bytes as they will be stored.
  struct FrameInput {
    std::string depth;                    // a 16-bit PNG, or raw uint16 little-endian
    std::string depth_extension = "png";  // "png" or "raw" (FrameRecord::depth_file ends so)
    std::string color;                    // PNG or JPEG bytes, or empty
    std::string color_extension;          // "png" or "jpg" when colour is given
    double timestamp = 0;
    std::optional<proto::Pose> pose;
  };
  /// Group commit of several frames of a receiving scan (the stream route): every file is
  /// written under a fresh name, then made durable with one syncfs(2) of the data directory's
  /// filesystem and one directory fsync, then all rows go in one BEGIN IMMEDIATE transaction.
  /// Returns the scan's frame count. NotFound, or Conflict when the scan is no longer receiving
  /// (the files are removed again). Files of a batch interrupted by a crash have no row and are
  /// swept by recover().
  std::int64_t add_frames(const std::string& id, const std::vector<FrameInput>& frames);
  /// The acknowledged frames of a scan, in order.
  std::vector<FrameRecord> frames(const std::string& id);

  /// receiving -> queued (Conflict without frames or in another state).
  Record finish(const std::string& id);
  /// failed -> queued again, its attempts, error and stats cleared (Conflict unless failed).
  Record retry(Kind kind, const std::string& id);
  /// receiving|queued|running -> cancelled (Conflict when already over).
  Record cancel(Kind kind, const std::string& id);
  /// Deletes the record, its frames and then its files (NotFound if absent). A running job is
  /// cancelled first; its worker notices.
  void remove(Kind kind, const std::string& id);

  /// Takes the oldest queued job: running, attempts + 1. nullopt when the queue is empty.
  std::optional<Record> claim_next();
  /// Stage and progress of a running job (ignored once it is no longer running).
  void set_progress(const std::string& id, const std::string& stage, double progress);
  /// running -> done with statistics; false if it was cancelled or deleted meanwhile.
  bool complete(const std::string& id, const nlohmann::json& stats);
  /// running (a job) or receiving (a live scan whose camera failed) -> failed with the reason;
  /// false if it was cancelled or deleted meanwhile.
  bool fail(const std::string& id, const std::string& error);
  /// running -> queued without using up an attempt (the daemon is stopping, not crashing).
  void requeue(const std::string& id);
  /// Whether the job is still meant to run (exists and is running).
  bool still_running(const std::string& id);

  /// The record's directory and its outputs' directory (created by the job).
  std::filesystem::path record_dir(Kind kind, const std::string& id) const;
  std::filesystem::path output_dir(Kind kind, const std::string& id) const;

  /// Records per state of one kind, for /metrics.
  std::map<std::string, std::int64_t> count_by_state(Kind kind);
  /// Bytes of frames and outputs on disk, for /metrics (a walk of the data directory).
  std::uint64_t bytes_stored() const;
  /// Whether a write transaction can be taken and a file created (for /readyz); the reason if not.
  /// After a write failed for a full disk, not until the file system has kRoomAfterFull free.
  std::optional<std::string> check_writable();

  /// Test hook called at each step of a durable write and around commits ("commit",
  /// "committed"); see files.hpp.
  void set_step_hook(StepHook hook);

  class Connection;

 private:
  std::unique_ptr<Connection> acquire();
  void release(std::unique_ptr<Connection> c);
  StepHook hook() const;
  // write_durable, noting in storage_full_ whether the disk was full.
  void write_watched(const std::filesystem::path& path, std::string_view bytes,
                     const StepHook& hook);
  friend class Lease;

  struct WalPolicy;

  std::filesystem::path dir_;
  StoreOptions options_;
  std::unique_ptr<WalPolicy> wal_;  // before pool_: connections refer to it
  mutable std::mutex recovery_mutex_;
  Recovery last_recovery_;
  std::mutex pool_mutex_;
  std::vector<std::unique_ptr<Connection>> pool_;
  mutable std::mutex hook_mutex_;
  StepHook hook_;
  // The last write of frames or an input failed with StorageFull (cleared by one that worked).
  std::atomic<bool> storage_full_{false};
};

}  // namespace fusion::store
