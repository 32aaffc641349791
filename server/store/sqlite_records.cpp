#include "server/store/sqlite_records.hpp"

#include "server/store/sqlite.hpp"

namespace fusion::store {
namespace {

// Version 1: the tables as the first fusiond made them (no schema_version row).
const char* kSchemaV1 = R"(
CREATE TABLE IF NOT EXISTS records(
  seq INTEGER PRIMARY KEY AUTOINCREMENT,
  id TEXT NOT NULL UNIQUE,
  kind TEXT NOT NULL,
  name TEXT NOT NULL,
  state TEXT NOT NULL,
  stage TEXT NOT NULL DEFAULT '',
  progress REAL NOT NULL DEFAULT 0,
  frames INTEGER NOT NULL DEFAULT 0,
  spec TEXT NOT NULL,
  stats TEXT,
  error TEXT,
  attempts INTEGER NOT NULL DEFAULT 0,
  queued REAL,
  created REAL NOT NULL,
  updated REAL NOT NULL);
CREATE INDEX IF NOT EXISTS records_state ON records(state, queued);
CREATE TABLE IF NOT EXISTS frames(
  record_id TEXT NOT NULL REFERENCES records(id) ON DELETE CASCADE,
  idx INTEGER NOT NULL,
  timestamp REAL NOT NULL,
  pose TEXT,
  depth_file TEXT NOT NULL,
  color_file TEXT,
  PRIMARY KEY(record_id, idx)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS schema_version(version INTEGER NOT NULL);
)";

// Each later version's change; kMigrations[i] takes the schema from version i + 1 to i + 2.
const char* kMigrations[] = {
    // 2: leases (the worker holding a running job, until when, and the fencing token).
    "ALTER TABLE records ADD COLUMN lease_generation INTEGER NOT NULL DEFAULT 0;"
    "ALTER TABLE records ADD COLUMN lease_expires REAL;"
    "ALTER TABLE records ADD COLUMN worker TEXT;",
};
constexpr int kVersion = 1 + static_cast<int>(std::size(kMigrations));

const char* kRecordColumns =
    "id, kind, name, state, stage, progress, frames, spec, stats, error, attempts, created, "
    "updated, lease_generation";

using Stmt = SqliteConnection::Stmt;

Record read_record(const Stmt& s) {
  Record r;
  r.id = s.text(0);
  r.kind = s.text(1) == kind_name(Kind::Mesh) ? Kind::Mesh : Kind::Scan;
  r.name = s.text(2);
  r.state = parse_state(s.text(3)).value_or(State::Failed);
  r.stage = s.text(4);
  r.progress = s.real(5);
  r.frames = s.integer(6);
  r.spec = nlohmann::json::parse(s.text(7));
  if (!s.is_null(8)) r.stats = nlohmann::json::parse(s.text(8));
  r.error = s.text(9);
  r.attempts = static_cast<int>(s.integer(10));
  r.created = s.real(11);
  r.updated = s.real(12);
  r.lease = s.integer(13);
  return r;
}

std::optional<Record> find_in(SqliteConnection& c, const std::string& id) {
  std::string sql = std::string("SELECT ") + kRecordColumns + " FROM records WHERE id = ?";
  auto s = c.prepare(sql.c_str());
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return read_record(s);
}

NotFound not_found(Kind kind, const std::string& id) {
  return NotFound(std::string("no ") + kind_name(kind) + " with id " + id);
}

// Puts the record in the queue (stage "queued", queued now); `reset` also clears what a failed
// run left (progress, attempts, error, stats).
double set_queued(SqliteConnection& c, const std::string& id, bool reset) {
  const double now = now_s();
  auto s = c.prepare(reset ? "UPDATE records SET state = ?, stage = 'queued', progress = 0, "
                             "attempts = 0, error = NULL, stats = NULL, queued = ?, updated = ? "
                             "WHERE id = ?"
                           : "UPDATE records SET state = ?, stage = 'queued', queued = ?, "
                             "updated = ? WHERE id = ?");
  s.bind(1, state_name(kQueued)).bind(2, now).bind(3, now).bind(4, id).step();
  return now;
}

}  // namespace

// A connection borrowed from the pool for one operation.
class SqliteRecordStore::Borrowed {
 public:
  explicit Borrowed(SqliteRecordStore& s) : store_(s), c_(s.acquire()) {}
  ~Borrowed() { store_.release(std::move(c_)); }
  SqliteConnection* operator->() { return c_.get(); }
  SqliteConnection& operator*() { return *c_; }

