#include "server/store/s3_credentials.hpp"

#include <curl/curl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/store/s3_client.hpp"
#include "server/store/types.hpp"

namespace fusion::store::s3 {
namespace {

using namespace std::chrono_literals;

constexpr std::size_t kMaxAnswer = 1u << 20;  // a credentials answer is a few KB

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

struct Answer {
  long status = 0;
  std::string body;
};

std::size_t on_body(char* data, std::size_t size, std::size_t n, void* user) {
  auto* body = static_cast<std::string*>(user);
  if (body->size() + size * n > kMaxAnswer) return 0;  // curl fails the transfer: bounded memory
  body->append(data, size * n);
  return size * n;
}

// One GET (or a form POST when `form` is given) to a credentials endpoint.
Answer request(const std::string& url, const std::vector<std::string>& headers,
               const std::string* form, double timeout_s) {
  CURL* h = curl_easy_init();
  if (!h) throw std::runtime_error("curl_easy_init failed");
  curl_slist* list = nullptr;
  for (const std::string& header : headers) list = curl_slist_append(list, header.c_str());
  Answer out;
  curl_easy_setopt(h, CURLOPT_URL, url.c_str());
  curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(h, CURLOPT_HTTPHEADER, list);
  curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, static_cast<long>(timeout_s * 1000));
  curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS, static_cast<long>(timeout_s * 500));
  curl_easy_setopt(h, CURLOPT_PROTOCOLS_STR, "http,https");
  curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, on_body);
  curl_easy_setopt(h, CURLOPT_WRITEDATA, &out.body);
  if (form) {
    curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(form->size()));
    curl_easy_setopt(h, CURLOPT_POSTFIELDS, form->c_str());
  }
  const CURLcode rc = curl_easy_perform(h);
  if (rc == CURLE_OK) curl_easy_getinfo(h, CURLINFO_RESPONSE_CODE, &out.status);
  curl_slist_free_all(list);
  curl_easy_cleanup(h);
  if (rc != CURLE_OK)
    throw std::runtime_error(url + ": " +
                             (rc == CURLE_WRITE_ERROR ? "answer larger than 1 MiB"
                                                      : std::string(curl_easy_strerror(rc))));
  return out;
}

std::string read_file(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(std::string(what) + " " + path + " cannot be read");
  std::stringstream s;
  s << in.rdbuf();
  std::string text = s.str();
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r' || text.back() == ' '))
    text.pop_back();
  if (text.empty()) throw std::runtime_error(std::string(what) + " " + path + " is empty");
  return text;
}

std::string first(const std::string& xml, const char* tag) {
  const auto v = xml_values(xml, tag);
  return v.empty() ? "" : v.front();
}

class WebIdentity : public CredentialSource {
 public:
  WebIdentity(std::string token_file, std::string role_arn, std::string session,
              std::string endpoint, double timeout_s)
      : token_file_(std::move(token_file)),
        role_arn_(std::move(role_arn)),
        session_(std::move(session)),
        endpoint_(std::move(endpoint)),
        timeout_s_(timeout_s) {
    while (!endpoint_.empty() && endpoint_.back() == '/') endpoint_.pop_back();
  }
  std::string describe() const override {
    return "web identity (role " + role_arn_ + ", token " + token_file_ + ", STS " + endpoint_ +
           ")";
  }

