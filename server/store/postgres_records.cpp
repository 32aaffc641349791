#include "server/store/postgres_records.hpp"

#include <algorithm>
#include <chrono>
#include <iterator>
#include <thread>

#include "server/store/postgres_conn.hpp"

namespace fusion::store {
namespace {

// Version 1: SQLite's first tables in PostgreSQL's types.
const char* kSchemaV1 = R"(
CREATE TABLE IF NOT EXISTS records(
  seq BIGSERIAL PRIMARY KEY,
  id TEXT NOT NULL UNIQUE,
  kind TEXT NOT NULL,
  name TEXT NOT NULL,
  state TEXT NOT NULL,
  stage TEXT NOT NULL DEFAULT '',
  progress DOUBLE PRECISION NOT NULL DEFAULT 0,
  frames BIGINT NOT NULL DEFAULT 0,
  spec TEXT NOT NULL,
  stats TEXT,
  error TEXT,
  attempts INTEGER NOT NULL DEFAULT 0,
  queued DOUBLE PRECISION,
  created DOUBLE PRECISION NOT NULL,
  updated DOUBLE PRECISION NOT NULL);
CREATE INDEX IF NOT EXISTS records_state ON records(state, queued);
CREATE TABLE IF NOT EXISTS frames(
  record_id TEXT NOT NULL REFERENCES records(id) ON DELETE CASCADE,
  idx BIGINT NOT NULL,
  timestamp DOUBLE PRECISION NOT NULL,
  pose TEXT,
  depth_file TEXT NOT NULL,
  color_file TEXT,
  PRIMARY KEY(record_id, idx));
CREATE TABLE IF NOT EXISTS schema_version(version INTEGER NOT NULL);
)";

// kMigrations[i] takes the schema from version i + 1 to i + 2 (as in sqlite_records.cpp).
const char* kMigrations[] = {
    "ALTER TABLE records ADD COLUMN lease_generation BIGINT NOT NULL DEFAULT 0,"
    " ADD COLUMN lease_expires DOUBLE PRECISION, ADD COLUMN worker TEXT",
};
constexpr int kVersion = 1 + static_cast<int>(std::size(kMigrations));
// Any constant shared by every fusiond: the advisory lock that serializes migrations.
constexpr const char* kMigrationLock = "SELECT pg_advisory_xact_lock(7366105)";

// The database's clock, in the records' unit (seconds since the epoch): leases are compared
// against one clock whichever node wrote them.
#define DB_NOW "EXTRACT(EPOCH FROM clock_timestamp())"

const char* kColumns =
    "id, kind, name, state, stage, progress, frames, spec, stats, error, attempts, created, "
    "updated, lease_generation";

Record read_record(const PgResult& r, int row) {
  Record out;
  out.id = r.text(row, 0);
  out.kind = r.text(row, 1) == kind_name(Kind::Mesh) ? Kind::Mesh : Kind::Scan;
  out.name = r.text(row, 2);
  out.state = parse_state(r.text(row, 3)).value_or(State::Failed);
  out.stage = r.text(row, 4);
  out.progress = r.real(row, 5);
  out.frames = r.integer(row, 6);
  out.spec = nlohmann::json::parse(r.text(row, 7));
  if (!r.is_null(row, 8)) out.stats = nlohmann::json::parse(r.text(row, 8));
  out.error = r.text(row, 9);
  out.attempts = static_cast<int>(r.integer(row, 10));
  out.created = r.real(row, 11);
  out.updated = r.real(row, 12);
  out.lease = r.integer(row, 13);
  return out;
}

std::string select_where(const char* where) {
  return std::string("SELECT ") + kColumns + " FROM records WHERE " + where;
}

std::optional<Record> find_in(PostgresRecordStore::Connection& c, const std::string& id,
                              bool lock = false) {
  const std::string sql = select_where("id = $1") + (lock ? " FOR UPDATE" : "");
  PgResult r = c.exec(sql.c_str(), {id});
  if (r.rows() == 0) return std::nullopt;
  return read_record(r, 0);
}

NotFound not_found(Kind kind, const std::string& id) {
  return NotFound(std::string("no ") + kind_name(kind) + " with id " + id);
}

Param st(State s) {
  return std::string(state_name(s));
}

// BEGIN ... COMMIT, rolled back if not committed (quietly: the connection may be gone).
class Tx {
 public:
  explicit Tx(PostgresRecordStore::Connection& c) : c_(c) { c_.exec("BEGIN"); }
  ~Tx() {
    if (!done_ && c_.ok()) {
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
  PostgresRecordStore::Connection& c_;
  bool done_ = false;
};

}  // namespace

PostgresRecordStore::PostgresRecordStore(const std::string& url, const Options& options)
    : url_(url), options_(options) {
  auto c = std::make_unique<Connection>(url_, options_.connect_timeout_s);
  where_ = std::string(PQhost(c->raw())) + ":" + PQport(c->raw()) + "/" + PQdb(c->raw());
  {
    Tx t(*c);
    c->exec(kMigrationLock);
    c->script(kSchemaV1);
    PgResult v = c->exec("SELECT MAX(version) FROM schema_version");
    const int version = v.is_null(0, 0) ? 1 : static_cast<int>(v.integer(0, 0));
    if (version > kVersion)
      throw StoreMismatch("postgresql " + where_ + ": schema version " + std::to_string(version) +
                          " was written by a newer fusiond (this one knows up to " +
                          std::to_string(kVersion) + "); run that version");
    for (int i = version; i < kVersion; ++i) c->exec(kMigrations[i - 1]);
    if (version < kVersion) {
      c->exec("DELETE FROM schema_version");
      c->exec("INSERT INTO schema_version(version) VALUES($1)", {num(kVersion)});
    }
    t.commit();
  }
  pool_.push_back(std::move(c));
}

PostgresRecordStore::~PostgresRecordStore() = default;

std::unique_ptr<PostgresRecordStore::Connection> PostgresRecordStore::acquire() {
  {
    std::lock_guard lock(pool_mutex_);
    while (!pool_.empty()) {
      auto c = std::move(pool_.back());
      pool_.pop_back();
      if (c->ok()) return c;
    }
  }
  return std::make_unique<Connection>(url_, options_.connect_timeout_s);
}

void PostgresRecordStore::release(std::unique_ptr<Connection> c) {
  std::lock_guard lock(pool_mutex_);
  // Only a connection outside any transaction goes back (a failed ROLLBACK leaves one open).
  if (c && c->ok() && PQtransactionStatus(c->raw()) == PQTRANS_IDLE &&
      static_cast<int>(pool_.size()) < options_.connections)
    pool_.push_back(std::move(c));
}

int PostgresRecordStore::reconnects() const {
  return reconnects_;
}

template <class F>
auto PostgresRecordStore::with(F&& f) {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration<double>(options_.retry_s);
  auto pause = std::chrono::milliseconds(50);
  auto wait_or_throw = [&](const std::string& why) {
    if (std::chrono::steady_clock::now() + pause > deadline) throw Unavailable(why);
    std::this_thread::sleep_for(pause);
    pause = std::min(pause * 2, std::chrono::milliseconds(500));
  };
  for (;;) {
    std::unique_ptr<Connection> c;
    try {
      c = acquire();
    } catch (const Unavailable& e) {
      wait_or_throw(e.what());  // the server is restarting or out of reach: a while longer
      continue;
    }
    try {
      if constexpr (std::is_void_v<decltype(f(*c))>) {
        f(*c);
        release(std::move(c));
        return;
      } else {
        auto out = f(*c);
        release(std::move(c));
        return out;
      }
    } catch (const ConnectionLost& e) {
      // The pool's other connections are likely dead too: drop them and reconnect.
      {
        std::lock_guard lock(pool_mutex_);
        pool_.clear();
        ++reconnects_;
      }
      wait_or_throw(e.what());
    } catch (...) {
      release(std::move(c));
      throw;
    }
  }
}

void PostgresRecordStore::insert(const Record& r) {
  with([&](Connection& c) {
    c.exec("INSERT INTO records(id, kind, name, state, stage, spec, queued, created, updated) "
           "VALUES($1, $2, $3, $4, $5, $6, $7, $8, $9)",
           {r.id, std::string(kind_name(r.kind)), r.name, st(r.state), r.stage, r.spec.dump(),
            r.state == kQueued ? num(r.created) : Param{}, num(r.created), num(r.updated)});
  });
}

std::optional<Record> PostgresRecordStore::find(const std::string& id) {
  return with([&](Connection& c) { return find_in(c, id); });
}

std::vector<Record> PostgresRecordStore::list(Kind kind, std::optional<State> state, int limit,
                                              const std::optional<std::string>& after) {
  return with([&](Connection& c) {
    std::int64_t after_seq = 0;
    if (after) {
      PgResult s = c.exec("SELECT seq FROM records WHERE id = $1", {*after});
      if (s.rows() == 0) throw not_found(kind, *after);
      after_seq = s.integer(0, 0);
    }
    const std::string sql =
        select_where("kind = $1 AND seq > $2 AND ($3::text IS NULL OR state = $3) ") +
        "ORDER BY seq LIMIT $4";
    PgResult r = c.exec(sql.c_str(), {std::string(kind_name(kind)), num(after_seq),
                                      state ? st(*state) : Param{}, num(limit)});
    std::vector<Record> out;
    for (int i = 0; i < r.rows(); ++i) out.push_back(read_record(r, i));
    return out;
  });
}

std::int64_t PostgresRecordStore::add_frames(const std::string& id,
                                             const std::vector<FrameRow>& rows) {
  return with([&](Connection& c) {
    Tx t(c);
    auto r = find_in(c, id, true);  // the row lock numbers concurrent writers' frames in turn
    if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
    if (r->state != kReceiving)
      throw Conflict("scan " + id + " is " + state_name(r->state) + ", not receiving frames");
    std::int64_t index = r->frames;
    for (const FrameRow& f : rows)
      c.exec("INSERT INTO frames(record_id, idx, timestamp, pose, depth_file, color_file) "
             "VALUES($1, $2, $3, $4, $5, $6)",
             {id, num(index++), num(f.timestamp),
              f.pose ? Param(nlohmann::json(*f.pose).dump()) : Param{}, f.depth_name,
              f.color_name.empty() ? Param{} : Param(f.color_name)});
    c.exec("UPDATE records SET frames = $1, updated = $2 WHERE id = $3",
           {num(index), num(now_s()), id});
    t.commit();
    return index;
  });
}

std::vector<FrameRow> PostgresRecordStore::frames(const std::string& id) {
  return with([&](Connection& c) {
    PgResult r = c.exec(
        "SELECT idx, timestamp, pose, depth_file, color_file FROM frames WHERE record_id = $1 "
        "ORDER BY idx",
        {id});
    std::vector<FrameRow> out;
    for (int i = 0; i < r.rows(); ++i) {
      FrameRow f;
      f.index = r.integer(i, 0);
      f.timestamp = r.real(i, 1);
      if (!r.is_null(i, 2)) f.pose = nlohmann::json::parse(r.text(i, 2)).get<proto::Pose>();
      f.depth_name = r.text(i, 3);
      if (!r.is_null(i, 4)) f.color_name = r.text(i, 4);
      out.push_back(std::move(f));
    }
    return out;
  });
}

Record PostgresRecordStore::finish(const std::string& id) {
  return with([&](Connection& c) {
    Tx t(c);
    auto r = find_in(c, id, true);
    if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
    if (r->state != kReceiving)
      throw Conflict("scan " + id + " is already " + state_name(r->state));
    if (r->frames == 0) throw Conflict("scan " + id + " has no frames to reconstruct");
    const double now = now_s();
    c.exec("UPDATE records SET state = $1, stage = 'queued', queued = $2, updated = $2 "
           "WHERE id = $3",
           {st(kQueued), num(now), id});
    t.commit();
    r->state = kQueued;
    r->stage = "queued";
    r->updated = now;
    return *r;
  });
}

Record PostgresRecordStore::retry(Kind kind, const std::string& id) {
  return with([&](Connection& c) {
    Tx t(c);
    auto r = find_in(c, id, true);
    if (!r || r->kind != kind) throw not_found(kind, id);
    if (r->state != kFailed)
      throw Conflict(std::string(kind_name(kind)) + " " + id + " is " + state_name(r->state) +
                     "; only a failed one can be retried");
    const double now = now_s();
    c.exec("UPDATE records SET state = $1, stage = 'queued', progress = 0, attempts = 0, "
           "error = NULL, stats = NULL, queued = $2, updated = $2 WHERE id = $3",
           {st(kQueued), num(now), id});
    auto out = find_in(c, id);
    t.commit();
    return *out;
  });
}

Record PostgresRecordStore::cancel(Kind kind, const std::string& id) {
  return with([&](Connection& c) {
    Tx t(c);
    auto r = find_in(c, id, true);
    if (!r || r->kind != kind) throw not_found(kind, id);
    if (r->state == kDone || r->state == kFailed || r->state == kCancelled)
      throw Conflict(std::string(kind_name(kind)) + " " + id + " is already " +
                     state_name(r->state));
    const double now = now_s();
    c.exec("UPDATE records SET state = $1, updated = $2 WHERE id = $3",
           {st(kCancelled), num(now), id});
    t.commit();
    r->state = kCancelled;
    r->updated = now;
    return *r;
  });
}

void PostgresRecordStore::remove(Kind kind, const std::string& id) {
  with([&](Connection& c) {
    PgResult r = c.exec("DELETE FROM records WHERE id = $1 AND kind = $2",
                        {id, std::string(kind_name(kind))});
    if (r.affected() == 0) throw not_found(kind, id);
  });
}

std::optional<Record> PostgresRecordStore::claim(const std::string& worker, double lease_s,
                                                 int max_attempts) {
  return with([&](Connection& c) -> std::optional<Record> {
    // One statement, so one round trip and one commit: first the jobs whose worker died (lease
    // expired) after using up their attempts are failed, then the oldest job nobody holds is
    // taken; rows other claimers locked are skipped, not waited for.
    const std::string sql =
        std::string(
            "WITH dead AS (UPDATE records SET state = $6, lease_expires = NULL, updated = $4, "
            "error = 'the worker running this job stopped ' || attempts || ' times (its lease "
            "expired); not retried again' WHERE id IN (SELECT id FROM records WHERE state = $1 "
            "AND lease_expires < " DB_NOW " AND attempts >= $7 FOR UPDATE SKIP LOCKED) "
            "RETURNING id) "
            "UPDATE records SET state = $1, stage = 'starting', progress = 0, "
            "attempts = attempts + 1, lease_generation = lease_generation + 1, "
            "lease_expires = " DB_NOW " + $2, worker = $3, updated = $4 "
            "WHERE id = (SELECT id FROM records WHERE state = $5 OR (state = $1 AND "
            "lease_expires < " DB_NOW " AND attempts < $7) ORDER BY queued, seq LIMIT 1 "
            "FOR UPDATE SKIP LOCKED) RETURNING ") +
        kColumns;
    PgResult r = c.exec(sql.c_str(), {st(kRunning), num(lease_s), worker, num(now_s()),
                                      st(kQueued), st(kFailed), num(max_attempts)});
    if (r.rows() == 0) return std::nullopt;
    return read_record(r, 0);
  });
}

// Every fenced statement: the job is running ($3) under this claim's lease generation ($2),
// checked in the same statement (one transaction) that writes; its own values follow from $4.
#define FENCED " WHERE id = $1 AND lease_generation = $2 AND state = $3"

namespace {
std::vector<Param> fenced(const JobLease& job, std::vector<Param> more) {
  std::vector<Param> p = {job.id, num(job.generation), st(kRunning)};
  p.insert(p.end(), more.begin(), more.end());
  return p;
}
}  // namespace

bool PostgresRecordStore::renew(const JobLease& job, double lease_s) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET lease_expires = " DB_NOW " + $4" FENCED,
                  fenced(job, {num(lease_s)}))
               .affected() == 1;
  });
}

