#pragma once
// The socket side of the API: a cpp-httplib server that turns each request into an
// http::Request, calls Api::handle and sends the Response. cpp-httplib's defaults (unlimited
// payloads, 5 s read timeouts, 8 pool threads) are replaced by the options below; long work runs
// on the job workers, never on these threads. Here too: bearer-token checks (auth.hpp), CORS,
// and the frame-stream route, read piecewise through cpp-httplib's content reader (stream.hpp).

#include <atomic>
#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/http/api.hpp"
#include "server/http/auth.hpp"
#include "server/http/stream.hpp"

namespace httplib {
class Server;
struct Request;
class ContentReader;
}  // namespace httplib

namespace fusion::http {

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;  // 0: any free port (see HttpServer::port())
  /// Largest request body; a larger one is answered 413 before it is read. A 640x480 depth PNG
  /// plus colour is about 1 MB; meshes are bigger.
  std::size_t max_body_bytes = 256u << 20;
  int threads = 32;         // connections served at once (keep-alive holds one each)
  int read_timeout_s = 30;  // a client that stalls this long mid-request is dropped
  int write_timeout_s = 30;
  int keep_alive_timeout_s = 5;
  int keep_alive_max_requests = 1000;
  /// POST /v1/scans/{id}/stream bodies read at once; each holds an HTTP thread for its whole
  /// length, so keep it well below `threads`. More get 503 too_many_streams (Retry-After: 1).
  int max_streams = 4;
  StreamLimits stream;
  /// Bearer tokens (auth.hpp); null: no authentication.
  std::shared_ptr<const Tokens> tokens;
  /// Origins answered with CORS headers (and whose OPTIONS preflights are answered); "*" is any.
  std::vector<std::string> cors_origins;
};

class HttpServer {
 public:
  HttpServer(Api& api, const ServerOptions& options);
  ~HttpServer();

  /// Binds the socket; std::runtime_error naming host:port when that fails.
  void bind();
  /// The bound port (after bind()).
  int port() const { return port_; }
  /// Serves until stop() (blocks).
  void serve();
  /// Stops serve() from another thread (or a signal-watching one).
  void stop();

 private:
  Response stream(const httplib::Request& req, const httplib::ContentReader& reader);
  std::optional<Response> preflight(const Request& r) const;
  bool allowed_origin(const std::string& origin) const;
  void add_cors(const Request& r, Response& out) const;

  Api& api_;
  ServerOptions options_;
  std::unique_ptr<httplib::Server> server_;
  int port_ = 0;
  std::atomic<int> streams_{0};
};

}  // namespace fusion::http
