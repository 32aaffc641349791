#pragma once
// RecordStore: scans, mesh jobs, frames' metadata, job states and the leases workers hold on
// running jobs. Two implementations share one schema: SQLite in the data directory (one node)
// and PostgreSQL (many nodes). Every method is safe to call from several threads at once and
// is one transaction.
//
// Leases: claim() hands a queued job (or a running one whose lease expired: its worker died)
// to a worker with a new lease generation, the fencing token, kept in Record::lease. Only the
// holder of the current generation can renew, report progress, complete, fail or requeue the
// job; a worker that lost its lease (expired, taken over) is refused (false) and must drop the
// job without writing anything a client could see as its result.

#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "server/store/types.hpp"

namespace fusion::store {

/// A frame's metadata as the record store keeps it: the blobs' file names within the scan's
/// frames/ (color empty when none).
struct FrameRow {
  std::int64_t index = 0;
  double timestamp = 0;
  std::optional<proto::Pose> pose;
  std::string depth_name, color_name;
};

/// The job a worker holds: its id and the fencing token its claim got.
struct JobLease {
  std::string id;
  std::int64_t generation = 0;
};

class RecordStore {
 public:
  virtual ~RecordStore() = default;
  /// "sqlite /var/lib/fusiond/fusiond.db", "postgresql host:port/db": for logs.
  virtual std::string describe() const = 0;
  /// Whether other processes (other nodes) may use the same records: then start-up must not
  /// requeue running jobs nor sweep blobs, as those may be another node's work in progress.
  virtual bool shared() const { return false; }

  /// Inserts a new record as given (receiving, or queued for a mesh job).
  virtual void insert(const Record& r) = 0;
  virtual std::optional<Record> find(const std::string& id) = 0;
  /// Records of a kind in creation order, optionally of one state, after the record `after`
  /// (NotFound when that one does not exist).
  virtual std::vector<Record> list(Kind kind, std::optional<State> state, int limit,
                                   const std::optional<std::string>& after) = 0;

  /// Appends frames to a receiving scan, numbering them from its count; the new count.
  /// NotFound, or Conflict when the scan is not receiving.
  virtual std::int64_t add_frames(const std::string& id, const std::vector<FrameRow>& rows) = 0;
  virtual std::vector<FrameRow> frames(const std::string& id) = 0;

  /// receiving -> queued (Conflict without frames or in another state).
  virtual Record finish(const std::string& id) = 0;
  /// failed -> queued, attempts, error and stats cleared (Conflict unless failed).
  virtual Record retry(Kind kind, const std::string& id) = 0;
  /// receiving|queued|running -> cancelled (Conflict when already over).
  virtual Record cancel(Kind kind, const std::string& id) = 0;
  /// Deletes the record and its frames (NotFound if absent).
  virtual void remove(Kind kind, const std::string& id) = 0;

  /// Takes the oldest queued job, or a running one whose lease expired, for `worker`: running,
  /// attempts + 1, a new lease generation valid `lease_s` seconds. An expired job that already
  /// used `max_attempts` is failed instead. nullopt when there is nothing to take.
  virtual std::optional<Record> claim(const std::string& worker, double lease_s,
                                      int max_attempts) = 0;
  /// Extends the lease by `lease_s` from now; false when it is no longer this generation's.
  virtual bool renew(const JobLease& job, double lease_s) = 0;
  virtual bool set_progress(const JobLease& job, const std::string& stage, double progress) = 0;
  /// running -> done with statistics, if the lease is still held.
  virtual bool complete(const JobLease& job, const nlohmann::json& stats) = 0;
  /// running -> failed with the reason, if the lease is still held.
  virtual bool fail(const JobLease& job, const std::string& error) = 0;
  /// receiving -> failed (a live scan whose camera failed).
  virtual bool fail_receiving(const std::string& id, const std::string& error) = 0;
  /// running -> queued without using up an attempt (the worker is stopping, not crashing).
  virtual bool requeue(const JobLease& job) = 0;
  /// Whether the job is running under this lease.
  virtual bool still_running(const JobLease& job) = 0;

  struct Requeued {
    int requeued = 0, failed = 0;
  };
  /// Every running job back to the queue, or failed once it used max_attempts: what a single
  /// node does at start-up, when no other process can be running them.
  virtual Requeued requeue_all_running(int max_attempts) = 0;

  /// Every record id, and each scan's frame file names (for start-up recovery).
  virtual std::set<std::string> ids() = 0;
  virtual std::map<std::string, std::set<std::string>> frame_names() = 0;
  /// Records per state of one kind, for /metrics.
  virtual std::map<State, std::int64_t> count_by_state(Kind kind) = 0;
  /// nullopt when a write transaction can be taken now, else why not (for /readyz).
  virtual std::optional<std::string> check_writable() = 0;

  /// SQLite's WAL checkpoints (nothing elsewhere).
  virtual void checkpoint() {}
  virtual std::uint64_t checkpoints() const { return 0; }
};

}  // namespace fusion::store
