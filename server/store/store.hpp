#pragma once
// fusiond's store: a RecordStore (scans, mesh jobs, frames' metadata, leases) and a BlobStore
// (frames, inputs, outputs by key), and the rules that hold across the two:
//   - a frame or mesh input is acknowledged only once its blobs are durable and then its row is
//     committed; blobs of a write that was refused are removed again;
//   - a record is deleted row first, blobs after (a crash in between leaves blobs recover()
//     moves to the quarantine, never deletes);
//   - a worker's claim carries a lease the store renews from a heartbeat thread while the job
//     runs; a job whose lease was lost can no longer be completed, failed or requeued by it.
// Store(dir) is the single-node default: SQLite (fusiond.db, WAL) and the files in `dir`:
//   fusiond.db (+ -wal, -shm)          the database
//   scans/<id>/scan.json               the scan's name and spec, as created (for re-import)
//   scans/<id>/frames/<token>.depth.png, <token>.color.png|jpg   uploaded frames, as uploaded
//   scans/<id>/frames/<token>.meta.json   the frame's timestamp, pose and upload order
//   scans/<id>/out/...                 a finished scan's outputs
//   meshes/<id>/input.<fmt>, out/...   a mesh job's input and outputs
//   quarantine/<stamp>/scans|meshes/...  blobs recover() found without a row, moved, never deleted
// open_store() picks the backends from --store and --blobs (PostgreSQL for many nodes).
// Every method is safe to call from several threads at once.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "server/store/blob_store.hpp"
#include "server/store/record_store.hpp"
#include "server/store/s3_client.hpp"
#include "server/store/types.hpp"

namespace fusion::store {

struct StoreOptions {
  int busy_timeout_ms = 10000;  // how long a SQLite writer waits for another's transaction
  int max_attempts = 3;         // a job whose worker died this often is marked failed
  int connections = 8;          // database connections in the pool
  // A PASSIVE WAL checkpoint after every this many commits (0: SQLite's default of 1000
  // pages), so that fusiond.db alone is never far behind the acknowledged frames.
  int checkpoint_every_commits = 32;
  // recover() refuses to start (throws StoreMismatch) when more record directories or frames
  // than these have no row: more than a crash can leave, a sign of a lost or damaged WAL.
  int max_unknown_dirs = 4;
  int max_unknown_files = 64;
  // Quarantine whatever recover() finds, however much (the operator's --quarantine-unknown).
  bool quarantine_any = false;
  // A claimed job's lease: renewed every lease_s / 3 while it runs; another worker takes the
  // job over once lease_s passed without a renewal (--lease-s).
  double lease_s = 30;
  // This process's name in the records' worker column (default: host:pid).
  std::string worker;
  // Endpoint, region, credentials and retry time of an s3:// blob store (--s3-*; what is
  // empty is taken from the AWS_* environment variables).
  s3::Config s3;
};

/// What recover() did at start-up.
struct Recovery {
  int requeued = 0;              // running jobs put back in the queue
  int failed = 0;                // running jobs out of attempts
  int removed_temporaries = 0;   // temporaries of unfinished durable writes (never acknowledged)
  int quarantined_dirs = 0;      // record directories without a row, moved to `quarantine`
  int quarantined_files = 0;     // frame files without a row, moved to `quarantine`
  std::string quarantine;        // the quarantine's key prefix; empty when nothing was moved
};

/// What reimport_quarantine() did with one quarantined record directory.
struct Reimported {
  std::string quarantine;  // "quarantine/<stamp>"
  Kind kind = Kind::Scan;
  std::string id;
  bool recreated = false;  // the scan's row was made again from its scan.json (state receiving)
  int frames = 0;          // frames added back to the scan (their rows committed)
  int left = 0;            // blobs left in the quarantine
  std::string note;        // why blobs were left; empty when none were
};

class Store {
 public:
  /// The single-node store in `data_dir` (created if needed): SQLite and a directory. Throws
  /// std::runtime_error naming the path when it cannot be created or opened, StoreMismatch
  /// when SQLite's quick_check finds the database damaged.
  explicit Store(const std::filesystem::path& data_dir, const StoreOptions& options = {});
  Store(std::unique_ptr<RecordStore> records, std::unique_ptr<BlobStore> blobs,
        const StoreOptions& options = {});
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  /// "records: sqlite /d/fusiond.db; blobs: /d", for the start-up log.
  std::string describe() const;
  const StoreOptions& options() const { return options_; }
  RecordStore& records() { return *records_; }
  BlobStore& blobs() { return *blobs_; }

