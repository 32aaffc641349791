#include "server/store/s3_client.hpp"

#include <curl/curl.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <stdexcept>
#include <thread>

#include "server/store/types.hpp"

namespace fusion::store::s3 {
namespace {

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

std::size_t on_body(char* data, std::size_t size, std::size_t n, void* user) {
  static_cast<std::string*>(user)->append(data, size * n);
  return size * n;
}

std::size_t on_header(char* data, std::size_t size, std::size_t n, void* user) {
  auto* headers = static_cast<std::map<std::string, std::string>*>(user);
  const std::string_view line(data, size * n);
  const auto colon = line.find(':');
  if (colon != std::string_view::npos) {
    std::string name(line.substr(0, colon));
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    std::string_view value = line.substr(colon + 1);
    while (!value.empty() && (value.front() == ' ' || value.front() == '\t'))
      value.remove_prefix(1);
    while (!value.empty() && (value.back() == '\r' || value.back() == '\n' || value.back() == ' '))
      value.remove_suffix(1);
    (*headers)[name] = std::string(value);
  }
  return size * n;
}

// 501 NotImplemented is an answer, not an outage.
bool retryable(long status) { return (status >= 500 && status != 501) || status == 429; }

}  // namespace

bool parse_url(const std::string& url, Config& config) {
  if (url.rfind("s3://", 0) != 0) return false;
  const std::string rest = url.substr(5);
  const auto slash = rest.find('/');
  config.bucket = rest.substr(0, slash);
  config.prefix = slash == std::string::npos ? "" : rest.substr(slash + 1);
  if (config.bucket.empty())
    throw std::invalid_argument("--blobs: '" + url + "' names no bucket (s3://BUCKET/PREFIX)");
  if (!config.prefix.empty() && config.prefix.back() != '/') config.prefix += '/';
  return true;
}

void fill_from_environment(Config& config) {
  Credentials& c = config.credentials;
  if (c.access_key.empty()) c.access_key = env("AWS_ACCESS_KEY_ID");
  if (c.secret_key.empty()) c.secret_key = env("AWS_SECRET_ACCESS_KEY");
  if (c.session_token.empty()) c.session_token = env("AWS_SESSION_TOKEN");
  if (config.region.empty()) config.region = env("AWS_REGION");
  if (config.region.empty()) config.region = env("AWS_DEFAULT_REGION");
  if (config.region.empty()) config.region = "us-east-1";
  if (config.endpoint.empty()) config.endpoint = env("AWS_ENDPOINT_URL");
  if (c.access_key.empty() && c.secret_key.empty() && !config.credential_source)
    config.credential_source = from_environment(config.region, std::min(config.timeout_s, 10.0));
}

std::vector<std::string> xml_values(std::string_view xml, std::string_view tag) {
  std::vector<std::string> out;
  const std::string open = "<" + std::string(tag) + ">", close = "</" + std::string(tag) + ">";
  for (std::size_t at = xml.find(open); at != std::string_view::npos; at = xml.find(open, at)) {
    const std::size_t b = at + open.size(), e = xml.find(close, b);
    if (e == std::string_view::npos) break;
    out.push_back(xml_unescape(xml.substr(b, e - b)));
    at = e + close.size();
  }
  return out;
}

std::string xml_unescape(std::string_view s) {
  static const std::pair<std::string_view, char> entities[] = {
      {"&amp;", '&'}, {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&apos;", '\''}};
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    bool hit = false;
    if (s[i] == '&')
      for (const auto& [name, c] : entities)
        if (s.substr(i, name.size()) == name) {
          out += c;
          i += name.size();
          hit = true;
          break;
        }
    if (!hit) out += s[i++];
  }
  return out;
}

std::string Response::error_code() const {
  auto codes = xml_values(body, "Code");
  return codes.empty() ? "HTTP " + std::to_string(status) : codes.front();
}

std::string Response::error_message() const {
  auto messages = xml_values(body, "Message");
  if (!messages.empty()) return messages.front();
  return body.substr(0, 200);
}

Client::Client(Config config) : config_(std::move(config)) {
  static const CURLcode init = curl_global_init(CURL_GLOBAL_DEFAULT);
  if (init != CURLE_OK) throw std::runtime_error("s3: libcurl failed to initialise");
  if (config_.region.empty()) config_.region = "us-east-1";
  if (config_.endpoint.empty()) config_.endpoint = "https://s3." + config_.region + ".amazonaws.com";
  std::string e = config_.endpoint;
  while (!e.empty() && e.back() == '/') e.pop_back();
  const auto scheme = e.find("://");
  if (scheme == std::string::npos || e.find('/', scheme + 3) != std::string::npos)
    throw std::invalid_argument("--s3-endpoint: '" + config_.endpoint +
                                "' is not http(s)://HOST[:PORT]");
  scheme_host_ = e;
  host_ = e.substr(scheme + 3);
  if (!config_.credential_source &&
      (config_.credentials.access_key.empty() || config_.credentials.secret_key.empty()))
    throw std::invalid_argument(
        "s3: no credentials (--s3-access-key/--s3-secret-key, AWS_ACCESS_KEY_ID/"
        "AWS_SECRET_ACCESS_KEY, AWS_WEB_IDENTITY_TOKEN_FILE with AWS_ROLE_ARN, or "
        "AWS_CONTAINER_CREDENTIALS_FULL_URI)");
}

Client::~Client() {
  for (void* h : handles_) curl_easy_cleanup(static_cast<CURL*>(h));
}

std::string Client::describe() const {
  return "s3://" + config_.bucket + "/" + config_.prefix + " at " + scheme_host_ +
         (config_.credential_source ? " (" + config_.credential_source->describe() + ")" : "");
}

void* Client::take_handle() const {
  {
    std::lock_guard lock(mutex_);
    ++attempts_;
    if (!handles_.empty()) {
      void* h = handles_.back();
      handles_.pop_back();
      return h;
    }
  }
  CURL* h = curl_easy_init();
  if (!h) throw std::runtime_error("s3: curl_easy_init failed");
  return h;
}

void Client::give_handle(void* handle) const {
  std::lock_guard lock(mutex_);
  handles_.push_back(handle);
}

std::uint64_t Client::attempts() const {
  std::lock_guard lock(mutex_);
  return attempts_;
}

Response Client::once(const Request& r, std::string& transport_error) const {
  const std::string key = r.raw_key ? r.key : (r.key.empty() ? "" : config_.prefix + r.key);
  SignInput in;
  in.method = r.method;
  in.host = host_;
  in.path = "/" + uri_encode(config_.bucket, false) + (key.empty() ? "" : "/" + uri_encode(key, true));
  in.query = canonical_query(r.query);
  in.headers = r.headers;
  in.payload_hash = sha256_hex(r.body);
  in.region = config_.region;
  in.now = std::time(nullptr);
  // Temporary keys are fetched (again, shortly before they expire) here; Unavailable when
  // they cannot be had.
  const Params headers = sign(in, config_.credential_source ? config_.credential_source->get()
                                                            : config_.credentials);

  CURL* h = static_cast<CURL*>(take_handle());
  curl_easy_reset(h);
  const std::string url = scheme_host_ + in.path + (in.query.empty() ? "" : "?" + in.query);
  curl_slist* list = nullptr;
  for (const auto& [k, v] : headers) list = curl_slist_append(list, (k + ": " + v).c_str());
  list = curl_slist_append(list, "Expect:");
  list = curl_slist_append(list, "Content-Type: application/octet-stream");
  Response out;
  curl_easy_setopt(h, CURLOPT_URL, url.c_str());
  curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(h, CURLOPT_HTTPHEADER, list);
  curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, static_cast<long>(config_.timeout_s * 1000));
  curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS, static_cast<long>(config_.timeout_s * 200));
  curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, on_body);
  curl_easy_setopt(h, CURLOPT_WRITEDATA, &out.body);
  curl_easy_setopt(h, CURLOPT_HEADERFUNCTION, on_header);
  curl_easy_setopt(h, CURLOPT_HEADERDATA, &out.headers);
  if (r.method == "HEAD") {
    curl_easy_setopt(h, CURLOPT_NOBODY, 1L);
  } else {
    curl_easy_setopt(h, CURLOPT_CUSTOMREQUEST, r.method.c_str());
    if (r.method == "PUT" || r.method == "POST") {
      curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(r.body.size()));
      curl_easy_setopt(h, CURLOPT_POSTFIELDS, r.body.empty() ? "" : r.body.data());
    }
  }
  const CURLcode rc = curl_easy_perform(h);
  if (rc == CURLE_OK) curl_easy_getinfo(h, CURLINFO_RESPONSE_CODE, &out.status);
  else transport_error = curl_easy_strerror(rc);
  curl_slist_free_all(list);
  if (rc == CURLE_OK) give_handle(h);
  else curl_easy_cleanup(h);  // its connection may be broken
  return out;
}

