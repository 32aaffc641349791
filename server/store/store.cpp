#include "server/store/store.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <random>

#include "server/store/blob_meta.hpp"
#include "server/store/dir_blobs.hpp"
#include "server/store/s3_blobs.hpp"
#include "server/store/postgres_records.hpp"
#include "server/store/sqlite_records.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

void check_id(const std::string& id) {
  if (!valid_id(id)) throw std::invalid_argument("'" + id + "' is not a valid id");
}

NotFound not_found(Kind kind, const std::string& id) {
  return NotFound(std::string("no ") + kind_name(kind) + " with id " + id);
}

std::string default_worker() {
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0) host[0] = 0;
  return std::string(host[0] ? host : "host") + ":" + std::to_string(::getpid()) + ":" +
         random_hex(3);
}

SqliteRecordStore::Options sqlite_options(const StoreOptions& o) {
  SqliteRecordStore::Options s;
  s.busy_timeout_ms = o.busy_timeout_ms;
  s.connections = o.connections;
  s.checkpoint_every_commits = o.checkpoint_every_commits;
  return s;
}

JobLease lease_of(const Record& job) {
  return {job.id, job.lease};
}

// Increasing over this process's frames: microseconds since the epoch, one more than the last
// when two frames would share one (the upload order a frame's metadata keeps).
std::int64_t next_frame_order() {
  static std::atomic<std::int64_t> last{0};
  const auto now = static_cast<std::int64_t>(now_s() * 1e6);
  std::int64_t prev = last.load();
  std::int64_t next = 0;
  do {
    next = std::max(now, prev + 1);
  } while (!last.compare_exchange_weak(prev, next));
  return next;
}

}  // namespace

double now_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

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

const char* kind_name(Kind kind) {
  return kind == Kind::Mesh ? "mesh" : "scan";
}

const char* state_name(State state) {
  switch (state) {
    case State::Receiving: return "receiving";
    case State::Queued: return "queued";
    case State::Running: return "running";
    case State::Done: return "done";
    case State::Failed: return "failed";
    case State::Cancelled: return "cancelled";
  }
  return "failed";
}

std::optional<State> parse_state(std::string_view name) {
  for (State s : kStates)
    if (name == state_name(s)) return s;
  return std::nullopt;
}

bool valid_id(std::string_view id) {
  if (id.size() != 32) return false;
  for (char ch : id)
    if (!((ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'f'))) return false;
  return true;
}

std::string record_prefix(Kind kind, const std::string& id) {
  check_id(id);
  return std::string(kind == Kind::Mesh ? "meshes/" : "scans/") + id + "/";
}
std::string frame_key(const std::string& scan_id, const std::string& file_name) {
  return record_prefix(Kind::Scan, scan_id) + "frames/" + file_name;
}
std::string output_key(Kind kind, const std::string& id, const std::string& file_name) {
  return record_prefix(kind, id) + "out/" + file_name;
}
std::string input_key(const std::string& mesh_id, const std::string& file_name) {
  return record_prefix(Kind::Mesh, mesh_id) + file_name;
}

Store::Store(const fs::path& data_dir, const StoreOptions& options) : options_(options) {
  auto blobs = std::make_unique<DirBlobStore>(data_dir);
  records_ = std::make_unique<SqliteRecordStore>(blobs->root() / "fusiond.db",
                                                 sqlite_options(options));
  blobs_ = std::move(blobs);
  if (options_.worker.empty()) options_.worker = default_worker();
}

Store::Store(std::unique_ptr<RecordStore> records, std::unique_ptr<BlobStore> blobs,
             const StoreOptions& options)
    : options_(options), records_(std::move(records)), blobs_(std::move(blobs)) {
  if (options_.worker.empty()) options_.worker = default_worker();
}

Store::~Store() {
  {
    std::lock_guard lock(leases_mutex_);
    stopping_ = true;
  }
  leases_wake_.notify_all();
  if (heartbeat_.joinable()) heartbeat_.join();
}

