#pragma once
// The socket side of the API: a cpp-httplib server that turns each request into an
// http::Request, calls Api::handle and sends the Response. cpp-httplib's defaults (unlimited
// payloads, 5 s read timeouts, 8 pool threads) are replaced by the options below; long work runs
// on the job workers, never on these threads.

#include <cstddef>
#include <memory>
#include <string>

#include "server/http/api.hpp"

namespace httplib {
class Server;
}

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
  Api& api_;
  ServerOptions options_;
  std::unique_ptr<httplib::Server> server_;
  int port_ = 0;
};

}  // namespace fusion::http
