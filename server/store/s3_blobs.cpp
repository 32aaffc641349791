#include "server/store/s3_blobs.hpp"

#include <algorithm>
#include <atomic>
#include <exception>
#include <functional>
#include <set>
#include <stdexcept>
#include <system_error>
#include <thread>

#include "server/store/types.hpp"

namespace fusion::store {
namespace {

using s3::Request;

// A blob read by ranged GETs of `chunk` bytes, each made when the previous one is consumed.
class RangeBuf : public std::streambuf {
 public:
  RangeBuf(std::shared_ptr<s3::Client> client, std::string key, std::uint64_t size,
           std::string etag)
      : client_(std::move(client)), key_(std::move(key)), size_(size), etag_(std::move(etag)) {}

 protected:
  int_type underflow() override {
    if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
    if (pos_ >= size_) return traits_type::eof();
    const std::uint64_t end = std::min<std::uint64_t>(size_, pos_ + client_->config().read_bytes);
    Request r;
    r.key = key_;
    r.headers = {{"Range", "bytes=" + std::to_string(pos_) + "-" + std::to_string(end - 1)}};
    if (!etag_.empty()) r.headers.emplace_back("If-Match", etag_);
    // Throws on failure; the istream turns that into badbit (BlobStore::read reports it).
    buf_ = client_->expect(r, key_, {200, 206}).body;
    if (buf_.empty()) return traits_type::eof();
    pos_ += buf_.size();
    setg(buf_.data(), buf_.data(), buf_.data() + buf_.size());
    return traits_type::to_int_type(*gptr());
  }

  // Seeking within the range held moves in it; elsewhere the next read GETs from there.
  pos_type seekoff(off_type off, std::ios_base::seekdir dir,
                   std::ios_base::openmode which) override {
    const off_type here = off_type(pos_) - (egptr() - gptr());
    const off_type base = dir == std::ios_base::beg   ? 0
                          : dir == std::ios_base::cur ? here
                                                      : off_type(size_);
    return seekpos(pos_type(base + off), which);
  }
  pos_type seekpos(pos_type to, std::ios_base::openmode which) override {
    const off_type p = off_type(to);
    if (!(which & std::ios_base::in) || p < 0 || std::uint64_t(p) > size_)
      return pos_type(off_type(-1));
    const off_type held_from = off_type(pos_) - (egptr() - eback());
    if (eback() && p >= held_from && p <= off_type(pos_)) {
      setg(eback(), eback() + (p - held_from), egptr());
    } else {
      pos_ = std::uint64_t(p);
      buf_.clear();
      setg(nullptr, nullptr, nullptr);
    }
    return to;
  }

 private:
  std::shared_ptr<s3::Client> client_;
  std::string key_;
  std::uint64_t size_, pos_ = 0;
  std::string etag_;
  std::string buf_;
};

class RangeStream : public std::istream {
 public:
  template <class... A>
  explicit RangeStream(A&&... a) : std::istream(nullptr), buf_(std::forward<A>(a)...) {
    rdbuf(&buf_);
  }

