#include "server/http/server.hpp"

#include <httplib.h>

#include <cctype>
#include <cstdlib>
#include <stdexcept>

#include "server/http/errors.hpp"

namespace fusion::http {
namespace {

Request translate(const httplib::Request& in) {
  Request r;
  r.method = in.method;
  r.path = in.path;
  for (const auto& [k, v] : in.params) r.query.emplace(k, v);
  // A browser cannot put a header on an <img> or a download link: reads may carry their token as
  // access_token instead (it is taken out of the query the routes see). Writes need the header.
  const bool read = in.method == "GET" || in.method == "HEAD";
  if (auto it = r.query.find("access_token"); read && it != r.query.end()) {
    if (!in.has_header("Authorization")) r.headers["authorization"] = "Bearer " + it->second;
    r.query.erase(it);
  }
  for (const auto& [k, v] : in.headers) {
    std::string key = k;
    for (auto& c : key) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    r.headers[key] = v;
  }
  r.multipart = in.is_multipart_form_data();
  if (r.multipart) {
    for (const auto& [name, part] : in.files)
      r.parts.push_back({part.name, part.filename, part.content_type, part.content});
  } else {
    r.body = in.body;
  }
  return r;
}

void send(const Response& from, httplib::Response& to) {
  to.status = from.status;
  for (const auto& [k, v] : from.headers) to.set_header(k, v);
  if (!from.content_type.empty())
    to.set_content(from.body, from.content_type.c_str());
  else
    to.body.clear();
}

// A refused stream's body is read and dropped up to this much, so that the client, still
// sending, gets the answer rather than a reset connection; past it the connection is closed.
constexpr std::size_t kDrainBytes = 64u << 20;

}  // namespace

std::optional<Response> HttpServer::preflight(const Request& r) const {
  if (r.method != "OPTIONS" || options_.cors_origins.empty()) return std::nullopt;
  if (r.header("access-control-request-method").empty()) return std::nullopt;
  Response out;
  out.status = 204;
  out.content_type.clear();
  if (!allowed_origin(r.header("origin"))) return out;  // no CORS headers: the browser refuses
  out.headers.emplace_back("Access-Control-Allow-Methods", "GET, POST, DELETE, OPTIONS");
  out.headers.emplace_back("Access-Control-Allow-Headers",
                           "Authorization, Content-Type, Fusiond-First-Frame");
  out.headers.emplace_back("Access-Control-Max-Age", "600");
  return out;
}

bool HttpServer::allowed_origin(const std::string& origin) const {
  if (origin.empty()) return false;
  for (const auto& o : options_.cors_origins)
    if (o == "*" || o == origin) return true;
  return false;
}

void HttpServer::add_cors(const Request& r, Response& out) const {
  const std::string origin = r.header("origin");
  if (!allowed_origin(origin)) return;
  out.headers.emplace_back("Access-Control-Allow-Origin", origin);
  out.headers.emplace_back("Vary", "Origin");
  out.headers.emplace_back("Access-Control-Expose-Headers", "Content-Disposition, Retry-After");
}

Response HttpServer::stream(const httplib::Request& req, const httplib::ContentReader& reader) {
  const Request r = translate(req);
  std::size_t dropped = 0;
  auto drain = [&] {
    reader([&](const char*, std::size_t n) {
      dropped += n;
      return dropped <= kDrainBytes;
    });
  };
  Response out;
  const std::string type = r.header("content-type").substr(0, r.header("content-type").find(';'));
  if (auto denied = authorize(options_.tokens.get(), r.method, r.path, r.header("authorization"))) {
    out = std::move(*denied);
    drain();
  } else if (type != kStreamMediaType && type != "application/octet-stream") {
    out = error_response(415, "unsupported_media_type",
                         std::string("a frame stream is ") + kStreamMediaType +
                             " (or application/octet-stream), not '" + type + "'");
    drain();
  } else if (streams_.fetch_add(1) >= options_.max_streams) {
    --streams_;
    out = error_response(503, "too_many_streams",
                         "this server reads at most " + std::to_string(options_.max_streams) +
                             " frame streams at once; retry later");
    out.headers.emplace_back("Retry-After", "1");
    drain();
  } else {
    try {
      std::optional<std::int64_t> first_frame;
      if (const std::string h = r.header("fusiond-first-frame"); !h.empty()) {
        char* end = nullptr;
        const long long v = std::strtoll(h.c_str(), &end, 10);
        if (end == h.c_str() || *end != '\0' || v < 0)
          throw ApiError(
              400, "bad_header",
              std::string(kFirstFrameHeader) + ": '" + clip(h) + "' is not a frame number");
        first_frame = v;
      }
      StreamUpload up(api_, req.matches[1].str(), options_.stream, first_frame);
      const bool complete = reader([&](const char* data, std::size_t n) {
        if (up.feed(data, n)) return true;
        dropped += n;
        return dropped <= kDrainBytes;
      });
      out = up.finish(complete);
    } catch (...) {
      out = error_from(std::current_exception(), "POST " + clip(r.path));
      drain();
    }
    --streams_;
  }
  api_.counters().request(r.method, out.status);
  add_cors(r, out);
  return out;
}

HttpServer::HttpServer(Api& api, const ServerOptions& options)
    : api_(api), options_(options), server_(std::make_unique<httplib::Server>()) {
  auto& s = *server_;
  const int threads = options_.threads;
  s.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  s.set_payload_max_length(options_.max_body_bytes);
  s.set_read_timeout(options_.read_timeout_s, 0);
  s.set_write_timeout(options_.write_timeout_s, 0);
  s.set_keep_alive_timeout(options_.keep_alive_timeout_s);
  s.set_keep_alive_max_count(options_.keep_alive_max_requests);
  auto handler = [this](const httplib::Request& req, httplib::Response& res) {
    const Request r = translate(req);
    Response out;
    if (auto pre = preflight(r)) {
      out = std::move(*pre);
    } else if (auto denied =
                   authorize(options_.tokens.get(), r.method, r.path, r.header("authorization"))) {
      out = std::move(*denied);
      api_.counters().request(r.method, out.status);
    } else {
      out = api_.handle(r);
    }
    add_cors(r, out);
    send(out, res);
  };
  // The frame stream is read as it arrives (content-reader handlers are matched before the
  // handlers above, which get the body whole).
  s.Post(R"(/v1/scans/([^/]+)/stream)",
         [this](const httplib::Request& req, httplib::Response& res,
                const httplib::ContentReader& reader) { send(stream(req, reader), res); });
  s.Get(".*", handler);
  s.Delete(".*", handler);
  s.Post(".*", handler);
  s.Put(".*", handler);
  s.Patch(".*", handler);
  s.Options(".*", handler);
  // What cpp-httplib answers itself (413 for an oversized body, 400 for a malformed request)
  // gets the same JSON error body as everything else, and is counted.
  s.set_error_handler([this](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;
    std::string code = res.status == 413 ? "payload_too_large" : "bad_request";
    std::string message = res.status == 413 ? "the request body exceeds the server's limit"
                                            : "the request could not be parsed";
    if (res.status == 404) code = "not_found", message = "no such route";
    Response e = error_response(res.status, code, message);
    res.set_content(e.body, e.content_type.c_str());
    api_.counters().request(req.method.empty() ? "-" : req.method, res.status);
  });
  s.set_exception_handler(
      [this](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
        Response e = error_from(ep, req.method + " " + clip(req.path));
        send(e, res);
        api_.counters().request(req.method, e.status);
      });
}

HttpServer::~HttpServer() {
  stop();
}

void HttpServer::bind() {
  if (options_.port == 0) {
    port_ = server_->bind_to_any_port(options_.host);
    if (port_ <= 0) throw std::runtime_error(options_.host + ": cannot bind any port");
  } else {
    if (!server_->bind_to_port(options_.host, options_.port))
      throw std::runtime_error(options_.host + ":" + std::to_string(options_.port) +
                               ": cannot listen (in use, or not an address of this machine)");
    port_ = options_.port;
  }
}

void HttpServer::serve() {
  server_->listen_after_bind();
}

void HttpServer::stop() {
  if (server_) server_->stop();
}

}  // namespace fusion::http