  /// At start-up, before any worker runs. On a single node: running jobs go back to the queue
  /// (or to failed once they used max_attempts), stray temporaries are removed, and record
  /// directories and frame files no row refers to are moved to quarantine/<stamp>/ (never
  /// deleted); StoreMismatch, moving nothing, when there are more of them than the options
  /// allow. With shared records (PostgreSQL) leases take care of dead workers' jobs and the
  /// blobs are left alone (other nodes' uploads in progress).
  Recovery recover();
  Recovery last_recovery() const;
  /// Puts quarantined scans back (single node, the daemon not serving): a scan whose row is
  /// gone is made again from its scan.json, with the same id, name and spec, in state receiving;
  /// frames whose images and metadata are all there are added to their scan (receiving) in
  /// their upload order, with their timestamps and poses, and leave the quarantine. Frames
  /// without metadata, scans without a row or scan.json, scans no longer receiving and mesh
  /// jobs stay where they are and are reported, with what to do. A crash midway loses nothing
  /// (blobs are copied back before their rows, and removed from the quarantine after).
  std::vector<Reimported> reimport_quarantine();
  /// A PASSIVE checkpoint of SQLite's WAL now; the count of checkpoints so far.
  void checkpoint();
  std::uint64_t checkpoints() const;

  /// A new scan in state receiving.
  Record create_scan(const std::string& name, const nlohmann::json& spec);
  /// A new mesh job, queued, its input stored durably first as input.<extension>.
  Record create_mesh_job(const std::string& name, const nlohmann::json& spec,
                         std::string_view input, const std::string& extension);
  /// The record (NotFound unless it exists with that kind).
  Record get(Kind kind, const std::string& id);
  /// Records of a kind in creation order, optionally of one state, after the record `after`.
  std::vector<Record> list(Kind kind, std::optional<State> state, int limit,
                           const std::optional<std::string>& after);

  /// Stores a frame of a receiving scan: its blobs durably, then its row. Returns the scan's
  /// frame count. NotFound, or Conflict when the scan is no longer receiving (the blobs are
  /// removed again).
  std::int64_t add_frame(const std::string& id, std::string_view depth_png, std::string_view color,
                         const std::string& color_extension, double timestamp,
                         const std::optional<proto::Pose>& pose);
  /// One frame for add_frames: the bytes as they will be stored.
  struct FrameInput {
    std::string depth;                    // a 16-bit PNG, or raw uint16 little-endian
    std::string depth_extension = "png";  // "png" or "raw" (FrameRecord::depth_key ends so)
    std::string color;                    // PNG or JPEG bytes, or empty
    std::string color_extension;          // "png" or "jpg" when colour is given
    double timestamp = 0;
    std::optional<proto::Pose> pose;
  };
  /// Group commit of several frames of a receiving scan (the stream route): every blob is
  /// written and flushed as one batch, then all rows go in one transaction. Returns the
  /// scan's frame count. NotFound, or Conflict when the scan is no longer receiving (the blobs
  /// are removed again). Blobs of a batch interrupted by a crash have no row and are swept by
  /// recover().
  std::int64_t add_frames(const std::string& id, const std::vector<FrameInput>& frames);
  /// The acknowledged frames of a scan, in order.
  std::vector<FrameRecord> frames(const std::string& id);

