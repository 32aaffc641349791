// The S3 backend's batches against a small S3 fake (cpp-httplib, in the test) that does what
// s3rver cannot: it honours If-None-Match: * on PUT as AWS S3 and MinIO do, holds each PUT a
// while and counts how many are in flight, refuses chosen keys with 500, and stores one PUT
// but loses its answer. So: a batch's PUTs run at once up to put_parallel and no further, new
// blobs are written conditionally without a HEAD each, an existing key is refused and left as
// it was, a failing object fails the batch naming it with none of the others left, and a
// retried conditional PUT whose first try landed is recognised as ours.

#include <gtest/gtest.h>
#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>

#include "server/store/s3_blobs.hpp"
#include "server/store/s3_sign.hpp"
#include "server/store/types.hpp"

namespace fusion::store {
namespace {

using namespace std::chrono_literals;

class FakeS3 {
 public:
  explicit FakeS3(bool conditional) : conditional_(conditional) {
    server_.Get("/bucket", [](const httplib::Request&, httplib::Response& res) {
      res.status = 200;  // HEAD of the bucket (and a GET): it is there
    });
    server_.Get("/bucket/(.+)", [this](const httplib::Request& req, httplib::Response& res) {
      std::lock_guard lock(mutex_);
      const auto it = objects.find(req.matches[1]);
      if (it == objects.end()) {
        res.status = 404;
        return;
      }
      res.set_header("ETag", "\"" + s3::md5_hex(it->second) + "\"");
      res.set_content(it->second, "application/octet-stream");
    });
    server_.Put("/bucket/(.+)", [this](const httplib::Request& req, httplib::Response& res) {
      const std::string key = req.matches[1];
      const int now = ++in_flight;
      for (int seen = max_in_flight;
           now > seen && !max_in_flight.compare_exchange_weak(seen, now);) {
      }
      std::this_thread::sleep_for(hold);
      --in_flight;
      std::lock_guard lock(mutex_);
      ++puts;
      if (key.find("refused") != std::string::npos) {
        res.status = 500;
        res.set_content("<Error><Code>InternalError</Code><Message>refused</Message></Error>",
                        "application/xml");
        return;
      }
      if (conditional_ && req.get_header_value("If-None-Match") == "*" && objects.count(key)) {
        res.status = 412;
        res.set_content("<Error><Code>PreconditionFailed</Code></Error>", "application/xml");
        return;
      }
      objects[key] = req.body;
      res.set_header("ETag", "\"" + s3::md5_hex(req.body) + "\"");
      if (key.find("lost") != std::string::npos && lost.insert(key).second)
        res.status = 503;  // stored, but the answer says otherwise: the client tries again
    });
    server_.Delete("/bucket/(.+)", [this](const httplib::Request& req, httplib::Response& res) {
      std::lock_guard lock(mutex_);
      objects.erase(req.matches[1]);
      res.status = 204;
    });
    port_ = server_.bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~FakeS3() {
    server_.stop();
    thread_.join();
  }
  s3::Config config() const {
    s3::Config c;
    c.endpoint = "http://127.0.0.1:" + std::to_string(port_);
    c.bucket = "bucket";
    c.credentials = {"KEY", "SECRET", ""};
    c.retry_s = 0.3;
    return c;
  }
  std::set<std::string> keys() {
    std::lock_guard lock(mutex_);
    std::set<std::string> out;
    for (const auto& [k, v] : objects) out.insert(k);
    return out;
  }

  std::mutex mutex_;
  std::map<std::string, std::string> objects;
  std::set<std::string> lost;
  std::atomic<int> in_flight{0}, max_in_flight{0};
  int puts = 0;
  std::chrono::milliseconds hold{0};

 private:
  bool conditional_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
};

std::vector<std::pair<std::string, std::string_view>> batch_of(const std::vector<std::string>& keys,
                                                               const std::string& bytes) {
  std::vector<std::pair<std::string, std::string_view>> out;
  for (const std::string& k : keys) out.emplace_back(k, bytes);
  return out;
}

TEST(S3Batch, ABatchsPutsRunAtOnceUpToTheBound) {
  FakeS3 fake(true);
  fake.hold = 100ms;
  s3::Config c = fake.config();
  c.put_parallel = 4;
  S3BlobStore blobs(c);
  std::vector<std::string> keys;
  for (int i = 0; i < 8; ++i) keys.push_back("scans/a/frames/" + std::to_string(i) + ".depth.raw");
  const auto t0 = std::chrono::steady_clock::now();
  blobs.put_all(batch_of(keys, "depth"));
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_EQ(fake.max_in_flight.load(), 4);  // never more than put_parallel
  EXPECT_LT(took, 700ms);                   // two rounds of 100 ms, not eight
  EXPECT_EQ(fake.keys().size(), 8u);
  c.put_parallel = 1;
  S3BlobStore one(c);
  fake.max_in_flight = 0;
  one.put_all(batch_of(keys, "again"));
  EXPECT_EQ(fake.max_in_flight.load(), 1);
}

TEST(S3Batch, NewBlobsAreWrittenConditionallyAndAnExistingOneIsLeftAlone) {
  FakeS3 fake(true);
  S3BlobStore blobs(fake.config());
  EXPECT_TRUE(blobs.conditional_writes());  // probed once: its PUT twice, the second 412
  const std::string a = "scans/a/frames/1.depth.raw", b = "scans/a/frames/1.color.jpg";
  std::uint64_t before = blobs.client().attempts();
  blobs.put_batch(batch_of({a, b}, "one"));
  EXPECT_EQ(blobs.client().attempts() - before, 2u);  // two PUTs, no HEAD
  const std::string c = "scans/a/frames/2.depth.raw";
  try {
    blobs.put_batch({{c, "two"}, {a, "overwritten?"}});
    ADD_FAILURE() << "a batch over an existing key was stored";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(a + " exists already"), std::string::npos) << e.what();
  }
  EXPECT_EQ(fake.keys(), (std::set<std::string>{a, b}));  // c removed again, a untouched
  EXPECT_EQ(blobs.read(a), "one");
}

TEST(S3Batch, AFailingObjectFailsTheBatchAndLeavesNoneOfTheOthers) {
  for (const bool conditional : {true, false}) {
    SCOPED_TRACE(conditional ? "conditional writes" : "HEAD before PUT");
    FakeS3 fake(conditional);
    s3::Config c = fake.config();
    c.put_parallel = 3;
    S3BlobStore blobs(c);
    std::vector<std::string> keys;
    for (int i = 0; i < 7; ++i)
      keys.push_back("scans/b/frames/" + std::to_string(i) + ".depth.raw");
    keys[4] = "scans/b/frames/refused.depth.raw";
    for (const bool fresh : {false, true}) {
      try {
        fresh ? blobs.put_batch(batch_of(keys, "x")) : blobs.put_all(batch_of(keys, "x"));
        ADD_FAILURE() << "a batch with an object the server refuses was stored";
      } catch (const Unavailable& e) {
        EXPECT_NE(std::string(e.what()).find("refused.depth.raw"), std::string::npos) << e.what();
      }
      EXPECT_TRUE(fake.keys().empty());
    }
  }
}

TEST(S3Batch, ARetriedConditionalPutWhoseFirstTryLandedIsOurs) {
  FakeS3 fake(true);
  S3BlobStore blobs(fake.config());
  const std::string key = "scans/c/frames/lost.depth.raw";
  blobs.put_batch({{key, "mine"}});  // 503 (but stored), then 412: the same bytes are there
  EXPECT_EQ(blobs.read(key), "mine");
  // Another writer's object under a key whose answer got lost: not ours, refused.
  const std::string other = "scans/c/frames/lost2.depth.raw";
  {
    std::lock_guard lock(fake.mutex_);
    fake.objects[other] = "theirs";
    fake.lost.insert(other);  // no 503 for it: the first try is answered 412 at once
  }
  EXPECT_THROW(blobs.put_batch({{other, "mine"}}), std::runtime_error);
  EXPECT_EQ(blobs.read(other), "theirs");
}

}  // namespace
}  // namespace fusion::store
