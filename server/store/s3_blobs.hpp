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

#include "server/store/blob_store.hpp"
#include "server/store/s3_client.hpp"

namespace fusion::store {

class S3BlobStore : public BlobStore {
 public:
  explicit S3BlobStore(s3::Config config);

  std::string describe() const override;
  void put(const std::string& key, std::string_view bytes) override;
  void put_batch(const std::vector<std::pair<std::string, std::string_view>>& blobs) override;
  std::unique_ptr<std::istream> open(const std::string& key) const override;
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

 private:
  struct Listing {
    std::vector<std::pair<std::string, std::uint64_t>> objects;  // key (under the prefix), size
  };
  // ListObjectsV2 of everything under `prefix`, following continuation tokens.
  Listing list_all(const std::string& prefix) const;
  void put_multipart(const std::string& key, std::string_view bytes);
  void copy(const std::string& from, const std::string& to);

  std::shared_ptr<s3::Client> client_;  // shared with open streams
  // bytes_stored() lists the whole prefix: its answer is kept for a while, not re-listed on
  // every /metrics scrape.
  mutable std::mutex bytes_mutex_;
  mutable std::uint64_t bytes_ = 0;
  mutable std::chrono::steady_clock::time_point bytes_at_{};
};

}  // namespace fusion::store
