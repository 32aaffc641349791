#include "server/store/s3_sign.hpp"

#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/sha.h>

#include <algorithm>
#include <cctype>
#include <stdexcept>

namespace fusion::store::s3 {
namespace {

std::string hex(const unsigned char* p, std::size_t n) {
  static const char* digits = "0123456789abcdef";
  std::string out(2 * n, '0');
  for (std::size_t i = 0; i < n; ++i) {
    out[2 * i] = digits[p[i] >> 4];
    out[2 * i + 1] = digits[p[i] & 15];
  }
  return out;
}

std::string hmac(std::string_view key, std::string_view data) {
  unsigned char out[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (!HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()),
            reinterpret_cast<const unsigned char*>(data.data()), data.size(), out, &len))
    throw std::runtime_error("s3: HMAC-SHA256 failed");
  return std::string(reinterpret_cast<const char*>(out), len);
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  return std::string(s.substr(b, s.find_last_not_of(" \t") - b + 1));
}

}  // namespace

std::string sha256_hex(std::string_view bytes) {
  unsigned char md[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), md);
  return hex(md, sizeof md);
}

std::string md5_hex(std::string_view bytes) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (!EVP_Digest(bytes.data(), bytes.size(), md, &n, EVP_md5(), nullptr))
    throw std::runtime_error("s3: MD5 is not available in libcrypto");
  return hex(md, n);
}

std::string uri_encode(std::string_view s, bool keep_slash) {
  std::string out;
  out.reserve(s.size());
  static const char* digits = "0123456789ABCDEF";
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~' ||
        (keep_slash && c == '/')) {
      out += static_cast<char>(c);
    } else {
      out += '%';
      out += digits[c >> 4];
      out += digits[c & 15];
    }
  }
  return out;
}

std::string canonical_query(Params query) {
  for (auto& [k, v] : query) {
    k = uri_encode(k, false);
    v = uri_encode(v, false);
  }
  std::sort(query.begin(), query.end());
  std::string out;
  for (const auto& [k, v] : query) out += (out.empty() ? "" : "&") + k + "=" + v;
  return out;
}

Params sign(const SignInput& in, const Credentials& creds) {
  char stamp[32], day[16];
  std::tm tm{};
  gmtime_r(&in.now, &tm);
  std::strftime(stamp, sizeof stamp, "%Y%m%dT%H%M%SZ", &tm);
  std::strftime(day, sizeof day, "%Y%m%d", &tm);

  Params out = in.headers;
  out.emplace_back("x-amz-date", stamp);
  out.emplace_back("x-amz-content-sha256", in.payload_hash);
  if (!creds.session_token.empty()) out.emplace_back("x-amz-security-token", creds.session_token);

  Params canon = {{"host", in.host}};
  for (const auto& [k, v] : out) canon.emplace_back(lower(k), trim(v));
  std::sort(canon.begin(), canon.end());
  std::string headers, signed_names;
  for (const auto& [k, v] : canon) {
    headers += k + ":" + v + "\n";
    signed_names += (signed_names.empty() ? "" : ";") + k;
  }
  const std::string request = in.method + "\n" + in.path + "\n" + in.query + "\n" + headers +
                              "\n" + signed_names + "\n" + in.payload_hash;
  const std::string scope = std::string(day) + "/" + in.region + "/s3/aws4_request";
  const std::string to_sign =
      "AWS4-HMAC-SHA256\n" + std::string(stamp) + "\n" + scope + "\n" + sha256_hex(request);
  std::string key = hmac("AWS4" + creds.secret_key, day);
  key = hmac(key, in.region);
  key = hmac(key, "s3");
  key = hmac(key, "aws4_request");
  const std::string mac = hmac(key, to_sign);
  const std::string signature =
      hex(reinterpret_cast<const unsigned char*>(mac.data()), mac.size());
  out.emplace_back("Authorization", "AWS4-HMAC-SHA256 Credential=" + creds.access_key + "/" +
                                        scope + ", SignedHeaders=" + signed_names +
                                        ", Signature=" + signature);
  return out;
}

}  // namespace fusion::store::s3
