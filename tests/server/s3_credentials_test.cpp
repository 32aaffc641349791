// Temporary S3 credentials: a fake container-credentials endpoint and a fake STS
// (AssumeRoleWithWebIdentity) served by cpp-httplib in the test hand out keys that expire in a
// few seconds; the source fetches them once, again before they expire (not on every request),
// re-reads a rotated token, refuses clearly when the endpoint refuses or is gone, and an S3
// blob store signs with what it fetched (s3rver checks the access key id).

#include <gtest/gtest.h>
#include <httplib.h>
#include <stdlib.h>

#include <atomic>
#include <chrono>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>

#include "server/store/s3_blobs.hpp"
#include "server/store/s3_credentials.hpp"
#include "server/store/types.hpp"
#include "tests/server/s3_server.hpp"
#include "tests/server/temp_dir.hpp"

namespace fusion::store::s3 {
namespace {

using namespace std::chrono_literals;

std::string iso_in(std::chrono::seconds from_now) {
  const std::time_t t = std::time(nullptr) + from_now.count();
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// A credentials endpoint on loopback: /creds (container, JSON) and / (STS, XML).
class FakeCredentials {
 public:
  FakeCredentials() {
    server_.Get("/creds", [this](const httplib::Request& req, httplib::Response& res) {
      std::lock_guard lock(mutex_);
      ++container_calls;
      if (req.get_header_value("Authorization") != authorization) {
        res.status = 403;
        res.set_content("{\"message\": \"bad token\"}", "application/json");
        return;
      }
      res.set_content("{\"AccessKeyId\": \"" + access_key +
                          "\", \"SecretAccessKey\": \"S3RVER\", \"Token\": \"tok-" +
                          std::to_string(container_calls) + "\", \"Expiration\": \"" +
                          iso_in(lifetime) + "\"}",
                      "application/json");
    });
    server_.Post("/", [this](const httplib::Request& req, httplib::Response& res) {
      std::lock_guard lock(mutex_);
      ++sts_calls;
      last_token = req.get_param_value("WebIdentityToken");
      if (req.get_param_value("Action") != "AssumeRoleWithWebIdentity" ||
          req.get_param_value("RoleArn") != "arn:aws:iam::123456789012:role/fusiond" ||
          last_token.rfind("jwt-", 0) != 0) {
        res.status = 400;
        res.set_content(
            "<ErrorResponse><Error><Code>InvalidIdentityToken</Code><Message>no"
            "</Message></Error></ErrorResponse>",
            "application/xml");
        return;
      }
      res.set_content(
          "<AssumeRoleWithWebIdentityResponse><AssumeRoleWithWebIdentityResult><Credentials>"
          "<AccessKeyId>" +
              access_key +
              "</AccessKeyId><SecretAccessKey>S3RVER</SecretAccessKey>"
              "<SessionToken>session</SessionToken><Expiration>" +
              iso_in(lifetime) +
              "</Expiration></Credentials></AssumeRoleWithWebIdentityResult>"
              "</AssumeRoleWithWebIdentityResponse>",
          "application/xml");
    });
    port_ = server_.bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~FakeCredentials() { stop(); }
  void stop() {
    if (!thread_.joinable()) return;
    server_.stop();
    thread_.join();
  }
  std::string url(const std::string& path) const {
    return "http://127.0.0.1:" + std::to_string(port_) + path;
  }

  std::mutex mutex_;
  std::string authorization = "Bearer test-token";
  std::string access_key = "S3RVER";
  std::chrono::seconds lifetime = 2s;
  int container_calls = 0, sts_calls = 0;
  std::string last_token;

 private:
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
};

TEST(S3Credentials, TimesParseAsUtc) {
  EXPECT_EQ(CredentialSource::Clock::to_time_t(parse_time("1970-01-02T00:00:01Z")), 86401);
  EXPECT_EQ(CredentialSource::Clock::to_time_t(parse_time("2019-11-09T13:34:41.123Z")), 1573306481);
  EXPECT_THROW(parse_time("2019-11-09 13:34"), std::invalid_argument);
  EXPECT_THROW(parse_time("2019-11-09T13:34:41+02:00"), std::invalid_argument);
}

TEST(S3Credentials, ContainerCredentialsAreFetchedOnceAndAgainBeforeTheyExpire) {
  FakeCredentials fake;
  auto source = container(fake.url("/creds"), "Bearer test-token", "", 2);
  const Credentials a = source->get();
  EXPECT_EQ(a.access_key, "S3RVER");
  EXPECT_EQ(a.session_token, "tok-1");
  EXPECT_EQ(source->get().session_token, "tok-1");  // still fresh: no second request
  EXPECT_EQ(source->fetches(), 1);
  // They expire in 2 s and are refreshed once half of that is left.
  std::this_thread::sleep_for(1200ms);
  EXPECT_EQ(source->get().session_token, "tok-2");
  EXPECT_EQ(source->fetches(), 2);

  // The endpoint refusing the token: a clear error naming the source, once the keys expired.
  {
    std::lock_guard lock(fake.mutex_);
    fake.authorization = "Bearer other";
  }
  std::this_thread::sleep_for(2200ms);
  try {
    source->get();
    ADD_FAILURE() << "expired credentials were used";
  } catch (const Unavailable& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(fake.url("/creds")), std::string::npos) << what;
    EXPECT_NE(what.find("HTTP 403"), std::string::npos) << what;
  }
  // Keys in clear text only to this host or the container agents.
  EXPECT_THROW(container("http://example.com/creds", "", "", 1), std::invalid_argument);
  EXPECT_THROW(container("ftp://127.0.0.1/creds", "", "", 1), std::invalid_argument);
  EXPECT_NO_THROW(container("https://example.com/creds", "", "", 1));
  EXPECT_NO_THROW(container("http://169.254.170.2/v2/credentials/x", "", "", 1));
  // Gone altogether: an error within the timeout, not a hang.
  fake.stop();
  auto gone = container(fake.url("/creds"), "", "", 1);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_THROW(gone->get(), Unavailable);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 3s);
}

TEST(S3Credentials, AWebIdentityTokenIsExchangedWithStsAndReReadOnRefresh) {
  FakeCredentials fake;
  const auto dir = test::fresh_temp_path("webid");
  std::filesystem::create_directories(dir);
  const auto token = dir / "token";
  std::ofstream(token) << "jwt-one\n";
  ::setenv("AWS_WEB_IDENTITY_TOKEN_FILE", token.c_str(), 1);
  ::setenv("AWS_ROLE_ARN", "arn:aws:iam::123456789012:role/fusiond", 1);
  ::setenv("AWS_ENDPOINT_URL_STS", fake.url("").c_str(), 1);
  auto source = from_environment("us-east-1", 2);
  ::unsetenv("AWS_WEB_IDENTITY_TOKEN_FILE");
  ::unsetenv("AWS_ROLE_ARN");
  ::unsetenv("AWS_ENDPOINT_URL_STS");
  ASSERT_TRUE(source);
  const Credentials c = source->get();
  EXPECT_EQ(c.access_key, "S3RVER");
  EXPECT_EQ(c.session_token, "session");
  EXPECT_EQ(fake.last_token, "jwt-one");
  std::ofstream(token) << "jwt-two\n";  // the kubelet rotated it
  std::this_thread::sleep_for(1200ms);
  source->get();
  EXPECT_EQ(fake.sts_calls, 2);
  EXPECT_EQ(fake.last_token, "jwt-two");
  // STS refusing the token: its code in the error.
  std::ofstream(token) << "not-a-jwt\n";
  std::this_thread::sleep_for(2200ms);
  try {
    source->get();
    ADD_FAILURE() << "a refused token gave credentials";
  } catch (const Unavailable& e) {
    EXPECT_NE(std::string(e.what()).find("InvalidIdentityToken"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(S3Credentials, AnS3StoreSignsWithTheFetchedKeys) {
  std::string why;
  test::S3Server* s3 = test::S3Server::shared(&why);
  if (!s3) GTEST_SKIP() << "no S3 server for this test: " << why;
  FakeCredentials fake;
  Config c = s3->config("t" + random_hex(8) + "/");
  c.credentials = {};
  c.credential_source = container(fake.url("/creds"), "Bearer test-token", "", 2);
  c.retry_s = 0.5;
  S3BlobStore blobs(c);
  const std::string key = frame_key(random_hex(16), "1.depth.png");
  blobs.put(key, "depth");
  EXPECT_EQ(blobs.read(key), "depth");
  // The next keys s3rver does not know: once refreshed, requests are refused with them.
  {
    std::lock_guard lock(fake.mutex_);
    fake.access_key = "NOT-S3RVER";
  }
  std::this_thread::sleep_for(1200ms);
  EXPECT_THROW(blobs.put(key, "again"), Unavailable);
  EXPECT_GE(fake.container_calls, 2);
}

}  // namespace
}  // namespace fusion::store::s3