  /// receiving -> queued (Conflict without frames or in another state).
  Record finish(const std::string& id);
  /// failed -> queued again, its attempts, error and stats cleared (Conflict unless failed).
  Record retry(Kind kind, const std::string& id);
  /// receiving|queued|running -> cancelled (Conflict when already over).
  Record cancel(Kind kind, const std::string& id);
  /// Deletes the record, its frames and then its blobs (NotFound if absent). A running job's
  /// worker notices (still_running turns false).
  void remove(Kind kind, const std::string& id);

  /// Takes the oldest queued job (or one whose worker's lease expired): running, attempts + 1,
  /// its lease (Record::lease) renewed by the heartbeat until complete/fail/requeue. nullopt
  /// when there is nothing to take.
  std::optional<Record> claim_next();
  /// Stage and progress of a claimed job (ignored once it is no longer this claim's).
  void set_progress(const Record& job, const std::string& stage, double progress);
  /// running -> done with statistics; false if it was cancelled, deleted or its lease lost.
  bool complete(const Record& job, const nlohmann::json& stats);
  /// A claimed job -> failed with the reason; false if it is no longer this claim's.
  bool fail(const Record& job, const std::string& error);
  /// A receiving scan (a live scan whose camera failed) -> failed; false if not receiving.
  bool fail(const std::string& id, const std::string& error);
  /// A claimed job back to the queue without using up an attempt (the daemon is stopping).
  void requeue(const Record& job);
  /// Whether the claimed job is still meant to run (exists, running, lease still held).
  bool still_running(const Record& job);

  /// A record's outputs (written by its job before it completes).
  void put_output(Kind kind, const std::string& id, const std::string& name,
                  std::string_view bytes);
  bool has_output(Kind kind, const std::string& id, const std::string& name);
  std::string read_output(Kind kind, const std::string& id, const std::string& name);
  /// An output as a stream with its size, for downloads that never hold it whole.
  BlobReader open_output(Kind kind, const std::string& id, const std::string& name);
  /// Any blob by key (frames: FrameRecord::depth_key); NotFound when absent.
  std::string read_blob(const std::string& key);

  /// Records per state of one kind, for /metrics.
  std::map<State, std::int64_t> count_by_state(Kind kind);
  /// Bytes of blobs stored, for /metrics.
  std::uint64_t bytes_stored() const;
  /// Whether the records and the blobs can be written now (for /readyz); the reason if not.
  std::optional<std::string> check_writable();
  /// Lease renewals since start, and leases this process lost (found taken over on renewal).
  std::uint64_t lease_renewals() const { return renewals_; }
  std::uint64_t leases_lost() const { return lost_; }

  /// Test hook called at each step of a durable write and around commits ("commit",
  /// "committed"); see files.hpp.
  void set_step_hook(StepHook hook);

 private:
  StepHook hook() const;
  void hold(const Record& job);
  void release(const Record& job);
  void heartbeat();

  StoreOptions options_;
  std::unique_ptr<RecordStore> records_;
  std::unique_ptr<BlobStore> blobs_;
  mutable std::mutex recovery_mutex_;
  Recovery last_recovery_;
  mutable std::mutex hook_mutex_;
  StepHook hook_;
  // Leases this process holds (id -> generation), and those the heartbeat found lost.
  std::mutex leases_mutex_;
  std::condition_variable leases_wake_;
  std::map<std::string, std::int64_t> held_;
  std::map<std::string, std::int64_t> lost_ids_;
  bool stopping_ = false;
  std::thread heartbeat_;
  std::atomic<std::uint64_t> renewals_{0}, lost_{0};
};

/// The store fusiond runs on. `records`: empty or "sqlite" for fusiond.db in `data_dir`, or a
/// PostgreSQL URL ("postgresql://user@host:port/db", libpq's syntax). `blobs`: empty for
/// `data_dir`, or a directory (shared by every node). Throws std::invalid_argument for a URL
/// it does not understand, Unavailable when the database cannot be reached.
std::unique_ptr<Store> open_store(const std::filesystem::path& data_dir, const std::string& records,
                                  const std::string& blobs, const StoreOptions& options);

}  // namespace fusion::store
