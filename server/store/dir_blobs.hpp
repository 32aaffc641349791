#pragma once
// DirBlobStore: blobs as files under one directory, the key as the relative path (the data
// directory of a single node, or a shared one: NFS, a Kubernetes ReadWriteMany volume). A put
// is write_durable (temporary, fsync, rename, fsync of the directory); a batch is written under
// fresh names and flushed with one syncfs(2).

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>

#include "server/store/blob_store.hpp"

namespace fusion::store {

class DirBlobStore : public BlobStore {
 public:
  /// Creates `root` (and its scans/ and meshes/) when missing; std::runtime_error naming it when
  /// that fails.
  explicit DirBlobStore(const std::filesystem::path& root);

  const std::filesystem::path& root() const { return root_; }
  std::string describe() const override { return root_.string(); }
  void put(const std::string& key, std::string_view bytes) override;
  void put_batch(const std::vector<std::pair<std::string, std::string_view>>& blobs) override;
  BlobReader open_sized(const std::string& key) const override;
  bool exists(const std::string& key) const override;
  std::vector<std::string> list(const std::string& prefix) const override;
  std::vector<std::string> children(const std::string& prefix) const override;
  void remove(const std::string& key) override;
  void remove_prefix(const std::string& prefix) override;
  void move(const std::string& prefix, const std::string& to) override;
  int sweep_unfinished(const std::string& prefix) override;
  std::uint64_t bytes_stored() const override;
  std::optional<std::string> check_writable() override;

 private:
  std::filesystem::path path(const std::string& key) const;  // checks the key
  void make_parents(const std::filesystem::path& file);       // created durably

  // Runs a write, noting whether it failed for a full disk (StorageFull) or succeeded.
  void watch_full(const std::function<void()>& write);

  std::filesystem::path root_;
  // The last write failed with StorageFull (cleared by one that worked): check_writable then
  // wants kRoomAfterFull free before it says ready again.
  std::atomic<bool> full_{false};
};

/// Free bytes a full store needs again before /readyz says ready (two 640x480 frames, raw).
inline constexpr std::uint64_t kRoomAfterFull = 4u << 20;

}  // namespace fusion::store