Response Client::send(const Request& r, const std::string& what) const {
  using clock = std::chrono::steady_clock;
  const auto deadline = clock::now() + std::chrono::duration<double>(config_.retry_s);
  auto backoff = std::chrono::milliseconds(50);
  for (int attempt = 1;; ++attempt) {
    std::string transport;
    Response resp = once(r, transport);
    if (transport.empty() && !retryable(resp.status)) {
      resp.attempts = attempt;
      return resp;
    }
    if (clock::now() + backoff > deadline) {
      const std::string why = transport.empty()
                                  ? resp.error_code() + ": " + resp.error_message()
                                  : transport;
      throw Unavailable("s3 " + r.method + " " + what + " (" + describe() + "): " + why +
                        " (gave up after " + std::to_string(attempt) + " attempts)");
    }
    std::this_thread::sleep_for(backoff);
    backoff = std::min(backoff * 2, std::chrono::milliseconds(1000));
  }
}

Response Client::expect(const Request& r, const std::string& what, std::vector<long> ok) const {
  Response resp = send(r, what);
  const bool good = ok.empty() ? (resp.status >= 200 && resp.status < 300)
                               : std::find(ok.begin(), ok.end(), resp.status) != ok.end();
  if (!good)
    throw Unavailable("s3 " + r.method + " " + what + " (" + describe() + "): " +
                      resp.error_code() + ": " + resp.error_message() + " (HTTP " +
                      std::to_string(resp.status) + ")");
  return resp;
}

}  // namespace fusion::store::s3