bool PostgresRecordStore::set_progress(const JobLease& job, const std::string& stage,
                                       double progress) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET stage = $4, progress = $5, updated = $6" FENCED,
                  fenced(job, {stage, num(progress), num(now_s())}))
               .affected() == 1;
  });
}

bool PostgresRecordStore::complete(const JobLease& job, const nlohmann::json& stats) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET state = $4, stage = 'done', progress = 1, stats = $5, "
                  "updated = $6, lease_expires = NULL" FENCED,
                  fenced(job, {st(kDone), stats.dump(), num(now_s())}))
               .affected() == 1;
  });
}

bool PostgresRecordStore::fail(const JobLease& job, const std::string& error) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET state = $4, error = $5, updated = $6, "
                  "lease_expires = NULL" FENCED,
                  fenced(job, {st(kFailed), error, num(now_s())}))
               .affected() == 1;
  });
}

bool PostgresRecordStore::fail_receiving(const std::string& id, const std::string& error) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET state = $1, error = $2, updated = $3 WHERE id = $4 AND "
                  "state = $5",
                  {st(kFailed), error, num(now_s()), id, st(kReceiving)})
               .affected() == 1;
  });
}

bool PostgresRecordStore::requeue(const JobLease& job) {
  return with([&](Connection& c) {
    return c.exec("UPDATE records SET state = $4, stage = 'queued', progress = 0, "
                  "attempts = GREATEST(attempts - 1, 0), lease_expires = NULL, updated = $5" FENCED,
                  fenced(job, {st(kQueued), num(now_s())}))
               .affected() == 1;
  });
}

