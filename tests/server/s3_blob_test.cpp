// The S3 backend beyond the blob store contract: the Signature V4 signer against AWS's
// documented example, a 20 MiB blob through a multipart upload read back as a stream of ranged
// GETs, retries across an s3rver outage (a put outlives a short one and fails clearly after a
// long one, leaving nothing behind), and bad credentials or a missing bucket refused clearly.

#include <gtest/gtest.h>

#include <algorithm>
#include <ctime>
#include <string>
#include <thread>

#include "server/store/s3_blobs.hpp"
#include "server/store/s3_sign.hpp"
#include "server/store/types.hpp"
#include "tests/server/s3_server.hpp"

namespace fusion::store {
namespace {

using test::S3Server;

// AWS's "GET Object" example of the Signature Version 4 documentation (examplebucket, a Range
// header, 2013-05-24): the signature it lists.
TEST(S3Sign, MatchesAwsDocumentedExample) {
  s3::SignInput in;
  in.method = "GET";
  in.host = "examplebucket.s3.amazonaws.com";
  in.path = "/test.txt";
  in.headers = {{"Range", "bytes=0-9"}};
  in.payload_hash = s3::sha256_hex("");
  in.region = "us-east-1";
  std::tm tm{};
  tm.tm_year = 113;
  tm.tm_mon = 4;
  tm.tm_mday = 24;
  in.now = timegm(&tm);
  const s3::Params h =
      s3::sign(in, {"AKIAIOSFODNN7EXAMPLE", "wJalrXUtnFEMI/K7MDENG/bPxRfiCYEXAMPLEKEY", ""});
  std::string auth;
  for (const auto& [k, v] : h)
    if (k == "Authorization") auth = v;
  EXPECT_EQ(auth,
            "AWS4-HMAC-SHA256 Credential=AKIAIOSFODNN7EXAMPLE/20130524/us-east-1/s3/aws4_request, "
            "SignedHeaders=host;range;x-amz-content-sha256;x-amz-date, "
            "Signature=f0e8bdb87c964420e857bd35b5d6ed310bd44f0170aba48dd91039c6036bdb41");
  EXPECT_EQ(s3::canonical_query({{"uploads", ""}, {"b", "x y"}, {"a", "1/2"}}),
            "a=1%2F2&b=x%20y&uploads=");
}

TEST(S3Sign, UrlsAndEnvironment) {
  s3::Config c;
  EXPECT_TRUE(s3::parse_url("s3://bucket/some/prefix", c));
  EXPECT_EQ(c.bucket, "bucket");
  EXPECT_EQ(c.prefix, "some/prefix/");
  EXPECT_FALSE(s3::parse_url("/srv/blobs", c));
  EXPECT_THROW(s3::parse_url("s3:///x", c), std::invalid_argument);
  ::setenv("AWS_REGION", "eu-west-3", 1);
  s3::Config e;
  s3::fill_from_environment(e);
  EXPECT_EQ(e.region, "eu-west-3");
  ::unsetenv("AWS_REGION");
}

class S3BlobTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string why;
    server = S3Server::shared(&why);
    if (!server) GTEST_SKIP() << "no S3 server for this test: " << why;
    prefix = "t" + random_hex(8) + "/";
  }
  S3Server* server = nullptr;
  std::string prefix;
};

TEST_F(S3BlobTest, ALargeBlobGoesUpInPartsAndIsReadAsItIsConsumed) {
  S3BlobStore blobs(server->config(prefix));
  std::string big(20u << 20, '\0');
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>((i * 131) >> 7);
  const std::string key = output_key(Kind::Scan, random_hex(16), "mesh-raw.ply");
  std::vector<std::string> steps;
  blobs.set_step_hook([&](std::string_view s) { steps.emplace_back(s); });
  blobs.put(key, big);
  EXPECT_EQ(steps, (std::vector<std::string>{"write", "complete"}));  // a multipart upload
  const std::uint64_t before = blobs.client().attempts();
  auto in = blobs.open(key);
  std::string head(1000, '\0');
  in->read(head.data(), head.size());
  EXPECT_EQ(head, big.substr(0, 1000));
  // A HEAD and one ranged GET so far: the rest is fetched as it is read.
  EXPECT_EQ(blobs.client().attempts() - before, 2u);
  std::string rest((std::istreambuf_iterator<char>(*in)), std::istreambuf_iterator<char>());
  EXPECT_TRUE(head + rest == big);
  EXPECT_EQ(blobs.client().attempts() - before, 1u + 5u);  // 20 MiB in 4 MiB ranges
  EXPECT_EQ(blobs.bytes_stored(), big.size());
  EXPECT_EQ(blobs.sweep_unfinished("scans/"), 0);
}

