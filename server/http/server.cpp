#include "server/http/server.hpp"

#include <httplib.h>

#include <cctype>
#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <thread>

#include "server/http/connection.hpp"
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
  if (from.stream && from.stream_size > 0) {  // a blob, read as it is sent
    // Left unset, cpp-httplib answers a Range request 206 (it serves the range from here).
    if (from.status == 200) to.status = -1;
    std::shared_ptr<std::istream> in = from.stream;
    to.set_content_provider(std::size_t(from.stream_size), from.content_type,
                            [in](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
                              return send_piece(
                                  *in, offset, length,
                                  [&](const char* d, std::size_t n) { return sink.write(d, n); });
                            });
  } else if (!from.content_type.empty())
    to.set_content(from.body, from.content_type.c_str());
  else
    to.body.clear();
}

std::string media_type_of(const httplib::Request& req) {
  std::string t = req.get_header_value("Content-Type");
  t = t.substr(0, t.find(';'));
  while (!t.empty() && t.back() == ' ') t.pop_back();
  for (auto& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return t;
}

// What a body route takes, for the 415 that a form-encoded body (curl -d / --data-binary without
// -H 'Content-Type: ...') gets.
std::string accepted_types(const std::string& method, const std::string& path) {
  const bool meshes = path.find("/meshes") != std::string::npos;
  if (method == "POST" && meshes && path.find("/meshes/") == std::string::npos)
    return "the mesh file as the body, as model/ply, model/obj, model/off or model/stl (or "
           "application/octet-stream to have the format detected), e.g. curl -H 'Content-Type: "
           "model/ply' --data-binary @mesh.ply";
  if (path.size() >= 7 && path.compare(path.size() - 7, 7, "/frames") == 0)
    return "multipart/form-data with a 'depth' part (curl -F depth=@depth.png)";
  if (path.size() >= 7 && path.compare(path.size() - 7, 7, "/stream") == 0)
    return std::string(kStreamMediaType) + " or application/octet-stream";
  return "application/json (curl -H 'Content-Type: application/json')";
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

std::optional<Response> HttpServer::refuse_early(const httplib::Request& req) const {
  // As the routes will see it (a read's access_token parameter stands for its header).
  const Request head = translate(req);
  if (options_.probes_only && head.path != "/healthz" && head.path != "/readyz" &&
      head.path != "/metrics")
    return error_response(404, "not_served",
                          "this fusiond is a worker node (--role worker): it serves only "
                          "/healthz, /readyz and /metrics; send API requests to an api node");
  if (auto denied =
          authorize(options_.tokens.get(), head.method, head.path, head.header("authorization")))
    return denied;
  const bool chunked =
      req.get_header_value("Transfer-Encoding").find("chunked") != std::string::npos;
  std::uint64_t length = 0;
  if (req.has_header("Content-Length")) {
    const std::string v = req.get_header_value("Content-Length");
    char* end = nullptr;
    length = std::strtoull(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || v[0] == '-')
      return error_response(400, "bad_request",
                            "Content-Length: '" + clip(v, 40) + "' is not a byte count");
  }
  if (length > options_.max_body_bytes)
    return error_response(413, "payload_too_large",
                          "the body of " + std::to_string(length) +
                              " bytes exceeds this server's limit of " +
                              std::to_string(options_.max_body_bytes) + " bytes");
  if ((chunked || length > 0) && media_type_of(req) == "application/x-www-form-urlencoded")
    return error_response(415, "unsupported_media_type",
                          req.method + " " + clip(req.path) + " takes " +
                              accepted_types(req.method, req.path) +
                              ", not application/x-www-form-urlencoded (what curl sends for "
                              "-d and --data-binary without a Content-Type)");
  return std::nullopt;
}

Response HttpServer::answer(const Request& r) {
  Response out;
  if (auto pre = preflight(r)) {
    out = std::move(*pre);
    api_.counters().request(r.method, out.status);
  } else if (auto denied =
                 authorize(options_.tokens.get(), r.method, r.path, r.header("authorization"))) {
    out = std::move(*denied);
    api_.counters().request(r.method, out.status);
  } else {
    out = api_.handle(r);
  }
  add_cors(r, out);
  return out;
}

// A share of HttpServer::body_bytes_, given back when it goes.
class BodyShare {
 public:
  BodyShare(std::atomic<std::size_t>& used, std::size_t cap) : used_(used), cap_(cap) {}
  ~BodyShare() { used_ -= held_; }
  BodyShare(const BodyShare&) = delete;
  BodyShare& operator=(const BodyShare&) = delete;
  /// Takes `n` more bytes; false when that would pass the cap.
  bool take(std::size_t n) {
    std::size_t cur = used_.load();
    do {
      if (cur + n > cap_) return false;
    } while (!used_.compare_exchange_weak(cur, cur + n));
    held_ += n;
    return true;
  }
  std::size_t held() const { return held_; }

 private:
  std::atomic<std::size_t>& used_;
  std::size_t cap_, held_ = 0;
};

Response HttpServer::with_body(const httplib::Request& req, const httplib::ContentReader& reader) {
  Request r = translate(req);
  BodyShare share(body_bytes_, options_.max_body_memory_bytes);
  const std::size_t declared = static_cast<std::size_t>(
      std::strtoull(req.get_header_value("Content-Length").c_str(), nullptr, 10));
  std::size_t total = 0;
  bool over = false, busy = !share.take(declared);
  auto room = [&](std::size_t n) {
    total += n;
    over = total > options_.max_body_bytes;
    if (!over && total > share.held() && !share.take(total - share.held())) busy = true;
    return !over && !busy;
  };
  bool read = false;
  if (busy) {
    // Not read at all: the answer below, then the connection is closed.
  } else if (req.is_multipart_form_data()) {
    r.multipart = true;
    read = reader(
        [&](const httplib::MultipartFormData& part) {
          r.parts.push_back({part.name, part.filename, part.content_type, {}});
          return true;
        },
        [&](const char* data, std::size_t n) {
          if (!room(n) || r.parts.empty()) return false;
          r.parts.back().content.append(data, n);
          return true;
        });
  } else {
    read = reader([&](const char* data, std::size_t n) {
      if (!room(n)) return false;
      r.body.append(data, n);
      return true;
    });
  }
  if (read) return answer(r);
  // The body was not read to its end: answer and close the connection.
  GuardedStream* conn = current_connection();
  if (conn) conn->close_after_response();
  Response out;
  if (busy) {
    out = error_response(503, "busy",
                         "this server holds at most " +
                             std::to_string(options_.max_body_memory_bytes) +
                             " bytes of request bodies at once; retry later");
    out.headers.emplace_back("Retry-After", "1");
  } else if (over) {
    out = error_response(413, "payload_too_large",
                         "the body exceeds this server's limit of " +
                             std::to_string(options_.max_body_bytes) + " bytes");
  } else if (conn && conn->failure() == ReadFailure::Timeout) {
    out =
        error_response(408, "request_timeout", "the body was too slow: " + conn->failure_message());
  } else {
    out = error_response(400, "bad_request", "the body could not be read (malformed or cut off)");
  }
  api_.counters().request(r.method, out.status);
  add_cors(r, out);
  return out;
}

Response HttpServer::stream(const httplib::Request& req, const httplib::ContentReader& reader) {
  const Request r = translate(req);
  GuardedStream* conn = current_connection();
  if (conn && options_.stream.idle_s > 0) {
    // Streams are long: no whole-request deadline, but an idle limit and a minimum rate.
    RateGuard::Policy p;
    p.idle_s = options_.stream.idle_s;
    p.min_bytes_per_s = options_.stream.min_bytes_per_s;
    p.window_s = options_.stream.idle_s;
    conn->set_body_policy(p);
  }
  std::size_t dropped = 0;
  auto drain = [&] {
    reader([&](const char*, std::size_t n) {
      dropped += n;
      return dropped <= kDrainBytes;
    });
  };
  Response out;
  const std::string type = media_type_of(req);
  if (type != kStreamMediaType && type != "application/octet-stream") {
    out = error_response(415, "unsupported_media_type",
                         std::string("a frame stream is ") + kStreamMediaType +
                             " (or application/octet-stream), not '" + clip(type) + "'");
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
      const bool cut = conn && conn->failure() == ReadFailure::Timeout;
      out = up.finish(complete, cut ? conn->failure_message() : "");
    } catch (...) {
      out = error_from(std::current_exception(), "POST " + clip(r.path));
      drain();
    }
    --streams_;
  }
  if (conn && conn->failure() != ReadFailure::None) conn->close_after_response();
  api_.counters().request(r.method, out.status);
  add_cors(r, out);
  return out;
}

HttpServer::HttpServer(Api& api, const ServerOptions& options)
    : api_(api),
      options_(options),
      server_(std::make_unique<GuardedServer>(options.connection,
                                              [&api](int status, const std::string& code) {
                                                api.counters().request("-", status);
                                                if (code == "too_many_connections")
                                                  api.counters().connection_refused("total");
                                                if (code == "too_many_connections_from_address")
                                                  api.counters().connection_refused("per_address");
                                              })) {
  auto& s = *server_;
  const ConnectionLimits& c = options_.connection;
  // The Keep-Alive header's values (GuardedServer applies them).
  s.set_keep_alive_timeout(static_cast<time_t>(c.keep_alive_timeout_s));
  s.set_keep_alive_max_count(static_cast<std::size_t>(c.keep_alive_max_requests));
  s.set_payload_max_length(options_.max_body_bytes);
  // Refusals from the headers alone, before the body is read; the body is left unread, so the
  // connection is closed after the answer.
  auto has_body = [](const httplib::Request& req) {
    return req.has_header("Transfer-Encoding") ||
           (req.has_header("Content-Length") && req.get_header_value("Content-Length") != "0");
  };
  auto refuse = [this, has_body](const httplib::Request& req, httplib::Response& res) {
    auto refused = refuse_early(req);
    if (!refused) return false;
    Request r;
    r.method = req.method;
    r.headers["origin"] = req.get_header_value("Origin");
    add_cors(r, *refused);
    if (has_body(req)) {
      refused->headers.emplace_back("Connection", "close");
      if (GuardedStream* conn = current_connection()) conn->close_after_response();
    }
    send(*refused, res);
    api_.counters().request(req.method, refused->status);
    return true;
  };
  s.set_pre_routing_handler([refuse, has_body](const httplib::Request& req,
                                               httplib::Response& res) {
    // A body on a route that reads none (GET, OPTIONS) would be parsed as the next request.
    if (has_body(req) && (req.method == "GET" || req.method == "HEAD" || req.method == "OPTIONS"))
      if (GuardedStream* conn = current_connection()) conn->close_after_response();
    return refuse(req, res) ? httplib::Server::HandlerResponse::Handled
                            : httplib::Server::HandlerResponse::Unhandled;
  });
  // A client that waits for "100 Continue" gets the refusal instead, and sends no body.
  s.set_expect_100_continue_handler([refuse](const httplib::Request& req, httplib::Response& res) {
    return refuse(req, res) ? res.status : 100;
  });
  auto handler = [this](const httplib::Request& req, httplib::Response& res) {
    send(answer(translate(req)), res);
  };
  auto body_handler = [this](const httplib::Request& req, httplib::Response& res,
                             const httplib::ContentReader& reader) {
    send(with_body(req, reader), res);
  };
  // The frame stream is read as it arrives; every other body through with_body (content-reader
  // handlers are matched before plain ones, in the order given).
  s.Post(R"(/v1/scans/([^/]+)/stream)",
         [this](const httplib::Request& req, httplib::Response& res,
                const httplib::ContentReader& reader) { send(stream(req, reader), res); });
  s.Post(".*", body_handler);
  s.Put(".*", body_handler);
  s.Patch(".*", body_handler);
  s.Delete(".*", body_handler);
  s.Get(".*", handler);
  s.Options(".*", handler);
  // What cpp-httplib answers itself (a malformed request, a URI over its limit) and what the
  // connection layer cut (headers too large, too slow) get the same JSON error body as
  // everything else, and are counted.
  s.set_error_handler([this](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;
    std::string code = "bad_request", message = "the request could not be parsed";
    const GuardedStream* conn = current_connection();
    if (conn && conn->failure() == ReadFailure::HeaderTooLarge)
      res.status = 431, code = "headers_too_large", message = conn->failure_message();
    else if (conn && conn->failure() == ReadFailure::Timeout)
      res.status = 408, code = "request_timeout", message = conn->failure_message();
    else if (res.status == 413)
      code = "payload_too_large", message = "the request body exceeds the server's limit";
    else if (res.status == 414)
      code = "uri_too_long", message = "the request line is too long";
    else if (res.status == 404)
      code = "not_found", message = "no such route";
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
  server_->widen_backlog(1024);
}

// cpp-httplib's stop() does nothing until listen_after_bind() has marked the server running, so
// a stop() in between (a SIGTERM just after start) was lost and serve() never returned. stop()
// is remembered; a relay hands it on once the server runs. Either stop() sees the server
// running or the relay sees the request (both flags are sequentially consistent atomics).
void HttpServer::serve() {
  if (stop_requested_) return;
  std::atomic<bool> done{false};
  std::thread relay([&] {
    while (!done && !server_->is_running())
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    if (!done && stop_requested_) stop_listening_once();
  });
  server_->listen_after_bind();
  done = true;
  relay.join();
}

void HttpServer::stop_listening_once() {
  if (!stopped_.exchange(true)) server_->stop();
}

int HttpServer::open_connections() const {
  return server_->open_connections();
}

void HttpServer::stop() {
  stop_requested_ = true;
  if (server_ && server_->is_running()) stop_listening_once();
}

}  // namespace fusion::http
