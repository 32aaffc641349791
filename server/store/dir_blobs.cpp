#include "server/store/dir_blobs.hpp"

#include <fcntl.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>
#include <system_error>

#include "server/store/types.hpp"

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

// Writes a new file under a fresh name (no temporary: nothing refers to it yet), not flushed.
void write_new(const fs::path& path, std::string_view bytes) {
  int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw_io_error("create", path, errno);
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
}

void syncfs_of(const fs::path& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(dir.string() + ": open: " + std::strerror(errno));
  const int rc = ::syncfs(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) throw_io_error("syncfs", dir, err);
}

}  // namespace

void check_key(const std::string& key) {
  bool ok = !key.empty() && key.front() != '/' && key.find('\0') == std::string::npos;
  for (std::size_t at = 0; ok && at <= key.size();) {
    const std::size_t end = std::min(key.find('/', at), key.size());
    const std::string_view seg(key.data() + at, end - at);
    if (seg == "." || seg == ".." || (seg.empty() && end != key.size())) ok = false;
    at = end + 1;
  }
  if (!ok) throw std::invalid_argument("'" + key + "' is not a blob key");
}

std::unique_ptr<std::istream> BlobStore::open(const std::string& key) const {
  return open_sized(key).stream;
}

std::string BlobStore::read(const std::string& key) const {
  auto in = open(key);
  std::string data((std::istreambuf_iterator<char>(*in)), std::istreambuf_iterator<char>());
  if (in->bad()) throw std::runtime_error(key + ": read failed");
  return data;
}

void BlobStore::put_all(const std::vector<std::pair<std::string, std::string_view>>& blobs) {
  std::size_t done = 0;
  try {
    for (; done < blobs.size(); ++done) put(blobs[done].first, blobs[done].second);
  } catch (...) {
    for (std::size_t i = 0; i < done; ++i) {
      try {
        remove(blobs[i].first);
      } catch (const std::exception&) {
      }
    }
    throw;
  }
}

void BlobStore::set_step_hook(StepHook hook) {
  std::lock_guard lock(hook_mutex_);
  hook_ = std::move(hook);
}

StepHook BlobStore::hook() const {
  std::lock_guard lock(hook_mutex_);
  return hook_;
}

DirBlobStore::DirBlobStore(const fs::path& root) : root_(root) {
  std::error_code ec;
  fs::create_directories(root_ / "scans", ec);
  if (!ec) fs::create_directories(root_ / "meshes", ec);
  if (ec)
    throw std::runtime_error(root_.string() + ": cannot create the data directory: " +
                             ec.message());
  root_ = fs::canonical(root_);
}

fs::path DirBlobStore::path(const std::string& key) const {
  check_key(key);
  return root_ / key;
}

void DirBlobStore::make_parents(const fs::path& file) {
  const fs::path dir = file.parent_path();
  std::error_code ec;
  if (fs::is_directory(dir, ec)) return;
  fs::path existing = dir;
  while (!fs::exists(existing, ec)) existing = existing.parent_path();
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create: " + ec.message());
  // Each new directory's entry is durable in its parent.
  for (fs::path p = dir; p != existing; p = p.parent_path()) fsync_dir(p.parent_path());
}

void DirBlobStore::put(const std::string& key, std::string_view bytes) {
  const fs::path p = path(key);
  watch_full([&] {
    make_parents(p);
    write_durable(p, bytes, hook());
  });
}

void DirBlobStore::watch_full(const std::function<void()>& write) {
  try {
    write();
    full_ = false;
  } catch (const StorageFull&) {
    full_ = true;
    throw;
  }
}

void DirBlobStore::put_batch(const std::vector<std::pair<std::string, std::string_view>>& blobs) {
  if (blobs.empty()) return;
  const StepHook h = hook();
  std::vector<fs::path> written;
  std::set<fs::path> dirs;
  try {
    if (h) h("write");
    for (const auto& [key, bytes] : blobs) {
      const fs::path p = path(key);
      make_parents(p);
      write_new(p, bytes);
      written.push_back(p);
      dirs.insert(p.parent_path());
    }
    // One flush for the whole batch: data and inodes of every file, then the directory entries.
    if (h) h("fsync");
    syncfs_of(*dirs.begin());
    if (h) h("fsync-dir");
    for (const fs::path& d : dirs) fsync_dir(d);
    full_ = false;
  } catch (const StorageFull&) {
    full_ = true;
    std::error_code ec;
    for (const fs::path& p : written) fs::remove(p, ec);
    throw;
  } catch (...) {
    std::error_code ec;
    for (const fs::path& p : written) fs::remove(p, ec);
    throw;
  }
}