bool PostgresRecordStore::still_running(const JobLease& job) {
  return with([&](Connection& c) {
    return c.exec("SELECT 1 FROM records" FENCED, fenced(job, {})).rows() == 1;
  });
}

RecordStore::Requeued PostgresRecordStore::requeue_all_running(int max_attempts) {
  return with([&](Connection& c) {
    Requeued out;
    Tx t(c);
    const double now = now_s();
    out.failed = c.exec("UPDATE records SET state = $1, lease_expires = NULL, updated = $2, "
                        "error = 'the daemon stopped during this job ' || attempts || "
                        "' times; not retried again' WHERE state = $3 AND attempts >= $4",
                        {st(kFailed), num(now), st(kRunning), num(max_attempts)})
                     .affected();
    out.requeued = c.exec("UPDATE records SET state = $1, stage = 'queued', progress = 0, "
                          "queued = $2, updated = $2, lease_expires = NULL WHERE state = $3",
                          {st(kQueued), num(now), st(kRunning)})
                       .affected();
    t.commit();
    return out;
  });
}

std::set<std::string> PostgresRecordStore::ids() {
  return with([&](Connection& c) {
    PgResult r = c.exec("SELECT id FROM records");
    std::set<std::string> out;
    for (int i = 0; i < r.rows(); ++i) out.insert(r.text(i, 0));
    return out;
  });
}

