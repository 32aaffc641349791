#pragma once
// BlobStore: frames, mesh inputs and job outputs as opaque byte strings addressed by keys
// ("scans/<id>/frames/<token>.depth.png", see types.hpp). A put returns only once the blob is
// durable; a reader never sees a half-written blob. Nothing above server/store knows where or
// how blobs are kept (a directory in --data today; a shared directory or object storage later).

#include <cstdint>
#include <functional>
#include <istream>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "server/store/files.hpp"

namespace fusion::store {

/// Throws std::invalid_argument unless `key` is a blob key or a prefix ("scans/<id>/"): relative,
/// no empty, "." or ".." segment, no NUL. Keys are made by the store from checked ids; this
/// refuses anything that could leave a backend's root.
void check_key(const std::string& key);

/// A blob opened for reading.
struct BlobReader {
  std::unique_ptr<std::istream> stream;
  std::uint64_t size = 0;
};

class BlobStore {
 public:
  virtual ~BlobStore() = default;
  /// Where the blobs are, for logs and error messages ("/var/lib/fusiond").
  virtual std::string describe() const = 0;

  /// Stores `bytes` under `key`, replacing what was there; durable when it returns. Throws
  /// std::runtime_error naming the key on failure (nothing half-written stays visible).
  virtual void put(const std::string& key, std::string_view bytes) = 0;
  /// Stores each blob as put() does (replacing, each durable on its own) and returns once all
  /// are; a backend with a round trip per blob sends them at once. On failure the ones written
  /// are removed again. By default one put() after the other.
  virtual void put_all(const std::vector<std::pair<std::string, std::string_view>>& blobs);
  /// Stores several new blobs, all durable when it returns (one flush for the batch where the
  /// backend can). On failure the ones written are removed again.
  virtual void put_batch(const std::vector<std::pair<std::string, std::string_view>>& blobs) = 0;
  /// The blob as a stream, read as it is consumed, and its size (a download's Content-Length).
  /// The stream seeks (a download's Range). NotFound when there is none.
  virtual BlobReader open_sized(const std::string& key) const = 0;
  /// open_sized(key)'s stream.
  std::unique_ptr<std::istream> open(const std::string& key) const;
  /// The whole blob (for small ones: frames, previews). NotFound when there is none.
  std::string read(const std::string& key) const;
  virtual bool exists(const std::string& key) const = 0;
  /// Keys under `prefix` (which ends in '/'), in no particular order.
  virtual std::vector<std::string> list(const std::string& prefix) const = 0;
  /// The next path segment of every key under `prefix` (S3's common prefixes): the record ids
  /// under "scans/".
  virtual std::vector<std::string> children(const std::string& prefix) const = 0;
  /// Removes one blob (nothing when absent).
  virtual void remove(const std::string& key) = 0;
  /// Removes every blob under `prefix`.
  virtual void remove_prefix(const std::string& prefix) = 0;
  /// Moves every blob under `prefix` (or the blob `prefix` itself) to `to` + the same key, never
  /// deleting (start-up recovery's quarantine).
  virtual void move(const std::string& prefix, const std::string& to) = 0;

  /// Unfinished writes (temporaries a crash left) under `prefix` removed; their count.
  virtual int sweep_unfinished(const std::string& prefix) = 0;
  /// Bytes stored, for /metrics.
  virtual std::uint64_t bytes_stored() const = 0;
  /// nullopt when a blob can be written now, else why not (for /readyz).
  virtual std::optional<std::string> check_writable() = 0;

  /// Test hook called at each step of a durable write (files.hpp).
  void set_step_hook(StepHook hook);

 protected:
  StepHook hook() const;

 private:
  mutable std::mutex hook_mutex_;
  StepHook hook_;
};

}  // namespace fusion::store