BlobReader DirBlobStore::open_sized(const std::string& key) const {
  auto in = std::make_unique<std::ifstream>(path(key), std::ios::binary);
  if (!*in) throw NotFound("no blob " + key);
  // The open file's size: a put that replaces the blob meanwhile renames a new file over it.
  in->seekg(0, std::ios::end);
  const std::streamoff size = in->tellg();
  in->seekg(0);
  if (size < 0 || !*in) throw std::runtime_error(key + ": cannot read its size");
  return {std::move(in), static_cast<std::uint64_t>(size)};
}

bool DirBlobStore::exists(const std::string& key) const {
  std::error_code ec;
  return fs::is_regular_file(path(key), ec);
}

std::vector<std::string> DirBlobStore::list(const std::string& prefix) const {
  std::vector<std::string> out;
  std::error_code ec;
  const fs::path dir = path(prefix);
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec)) out.push_back(fs::relative(it->path(), root_).generic_string());
  return out;
}

std::vector<std::string> DirBlobStore::children(const std::string& prefix) const {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(path(prefix), ec))
    out.push_back(e.path().filename().string());
  return out;
}

void DirBlobStore::remove(const std::string& key) {
  const fs::path p = path(key);
  std::error_code ec;
  if (fs::remove(p, ec)) fsync_dir(p.parent_path());
}

void DirBlobStore::remove_prefix(const std::string& prefix) {
  fs::path p = path(prefix);
  if (!p.has_filename()) p = p.parent_path();  // "scans/<id>/"
  std::error_code ec;
  if (!fs::exists(p, ec)) return;
  fs::remove_all(p, ec);
  if (ec) throw std::runtime_error(p.string() + ": " + ec.message());
  fsync_dir(p.parent_path());
}

void DirBlobStore::move(const std::string& prefix, const std::string& to) {
  fs::path from = path(prefix);
  if (!from.has_filename()) from = from.parent_path();
  const fs::path dest = root_ / to / fs::relative(from, root_);
  std::error_code ec;
  fs::create_directories(dest.parent_path(), ec);
  if (!ec) fs::rename(from, dest, ec);
  if (ec && fs::is_directory(from) && fs::is_directory(dest)) {
    // Part of this prefix was moved there before: move the rest blob by blob (same keys).
    ec.clear();
    std::vector<fs::path> files, dirs = {from};
    for (auto it = fs::recursive_directory_iterator(from, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
      (it->is_directory(ec) ? dirs : files).push_back(it->path());
    if (!ec) {
      for (const fs::path& f : files) move(fs::relative(f, root_).generic_string(), to);
      // The emptied directories, deepest first; one that is not empty stays.
      std::sort(dirs.begin(), dirs.end(), [](const fs::path& a, const fs::path& b) {
        return a.native().size() > b.native().size();
      });
      std::error_code rm;
      for (const fs::path& d : dirs) fs::remove(d, rm);
      fsync_dir(from.parent_path());
      return;
    }
  }
  if (ec)
    throw std::runtime_error("cannot move " + from.string() + " to " + dest.string() +
                             " (nothing was deleted): " + ec.message());
  fsync_dir(from.parent_path());
  fsync_dir(dest.parent_path());
}

int DirBlobStore::sweep_unfinished(const std::string& prefix) {
  int n = 0;
  std::error_code ec;
  std::vector<fs::path> temporaries;
  for (auto it = fs::recursive_directory_iterator(path(prefix), ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec) && it->path().extension() == ".tmp")
      temporaries.push_back(it->path());
  // An unfinished write_durable: never renamed into place, so never acknowledged.
  for (const fs::path& p : temporaries)
    if (fs::remove(p, ec)) ++n;
  return n;
}

std::uint64_t DirBlobStore::bytes_stored() const {
  std::uint64_t total = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root_, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec)) total += it->file_size(ec);
  return total;
}

std::optional<std::string> DirBlobStore::check_writable() {
  // After a write failed for a full disk, a tiny probe could fit where frames do not: ready again
  // only once the file system has room for a frame (a depth and colour pair).
  if (full_) {
    struct statvfs info {};
    if (::statvfs(root_.c_str(), &info) == 0) {
      const std::uint64_t free = std::uint64_t{info.f_bavail} * info.f_frsize;
      if (free < kRoomAfterFull)
        return "the disk is full (" + std::to_string(free >> 10) +
               " KiB free); uploads fail with 507 until there is room";
    }
    full_ = false;
  }
  try {
    write_durable(root_ / ".readyz", "ok");
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

}  // namespace fusion::store
