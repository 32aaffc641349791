// Store::recover(): what start-up does with the store a crash (or a damaged WAL) left. Nothing
// acknowledged is ever deleted: files and directories no row refers to go to a quarantine, and
// more of them than a crash can leave stops the daemon before anything is moved.

#include <set>
#include <system_error>

#include "server/store/sqlite.hpp"
#include "server/store/store.hpp"

namespace fusion::store {
namespace {

// Moves `from` to `to` (creating its parent), fsyncing both directories; throws naming both.
void move_durably(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  fs::create_directories(to.parent_path(), ec);
  if (!ec) fs::rename(from, to, ec);
  if (ec)
    throw std::runtime_error("cannot move " + from.string() + " to " + to.string() +
                             " (nothing was deleted): " + ec.message());
  fsync_dir(from.parent_path());
  fsync_dir(to.parent_path());
}

// A fresh quarantine/<unix seconds>[-n] name, relative to the data directory.
fs::path quarantine_name(const fs::path& dir) {
  const std::string stamp = std::to_string(static_cast<long long>(now_s()));
  fs::path name = fs::path("quarantine") / stamp;
  for (int n = 1; fs::exists(dir / name); ++n)
    name = fs::path("quarantine") / (stamp + "-" + std::to_string(n));
  return name;
}

}  // namespace

Recovery Store::recover() {
  Recovery out;
  std::set<std::string> ids;
  std::map<std::string, std::set<std::string>> referenced;  // scan id -> frame file names
  {
    Lease c(*this);
    Transaction t(*c.operator->());
    auto s = c->prepare("SELECT id, attempts FROM records WHERE state = 'running'");
    std::vector<std::pair<std::string, int>> running;
    while (s.step()) running.emplace_back(s.text(0), static_cast<int>(s.integer(1)));
    const double now = now_s();
    for (const auto& [id, attempts] : running) {
      if (attempts >= options_.max_attempts) {
        auto f =
            c->prepare("UPDATE records SET state = 'failed', error = ?, updated = ? WHERE id = ?");
        f.bind(1, "the daemon stopped during this job " + std::to_string(attempts) +
                      " times; not retried again");
        f.bind(2, now).bind(3, id).step();
        ++out.failed;
      } else {
        auto q = c->prepare(
            "UPDATE records SET state = 'queued', stage = 'queued', progress = 0, queued = ?, "
            "updated = ? WHERE id = ?");
        q.bind(1, now).bind(2, now).bind(3, id).step();
        ++out.requeued;
      }
    }
    t.commit();
    auto all = c->prepare("SELECT id FROM records");
    while (all.step()) ids.insert(all.text(0));
    auto fr = c->prepare("SELECT record_id, depth_file, color_file FROM frames");
    while (fr.step()) {
      referenced[fr.text(0)].insert(fr.text(1));
      if (!fr.is_null(2)) referenced[fr.text(0)].insert(fr.text(2));
    }
  }
  // First find everything; move only once the counts are known to be within the margin.
  std::vector<fs::path> unknown_dirs, unknown_files;  // relative to dir_
  std::error_code ec;
  for (const char* sub : {"scans", "meshes"}) {
    for (const auto& entry : fs::directory_iterator(dir_ / sub, ec)) {
      const std::string id = entry.path().filename().string();
      if (!ids.count(id) || !entry.is_directory()) {
        unknown_dirs.push_back(fs::path(sub) / id);
        continue;
      }
      for (const auto& f : fs::recursive_directory_iterator(entry.path(), ec)) {
        if (!f.is_regular_file()) continue;
        const fs::path& p = f.path();
        if (p.extension() == ".tmp") {
          // An unfinished write_durable: never renamed into place, so never acknowledged.
          std::error_code rm;
          if (fs::remove(p, rm)) ++out.removed_temporaries;
        } else if (p.parent_path().filename() == "frames" &&
                   !referenced[id].count(p.filename().string())) {
          unknown_files.push_back(fs::relative(p, dir_));
        }
      }
    }
  }
  const bool over = static_cast<int>(unknown_dirs.size()) > options_.max_unknown_dirs ||
                    static_cast<int>(unknown_files.size()) > options_.max_unknown_files;
  if (over && !options_.quarantine_any)
    throw StoreMismatch(
        dir_.string() + ": the files and the database disagree: " +
        std::to_string(unknown_dirs.size()) + " record directories and " +
        std::to_string(unknown_files.size()) + " frame files have no row (a crash leaves at most " +
        std::to_string(options_.max_unknown_dirs) + " and " +
        std::to_string(options_.max_unknown_files) +
        "), as when fusiond.db is restored or copied without fusiond.db-wal. Nothing was moved or "
        "deleted. Restore fusiond.db together with its -wal file, or start with "
        "--quarantine-unknown to move them to " +
        (dir_ / "quarantine").string() + "/<time> and start anyway");
  if (!unknown_dirs.empty() || !unknown_files.empty()) {
    const fs::path q = quarantine_name(dir_);
    for (const fs::path& rel : unknown_dirs) move_durably(dir_ / rel, dir_ / q / rel);
    for (const fs::path& rel : unknown_files) move_durably(dir_ / rel, dir_ / q / rel);
    out.quarantined_dirs = static_cast<int>(unknown_dirs.size());
    out.quarantined_files = static_cast<int>(unknown_files.size());
    out.quarantine = q.string();
  }
  checkpoint();
  std::lock_guard lock(recovery_mutex_);
  last_recovery_ = out;
  return out;
}

Recovery Store::last_recovery() const {
  std::lock_guard lock(recovery_mutex_);
  return last_recovery_;
}

void Store::checkpoint() {
  Lease c(*this);
  if (c->checkpoint()) ++wal_->checkpoints;
}

std::uint64_t Store::checkpoints() const {
  return wal_->checkpoints;
}

}  // namespace fusion::store
