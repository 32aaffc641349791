#pragma once
// SqliteRecordStore: the record store of a single node, fusiond.db (WAL mode) in the data
// directory. A small pool of connections; writers take BEGIN IMMEDIATE and wait up to
// busy_timeout for each other; synchronous=FULL, so a commit is on disk when it returns.

#include <filesystem>
#include <memory>
#include <mutex>
#include <vector>

#include "server/store/record_store.hpp"

namespace fusion::store {

class SqliteConnection;
struct WalPolicy;

class SqliteRecordStore : public RecordStore {
 public:
  struct Options {
    int busy_timeout_ms = 10000;
    int connections = 8;
    int checkpoint_every_commits = 32;  // 0: SQLite's default of 1000 pages
  };
  /// Opens (creating and migrating if needed) `db`. StoreMismatch when SQLite cannot open it or
  /// its quick_check finds it damaged, or it was written by a newer fusiond.
  SqliteRecordStore(const std::filesystem::path& db, const Options& options);
  ~SqliteRecordStore() override;

  std::string describe() const override { return "sqlite " + db_.string(); }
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
  void checkpoint() override;
  std::uint64_t checkpoints() const override;

 private:
  class Borrowed;
  std::unique_ptr<SqliteConnection> acquire();
  void release(std::unique_ptr<SqliteConnection> c);
  void migrate(SqliteConnection& c);

  std::filesystem::path db_;
  Options options_;
  std::unique_ptr<WalPolicy> wal_;  // before pool_: connections refer to it
  std::mutex pool_mutex_;
  std::vector<std::unique_ptr<SqliteConnection>> pool_;
};

}  // namespace fusion::store