std::string Store::describe() const {
  return "records: " + records_->describe() + "; blobs: " + blobs_->describe();
}

void Store::set_step_hook(StepHook hook) {
  blobs_->set_step_hook(hook);
  std::lock_guard lock(hook_mutex_);
  hook_ = std::move(hook);
}

StepHook Store::hook() const {
  std::lock_guard lock(hook_mutex_);
  return hook_;
}

void Store::checkpoint() {
  records_->checkpoint();
}

std::uint64_t Store::checkpoints() const {
  return records_->checkpoints();
}

Record Store::create_scan(const std::string& name, const nlohmann::json& spec) {
  Record r;
  r.id = random_hex(16);
  r.kind = Kind::Scan;
  r.name = name;
  r.state = kReceiving;
  r.spec = spec;
  r.created = r.updated = now_s();
  // The scan's description first, so that its frames can be re-imported should its row be lost.
  const std::string meta_key = record_prefix(Kind::Scan, r.id) + kScanMetaName;
  blobs_->put(meta_key, scan_meta(r).dump());
  try {
    records_->insert(r);
  } catch (...) {
    blobs_->remove(meta_key);
    throw;
  }
  return r;
}

Record Store::create_mesh_job(const std::string& name, const nlohmann::json& spec,
                              std::string_view input, const std::string& extension) {
  Record r;
  r.id = random_hex(16);
  r.kind = Kind::Mesh;
  r.name = name;
  r.state = kQueued;
  r.stage = "queued";
  r.spec = spec;
  r.spec["input"] = "input." + extension;
  r.created = r.updated = now_s();
  const std::string key = input_key(r.id, "input." + extension);
  blobs_->put(key, input);
  try {
    records_->insert(r);
  } catch (...) {
    blobs_->remove(key);
    throw;
  }
  return r;
}

Record Store::get(Kind kind, const std::string& id) {
  check_id(id);
  auto r = records_->find(id);
  if (!r || r->kind != kind) throw not_found(kind, id);
  return *r;
}

std::vector<Record> Store::list(Kind kind, std::optional<State> state, int limit,
                                const std::optional<std::string>& after) {
  if (after) check_id(*after);
  return records_->list(kind, state, limit, after);
}

std::int64_t Store::add_frame(const std::string& id, std::string_view depth_png,
                              std::string_view color, const std::string& color_extension,
                              double timestamp, const std::optional<proto::Pose>& pose) {
  // One batch: the images and the metadata durable with one flush, then the row.
  FrameInput f;
  f.depth = std::string(depth_png);
  f.color = std::string(color);
  f.color_extension = color_extension;
  f.timestamp = timestamp;
  f.pose = pose;
  return add_frames(id, {f});
}

std::int64_t Store::add_frames(const std::string& id, const std::vector<FrameInput>& frames) {
  const Record rec = get(Kind::Scan, id);
  if (frames.empty()) return rec.frames;
  if (rec.state != kReceiving)
    throw Conflict("scan " + id + " is " + state_name(rec.state) + ", not receiving frames");
  const StepHook h = hook();
  std::vector<FrameRow> rows;
  std::vector<std::pair<std::string, std::string_view>> blobs;
  for (const FrameInput& f : frames) {
    if (f.depth_extension != "png" && f.depth_extension != "raw")
      throw std::invalid_argument("depth extension '" + f.depth_extension + "' is not png or raw");
    const std::string token = random_hex(8);
    FrameRow row;
    row.timestamp = f.timestamp;
    row.pose = f.pose;
    row.depth_name = token + ".depth." + f.depth_extension;
    blobs.emplace_back(frame_key(id, row.depth_name), f.depth);
    if (!f.color.empty()) {
      row.color_name = token + ".color." + f.color_extension;
      blobs.emplace_back(frame_key(id, row.color_name), f.color);
    }
    rows.push_back(std::move(row));
  }
  // Each frame's metadata beside its images (kept alive here: put_batch takes views).
  std::vector<std::string> metas;
  metas.reserve(rows.size());
  for (const FrameRow& row : rows) {
    metas.push_back(frame_meta(row, next_frame_order()).dump());
    blobs.emplace_back(frame_key(id, frame_token(row.depth_name) + kFrameMetaSuffix),
                       metas.back());
  }
  blobs_->put_batch(blobs);
  try {
    if (h) h("commit");
    const std::int64_t n = records_->add_frames(id, rows);
    if (h) h("committed");
    return n;
  } catch (...) {
    for (const auto& b : blobs) {
      try {
        blobs_->remove(b.first);
      } catch (...) {
      }
    }
    throw;
  }
}

