#pragma once
// PostgresRecordStore: the record store shared by many fusiond processes on many machines,
// through libpq. The schema is SQLite's (records, frames, schema_version), created and migrated
// by whichever process comes first (under an advisory lock). Claims take the oldest queued job
// with SELECT ... FOR UPDATE SKIP LOCKED, so concurrent workers never wait for or take the same
// row; lease times are the database's clock, so nodes' clocks need not agree. A connection the
// server dropped (a restart, a failover) is reopened and the operation tried again for up to
// Options::retry_s (an operation whose commit was lost with the connection may run twice:
// every one is a state move or a fenced update, which a second run refuses or repeats).

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/store/record_store.hpp"

namespace fusion::store {

class PostgresRecordStore : public RecordStore {
 public:
  struct Options {
    int connections = 8;      // pooled connections kept open
    int connect_timeout_s = 5;
    // How long an operation keeps retrying while the server is unreachable or restarting
    // (fresh connections, backing off from 50 ms to 500 ms) before it throws Unavailable.
    double retry_s = 5;
  };
  /// Connects to `url` (libpq's URI or key=value syntax) and creates or migrates the schema.
  /// Unavailable, with libpq's reason, when it cannot connect; StoreMismatch when the schema is
  /// newer than this fusiond knows.
  PostgresRecordStore(const std::string& url, const Options& options);
  ~PostgresRecordStore() override;

  std::string describe() const override { return "postgresql " + where_; }
  bool shared() const override { return true; }
  void insert(const Record& r) override;
  std::optional<Record> find(const std::string& id) override;
  std::vector<Record> list(Kind kind, std::optional<State> state, int limit,
                           const std::optional<std::string>& after) override;
  std::int64_t add_frames(const std::string& id, const std::vector<FrameRow>& rows) override;
  std::vector<FrameRow> frames(const std::string& id) override;
  Record finish(const std::string& id) override;
  Record retry(Kind kind, const std::string& id) override;
  Record cancel(Kind kind, const std::string& id) override;
  void remove(Kind kind, const std::string& id) override;
  std::optional<Record> claim(const std::string& worker, double lease_s,
                              int max_attempts) override;
  bool renew(const JobLease& job, double lease_s) override;
  bool set_progress(const JobLease& job, const std::string& stage, double progress) override;
  bool complete(const JobLease& job, const nlohmann::json& stats) override;
  bool fail(const JobLease& job, const std::string& error) override;
  bool fail_receiving(const std::string& id, const std::string& error) override;
  bool requeue(const JobLease& job) override;
  bool still_running(const JobLease& job) override;
  Requeued requeue_all_running(int max_attempts) override;
  std::set<std::string> ids() override;
  std::map<std::string, std::set<std::string>> frame_names() override;
  std::map<State, std::int64_t> count_by_state(Kind kind) override;
  std::optional<std::string> check_writable() override;

  /// Connections reopened after the server dropped them (for tests and logs).
  int reconnects() const;

  class Connection;

 private:
  // Runs `f` on a pooled connection; once more on a fresh one if the server dropped it.
  template <class F>
  auto with(F&& f);
  std::unique_ptr<Connection> acquire();
  void release(std::unique_ptr<Connection> c);

  std::string url_, where_;
  Options options_;
  std::mutex pool_mutex_;
  std::vector<std::unique_ptr<Connection>> pool_;
  int reconnects_ = 0;
};

}  // namespace fusion::store
