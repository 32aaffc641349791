#pragma once
// A small S3 REST client over libcurl: one signed request to a bucket on an S3-compatible
// server (AWS S3, MinIO, Ceph RGW; s3rver in the tests), path-style addressing, retried with
// exponential backoff on connection errors, timeouts, 5xx and 429 for a bounded time.

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "server/store/s3_credentials.hpp"
#include "server/store/s3_sign.hpp"

namespace fusion::store::s3 {

struct Config {
  std::string endpoint;  // "http://127.0.0.1:4568"; empty: https://s3.REGION.amazonaws.com
  std::string region;    // empty: AWS_REGION, AWS_DEFAULT_REGION or us-east-1
  std::string bucket;
  std::string prefix;  // key prefix inside the bucket, "" or ending in '/'
  Credentials credentials;
  // Temporary credentials fetched and refreshed (web identity, container); null: `credentials`.
  std::shared_ptr<CredentialSource> credential_source;
  double retry_s = 4;         // how long a request is retried before it fails
  double timeout_s = 30;      // one attempt's limit (connecting: a fifth of it)
  std::size_t part_bytes = 8u << 20;  // blobs larger than this go up in parts (>= 5 MiB)
  std::size_t read_bytes = 4u << 20;  // a streamed read's ranged GETs
  int put_parallel = 4;               // a batch's objects sent at once, at most (>= 1)
  int list_page = 1000;               // keys per ListObjectsV2 page (max-keys)
};

/// "s3://BUCKET/PREFIX" into config.bucket and config.prefix; false when it is no s3:// URL.
/// Throws std::invalid_argument for an s3:// URL without a bucket.
bool parse_url(const std::string& url, Config& config);
/// Credentials, region and endpoint not given on the command line from AWS_ACCESS_KEY_ID,
/// AWS_SECRET_ACCESS_KEY, AWS_SESSION_TOKEN, AWS_REGION (or AWS_DEFAULT_REGION) and
/// AWS_ENDPOINT_URL; without static keys, a web identity or container credentials source when
/// the environment names one (s3_credentials.hpp).
void fill_from_environment(Config& config);

struct Response {
  long status = 0;
  std::string body;
  std::map<std::string, std::string> headers;  // names in lower case
  int attempts = 1;  // requests send() made for it (more than one: earlier tries failed)
  std::string error_code() const;              // <Code> of an S3 error body, or "HTTP <status>"
  std::string error_message() const;           // <Message>, or the body's start
};

struct Request {
  std::string method = "GET";
  std::string key;  // the object's key under the prefix; "" for the bucket itself
  Params query;
  Params headers;
  std::string_view body;
  bool raw_key = false;  // key is already the full key in the bucket (no prefix added)
};

class Client {
 public:
  explicit Client(Config config);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const Config& config() const { return config_; }
  /// "s3://bucket/prefix at http://host:port".
  std::string describe() const;
  /// Sends `request`, retrying connection errors, timeouts, 5xx and 429 with backoff for up to
  /// config.retry_s; the last response otherwise. Throws store::Unavailable naming `what` when
  /// the server cannot be reached within that time.
  Response send(const Request& request, const std::string& what) const;
  /// send(), and Unavailable naming `what` and S3's error code and message unless the status
  /// is one of `ok` (default: 2xx).
  Response expect(const Request& request, const std::string& what,
                  std::vector<long> ok = {}) const;
  /// Requests sent, for tests and /metrics: every attempt counted.
  std::uint64_t attempts() const;

 private:
  Response once(const Request& request, std::string& transport_error) const;
  void* take_handle() const;
  void give_handle(void* handle) const;

  Config config_;
  std::string scheme_host_;  // "http://127.0.0.1:4568"
  std::string host_;         // "127.0.0.1:4568"
  mutable std::mutex mutex_;
  mutable std::vector<void*> handles_;  // idle CURL easy handles: their connections reused
  mutable std::uint64_t attempts_ = 0;
};

/// The text of each <tag>...</tag> in `xml`, in order (S3's small, regular XML answers).
std::vector<std::string> xml_values(std::string_view xml, std::string_view tag);
/// XML entities (&amp; &lt; &gt; &quot; &apos;) decoded.
std::string xml_unescape(std::string_view s);

}  // namespace fusion::store::s3