 protected:
  Fetched fetch() override {
    // Read again each time: the kubelet replaces the projected token before it expires.
    const std::string token = read_file(token_file_, "AWS_WEB_IDENTITY_TOKEN_FILE");
    const std::string form = "Action=AssumeRoleWithWebIdentity&Version=2011-06-15&RoleArn=" +
                             uri_encode(role_arn_, false) +
                             "&RoleSessionName=" + uri_encode(session_, false) +
                             "&WebIdentityToken=" + uri_encode(token, false);
    const Answer a =
        request(endpoint_ + "/",
                {"Content-Type: application/x-www-form-urlencoded", "Accept: application/xml"},
                &form, timeout_s_);
    if (a.status != 200) {
      const std::string code = first(a.body, "Code"), message = first(a.body, "Message");
      throw std::runtime_error("STS answered HTTP " + std::to_string(a.status) +
                               (code.empty() ? "" : ": " + code + ": " + message));
    }
    Fetched f;
    f.credentials.access_key = first(a.body, "AccessKeyId");
    f.credentials.secret_key = first(a.body, "SecretAccessKey");
    f.credentials.session_token = first(a.body, "SessionToken");
    if (f.credentials.access_key.empty() || f.credentials.secret_key.empty())
      throw std::runtime_error("STS answer without AccessKeyId/SecretAccessKey");
    f.expires = parse_time(first(a.body, "Expiration"));
    return f;
  }

 private:
  std::string token_file_, role_arn_, session_, endpoint_;
  double timeout_s_;
};

class Container : public CredentialSource {
 public:
  Container(std::string uri, std::string authorization, std::string authorization_file,
            double timeout_s)
      : uri_(std::move(uri)),
        authorization_(std::move(authorization)),
        authorization_file_(std::move(authorization_file)),
        timeout_s_(timeout_s) {}
  std::string describe() const override { return "container credentials at " + uri_; }

 protected:
  Fetched fetch() override {
    std::vector<std::string> headers = {"Accept: application/json"};
    // The file (EKS Pod Identity) is re-read too: its token rotates.
    const std::string auth =
        !authorization_file_.empty()
            ? read_file(authorization_file_, "AWS_CONTAINER_AUTHORIZATION_TOKEN_FILE")
            : authorization_;
    if (auth.find_first_of("\r\n") != std::string::npos)
      throw std::runtime_error("the authorization token holds a line break");
    if (!auth.empty()) headers.push_back("Authorization: " + auth);
    const Answer a = request(uri_, headers, nullptr, timeout_s_);
    if (a.status != 200)
      throw std::runtime_error("HTTP " + std::to_string(a.status) + ": " + a.body.substr(0, 200));
    const nlohmann::json j = nlohmann::json::parse(a.body, nullptr, false);
    const auto text = [&](const char* key) {
      return j.is_object() && j.contains(key) && j[key].is_string() ? j[key].get<std::string>()
                                                                    : std::string();
    };
    Fetched f;
    f.credentials.access_key = text("AccessKeyId");
    f.credentials.secret_key = text("SecretAccessKey");
    f.credentials.session_token = text("Token");
    if (f.credentials.access_key.empty() || f.credentials.secret_key.empty())
      throw std::runtime_error("answer without AccessKeyId/SecretAccessKey: " +
                               a.body.substr(0, 200));
    f.expires = parse_time(text("Expiration"));
    return f;
  }

 private:
  std::string uri_, authorization_, authorization_file_;
  double timeout_s_;
};

}  // namespace

Credentials CredentialSource::get() {
  std::lock_guard lock(mutex_);
  const Clock::time_point now = Clock::now();
  if (have_ && now < refresh_at_) return current_.credentials;
  try {
    ++fetches_;
    Fetched f = fetch();
    if (f.expires <= now) throw std::runtime_error("the credentials fetched have expired already");
    const Clock::duration margin = std::min<Clock::duration>(5min, (f.expires - now) / 2);
    current_ = std::move(f);
    refresh_at_ = current_.expires - margin;
    have_ = true;
    return current_.credentials;
  } catch (const std::exception& e) {
    // The last ones still hold: use them, and ask again in a while rather than on every
    // request (each would wait for the endpoint's timeout).
    if (have_ && now < current_.expires) {
      refresh_at_ = std::min(current_.expires, now + Clock::duration(10s));
      return current_.credentials;
    }
    throw Unavailable("s3 credentials from " + describe() + ": " + e.what());
  }
}

