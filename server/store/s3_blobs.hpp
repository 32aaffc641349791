#pragma once
// S3BlobStore: the blobs as objects in an S3-compatible bucket (AWS S3, MinIO, Ceph RGW; the
// tests use s3rver), under a key prefix: fusiond --blobs s3://BUCKET/PREFIX. A put returns once
// S3 answered 200 (S3 acknowledges only durable objects); a blob above part_bytes goes up as a
// multipart upload, invisible until it is completed. Reads are ranged GETs of read_bytes each,
// made as the stream is consumed. Every request is retried on 5xx, 429 and connection errors
// for config.retry_s, then fails with store::Unavailable naming the key and S3's error.

#include <chrono>
#include <memory>
#include <mutex>
#include <optional>

#include "server/store/blob_store.hpp"
#include "server/store/s3_client.hpp"

namespace fusion::store {

class S3BlobStore : public BlobStore {
 public:
  explicit S3BlobStore(s3::Config config);

  std::string describe() const override;
  void put(const std::string& key, std::string_view bytes) override;
  /// The blobs' PUTs at once, on up to config.put_parallel threads.
  void put_all(const std::vector<std::pair<std::string, std::string_view>>& blobs) override;
  /// As put_all(), each PUT conditional (If-None-Match: *) where the server honours that, else
  /// after a HEAD that finds no object there.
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

  const s3::Client& client() const { return *client_; }
  /// Whether the server refuses a PUT with If-None-Match: * over an existing object (AWS S3
  /// since 2024, MinIO) rather than ignoring the header (s3rver): asked once, with a probe
  /// object, on first use. Throws Unavailable when the server cannot be reached.
  bool conditional_writes() const;

 private:
  struct Listing {
    std::vector<std::pair<std::string, std::uint64_t>> objects;  // key (under the prefix), size
  };
  // ListObjectsV2 of everything under `prefix`, following continuation tokens.
  Listing list_all(const std::string& prefix) const;
  // One object, a PUT or a multipart upload; with `if_absent`, refused (runtime_error) when
  // the key exists already. No step hook.
  void put_one(const std::string& key, std::string_view bytes, bool if_absent);
  void put_multipart(const std::string& key, std::string_view bytes);
  // put_one() of every blob on up to put_parallel threads; what was written removed on failure.
  void put_parallel(const std::vector<std::pair<std::string, std::string_view>>& blobs,
                    bool if_absent);
  // Whether `key` holds exactly `bytes` (its size and, for a plain PUT's ETag, its MD5).
  bool holds(const std::string& key, std::string_view bytes) const;
  void copy(const std::string& from, const std::string& to);

  std::shared_ptr<s3::Client> client_;  // shared with open streams
  mutable std::mutex probe_mutex_;
  mutable std::optional<bool> conditional_;  // conditional_writes(), once asked
  // bytes_stored() lists the whole prefix: its answer is kept for a while, not re-listed on
  // every /metrics scrape.
  mutable std::mutex bytes_mutex_;
  mutable std::uint64_t bytes_ = 0;
  mutable std::chrono::steady_clock::time_point bytes_at_{};
};

}  // namespace fusion::store
