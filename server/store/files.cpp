#include "server/store/files.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <random>
#include <stdexcept>
#include <system_error>

namespace fusion::store {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void fail(const std::string& what, const fs::path& path, int err) {
  throw_io_error(what, path, err);
}

void step(const StepHook& hook, std::string_view name) {
  if (hook) hook(name);
}

void fsync_path(const fs::path& path, int flags) {
  int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) fail("open for fsync", path, errno);
  if (::fsync(fd) != 0) {
    int err = errno;
    ::close(fd);
    fail("fsync", path, err);
  }
  ::close(fd);
}

std::string temp_suffix() {
  static thread_local std::mt19937_64 rng{std::random_device{}()};
  char buf[24];
  std::snprintf(buf, sizeof buf, ".%016llx.tmp", static_cast<unsigned long long>(rng()));
  return buf;
}

}  // namespace

void throw_io_error(const std::string& what, const fs::path& path, int err) {
  std::string message = path.string();
  message += ": ";
  message += what;
  message += ": ";
  message += std::strerror(err);
  if (err == ENOSPC || err == EDQUOT) throw StorageFull(message);
  throw std::runtime_error(message);
}

void fsync_dir(const fs::path& dir) {
  fsync_path(dir, O_RDONLY | O_DIRECTORY);
}

void commit_durable(const fs::path& tmp, const fs::path& path, const StepHook& hook) {
  step(hook, "fsync");
  fsync_path(tmp, O_RDONLY);
  step(hook, "rename");
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail("rename from " + tmp.string(), path, errno);
  step(hook, "fsync-dir");
  fsync_dir(path.parent_path().empty() ? fs::path(".") : path.parent_path());
}

void write_durable(const fs::path& path, std::string_view bytes, const StepHook& hook) {
  fs::path tmp = path;
  tmp += temp_suffix();
  step(hook, "write");
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("create", tmp, errno);
  std::size_t done = 0;
  while (done < bytes.size()) {
    ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      int err = n < 0 ? errno : EIO;
      ::close(fd);
      ::unlink(tmp.c_str());
      fail("write", tmp, err);
    }
    done += static_cast<std::size_t>(n);
  }
  ::close(fd);
  try {
    commit_durable(tmp, path, hook);
  } catch (...) {
    ::unlink(tmp.c_str());
    throw;
  }
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot be read");
  std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw std::runtime_error(path.string() + ": read failed");
  return data;
}

}  // namespace fusion::store