int CredentialSource::fetches() const {
  std::lock_guard lock(mutex_);
  return fetches_;
}

CredentialSource::Clock::time_point parse_time(const std::string& s) {
  std::tm tm{};
  int consumed = 0;
  if (std::sscanf(s.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%n", &tm.tm_year, &tm.tm_mon, &tm.tm_mday,
                  &tm.tm_hour, &tm.tm_min, &tm.tm_sec, &consumed) != 6)
    throw std::invalid_argument("'" + s + "' is not an ISO 8601 time");
  std::string rest = s.substr(std::size_t(consumed));
  if (!rest.empty() && rest.front() == '.') {
    std::size_t digits = 1;
    while (digits < rest.size() && std::isdigit(static_cast<unsigned char>(rest[digits]))) ++digits;
    rest.erase(0, digits);
  }
  if (rest != "Z" && rest != "+00:00")
    throw std::invalid_argument("'" + s + "' is not an ISO 8601 time in UTC");
  tm.tm_year -= 1900;
  tm.tm_mon -= 1;
  return CredentialSource::Clock::from_time_t(timegm(&tm));
}

std::shared_ptr<CredentialSource> web_identity(std::string token_file, std::string role_arn,
                                               std::string session_name, std::string sts_endpoint,
                                               double timeout_s) {
  return std::make_shared<WebIdentity>(std::move(token_file), std::move(role_arn),
                                       std::move(session_name), std::move(sts_endpoint), timeout_s);
}

std::shared_ptr<CredentialSource> container(std::string uri, std::string authorization,
                                            std::string authorization_file, double timeout_s) {
  // As the AWS SDKs do: keys and the token go in clear text only to this host or to the
  // ECS/EKS agents' link-local addresses; anywhere else it must be https.
  if (uri.rfind("https://", 0) != 0) {
    const bool http = uri.rfind("http://", 0) == 0;
    const std::string rest = http ? uri.substr(7) : "";
    const std::string host = rest.substr(0, rest.find_first_of(":/"));
    const bool local = host == "localhost" || host.rfind("127.", 0) == 0 ||
                       rest.rfind("[::1]", 0) == 0 || host == "169.254.170.2" ||
                       host == "169.254.170.23";
    if (!http || !local)
      throw std::invalid_argument("AWS_CONTAINER_CREDENTIALS_FULL_URI: '" + uri +
                                  "' is neither https nor http to loopback or 169.254.170.2/.23");
  }
  return std::make_shared<Container>(std::move(uri), std::move(authorization),
                                     std::move(authorization_file), timeout_s);
}

std::shared_ptr<CredentialSource> from_environment(const std::string& region, double timeout_s) {
  const std::string token_file = env("AWS_WEB_IDENTITY_TOKEN_FILE"), role = env("AWS_ROLE_ARN");
  if (!token_file.empty() && !role.empty()) {
    std::string sts = env("AWS_ENDPOINT_URL_STS");
    if (sts.empty())
      sts = "https://sts." + (region.empty() ? "us-east-1" : region) + ".amazonaws.com";
    std::string session = env("AWS_ROLE_SESSION_NAME");
    if (session.empty()) session = "fusiond-" + std::to_string(::getpid());
    return web_identity(token_file, role, session, sts, timeout_s);
  }
  std::string uri = env("AWS_CONTAINER_CREDENTIALS_FULL_URI");
  if (uri.empty() && !env("AWS_CONTAINER_CREDENTIALS_RELATIVE_URI").empty())
    uri = "http://169.254.170.2" + env("AWS_CONTAINER_CREDENTIALS_RELATIVE_URI");
  if (!uri.empty())
    return container(uri, env("AWS_CONTAINER_AUTHORIZATION_TOKEN"),
                     env("AWS_CONTAINER_AUTHORIZATION_TOKEN_FILE"), timeout_s);
  return nullptr;
}

}  // namespace fusion::store::s3
