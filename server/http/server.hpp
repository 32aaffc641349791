#pragma once
// The socket side of the API: a cpp-httplib server that turns each request into an
// http::Request, calls Api::handle and sends the Response. Connections are read under the limits
// of connection.hpp (header caps, deadlines, minimum rates, a thread per connection up to
// --max-connections); long work runs on the job workers, never on these threads. Before any
// body byte is read, each request's token, Content-Length and Content-Type are checked (401/403,
// 413, 415); bodies are then read through cpp-httplib's content reader with the size limit
// applied as they arrive, chunked ones too. Here too: CORS, and the frame-stream route, read
// piecewise (stream.hpp).

#include <atomic>
#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/http/api.hpp"
#include "server/http/auth.hpp"
#include "server/http/limits.hpp"
#include "server/http/stream.hpp"

namespace httplib {
struct Request;
class ContentReader;
}  // namespace httplib

namespace fusion::http {

class GuardedServer;

struct ServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;  // 0: any free port (see HttpServer::port())
  /// Largest request body: a larger Content-Length is answered 413 before the body is read, a
  /// chunked body once it grows past it. A 640x480 depth PNG plus colour is about 1 MB; meshes
  /// are bigger. Frame streams (chunked) are bounded per frame instead (stream.max_frame_bytes).
  std::size_t max_body_bytes = 256u << 20;
  /// Bytes of request bodies held in memory at once, over all requests (frame streams hold
  /// theirs frame by frame, outside it). A body that does not fit now gets 503 (Retry-After: 1)
  /// before it is read: with the header caps and max_connections, this bounds what clients can
  /// make the server hold.
  std::size_t max_body_memory_bytes = 1u << 30;
  /// Connections, header caps, deadlines and minimum rates (limits.hpp).
  ConnectionLimits connection;
  /// POST /v1/scans/{id}/stream bodies read at once; more get 503 too_many_streams
  /// (Retry-After: 1). Keep it below connection.max_connections.
  int max_streams = 4;
  StreamLimits stream;
  /// Bearer tokens (auth.hpp); null: no authentication.
  std::shared_ptr<const Tokens> tokens;
  /// Origins answered with CORS headers (and whose OPTIONS preflights are answered); "*" is any.
  std::vector<std::string> cors_origins;
  /// A worker node (fusiond --role worker): only /healthz, /readyz and /metrics are served,
  /// anything else gets 404 not_served naming the role.
  bool probes_only = false;
};

class HttpServer {
 public:
  HttpServer(Api& api, const ServerOptions& options);
  ~HttpServer();

  /// Binds the socket; std::runtime_error naming host:port when that fails.
  void bind();
  /// The bound port (after bind()).
  int port() const { return port_; }
  /// Serves until stop() (blocks); returns at once when stop() came first.
  void serve();
  /// Stops serve() from another thread (or a signal-watching one), whether serve() is running
  /// yet or not: a stop that comes first is kept, not lost.
  void stop();
  /// Connections open now.
  int open_connections() const;

 private:
  Response stream(const httplib::Request& req, const httplib::ContentReader& reader);
  /// A request with a body (all but the stream route), read with the size limit applied.
  Response with_body(const httplib::Request& req, const httplib::ContentReader& reader);
  /// The answer for a request without reading its body: preflights, then the API.
  Response answer(const Request& r);
  /// The refusal of a request from its headers alone (token, Content-Length, Content-Type), or
  /// nullopt: checked before any body byte is read.
  std::optional<Response> refuse_early(const httplib::Request& req) const;
  std::optional<Response> preflight(const Request& r) const;
  bool allowed_origin(const std::string& origin) const;
  void add_cors(const Request& r, Response& out) const;

  Api& api_;
  ServerOptions options_;
  std::unique_ptr<GuardedServer> server_;
  int port_ = 0;
  void stop_listening_once();

  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> stopped_{false};  // cpp-httplib's stop() called (it must be called once)
  std::atomic<int> streams_{0};
  std::atomic<std::size_t> body_bytes_{0};  // held by bodies being read or handled
};

}  // namespace fusion::http
