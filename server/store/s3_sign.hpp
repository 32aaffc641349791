#pragma once
// AWS Signature Version 4 for S3 requests (path-style), written against the AWS
// "Signature Version 4 signing process" documentation: canonical request, string to sign,
// derived signing key, Authorization header. Hashes and HMACs come from OpenSSL's libcrypto.

#include <ctime>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace fusion::store::s3 {

struct Credentials {
  std::string access_key;
  std::string secret_key;
  std::string session_token;  // temporary credentials (AWS_SESSION_TOKEN); empty when none
};

using Params = std::vector<std::pair<std::string, std::string>>;

/// Hex SHA-256 of `bytes` (the x-amz-content-sha256 header).
std::string sha256_hex(std::string_view bytes);
/// Hex MD5 of `bytes`: the ETag S3 gives an object stored by one plain PUT.
std::string md5_hex(std::string_view bytes);
/// RFC 3986 percent-encoding as SigV4 wants it; '/' kept when `keep_slash` (object paths).
std::string uri_encode(std::string_view s, bool keep_slash);
/// "k1=v1&k2=v2", keys and values encoded and sorted by key: the URL's and the canonical query.
std::string canonical_query(Params query);

struct SignInput {
  std::string method;        // "PUT"
  std::string host;          // "127.0.0.1:4568", as sent in the Host header
  std::string path;          // already encoded: "/bucket/scans/x/frames/1.depth.png"
  std::string query;         // canonical_query(...)
  Params headers;            // the x-amz-* headers to send besides the ones added here
  std::string payload_hash;  // sha256_hex(body)
  std::string region;
  std::time_t now = 0;
};

/// The headers to send, signed: the caller's plus x-amz-date, x-amz-content-sha256,
/// x-amz-security-token (when set) and Authorization. Host is signed but left to the caller.
Params sign(const SignInput& in, const Credentials& creds);

}  // namespace fusion::store::s3