TEST_F(S3BlobTest, FramesGoUpWithoutAHeadAndBatchesOfNewBlobsWithOneWhereIgnored) {
  s3::Config c = server->config(prefix);
  c.put_parallel = 4;
  S3BlobStore blobs(c);
  // s3rver ignores If-None-Match on a PUT (it reads it on GET only), so batches of new blobs
  // are checked with a HEAD each here; AWS S3 and MinIO refuse the second PUT with 412
  // (s3_batch_test.cpp runs that path against a server that honours it).
  EXPECT_FALSE(blobs.conditional_writes());
  const std::string id = random_hex(16);
  std::vector<std::string> bytes;
  for (int i = 0; i < 6; ++i) bytes.push_back(std::string(1000 + i, char('a' + i)));
  std::vector<std::pair<std::string, std::string_view>> batch;
  for (int i = 0; i < 6; ++i)
    batch.emplace_back(frame_key(id, std::to_string(i) + ".depth.raw"), bytes[i]);
  std::uint64_t before = blobs.client().attempts();
  blobs.put_all(batch);  // a frame's depth and colour: replacing puts, one PUT each
  EXPECT_EQ(blobs.client().attempts() - before, 6u);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(blobs.read(batch[i].first), bytes[i]);
  blobs.remove_prefix(record_prefix(Kind::Scan, id));
  before = blobs.client().attempts();
  blobs.put_batch(batch);  // new blobs: a HEAD and a PUT each here
  EXPECT_EQ(blobs.client().attempts() - before, 12u);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(blobs.read(batch[i].first), bytes[i]);
}

TEST_F(S3BlobTest, ListingsFollowContinuationTokensAcrossPages) {
  s3::Config c = server->config(prefix);
  c.list_page = 2;
  S3BlobStore blobs(c);
  const std::string id = random_hex(16);
  std::vector<std::string> keys;
  for (int i = 0; i < 5; ++i) {
    keys.push_back(frame_key(id, std::to_string(i) + ".depth.png"));
    blobs.put(keys.back(), std::string(i + 1, 'd'));
  }
  blobs.put(frame_key(random_hex(16), "0.depth.png"), "other");
  std::vector<std::string> listed = blobs.list(record_prefix(Kind::Scan, id));
  std::sort(listed.begin(), listed.end());
  EXPECT_EQ(listed, keys);  // three pages of two
  EXPECT_EQ(blobs.children("scans/").size(), 2u);
  EXPECT_EQ(blobs.bytes_stored(), 1u + 2 + 3 + 4 + 5 + 5);
  blobs.remove_prefix(record_prefix(Kind::Scan, id));
  EXPECT_TRUE(blobs.list(record_prefix(Kind::Scan, id)).empty());
}

TEST_F(S3BlobTest, APutOutlivesAShortOutageAndFailsClearlyAfterALongOne) {
  s3::Config c = server->config(prefix);
  c.retry_s = 4;
  S3BlobStore blobs(c);
  const std::string a = frame_key(random_hex(16), "1.depth.png");
  server->stop();
  std::thread back([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    server->start();
  });
  EXPECT_NO_THROW(blobs.put(a, "depth"));  // retried until s3rver was back
  back.join();
  EXPECT_EQ(blobs.read(a), "depth");

  const std::string b = frame_key(random_hex(16), "2.depth.png");
  server->stop();
  const auto t0 = std::chrono::steady_clock::now();
  try {
    blobs.put(b, std::string(12u << 20, 'x'));  // multipart: fails at its first request
    ADD_FAILURE() << "a put to a stopped server succeeded";
  } catch (const Unavailable& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(b), std::string::npos) << what;
    EXPECT_NE(what.find("gave up after"), std::string::npos) << what;
  }
  const double took =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GT(took, 3.0);
  EXPECT_LT(took, 8.0);
  ASSERT_EQ(server->start(), "");
  EXPECT_FALSE(blobs.exists(b));  // nothing half-written is visible
  EXPECT_EQ(blobs.list(record_prefix(Kind::Scan, b.substr(6, 32))).size(), 0u);
  EXPECT_FALSE(blobs.check_writable());
}

TEST_F(S3BlobTest, BadCredentialsAndAMissingBucketAreRefusedClearly) {
  s3::Config c = server->config(prefix);
  // s3rver checks the access key but not V4 signatures (the signer is checked against AWS's
  // example above), so the wrong credential here is the key id.
  c.credentials.access_key = "NOT-S3RVER";
  c.retry_s = 0.5;
  try {
    S3BlobStore blobs(c);
    ADD_FAILURE() << "a store with an unknown access key opened";
  } catch (const Unavailable& e) {
    EXPECT_NE(std::string(e.what()).find("credentials"), std::string::npos) << e.what();
  }
  c = server->config(prefix);
  c.bucket = "no-such-bucket";
  try {
    S3BlobStore blobs(c);
    ADD_FAILURE() << "a store on a missing bucket opened";
  } catch (const Unavailable& e) {
    EXPECT_NE(std::string(e.what()).find("no such bucket"), std::string::npos) << e.what();
  }
  c = server->config(prefix);
  c.credentials = {};
  EXPECT_THROW(S3BlobStore{c}, std::invalid_argument);
}

}  // namespace
}  // namespace fusion::store
