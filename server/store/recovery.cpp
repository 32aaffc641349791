// Store::recover(): what start-up does with the store a crash (or a damaged WAL) left. Nothing
// acknowledged is ever deleted: blobs and record directories no row refers to go to a
// quarantine, and more of them than a crash can leave stops the daemon before anything moves.
// Store::reimport_quarantine(): the way back, for what the blobs describe well enough.

#include <algorithm>
#include <map>
#include <set>

#include "server/store/blob_meta.hpp"
#include "server/store/store.hpp"

namespace fusion::store {
namespace {

// A fresh quarantine/<unix seconds>[-n]/ key prefix.
std::string quarantine_name(const BlobStore& blobs) {
  const std::string stamp = std::to_string(static_cast<long long>(now_s()));
  const std::vector<std::string> taken = blobs.children("quarantine/");
  std::string name = stamp;
  for (int n = 1; std::find(taken.begin(), taken.end(), name) != taken.end(); ++n)
    name = stamp + "-" + std::to_string(n);
  return "quarantine/" + name;
}

}  // namespace

Recovery Store::recover() {
  Recovery out;
  if (records_->shared()) {
    // Other nodes may be running jobs (their leases say so) and uploading frames whose rows
    // are not committed yet: nothing to requeue or sweep here.
    std::lock_guard lock(recovery_mutex_);
    last_recovery_ = out;
    return out;
  }
  const RecordStore::Requeued q = records_->requeue_all_running(options_.max_attempts);
  out.requeued = q.requeued;
  out.failed = q.failed;
  const std::set<std::string> ids = records_->ids();
  auto referenced = records_->frame_names();  // scan id -> frame file names
  // First find everything; move only once the counts are known to be within the margin.
  std::vector<std::string> unknown_dirs, unknown_files;  // key prefixes, keys
  for (const char* sub : {"scans", "meshes"}) {
    for (const std::string& id : blobs_->children(std::string(sub) + "/")) {
      const std::string prefix = std::string(sub) + "/" + id + "/";
      if (!ids.count(id)) {
        unknown_dirs.push_back(prefix);
        continue;
      }
      out.removed_temporaries += blobs_->sweep_unfinished(prefix);
      const std::string frames = prefix + "frames/";
      // A frame's files (depth, colour, metadata) share its token: any of them is known when
      // a row names the frame.
      std::set<std::string> tokens;
      for (const std::string& name : referenced[id]) tokens.insert(frame_token(name));
      for (const std::string& key : blobs_->list(prefix))
        if (key.rfind(frames, 0) == 0 && key.find('/', frames.size()) == std::string::npos &&
            !tokens.count(frame_token(key.substr(frames.size()))))
          unknown_files.push_back(key);
    }
  }
  // The margin counts frames, not files: a frame is up to three (depth, colour, metadata).
  std::set<std::string> unknown_frames;
  for (const std::string& key : unknown_files)
    unknown_frames.insert(key.substr(0, key.rfind('/') + 1) +
                          frame_token(key.substr(key.rfind('/') + 1)));
  const bool over = static_cast<int>(unknown_dirs.size()) > options_.max_unknown_dirs ||
                    static_cast<int>(unknown_frames.size()) > options_.max_unknown_files;
  if (over && !options_.quarantine_any)
    throw StoreMismatch(
        blobs_->describe() + ": the files and the database disagree: " +
        std::to_string(unknown_dirs.size()) + " record directories and " +
        std::to_string(unknown_frames.size()) + " frames (" +
        std::to_string(unknown_files.size()) + " files) have no row (a crash leaves at most " +
        std::to_string(options_.max_unknown_dirs) + " and " +
        std::to_string(options_.max_unknown_files) +
        "), as when fusiond.db is restored or copied without fusiond.db-wal. Nothing was moved or "
        "deleted. Restore fusiond.db together with its -wal file, or start with "
        "--quarantine-unknown to move them to " +
        blobs_->describe() + "/quarantine/<time> and start anyway");
  if (!unknown_dirs.empty() || !unknown_files.empty()) {
    const std::string q = quarantine_name(*blobs_);
    for (const std::string& prefix : unknown_dirs) blobs_->move(prefix, q);
    for (const std::string& key : unknown_files) blobs_->move(key, q);
    out.quarantined_dirs = static_cast<int>(unknown_dirs.size());
    out.quarantined_files = static_cast<int>(unknown_files.size());
    out.quarantine = q;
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

}  // namespace fusion::store