 private:
  RangeBuf buf_;
};

bool ok_status(long s) { return s >= 200 && s < 300; }

// Runs task(i) for every i < n on up to `width` threads, the caller's among them, and returns
// once all have finished; after a failure the tasks not yet begun are skipped. done[i] says
// whether task i returned. The first failure is rethrown once no task runs any more.
void run_parallel(std::size_t n, int width, const std::function<void(std::size_t)>& task,
                  std::vector<char>& done) {
  done.assign(n, 0);
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  std::mutex mutex;
  std::exception_ptr first;
  const auto work = [&] {
    for (std::size_t i = 0; !failed && (i = next++) < n;) {
      try {
        task(i);
        done[i] = 1;
      } catch (...) {
        std::lock_guard lock(mutex);
        if (!first) first = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> helpers;
  const std::size_t extra = std::min<std::size_t>(n, std::size_t(std::max(width, 1))) - 1;
  for (std::size_t t = 0; t < extra; ++t) {
    try {
      helpers.emplace_back(work);
    } catch (const std::system_error&) {
      break;  // no thread to spare: the ones there (the caller at least) do the rest
    }
  }
  work();
  for (auto& t : helpers) t.join();
  if (first) std::rethrow_exception(first);
}

// CopyObject and CompleteMultipartUpload may answer 200 with an <Error> body.
void check_body(const s3::Response& resp, const std::string& what) {
  if (resp.body.find("<Error>") != std::string::npos)
    throw Unavailable("s3 " + what + ": " + resp.error_code() + ": " + resp.error_message());
}

}  // namespace

S3BlobStore::S3BlobStore(s3::Config config)
    : client_(std::make_shared<s3::Client>(std::move(config))) {
  // The bucket must be there and ours: a HEAD answers 200 (404: no such bucket, 403: the
  // credentials do not fit).
  Request r;
  r.method = "HEAD";
  const s3::Response resp = client_->send(r, "bucket");
  if (!ok_status(resp.status))
    throw Unavailable("s3: bucket " + client_->describe() + " is not usable: HTTP " +
                      std::to_string(resp.status) +
                      (resp.status == 404   ? " (no such bucket)"
                       : resp.status == 403 ? " (access denied: check the credentials)"
                                            : ""));
}

std::string S3BlobStore::describe() const { return client_->describe(); }

void S3BlobStore::put(const std::string& key, std::string_view bytes) {
  check_key(key);
  if (const StepHook h = hook()) h("write");
  put_one(key, bytes, false);
}

void S3BlobStore::put_one(const std::string& key, std::string_view bytes, bool if_absent) {
  if (bytes.size() > client_->config().part_bytes) {
    // A conditional CompleteMultipartUpload is newer than a conditional PUT: ask with a HEAD.
    if (if_absent && exists(key)) throw std::runtime_error("s3: " + key + " exists already");
    return put_multipart(key, bytes);
  }
  Request r;
  r.method = "PUT";
  r.key = key;
  r.body = bytes;
  if (if_absent) r.headers = {{"If-None-Match", "*"}};
  const s3::Response resp =
      client_->expect(r, key, if_absent ? std::vector<long>{200, 412} : std::vector<long>{});
  if (resp.status == 412) {
    // Retried: an earlier try may have landed and only its answer been lost.
    if (resp.attempts > 1 && holds(key, bytes)) return;
    throw std::runtime_error("s3: " + key + " exists already");
  }
}

bool S3BlobStore::holds(const std::string& key, std::string_view bytes) const {
  Request r;
  r.method = "HEAD";
  r.key = key;
  const s3::Response resp = client_->expect(r, key, {200, 404});
  if (resp.status != 200) return false;
  const auto len = resp.headers.find("content-length");
  const auto etag = resp.headers.find("etag");
  return len != resp.headers.end() && len->second == std::to_string(bytes.size()) &&
         etag != resp.headers.end() && etag->second == "\"" + s3::md5_hex(bytes) + "\"";
}

bool S3BlobStore::conditional_writes() const {
  std::lock_guard lock(probe_mutex_);
  if (conditional_) return *conditional_;
  Request r;
  r.method = "PUT";
  r.key = ".conditional-probe-" + random_hex(8);
  r.body = "probe";
  r.headers = {{"If-None-Match", "*"}};
  // A server that refuses the header (4xx, 501) has no conditional writes either.
  bool honoured = false;
  if (ok_status(client_->send(r, r.key).status))
    honoured = client_->send(r, r.key).status == 412;
  Request del;
  del.method = "DELETE";
  del.key = r.key;
  client_->expect(del, r.key, {200, 204, 404});
  conditional_ = honoured;
  return honoured;
}

void S3BlobStore::put_multipart(const std::string& key, std::string_view bytes) {
  Request init;
  init.method = "POST";
  init.key = key;
  init.query = {{"uploads", ""}};
  const auto ids = s3::xml_values(client_->expect(init, key + " (start multipart)").body, "UploadId");
  if (ids.empty()) throw Unavailable("s3 " + key + ": multipart upload started without an id");
  const std::string id = ids.front();
  try {
    std::string done = "<CompleteMultipartUpload>";
    const std::size_t part = std::max<std::size_t>(client_->config().part_bytes, 5u << 20);
    for (std::size_t at = 0, n = 1; at < bytes.size(); at += part, ++n) {
      Request r;
      r.method = "PUT";
      r.key = key;
      r.query = {{"partNumber", std::to_string(n)}, {"uploadId", id}};
      r.body = bytes.substr(at, part);
      const s3::Response resp = client_->expect(r, key + " (part " + std::to_string(n) + ")");
      const auto etag = resp.headers.find("etag");
      if (etag == resp.headers.end())
        throw Unavailable("s3 " + key + ": part " + std::to_string(n) + " has no ETag");
      done += "<Part><PartNumber>" + std::to_string(n) + "</PartNumber><ETag>" + etag->second +
              "</ETag></Part>";
    }
    done += "</CompleteMultipartUpload>";
    if (const StepHook h = hook()) h("complete");
    Request fin;
    fin.method = "POST";
    fin.key = key;
    fin.query = {{"uploadId", id}};
    fin.body = done;
    check_body(client_->expect(fin, key + " (complete multipart)"), key);
  } catch (...) {
    // Never completed, so never visible; the parts are freed now or by sweep_unfinished.
    Request abort;
    abort.method = "DELETE";
    abort.key = key;
    abort.query = {{"uploadId", id}};
    try {
      client_->send(abort, key + " (abort multipart)");
    } catch (const std::exception&) {
    }
    throw;
  }
}

void S3BlobStore::put_parallel(const std::vector<std::pair<std::string, std::string_view>>& blobs,
                               bool if_absent) {
  for (const auto& b : blobs) {
    check_key(b.first);
    if (const StepHook h = hook()) h("write");
  }
  // A HEAD where the server ignores If-None-Match; asked before any PUT goes out.
  const bool conditional = if_absent && conditional_writes();
  std::vector<char> done;
  try {
    run_parallel(
        blobs.size(), client_->config().put_parallel,
        [&](std::size_t i) {
          const auto& [key, bytes] = blobs[i];
          if (if_absent && !conditional && exists(key))
            throw std::runtime_error("s3: " + key + " exists already");
          put_one(key, bytes, conditional);
        },
        done);
  } catch (...) {
    for (std::size_t i = 0; i < blobs.size(); ++i) {
      if (!done[i]) continue;
      try {
        remove(blobs[i].first);
      } catch (const std::exception&) {
      }
    }
    throw;
  }
}

void S3BlobStore::put_all(const std::vector<std::pair<std::string, std::string_view>>& blobs) {
  put_parallel(blobs, false);
}

void S3BlobStore::put_batch(const std::vector<std::pair<std::string, std::string_view>>& blobs) {
  put_parallel(blobs, true);
}

BlobReader S3BlobStore::open_sized(const std::string& key) const {
  check_key(key);
  Request r;
  r.method = "HEAD";
  r.key = key;
  const s3::Response resp = client_->send(r, key);
  if (resp.status == 404) throw NotFound("no blob " + key);
  if (!ok_status(resp.status))
    throw Unavailable("s3 HEAD " + key + " (" + describe() + "): HTTP " +
                      std::to_string(resp.status));
  const auto len = resp.headers.find("content-length");
  const auto etag = resp.headers.find("etag");
  std::uint64_t size = 0;
  try {
    if (len != resp.headers.end()) size = std::stoull(len->second);
  } catch (const std::exception&) {
    throw Unavailable("s3 HEAD " + key + ": Content-Length '" + len->second + "' is no size");
  }
  return {std::make_unique<RangeStream>(client_, key, size,
                                        etag == resp.headers.end() ? "" : etag->second),
          size};
}

bool S3BlobStore::exists(const std::string& key) const {
  check_key(key);
  Request r;
  r.method = "HEAD";
  r.key = key;
  return client_->expect(r, key, {200, 404}).status == 200;
}

S3BlobStore::Listing S3BlobStore::list_all(const std::string& prefix) const {
  const std::string& root = client_->config().prefix;
  Listing out;
  std::string token;
  do {
    Request r;
    r.query = {{"list-type", "2"},
               {"prefix", root + prefix},
               {"max-keys", std::to_string(client_->config().list_page)}};
    if (!token.empty()) r.query.emplace_back("continuation-token", token);
    const std::string body = client_->expect(r, "list " + prefix).body;
    for (const std::string& item : s3::xml_values(body, "Contents")) {
      const auto keys = s3::xml_values(item, "Key"), sizes = s3::xml_values(item, "Size");
      if (keys.empty() || keys.front().rfind(root, 0) != 0) continue;
      out.objects.emplace_back(keys.front().substr(root.size()),
                               sizes.empty() ? 0 : std::stoull(sizes.front()));
    }
    const auto truncated = s3::xml_values(body, "IsTruncated");
    const auto next = s3::xml_values(body, "NextContinuationToken");
    token = !truncated.empty() && truncated.front() == "true" && !next.empty() ? next.front() : "";
  } while (!token.empty());
  return out;
}

std::vector<std::string> S3BlobStore::list(const std::string& prefix) const {
  check_key(prefix);
  std::vector<std::string> out;
  for (auto& [key, size] : list_all(prefix).objects) out.push_back(std::move(key));
  return out;
}

std::vector<std::string> S3BlobStore::children(const std::string& prefix) const {
  check_key(prefix);
  // From the full listing rather than with delimiter '/': s3rver leaves out the common prefixes
  // of keys two or more levels down, and the one caller (start-up recovery) lists every
  // record's blobs next anyway.
  std::set<std::string> names;
  for (const auto& [key, size] : list_all(prefix).objects) {
    const std::string rest = key.substr(prefix.size());
    names.insert(rest.substr(0, rest.find('/')));
  }
  return {names.begin(), names.end()};
}

void S3BlobStore::remove(const std::string& key) {
  check_key(key);
  Request r;
  r.method = "DELETE";
  r.key = key;
  client_->expect(r, key, {200, 204, 404});
}

void S3BlobStore::remove_prefix(const std::string& prefix) {
  for (const std::string& key : list(prefix)) remove(key);
}

void S3BlobStore::copy(const std::string& from, const std::string& to) {
  const s3::Config& c = client_->config();
  Request r;
  r.method = "PUT";
  r.key = to;
  r.headers = {{"x-amz-copy-source",
                "/" + c.bucket + "/" + s3::uri_encode(c.prefix + from, true)}};
  check_body(client_->expect(r, from + " -> " + to), "copy " + from + " to " + to);
}

void S3BlobStore::move(const std::string& prefix, const std::string& to) {
  check_key(prefix);
  check_key(to);
  std::vector<std::string> keys;
  if (!prefix.empty() && prefix.back() == '/') keys = list(prefix);
  else if (exists(prefix)) keys = {prefix};
  else keys = list(prefix + "/");
  // Copy then delete, blob by blob: a failure in between leaves both, never neither.
  for (const std::string& key : keys) {
    copy(key, to + "/" + key);
    remove(key);
  }
}

int S3BlobStore::sweep_unfinished(const std::string& prefix) {
  check_key(prefix);
  const std::string& root = client_->config().prefix;
  Request r;
  r.query = {{"uploads", ""}, {"prefix", root + prefix}};
  const s3::Response resp = client_->send(r, "list multipart uploads " + prefix);
  // Servers without ListMultipartUploads (s3rver) keep no visible trace of unfinished ones.
  if (resp.status == 501 || resp.error_code() == "NotImplemented") return 0;
  if (!ok_status(resp.status))
    throw Unavailable("s3 list multipart uploads " + prefix + ": " + resp.error_code() + ": " +
                      resp.error_message());
  int n = 0;
  for (const std::string& upload : s3::xml_values(resp.body, "Upload")) {
    const auto keys = s3::xml_values(upload, "Key"), ids = s3::xml_values(upload, "UploadId");
    if (keys.empty() || ids.empty()) continue;
    Request abort;
    abort.method = "DELETE";
    abort.key = keys.front();
    abort.raw_key = true;
    abort.query = {{"uploadId", ids.front()}};
    client_->expect(abort, keys.front() + " (abort multipart)", {200, 204, 404});
    ++n;
  }
  return n;
}

std::uint64_t S3BlobStore::bytes_stored() const {
  constexpr auto kFresh = std::chrono::seconds(30);
  std::lock_guard lock(bytes_mutex_);
  const auto now = std::chrono::steady_clock::now();
  if (bytes_at_ != std::chrono::steady_clock::time_point{} && now - bytes_at_ < kFresh)
    return bytes_;
  std::uint64_t total = 0;
  for (const auto& [key, size] : list_all("").objects) total += size;
  bytes_ = total;
  bytes_at_ = now;
  return total;
}

std::optional<std::string> S3BlobStore::check_writable() {
  try {
    Request r;
    r.method = "PUT";
    r.key = ".readyz";
    r.body = "ok";
    client_->expect(r, ".readyz");
    r.method = "DELETE";
    r.body = {};
    client_->expect(r, ".readyz", {200, 204, 404});
    return std::nullopt;
  } catch (const std::exception& e) {
    return std::string(e.what());
  }
}

}  // namespace fusion::store