std::vector<FrameRecord> Store::frames(const std::string& id) {
  check_id(id);
  std::vector<FrameRecord> out;
  for (FrameRow& r : records_->frames(id)) {
    FrameRecord f;
    f.index = r.index;
    f.timestamp = r.timestamp;
    f.pose = r.pose;
    f.depth_key = frame_key(id, r.depth_name);
    if (!r.color_name.empty()) f.color_key = frame_key(id, r.color_name);
    out.push_back(std::move(f));
  }
  return out;
}

Record Store::finish(const std::string& id) {
  check_id(id);
  return records_->finish(id);
}

Record Store::retry(Kind kind, const std::string& id) {
  check_id(id);
  return records_->retry(kind, id);
}

Record Store::cancel(Kind kind, const std::string& id) {
  check_id(id);
  return records_->cancel(kind, id);
}

void Store::remove(Kind kind, const std::string& id) {
  check_id(id);
  // The scan's description goes first: blobs that a crash leaves after the row is gone must not
  // be re-imported as the scan (reimport_quarantine() needs it to make the row again).
  if (kind == Kind::Scan && get(kind, id).kind == Kind::Scan)
    blobs_->remove(record_prefix(kind, id) + kScanMetaName);
  records_->remove(kind, id);
  // Rows first, blobs after: a crash in between leaves blobs recover() sweeps.
  blobs_->remove_prefix(record_prefix(kind, id));
}

std::optional<Record> Store::claim_next() {
  auto r = records_->claim(options_.worker, options_.lease_s, options_.max_attempts);
  if (r) hold(*r);
  return r;
}

void Store::set_progress(const Record& job, const std::string& stage, double progress) {
  try {
    records_->set_progress(lease_of(job), stage, progress);
  } catch (const Unavailable&) {
    // Progress is advice: a database briefly out of reach must not fail the job.
  }
}

bool Store::complete(const Record& job, const nlohmann::json& stats) {
  const bool ok = records_->complete(lease_of(job), stats);
  release(job);
  return ok;
}

bool Store::fail(const Record& job, const std::string& error) {
  const bool ok = records_->fail(lease_of(job), error);
  release(job);
  return ok;
}

bool Store::fail(const std::string& id, const std::string& error) {
  return records_->fail_receiving(id, error);
}

void Store::requeue(const Record& job) {
  records_->requeue(lease_of(job));
  release(job);
}

bool Store::still_running(const Record& job) {
  {
    std::lock_guard lock(leases_mutex_);
    auto it = lost_ids_.find(job.id);
    if (it != lost_ids_.end() && it->second == job.lease) return false;
  }
  try {
    return records_->still_running(lease_of(job));
  } catch (const Unavailable&) {
    // Out of reach for now: keep working; the fenced complete() decides whether it counts.
    return true;
  }
}

void Store::hold(const Record& job) {
  std::lock_guard lock(leases_mutex_);
  held_[job.id] = job.lease;
  lost_ids_.erase(job.id);
  if (!heartbeat_.joinable()) heartbeat_ = std::thread([this] { heartbeat(); });
}

