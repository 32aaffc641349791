#include "server/http/server.hpp"

#include <httplib.h>

#include <cctype>
#include <stdexcept>

namespace fusion::http {
namespace {

Request translate(const httplib::Request& in) {
  Request r;
  r.method = in.method;
  r.path = in.path;
  for (const auto& [k, v] : in.params) r.query.emplace(k, v);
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

}  // namespace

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
    send(api_.handle(translate(req)), res);
  };
  s.Get(".*", handler);
  s.Delete(".*", handler);
  s.Post(".*", handler);
  s.Put(".*", handler);
  s.Patch(".*", handler);
  s.Options(".*", handler);
  // What cpp-httplib answers itself (413 for an oversized body, 400 for a malformed request)
  // gets the same JSON error body as everything else.
  s.set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (!res.body.empty()) return;
    std::string code = res.status == 413 ? "payload_too_large" : "bad_request";
    std::string message = res.status == 413 ? "the request body exceeds the server's limit"
                                            : "the request could not be parsed";
    if (res.status == 404) code = "not_found", message = "no such route";
    Response e = error_response(res.status, code, message);
    res.set_content(e.body, e.content_type.c_str());
  });
  s.set_exception_handler(
      [](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
        std::string message = "internal error";
        try {
          if (ep) std::rethrow_exception(ep);
        } catch (const std::exception& e) {
          message = e.what();
        } catch (...) {
        }
        Response e = error_response(500, "internal", message);
        res.status = 500;
        res.set_content(e.body, e.content_type.c_str());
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