std::map<std::string, std::set<std::string>> PostgresRecordStore::frame_names() {
  return with([&](Connection& c) {
    PgResult r = c.exec("SELECT record_id, depth_file, color_file FROM frames");
    std::map<std::string, std::set<std::string>> out;
    for (int i = 0; i < r.rows(); ++i) {
      out[r.text(i, 0)].insert(r.text(i, 1));
      if (!r.is_null(i, 2)) out[r.text(i, 0)].insert(r.text(i, 2));
    }
    return out;
  });
}

std::map<State, std::int64_t> PostgresRecordStore::count_by_state(Kind kind) {
  return with([&](Connection& c) {
    PgResult r = c.exec("SELECT state, COUNT(*) FROM records WHERE kind = $1 GROUP BY state",
                        {std::string(kind_name(kind))});
    std::map<State, std::int64_t> out;
    for (State s : kStates) out[s] = 0;
    for (int i = 0; i < r.rows(); ++i)
      if (auto s = parse_state(r.text(i, 0))) out[*s] = r.integer(i, 1);
    return out;
  });
}

std::optional<std::string> PostgresRecordStore::check_writable() {
  try {
    const bool standby = with([&](Connection& c) {
      return c.exec("SELECT pg_is_in_recovery()").text(0, 0) == "t";
    });
    if (standby) return "postgresql " + where_ + " is a read-only standby";
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

}  // namespace fusion::store