void Store::release(const Record& job) {
  std::lock_guard lock(leases_mutex_);
  auto it = held_.find(job.id);
  if (it != held_.end() && it->second == job.lease) held_.erase(it);
  lost_ids_.erase(job.id);
}

// Renews every lease this process holds every lease_s / 3; one found taken over (this process
// stalled past its lease, or the database was out of reach that long) is marked lost, so the
// job's still_running() turns false and its worker drops it.
void Store::heartbeat() {
  const auto period = std::chrono::duration<double>(options_.lease_s / 3);
  std::unique_lock lock(leases_mutex_);
  while (!stopping_) {
    leases_wake_.wait_for(lock, period);
    if (stopping_) break;
    const auto held = held_;
    lock.unlock();
    for (const auto& [id, generation] : held) {
      bool renewed = true;
      try {
        renewed = records_->renew({id, generation}, options_.lease_s);
      } catch (const std::exception&) {
        continue;  // the database is out of reach: try again next period
      }
      if (renewed) {
        ++renewals_;
      } else {
        ++lost_;
        std::lock_guard l(leases_mutex_);
        auto it = held_.find(id);
        if (it != held_.end() && it->second == generation) {
          held_.erase(it);
          lost_ids_[id] = generation;
        }
      }
    }
    lock.lock();
  }
}

void Store::put_output(Kind kind, const std::string& id, const std::string& name,
                       std::string_view bytes) {
  blobs_->put(output_key(kind, id, name), bytes);
}

bool Store::has_output(Kind kind, const std::string& id, const std::string& name) {
  return blobs_->exists(output_key(kind, id, name));
}

std::string Store::read_output(Kind kind, const std::string& id, const std::string& name) {
  return blobs_->read(output_key(kind, id, name));
}

BlobReader Store::open_output(Kind kind, const std::string& id, const std::string& name) {
  return blobs_->open_sized(output_key(kind, id, name));
}

std::string Store::read_blob(const std::string& key) {
  return blobs_->read(key);
}

std::map<State, std::int64_t> Store::count_by_state(Kind kind) {
  return records_->count_by_state(kind);
}

std::uint64_t Store::bytes_stored() const {
  return blobs_->bytes_stored();
}

std::optional<std::string> Store::check_writable() {
  if (auto why = blobs_->check_writable()) return "blobs: " + *why;
  if (auto why = records_->check_writable()) return "records: " + *why;
  return std::nullopt;
}

std::unique_ptr<Store> open_store(const fs::path& data_dir, const std::string& records,
                                  const std::string& blobs, const StoreOptions& options) {
  if ((records.empty() || records == "sqlite") && blobs.empty())
    return std::make_unique<Store>(data_dir, options);
  std::unique_ptr<BlobStore> b;
  s3::Config s3 = options.s3;
  if (s3::parse_url(blobs, s3)) {
    s3::fill_from_environment(s3);
    std::error_code ec;  // the SQLite records stay in --data
    fs::create_directories(data_dir, ec);
    b = std::make_unique<S3BlobStore>(s3);
  } else {
    b = std::make_unique<DirBlobStore>(blobs.empty() ? data_dir : fs::path(blobs));
  }
  std::unique_ptr<RecordStore> r;
  if (records.empty() || records == "sqlite") {
    r = std::make_unique<SqliteRecordStore>(fs::path(data_dir) / "fusiond.db",
                                            sqlite_options(options));
  } else if (records.rfind("postgresql://", 0) == 0 || records.rfind("postgres://", 0) == 0) {
    PostgresRecordStore::Options p;
    p.connections = options.connections;
    r = std::make_unique<PostgresRecordStore>(records, p);
  } else {
    throw std::invalid_argument("--store: '" + records +
                                "' is neither sqlite nor a postgresql://USER@HOST:PORT/DB URL");
  }
  return std::make_unique<Store>(std::move(r), std::move(b), options);
}

}  // namespace fusion::store
