#pragma once
// The SQLite record store's plumbing (not a public header): one pooled connection with its
// statement helpers, the BEGIN IMMEDIATE transaction, and the WAL checkpoint policy every
// connection's commit hook applies.

#include <sqlite3.h>

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "server/store/files.hpp"
#include "server/store/types.hpp"

namespace fusion::store {

namespace fs = std::filesystem;

/// Commits counted over all connections; a PASSIVE checkpoint every `every_commits` of them.
struct WalPolicy {
  int every_commits = 0;
  std::atomic<std::uint64_t> commits{0};
  std::atomic<std::uint64_t> checkpoints{0};
};

// One SQLite connection and the statement helpers the store uses.
class SqliteConnection {
 public:
  SqliteConnection(const fs::path& db_path, int busy_timeout_ms, WalPolicy* wal) {
    int rc =
        sqlite3_open_v2(db_path.c_str(), &db_,
                        SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX, nullptr);
    if (rc != SQLITE_OK) {
      std::string message = db_path.string() + ": cannot open the database: ";
      message += db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
      sqlite3_close(db_);
      db_ = nullptr;
      throw std::runtime_error(message);
    }
    sqlite3_busy_timeout(db_, busy_timeout_ms);
    // WAL: readers never block the writer; synchronous=FULL: a commit is on disk when it returns.
    exec("PRAGMA journal_mode=WAL");
    exec("PRAGMA synchronous=FULL");
    exec("PRAGMA foreign_keys=ON");
    if (wal && wal->every_commits > 0) sqlite3_wal_hook(db_, &SqliteConnection::on_commit, wal);
  }
  ~SqliteConnection() { sqlite3_close(db_); }

  void exec(const char* sql) {
    char* err = nullptr;
    if (const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &err); rc != SQLITE_OK) {
      std::string message = std::string("database: ") + (err ? err : "error") + " in " + sql;
      sqlite3_free(err);
      if (rc == SQLITE_FULL) throw StorageFull(message);
      throw std::runtime_error(message);
    }
  }

  // A prepared statement, finalized on destruction.
  class Stmt {
   public:
    Stmt(sqlite3* db, const char* sql) : db_(db) {
      if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
        throw std::runtime_error(std::string("database: ") + sqlite3_errmsg(db) + " in " + sql);
    }
    ~Stmt() { sqlite3_finalize(s_); }
    Stmt& bind(int i, const std::string& v) {
      sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
      return *this;
    }
    Stmt& bind(int i, const char* v) { return bind(i, std::string(v)); }
    Stmt& bind(int i, double v) {
      sqlite3_bind_double(s_, i, v);
      return *this;
    }
    Stmt& bind(int i, std::int64_t v) {
      sqlite3_bind_int64(s_, i, v);
      return *this;
    }
    Stmt& bind_null(int i) {
      sqlite3_bind_null(s_, i);
      return *this;
    }
    // Ready to run again with new bindings.
    void reset() {
      sqlite3_reset(s_);
      sqlite3_clear_bindings(s_);
    }
    // True while there is a row.
    bool step() {
      int rc = sqlite3_step(s_);
      if (rc == SQLITE_ROW) return true;
      if (rc == SQLITE_DONE) return false;
      const std::string message = std::string("database: ") + sqlite3_errmsg(db_);
      if (rc == SQLITE_FULL) throw StorageFull(message);
      throw std::runtime_error(message);
    }
    std::string text(int c) const {
      auto p = sqlite3_column_text(s_, c);
      return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(s_, c)) : "";
    }
    bool is_null(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
    double real(int c) const { return sqlite3_column_double(s_, c); }
    std::int64_t integer(int c) const { return sqlite3_column_int64(s_, c); }

   private:
    sqlite3* db_;
    sqlite3_stmt* s_ = nullptr;
  };

  Stmt prepare(const char* sql) { return Stmt(db_, sql); }

  /// Copies the WAL's committed pages into the database without waiting for readers; true when
  /// every page went in.
  bool checkpoint() {
    int log = 0, done = 0;
    const int rc = sqlite3_wal_checkpoint_v2(db_, nullptr, SQLITE_CHECKPOINT_PASSIVE, &log, &done);
    return rc == SQLITE_OK && log == done;
  }
  int changes() const { return sqlite3_changes(db_); }

 private:
  // SQLite's commit hook (which replaces its 1000-page auto-checkpoint): a PASSIVE checkpoint
  // every wal->every_commits commits of any connection, and at 1000 pages as before.
  static int on_commit(void* arg, sqlite3* db, const char* schema, int pages) {
    auto* wal = static_cast<WalPolicy*>(arg);
    const std::uint64_t n = ++wal->commits;
    if (n % static_cast<std::uint64_t>(wal->every_commits) == 0 || pages >= 1000) {
      if (sqlite3_wal_checkpoint_v2(db, schema, SQLITE_CHECKPOINT_PASSIVE, nullptr, nullptr) ==
          SQLITE_OK)
        ++wal->checkpoints;
    }
    return SQLITE_OK;
  }

  sqlite3* db_ = nullptr;
};

// BEGIN IMMEDIATE ... COMMIT, rolled back if not committed.
class Transaction {
 public:
  explicit Transaction(SqliteConnection& c) : c_(c) { c_.exec("BEGIN IMMEDIATE"); }
  ~Transaction() {
    if (!done_) {
      try {
        c_.exec("ROLLBACK");
      } catch (...) {
      }
    }
  }
  void commit() {
    c_.exec("COMMIT");
    done_ = true;
  }

 private:
  SqliteConnection& c_;
  bool done_ = false;
};


}  // namespace fusion::store