 private:
  SqliteRecordStore& store_;
  std::unique_ptr<SqliteConnection> c_;
};

SqliteRecordStore::SqliteRecordStore(const fs::path& db, const Options& options)
    : db_(db), options_(options), wal_(std::make_unique<WalPolicy>()) {
  wal_->every_commits = options_.checkpoint_every_commits;
  std::unique_ptr<SqliteConnection> first;
  try {
    first = std::make_unique<SqliteConnection>(db, options_.busy_timeout_ms, wal_.get());
  } catch (const std::exception& e) {
    throw StoreMismatch(std::string(e.what()) +
                        " (is fusiond.db damaged? restore it together with fusiond.db-wal)");
  }
  // A damaged database must not be written to (nor its files swept against wrong rows).
  std::string problems;
  try {
    auto check = first->prepare("PRAGMA quick_check(5)");
    while (check.step())
      if (check.text(0) != "ok") problems += (problems.empty() ? "" : "; ") + check.text(0);
  } catch (const std::exception& e) {
    problems = e.what();
  }
  if (!problems.empty())
    throw StoreMismatch(db.string() + ": the database is damaged (SQLite quick_check: " +
                        problems +
                        "); fusiond will not start on it. Restore fusiond.db together with "
                        "fusiond.db-wal from a backup, or try `sqlite3 fusiond.db .recover`");
  migrate(*first);
  pool_.push_back(std::move(first));
}

SqliteRecordStore::~SqliteRecordStore() = default;

void SqliteRecordStore::migrate(SqliteConnection& c) {
  Transaction t(c);
  c.exec(kSchemaV1);
  int version = 1;
  {
    auto s = c.prepare("SELECT MAX(version) FROM schema_version");
    if (s.step() && !s.is_null(0)) version = static_cast<int>(s.integer(0));
  }
  if (version > kVersion)
    throw StoreMismatch(db_.string() + ": schema version " + std::to_string(version) +
                        " was written by a newer fusiond (this one knows up to " +
                        std::to_string(kVersion) + "); run that version");
  for (int v = version; v < kVersion; ++v) c.exec(kMigrations[v - 1]);
  if (version < kVersion) {
    c.exec("DELETE FROM schema_version");
    auto s = c.prepare("INSERT INTO schema_version(version) VALUES(?)");
    s.bind(1, std::int64_t{kVersion}).step();
  }
  t.commit();
}

std::unique_ptr<SqliteConnection> SqliteRecordStore::acquire() {
  {
    std::lock_guard lock(pool_mutex_);
    if (!pool_.empty()) {
      auto c = std::move(pool_.back());
      pool_.pop_back();
      return c;
    }
  }
  return std::make_unique<SqliteConnection>(db_, options_.busy_timeout_ms, wal_.get());
}

void SqliteRecordStore::release(std::unique_ptr<SqliteConnection> c) {
  std::lock_guard lock(pool_mutex_);
  if (static_cast<int>(pool_.size()) < options_.connections) pool_.push_back(std::move(c));
}

void SqliteRecordStore::insert(const Record& r) {
  Borrowed c(*this);
  auto s = c->prepare(
      "INSERT INTO records(id, kind, name, state, stage, spec, queued, created, updated) "
      "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)");
  s.bind(1, r.id).bind(2, kind_name(r.kind)).bind(3, r.name).bind(4, state_name(r.state));
  s.bind(5, r.stage).bind(6, r.spec.dump());
  if (r.state == kQueued)
    s.bind(7, r.created);
  else
    s.bind_null(7);
  s.bind(8, r.created).bind(9, r.updated).step();
}

std::optional<Record> SqliteRecordStore::find(const std::string& id) {
  Borrowed c(*this);
  return find_in(*c, id);
}

std::vector<Record> SqliteRecordStore::list(Kind kind, std::optional<State> state, int limit,
                                            const std::optional<std::string>& after) {
  Borrowed c(*this);
  std::int64_t after_seq = 0;
  if (after) {
    auto s = c->prepare("SELECT seq FROM records WHERE id = ?");
    s.bind(1, *after);
    if (!s.step()) throw not_found(kind, *after);
    after_seq = s.integer(0);
  }
  std::string sql = std::string("SELECT ") + kRecordColumns +
                    " FROM records WHERE kind = ? AND seq > ? AND (? IS NULL OR state = ?) "
                    "ORDER BY seq LIMIT ?";
  auto s = c->prepare(sql.c_str());
  s.bind(1, kind_name(kind)).bind(2, after_seq);
  if (state)
    s.bind(3, state_name(*state)).bind(4, state_name(*state));
  else
    s.bind_null(3).bind_null(4);
  s.bind(5, static_cast<std::int64_t>(limit));
  std::vector<Record> out;
  while (s.step()) out.push_back(read_record(s));
  return out;
}

std::int64_t SqliteRecordStore::add_frames(const std::string& id,
                                           const std::vector<FrameRow>& rows) {
  Borrowed c(*this);
  Transaction t(*c);
  auto r = find_in(*c, id);
  if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
  if (r->state != kReceiving)
    throw Conflict("scan " + id + " is " + state_name(r->state) + ", not receiving frames");
  std::int64_t index = r->frames;
  if (rows.empty()) return index;
  auto ins = c->prepare(
      "INSERT INTO frames(record_id, idx, timestamp, pose, depth_file, color_file) "
      "VALUES(?, ?, ?, ?, ?, ?)");
  for (const FrameRow& f : rows) {
    ins.reset();
    ins.bind(1, id).bind(2, index++).bind(3, f.timestamp);
    if (f.pose)
      ins.bind(4, nlohmann::json(*f.pose).dump());
    else
      ins.bind_null(4);
    ins.bind(5, f.depth_name);
    if (f.color_name.empty())
      ins.bind_null(6);
    else
      ins.bind(6, f.color_name);
    ins.step();
  }
  auto up = c->prepare("UPDATE records SET frames = ?, updated = ? WHERE id = ?");
  up.bind(1, index).bind(2, now_s()).bind(3, id).step();
  t.commit();
  return index;
}

std::vector<FrameRow> SqliteRecordStore::frames(const std::string& id) {
  Borrowed c(*this);
  auto s = c->prepare(
      "SELECT idx, timestamp, pose, depth_file, color_file FROM frames WHERE record_id = ? "
      "ORDER BY idx");
  s.bind(1, id);
  std::vector<FrameRow> out;
  while (s.step()) {
    FrameRow f;
    f.index = s.integer(0);
    f.timestamp = s.real(1);
    if (!s.is_null(2)) f.pose = nlohmann::json::parse(s.text(2)).get<proto::Pose>();
    f.depth_name = s.text(3);
    if (!s.is_null(4)) f.color_name = s.text(4);
    out.push_back(std::move(f));
  }
  return out;
}

Record SqliteRecordStore::finish(const std::string& id) {
  Borrowed c(*this);
  Transaction t(*c);
  auto r = find_in(*c, id);
  if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
  if (r->state != kReceiving)
    throw Conflict("scan " + id + " is already " + state_name(r->state));
  if (r->frames == 0) throw Conflict("scan " + id + " has no frames to reconstruct");
  const double now = set_queued(*c, id, false);
  t.commit();
  r->state = kQueued;
  r->stage = "queued";
  r->updated = now;
  return *r;
}

Record SqliteRecordStore::retry(Kind kind, const std::string& id) {
  Borrowed c(*this);
  Transaction t(*c);
  auto r = find_in(*c, id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  if (r->state != kFailed)
    throw Conflict(std::string(kind_name(kind)) + " " + id + " is " + state_name(r->state) +
                   "; only a failed one can be retried");
  set_queued(*c, id, true);
  t.commit();
  return *find_in(*c, id);
}

Record SqliteRecordStore::cancel(Kind kind, const std::string& id) {
  Borrowed c(*this);
  Transaction t(*c);
  auto r = find_in(*c, id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  if (r->state == kDone || r->state == kFailed || r->state == kCancelled)
    throw Conflict(std::string(kind_name(kind)) + " " + id + " is already " +
                   state_name(r->state));
  const double now = now_s();
  auto s = c->prepare("UPDATE records SET state = ?, updated = ? WHERE id = ?");
  s.bind(1, state_name(kCancelled)).bind(2, now).bind(3, id).step();
  t.commit();
  r->state = kCancelled;
  r->updated = now;
  return *r;
}

void SqliteRecordStore::remove(Kind kind, const std::string& id) {
  Borrowed c(*this);
  Transaction t(*c);
  auto r = find_in(*c, id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  auto s = c->prepare("DELETE FROM records WHERE id = ?");
  s.bind(1, id).step();
  t.commit();
}

std::optional<Record> SqliteRecordStore::claim(const std::string& worker, double lease_s,
                                               int max_attempts) {
  Borrowed c(*this);
  Transaction t(*c);
  const double now = now_s();
  // Jobs whose worker died (lease expired) and that used up their attempts fail here.
  {
    auto s = c->prepare(
        "SELECT id, attempts FROM records WHERE state = ? AND lease_expires < ? AND attempts >= ?");
    s.bind(1, state_name(kRunning)).bind(2, now).bind(3, std::int64_t{max_attempts});
    std::vector<std::pair<std::string, std::int64_t>> dead;
    while (s.step()) dead.emplace_back(s.text(0), s.integer(1));
    for (const auto& [id, attempts] : dead) {
      auto f = c->prepare("UPDATE records SET state = ?, error = ?, updated = ? WHERE id = ?");
      f.bind(1, state_name(kFailed));
      f.bind(2, "the worker running this job stopped " + std::to_string(attempts) +
                    " times (its lease expired); not retried again");
      f.bind(3, now).bind(4, id).step();
    }
  }
  auto s = c->prepare(
      "SELECT id FROM records WHERE state = ? OR (state = ? AND lease_expires < ?) "
      "ORDER BY queued, seq LIMIT 1");
  s.bind(1, state_name(kQueued)).bind(2, state_name(kRunning)).bind(3, now);
  if (!s.step()) {
    t.commit();
    return std::nullopt;
  }
  const std::string id = s.text(0);
  auto up = c->prepare(
      "UPDATE records SET state = ?, stage = 'starting', progress = 0, attempts = attempts + 1, "
      "lease_generation = lease_generation + 1, lease_expires = ?, worker = ?, updated = ? "
      "WHERE id = ?");
  up.bind(1, state_name(kRunning)).bind(2, now + lease_s).bind(3, worker).bind(4, now);
  up.bind(5, id).step();
  auto r = find_in(*c, id);
  t.commit();
  return r;
}

bool SqliteRecordStore::renew(const JobLease& job, double lease_s) {
  Borrowed c(*this);
  auto s = c->prepare("UPDATE records SET lease_expires = ? WHERE id = ? AND state = ? AND "
                      "lease_generation = ?");
  s.bind(1, now_s() + lease_s).bind(2, job.id).bind(3, state_name(kRunning));
  s.bind(4, job.generation).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::set_progress(const JobLease& job, const std::string& stage,
                                     double progress) {
  Borrowed c(*this);
  auto s = c->prepare(
      "UPDATE records SET stage = ?, progress = ?, updated = ? WHERE id = ? AND state = ? AND "
      "lease_generation = ?");
  s.bind(1, stage).bind(2, progress).bind(3, now_s()).bind(4, job.id);
  s.bind(5, state_name(kRunning)).bind(6, job.generation).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::complete(const JobLease& job, const nlohmann::json& stats) {
  Borrowed c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = ?, stage = 'done', progress = 1, stats = ?, updated = ?, "
      "lease_expires = NULL WHERE id = ? AND state = ? AND lease_generation = ?");
  s.bind(1, state_name(kDone)).bind(2, stats.dump()).bind(3, now_s()).bind(4, job.id);
  s.bind(5, state_name(kRunning)).bind(6, job.generation).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::fail(const JobLease& job, const std::string& error) {
  Borrowed c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = ?, error = ?, updated = ?, lease_expires = NULL "
      "WHERE id = ? AND state = ? AND lease_generation = ?");
  s.bind(1, state_name(kFailed)).bind(2, error).bind(3, now_s()).bind(4, job.id);
  s.bind(5, state_name(kRunning)).bind(6, job.generation).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::fail_receiving(const std::string& id, const std::string& error) {
  Borrowed c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = ?, error = ?, updated = ? WHERE id = ? AND state = ?");
  s.bind(1, state_name(kFailed)).bind(2, error).bind(3, now_s()).bind(4, id);
  s.bind(5, state_name(kReceiving)).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::requeue(const JobLease& job) {
  Borrowed c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = ?, stage = 'queued', progress = 0, "
      "attempts = MAX(attempts - 1, 0), lease_expires = NULL, updated = ? "
      "WHERE id = ? AND state = ? AND lease_generation = ?");
  s.bind(1, state_name(kQueued)).bind(2, now_s()).bind(3, job.id);
  s.bind(4, state_name(kRunning)).bind(5, job.generation).step();
  return c->changes() == 1;
}

bool SqliteRecordStore::still_running(const JobLease& job) {
  Borrowed c(*this);
  auto s = c->prepare("SELECT 1 FROM records WHERE id = ? AND state = ? AND lease_generation = ?");
  s.bind(1, job.id).bind(2, state_name(kRunning)).bind(3, job.generation);
  return s.step();
}

RecordStore::Requeued SqliteRecordStore::requeue_all_running(int max_attempts) {
  Requeued out;
  Borrowed c(*this);
  Transaction t(*c);
  auto s = c->prepare("SELECT id, attempts FROM records WHERE state = ?");
  s.bind(1, state_name(kRunning));
  std::vector<std::pair<std::string, int>> running;
  while (s.step()) running.emplace_back(s.text(0), static_cast<int>(s.integer(1)));
  const double now = now_s();
  for (const auto& [id, attempts] : running) {
    if (attempts >= max_attempts) {
      auto f = c->prepare(
          "UPDATE records SET state = ?, error = ?, lease_expires = NULL, updated = ? WHERE id = ?");
      f.bind(1, state_name(kFailed));
      f.bind(2, "the daemon stopped during this job " + std::to_string(attempts) +
                    " times; not retried again");
      f.bind(3, now).bind(4, id).step();
      ++out.failed;
    } else {
      auto q = c->prepare(
          "UPDATE records SET state = ?, stage = 'queued', progress = 0, queued = ?, "
          "lease_expires = NULL, updated = ? WHERE id = ?");
      q.bind(1, state_name(kQueued)).bind(2, now).bind(3, now).bind(4, id).step();
      ++out.requeued;
    }
  }
  t.commit();
  return out;
}

std::set<std::string> SqliteRecordStore::ids() {
  Borrowed c(*this);
  std::set<std::string> out;
  auto all = c->prepare("SELECT id FROM records");
  while (all.step()) out.insert(all.text(0));
  return out;
}

std::map<std::string, std::set<std::string>> SqliteRecordStore::frame_names() {
  Borrowed c(*this);
  std::map<std::string, std::set<std::string>> out;
  auto fr = c->prepare("SELECT record_id, depth_file, color_file FROM frames");
  while (fr.step()) {
    out[fr.text(0)].insert(fr.text(1));
    if (!fr.is_null(2)) out[fr.text(0)].insert(fr.text(2));
  }
  return out;
}

std::map<State, std::int64_t> SqliteRecordStore::count_by_state(Kind kind) {
  Borrowed c(*this);
  auto s = c->prepare("SELECT state, COUNT(*) FROM records WHERE kind = ? GROUP BY state");
  s.bind(1, kind_name(kind));
  std::map<State, std::int64_t> out;
  for (State st : kStates) out[st] = 0;
  while (s.step())
    if (auto st = parse_state(s.text(0))) out[*st] = s.integer(1);
  return out;
}

std::optional<std::string> SqliteRecordStore::check_writable() {
  try {
    Borrowed c(*this);
    Transaction t(*c);
    c->exec("CREATE TEMP TABLE IF NOT EXISTS readyz(x)");
    t.commit();
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

void SqliteRecordStore::checkpoint() {
  Borrowed c(*this);
  if (c->checkpoint()) ++wal_->checkpoints;
}

std::uint64_t SqliteRecordStore::checkpoints() const {
  return wal_->checkpoints;
}

}  // namespace fusion::store
