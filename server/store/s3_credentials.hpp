#pragma once
// Where the S3 backend's signing keys come from, besides static keys (--s3-access-key or
// AWS_ACCESS_KEY_ID): temporary credentials that expire and are fetched again before they do.
//  - Web identity (Kubernetes IRSA): AWS_WEB_IDENTITY_TOKEN_FILE and AWS_ROLE_ARN; the token
//    (re-read on every refresh: the kubelet rotates it) is exchanged with STS
//    AssumeRoleWithWebIdentity at AWS_ENDPOINT_URL_STS, else https://sts.REGION.amazonaws.com.
//  - Container credentials (ECS, EKS Pod Identity): AWS_CONTAINER_CREDENTIALS_FULL_URI, or
//    AWS_CONTAINER_CREDENTIALS_RELATIVE_URI under http://169.254.170.2, with the Authorization
//    header from AWS_CONTAINER_AUTHORIZATION_TOKEN or AWS_CONTAINER_AUTHORIZATION_TOKEN_FILE.
// Both are plain HTTP(S) requests through libcurl; nothing here signs them.

#include <chrono>
#include <memory>
#include <mutex>
#include <string>

#include "server/store/s3_sign.hpp"

namespace fusion::store::s3 {

class CredentialSource {
 public:
  virtual ~CredentialSource() = default;
  /// The keys to sign with now: fetched again once less than a refresh margin (five minutes,
  /// or half their lifetime when that is shorter) is left. Throws store::Unavailable naming
  /// the source when they cannot be had and the last ones expired.
  Credentials get();
  /// "web identity (role arn:aws:iam::1:role/x, STS https://...)", for logs and errors.
  virtual std::string describe() const = 0;
  /// Fetches done so far (tests).
  int fetches() const;

  using Clock = std::chrono::system_clock;
  struct Fetched {
    Credentials credentials;
    Clock::time_point expires;
  };

 protected:
  /// New credentials and when they expire; throws on failure.
  virtual Fetched fetch() = 0;

 private:
  mutable std::mutex mutex_;
  Fetched current_{};
  Clock::time_point refresh_at_{};
  bool have_ = false;
  int fetches_ = 0;
};

/// AssumeRoleWithWebIdentity at `sts_endpoint` ("https://sts.us-east-1.amazonaws.com").
std::shared_ptr<CredentialSource> web_identity(std::string token_file, std::string role_arn,
                                               std::string session_name,
                                               std::string sts_endpoint, double timeout_s);
/// A GET of `uri` answering {"AccessKeyId", "SecretAccessKey", "Token", "Expiration"}, with
/// `authorization` (or the contents of `authorization_file`) as its Authorization header.
/// std::invalid_argument unless `uri` is https, or http to loopback or 169.254.170.2/.23.
std::shared_ptr<CredentialSource> container(std::string uri, std::string authorization,
                                            std::string authorization_file, double timeout_s);
/// The source the AWS_* environment names (web identity first, then container), or null.
std::shared_ptr<CredentialSource> from_environment(const std::string& region, double timeout_s);

/// "2026-12-17T16:20:00Z" (ISO 8601, UTC, optional fraction) as a time; throws
/// std::invalid_argument otherwise.
CredentialSource::Clock::time_point parse_time(const std::string& iso8601);

}  // namespace fusion::store::s3
