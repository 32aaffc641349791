#include "server/store/store.hpp"

#include "server/store/sqlite.hpp"

#include <fcntl.h>
#include <sys/statvfs.h>
#include <sqlite3.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <set>
#include <system_error>

namespace fusion::store {
namespace {


std::string random_hex(int bytes) {
  static thread_local std::mt19937_64 rng = [] {
    std::random_device rd;
    std::seed_seq seq{rd(), rd(), rd(), rd(), rd(), rd(), rd(), rd()};
    return std::mt19937_64(seq);
  }();
  static const char* digits = "0123456789abcdef";
  std::string s;
  for (int i = 0; i < bytes; ++i) {
    auto v = static_cast<unsigned>(rng() & 0xff);
    s += digits[v >> 4];
    s += digits[v & 15];
  }
  return s;
}

const char* kSchema = R"(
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
)";

}  // namespace

namespace {

const char* kRecordColumns =
    "id, kind, name, state, stage, progress, frames, spec, stats, error, attempts, created, "
    "updated";

Record read_record(const Store::Connection::Stmt& s) {
  Record r;
  r.id = s.text(0);
  r.kind = s.text(1) == "mesh" ? Kind::Mesh : Kind::Scan;
  r.name = s.text(2);
  r.state = s.text(3);
  r.stage = s.text(4);
  r.progress = s.real(5);
  r.frames = s.integer(6);
  r.spec = nlohmann::json::parse(s.text(7));
  if (!s.is_null(8)) r.stats = nlohmann::json::parse(s.text(8));
  r.error = s.text(9);
  r.attempts = static_cast<int>(s.integer(10));
  r.created = s.real(11);
  r.updated = s.real(12);
  return r;
}

std::optional<Record> find(Store::Connection& c, const std::string& id) {
  std::string sql = std::string("SELECT ") + kRecordColumns + " FROM records WHERE id = ?";
  auto s = c.prepare(sql.c_str());
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return read_record(s);
}

void check_id(const std::string& id) {
  if (!valid_id(id)) throw std::invalid_argument("'" + id + "' is not a valid id");
}

NotFound not_found(Kind kind, const std::string& id) {
  std::string m = "no ";
  m += kind_name(kind);
  m += " with id " + id;
  return NotFound(m);
}

// Puts the record in the queue (stage "queued", queued now); `reset` also clears what a failed
// run left (progress, attempts, error, stats). Returns the time it was queued.
double set_queued(Store::Connection& c, const std::string& id, bool reset) {
  const double now = now_s();
  auto s = c.prepare(reset ? "UPDATE records SET state = 'queued', stage = 'queued', progress = 0, "
                             "attempts = 0, error = NULL, stats = NULL, queued = ?, updated = ? "
                             "WHERE id = ?"
                           : "UPDATE records SET state = 'queued', stage = 'queued', queued = ?, "
                             "updated = ? WHERE id = ?");
  s.bind(1, now).bind(2, now).bind(3, id).step();
  return now;
}

void remove_quietly(const fs::path& p) {
  std::error_code ec;
  fs::remove(p, ec);
}

}  // namespace

double now_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

const char* kind_name(Kind kind) {
  return kind == Kind::Mesh ? "mesh" : "scan";
}

bool valid_id(std::string_view id) {
  if (id.size() != 32) return false;
  for (char ch : id)
    if (!((ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'f'))) return false;
  return true;
}

Store::Store(const fs::path& data_dir, const StoreOptions& options)
    : dir_(data_dir), options_(options), wal_(std::make_unique<WalPolicy>()) {
  wal_->every_commits = options_.checkpoint_every_commits;
  std::error_code ec;
  fs::create_directories(dir_ / "scans", ec);
  if (!ec) fs::create_directories(dir_ / "meshes", ec);
  if (ec)
    throw std::runtime_error(dir_.string() + ": cannot create the data directory: " + ec.message());
  dir_ = fs::canonical(dir_);
  const fs::path db = dir_ / "fusiond.db";
  std::unique_ptr<Connection> first;
  try {
    first = std::make_unique<Connection>(db, options_.busy_timeout_ms, wal_.get());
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
  first->exec(kSchema);
  pool_.push_back(std::move(first));
}

Store::~Store() = default;

std::unique_ptr<Store::Connection> Store::acquire() {
  {
    std::lock_guard lock(pool_mutex_);
    if (!pool_.empty()) {
      auto c = std::move(pool_.back());
      pool_.pop_back();
      return c;
    }
  }
  return std::make_unique<Connection>(dir_ / "fusiond.db", options_.busy_timeout_ms, wal_.get());
}

void Store::release(std::unique_ptr<Connection> c) {
  std::lock_guard lock(pool_mutex_);
  if (static_cast<int>(pool_.size()) < options_.connections) pool_.push_back(std::move(c));
}

void Store::set_step_hook(StepHook hook) {
  std::lock_guard lock(hook_mutex_);
  hook_ = std::move(hook);
}

void Store::write_watched(const fs::path& path, std::string_view bytes, const StepHook& hook) {
  try {
    write_durable(path, bytes, hook);
    storage_full_ = false;
  } catch (const StorageFull&) {
    storage_full_ = true;
    throw;
  }
}

StepHook Store::hook() const {
  std::lock_guard lock(hook_mutex_);
  return hook_;
}

fs::path Store::record_dir(Kind kind, const std::string& id) const {
  check_id(id);
  return dir_ / (kind == Kind::Mesh ? "meshes" : "scans") / id;
}

fs::path Store::output_dir(Kind kind, const std::string& id) const {
  return record_dir(kind, id) / "out";
}

Record Store::create_scan(const std::string& name, const nlohmann::json& spec) {
  Record r;
  r.id = random_hex(16);
  r.kind = Kind::Scan;
  r.name = name;
  r.state = kReceiving;
  r.spec = spec;
  r.created = r.updated = now_s();
  fs::path frames = record_dir(Kind::Scan, r.id) / "frames";
  fs::create_directories(frames);
  fsync_dir(frames.parent_path());
  fsync_dir(frames.parent_path().parent_path());
  Lease c(*this);
  auto s = c->prepare(
      "INSERT INTO records(id, kind, name, state, spec, created, updated) "
      "VALUES(?, 'scan', ?, ?, ?, ?, ?)");
  s.bind(1, r.id).bind(2, name).bind(3, r.state).bind(4, spec.dump()).bind(5, r.created);
  s.bind(6, r.updated).step();
  return r;
}

Record Store::create_mesh_job(const std::string& name, const nlohmann::json& spec,
                              std::string_view input, const std::string& extension) {
  Record r;
  r.id = random_hex(16);
  r.kind = Kind::Mesh;
  r.name = name;
  r.state = kQueued;
  r.spec = spec;
  r.spec["input"] = "input." + extension;
  r.created = r.updated = now_s();
  fs::path dir = record_dir(Kind::Mesh, r.id);
  fs::create_directories(dir);
  fsync_dir(dir.parent_path());
  write_watched(dir / ("input." + extension), input, hook());
  Lease c(*this);
  auto s = c->prepare(
      "INSERT INTO records(id, kind, name, state, spec, queued, created, updated) "
      "VALUES(?, 'mesh', ?, ?, ?, ?, ?, ?)");
  s.bind(1, r.id).bind(2, name).bind(3, r.state).bind(4, r.spec.dump()).bind(5, r.created);
  s.bind(6, r.created).bind(7, r.updated).step();
  return r;
}

Record Store::get(Kind kind, const std::string& id) {
  check_id(id);
  Lease c(*this);
  auto r = find(*c.operator->(), id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  return *r;
}

std::vector<Record> Store::list(Kind kind, const std::optional<std::string>& state, int limit,
                                const std::optional<std::string>& after) {
  Lease c(*this);
  std::int64_t after_seq = 0;
  if (after) {
    check_id(*after);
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
    s.bind(3, *state).bind(4, *state);
  else
    s.bind_null(3).bind_null(4);
  s.bind(5, static_cast<std::int64_t>(limit));
  std::vector<Record> out;
  while (s.step()) out.push_back(read_record(s));
  return out;
}

std::int64_t Store::add_frame(const std::string& id, std::string_view depth_png,
                              std::string_view color, const std::string& color_extension,
                              double timestamp, const std::optional<proto::Pose>& pose) {
  check_id(id);
  const StepHook h = hook();
  // Cheap early refusal; the transaction below checks again.
  {
    Lease c(*this);
    auto r = find(*c.operator->(), id);
    if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
    if (r->state != kReceiving)
      throw Conflict("scan " + id + " is " + r->state + ", not receiving frames");
  }
  // Files first, under a fresh name: the row that makes them part of the scan comes last.
  const fs::path frames_dir = record_dir(Kind::Scan, id) / "frames";
  const std::string token = random_hex(8);
  const fs::path depth_file = frames_dir / (token + ".depth.png");
  fs::path color_file;
  write_watched(depth_file, depth_png, h);
  try {
    if (!color.empty()) {
      color_file = frames_dir / (token + ".color." + color_extension);
      write_watched(color_file, color, h);
    }
    Lease c(*this);
    Transaction t(*c.operator->());
    auto r = find(*c.operator->(), id);
    if (!r) throw not_found(Kind::Scan, id);
    if (r->state != kReceiving)
      throw Conflict("scan " + id + " is " + r->state + ", not receiving frames");
    const std::int64_t index = r->frames;
    auto ins = c->prepare(
        "INSERT INTO frames(record_id, idx, timestamp, pose, depth_file, color_file) "
        "VALUES(?, ?, ?, ?, ?, ?)");
    ins.bind(1, id).bind(2, index).bind(3, timestamp);
    if (pose)
      ins.bind(4, nlohmann::json(*pose).dump());
    else
      ins.bind_null(4);
    ins.bind(5, depth_file.filename().string());
    if (color_file.empty())
      ins.bind_null(6);
    else
      ins.bind(6, color_file.filename().string());
    ins.step();
    auto up = c->prepare("UPDATE records SET frames = ?, updated = ? WHERE id = ?");
    up.bind(1, index + 1).bind(2, now_s()).bind(3, id).step();
    if (h) h("commit");
    t.commit();
    if (h) h("committed");
    return index + 1;
  } catch (...) {
    // Not acknowledged: the files go (a crash instead leaves them to recover()).
    remove_quietly(depth_file);
    if (!color_file.empty()) remove_quietly(color_file);
    throw;
  }
}

std::int64_t Store::add_frames(const std::string& id, const std::vector<FrameInput>& frames) {
  check_id(id);
  if (frames.empty()) {
    Lease c(*this);
    auto r = find(*c.operator->(), id);
    if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
    return r->frames;
  }
  const StepHook h = hook();
  const fs::path frames_dir = record_dir(Kind::Scan, id) / "frames";
  std::vector<fs::path> written;
  std::vector<std::pair<std::string, std::string>> names;  // depth, colour ("" when none)
  auto write_plain = [&](const fs::path& path, std::string_view bytes) {
    // No temporary: the name is fresh and no row refers to it until the commit below.
    int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0) throw_io_error("create", path, errno);
    written.push_back(path);
    std::size_t done = 0;
    while (done < bytes.size()) {
      ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        const int err = n < 0 ? errno : EIO;
        ::close(fd);
        throw_io_error("write", path, err);
      }
      done += static_cast<std::size_t>(n);
    }
    if (::close(fd) != 0) throw_io_error("close", path, errno);
  };
  try {
    {
      Lease c(*this);
      auto r = find(*c.operator->(), id);
      if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
      if (r->state != kReceiving)
        throw Conflict("scan " + id + " is " + r->state + ", not receiving frames");
    }
    if (h) h("write");
    for (const FrameInput& f : frames) {
      if (f.depth_extension != "png" && f.depth_extension != "raw")
        throw std::invalid_argument("depth extension '" + f.depth_extension +
                                    "' is not png or raw");
      const std::string token = random_hex(8);
      std::string depth_name = token + ".depth." + f.depth_extension, color_name;
      write_plain(frames_dir / depth_name, f.depth);
      if (!f.color.empty()) {
        color_name = token + ".color." + f.color_extension;
        write_plain(frames_dir / color_name, f.color);
      }
      names.emplace_back(std::move(depth_name), std::move(color_name));
    }
    // One flush for the whole batch: data and inodes of every file, then the directory entries.
    if (h) h("fsync");
    {
      int fd = ::open(frames_dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
      if (fd < 0) throw std::runtime_error(frames_dir.string() + ": open: " + std::strerror(errno));
      const int rc = ::syncfs(fd);
      const int err = errno;
      ::close(fd);
      if (rc != 0) throw_io_error("syncfs", frames_dir, err);
    }
    if (h) h("fsync-dir");
    fsync_dir(frames_dir);
    Lease c(*this);
    Transaction t(*c.operator->());
    auto r = find(*c.operator->(), id);
    if (!r) throw not_found(Kind::Scan, id);
    if (r->state != kReceiving)
      throw Conflict("scan " + id + " is " + r->state + ", not receiving frames");
    std::int64_t index = r->frames;
    auto ins = c->prepare(
        "INSERT INTO frames(record_id, idx, timestamp, pose, depth_file, color_file) "
        "VALUES(?, ?, ?, ?, ?, ?)");
    for (std::size_t i = 0; i < frames.size(); ++i, ++index) {
      ins.reset();
      ins.bind(1, id).bind(2, index).bind(3, frames[i].timestamp);
      if (frames[i].pose)
        ins.bind(4, nlohmann::json(*frames[i].pose).dump());
      else
        ins.bind_null(4);
      ins.bind(5, names[i].first);
      if (names[i].second.empty())
        ins.bind_null(6);
      else
        ins.bind(6, names[i].second);
      ins.step();
    }
    auto up = c->prepare("UPDATE records SET frames = ?, updated = ? WHERE id = ?");
    up.bind(1, index).bind(2, now_s()).bind(3, id).step();
    if (h) h("commit");
    t.commit();
    if (h) h("committed");
    storage_full_ = false;
    return index;
  } catch (const StorageFull&) {
    storage_full_ = true;
    for (const auto& p : written) remove_quietly(p);
    throw;
  } catch (...) {
    for (const auto& p : written) remove_quietly(p);
    throw;
  }
}

std::vector<FrameRecord> Store::frames(const std::string& id) {
  check_id(id);
  const fs::path frames_dir = record_dir(Kind::Scan, id) / "frames";
  Lease c(*this);
  auto s = c->prepare(
      "SELECT idx, timestamp, pose, depth_file, color_file FROM frames WHERE record_id = ? "
      "ORDER BY idx");
  s.bind(1, id);
  std::vector<FrameRecord> out;
  while (s.step()) {
    FrameRecord f;
    f.index = s.integer(0);
    f.timestamp = s.real(1);
    if (!s.is_null(2)) f.pose = nlohmann::json::parse(s.text(2)).get<proto::Pose>();
    f.depth_file = frames_dir / s.text(3);
    if (!s.is_null(4)) f.color_file = frames_dir / s.text(4);
    out.push_back(std::move(f));
  }
  return out;
}

Record Store::finish(const std::string& id) {
  check_id(id);
  Lease c(*this);
  Transaction t(*c.operator->());
  auto r = find(*c.operator->(), id);
  if (!r || r->kind != Kind::Scan) throw not_found(Kind::Scan, id);
  if (r->state != kReceiving) throw Conflict("scan " + id + " is already " + r->state);
  if (r->frames == 0) throw Conflict("scan " + id + " has no frames to reconstruct");
  const double now = set_queued(*c.operator->(), id, false);
  t.commit();
  r->state = kQueued;
  r->stage = "queued";
  r->updated = now;
  return *r;
}

Record Store::retry(Kind kind, const std::string& id) {
  check_id(id);
  Lease c(*this);
  Transaction t(*c.operator->());
  auto r = find(*c.operator->(), id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  if (r->state != kFailed)
    throw Conflict(std::string(kind_name(kind)) + " " + id + " is " + r->state +
                   "; only a failed one can be retried");
  set_queued(*c.operator->(), id, true);
  t.commit();
  return *find(*c.operator->(), id);
}

Record Store::cancel(Kind kind, const std::string& id) {
  check_id(id);
  Lease c(*this);
  Transaction t(*c.operator->());
  auto r = find(*c.operator->(), id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  if (r->state == kDone || r->state == kFailed || r->state == kCancelled)
    throw Conflict(std::string(kind_name(kind)) + " " + id + " is already " + r->state);
  const double now = now_s();
  auto s = c->prepare("UPDATE records SET state = 'cancelled', updated = ? WHERE id = ?");
  s.bind(1, now).bind(2, id).step();
  t.commit();
  r->state = kCancelled;
  r->updated = now;
  return *r;
}

void Store::remove(Kind kind, const std::string& id) {
  check_id(id);
  {
    Lease c(*this);
    Transaction t(*c.operator->());
    auto r = find(*c.operator->(), id);
    if (!r || r->kind != kind) throw not_found(kind, id);
    auto s = c->prepare("DELETE FROM records WHERE id = ?");
    s.bind(1, id).step();
    t.commit();
  }
  // Rows first, files after: a crash in between leaves a directory recover() sweeps.
  std::error_code ec;
  fs::remove_all(record_dir(kind, id), ec);
  if (ec) throw std::runtime_error(record_dir(kind, id).string() + ": " + ec.message());
  fsync_dir(record_dir(kind, id).parent_path());
}

std::optional<Record> Store::claim_next() {
  Lease c(*this);
  Transaction t(*c.operator->());
  auto s = c->prepare("SELECT id FROM records WHERE state = 'queued' ORDER BY queued, seq LIMIT 1");
  if (!s.step()) return std::nullopt;
  const std::string id = s.text(0);
  auto up = c->prepare(
      "UPDATE records SET state = 'running', stage = 'starting', progress = 0, "
      "attempts = attempts + 1, updated = ? WHERE id = ?");
  up.bind(1, now_s()).bind(2, id).step();
  auto r = find(*c.operator->(), id);
  t.commit();
  return r;
}

void Store::set_progress(const std::string& id, const std::string& stage, double progress) {
  Lease c(*this);
  auto s = c->prepare(
      "UPDATE records SET stage = ?, progress = ?, updated = ? WHERE id = ? AND state = "
      "'running'");
  s.bind(1, stage).bind(2, progress).bind(3, now_s()).bind(4, id).step();
}

bool Store::complete(const std::string& id, const nlohmann::json& stats) {
  Lease c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = 'done', stage = 'done', progress = 1, stats = ?, "
      "updated = ? WHERE id = ? AND state = 'running'");
  s.bind(1, stats.dump()).bind(2, now_s()).bind(3, id).step();
  return c->changes() == 1;
}

bool Store::fail(const std::string& id, const std::string& error) {
  Lease c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = 'failed', error = ?, updated = ? WHERE id = ? AND state IN "
      "('running', 'receiving')");
  s.bind(1, error).bind(2, now_s()).bind(3, id).step();
  return c->changes() == 1;
}

void Store::requeue(const std::string& id) {
  Lease c(*this);
  auto s = c->prepare(
      "UPDATE records SET state = 'queued', stage = 'queued', progress = 0, "
      "attempts = MAX(attempts - 1, 0), updated = ? WHERE id = ? AND state = 'running'");
  s.bind(1, now_s()).bind(2, id).step();
}

bool Store::still_running(const std::string& id) {
  Lease c(*this);
  auto s = c->prepare("SELECT state FROM records WHERE id = ?");
  s.bind(1, id);
  return s.step() && s.text(0) == kRunning;
}

std::map<std::string, std::int64_t> Store::count_by_state(Kind kind) {
  Lease c(*this);
  auto s = c->prepare("SELECT state, COUNT(*) FROM records WHERE kind = ? GROUP BY state");
  s.bind(1, kind_name(kind));
  std::map<std::string, std::int64_t> out;
  for (const char* st : {kReceiving, kQueued, kRunning, kDone, kFailed, kCancelled}) out[st] = 0;
  while (s.step()) out[s.text(0)] = s.integer(1);
  return out;
}

std::uint64_t Store::bytes_stored() const {
  std::uint64_t total = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir_, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it->is_regular_file(ec)) total += it->file_size(ec);
  }
  return total;
}

std::optional<std::string> Store::check_writable() {
  try {
    // After a write failed for a full disk, a tiny probe could fit where frames do not: ready
    // again only once the file system has room for a frame (a depth and colour pair).
    if (storage_full_) {
      struct statvfs fs_info {};
      if (::statvfs(dir_.c_str(), &fs_info) == 0 &&
          std::uint64_t{fs_info.f_bavail} * fs_info.f_frsize < kRoomAfterFull)
        return "the disk is full (" + std::to_string(std::uint64_t{fs_info.f_bavail} *
                                                      fs_info.f_frsize >> 10) +
               " KiB free); uploads fail with 507 until there is room";
      storage_full_ = false;
    }
    write_durable(dir_ / ".readyz", "ok");
    Lease c(*this);
    Transaction t(*c.operator->());
    c->exec("CREATE TEMP TABLE IF NOT EXISTS readyz(x)");
    t.commit();
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

}  // namespace fusion::store
